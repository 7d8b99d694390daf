//! The record's messages, one struct per channel. Each channel's JSON schema is derived from its
//! struct ([`schema`]); the field documentation is the schema's description.

use std::borrow::Cow;
use std::collections::BTreeMap;

use encircle_runtime::geometry::polar;
use encircle_runtime::msg::{
    Setpoint, SetpointKind, SwarmState, UavState, NO_SETPOINT, NO_UAV, PLANT,
};
use encircle_runtime::timing::{LatencySummary, LoopStats, TimingSummary};
use schemars::{JsonSchema, Schema, SchemaGenerator};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::metrics::{Recovery, Separation, Tolerances, UavMetrics};

/// The JSON schema of `T` and its name (the schema's `title`, such as `encircle.UavState`), as
/// the record's channels carry them.
pub fn schema<T: JsonSchema>() -> (String, Vec<u8>) {
    let s = schemars::schema_for!(T);
    let name = s
        .get("title")
        .and_then(|t| t.as_str())
        .map_or_else(|| T::schema_name().into_owned(), str::to_owned);
    (name, serde_json::to_vec(&s).expect("a schema serialises"))
}

/// The schema of an `f64` that a fault can make non-finite: serde_json writes NaN and ±inf as
/// `null`, so the schema declares `["number", "null"]`. Unlike `Option<f64>` the field is
/// required: it is always written.
pub(crate) struct Nullable;

impl JsonSchema for Nullable {
    fn schema_name() -> Cow<'static, str> {
        "Nullable".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        schemars::json_schema!({
            "type": ["number", "null"],
            "format": "double",
            "description": "null when not finite (NaN or ±inf)"
        })
    }
}

/// serde_json writes NaN and ±inf as `null`: read a `null` back as NaN, so that a record of
/// garbage data still reads.
pub(crate) fn nullable<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// [`nullable`] for each element of an array (serde reads arrays of up to 32 elements).
pub(crate) fn nullable2<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    Ok(<[Option<f64>; 2]>::deserialize(d)?.map(|v| v.unwrap_or(f64::NAN)))
}

pub(crate) fn nullable4<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 4], D::Error> {
    Ok(<[Option<f64>; 4]>::deserialize(d)?.map(|v| v.unwrap_or(f64::NAN)))
}

fn nullable4_opt<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 4]>, D::Error> {
    Ok(Option::<[Option<f64>; 4]>::deserialize(d)?.map(|a| a.map(|v| v.unwrap_or(f64::NAN))))
}

/// One `/uav/<i>/state` message. A non-finite value is written as `null` and reads back as NaN.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.UavState")]
pub struct StateMsg {
    /// sim time, s
    pub t: f64,
    pub tick: u64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub x: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub y: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub vx: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub vy: f64,
    /// distance to the target, m
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub r: f64,
    /// angle about the target, rad
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub phi: f64,
    /// angular speed, rad/s
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub phidot: f64,
    /// the plant's flags of the UAV (`msg::flags`)
    pub flags: u32,
    /// the tick the entry was measured; frozen (≠ tick) when the sensor is stuck (absent in
    /// records older than the fault contract)
    #[serde(default)]
    pub stamp_tick: Option<u64>,
    /// setpoints of this UAV the plant dropped on purpose, since it started
    #[serde(default)]
    pub dropped_setpoints: u32,
    /// state tick of the newest setpoint the plant has taken (null before the first)
    #[serde(default)]
    pub setpoint_tick: Option<u64>,
    /// MPC release tick held by that setpoint
    #[serde(default)]
    pub setpoint_mpc_tick: Option<u64>,
}

impl StateMsg {
    /// The message of UAV `u` in sample `s`.
    pub fn of(s: &SwarmState, u: &UavState) -> Self {
        let tg = s.target;
        let p = polar(u.x - tg.x, u.y - tg.y, u.vx - tg.vx, u.vy - tg.vy);
        let held = |tick: u64| (tick != NO_SETPOINT).then_some(tick);
        Self {
            t: s.t_ns as f64 * 1e-9,
            tick: s.tick,
            x: u.x,
            y: u.y,
            vx: u.vx,
            vy: u.vy,
            r: p.r,
            phi: p.phi,
            phidot: p.phidot,
            flags: u.flags,
            stamp_tick: Some(u.stamp_tick),
            dropped_setpoints: u.dropped_setpoints,
            setpoint_tick: held(u.setpoint_tick),
            setpoint_mpc_tick: held(u.setpoint_mpc_tick),
        }
    }
}

/// One `/uav/<i>/setpoint` message.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Setpoint")]
pub struct SetpointMsg {
    /// sim time of the state tick it answers, s
    pub t: f64,
    pub tick: u64,
    /// the newest state tick the agent had read: the tick it answers
    pub reply_tick: u64,
    pub seq: u64,
    #[schemars(extend("enum" = ["inner", "mpc", "skip"]))]
    pub kind: Cow<'static, str>,
    pub mpc_tick: u64,
    pub release_ns: u64,
    pub finish_ns: u64,
    pub publish_ns: u64,
    pub solve_ns: u64,
    /// state publish → setpoint publish, ns (null when the monitor could not match its state)
    pub response_ns: Option<u64>,
    /// state publish → the monitor's receipt, on the plant host's clock
    pub round_trip_ns: Option<u64>,
    /// the round trip less the agent's own wake-up → publish: what shared memory or the link
    /// took
    pub transport_ns: Option<u64>,
    pub status: u32,
    pub iterations: u32,
    /// Xd, Yd (Qball-X4) or omega, a (unicycle)
    #[serde(deserialize_with = "nullable2")]
    #[schemars(with = "[Nullable; 2]")]
    pub cmd: [f64; 2],
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub xd: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub yd: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub v1: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub v2: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub phi_di: f64,
    /// 1 hold, 2 fallback, 4 delayed state, 8 dropped state, 16 waiting, 32 fast path (the
    /// LMPC's closed form solved mpc_tick; clarabel was not called)
    pub flags: u32,
    /// what the solver was given: r, phi, gap to leader, gap to lagger
    #[serde(deserialize_with = "nullable4")]
    #[schemars(with = "[Nullable; 4]")]
    pub input: [f64; 4],
    pub lead: Option<u32>,
    pub lag: Option<u32>,
    /// UAVs treated as absent
    pub absent: u32,
}

impl SetpointMsg {
    /// The message of `sp`; `tick_ns` is the sim time of its state tick, `round_trip` the round
    /// trip and transport times (the monitor's `DeadlineBook::round_trip`).
    pub fn of(
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        round_trip: Option<(u64, u64)>,
    ) -> Self {
        let some = |v: u32| (v != NO_UAV).then_some(v);
        let kind = match sp.kind {
            k if k == SetpointKind::Mpc as u32 => "mpc",
            k if k == SetpointKind::Skip as u32 => "skip",
            _ => "inner",
        };
        Self {
            t: tick_ns as f64 * 1e-9,
            tick: sp.tick,
            reply_tick: sp.reply_tick,
            seq: sp.seq,
            kind: Cow::Borrowed(kind),
            mpc_tick: sp.mpc_tick,
            release_ns: sp.release_ns,
            finish_ns: sp.finish_ns,
            publish_ns: sp.publish_ns,
            solve_ns: sp.solve_ns,
            response_ns,
            round_trip_ns: round_trip.map(|r| r.0),
            transport_ns: round_trip.map(|r| r.1),
            status: sp.status,
            iterations: sp.iterations,
            cmd: sp.cmd,
            xd: sp.cmd[0],
            yd: sp.cmd[1],
            v1: sp.v[0],
            v2: sp.v[1],
            phi_di: sp.phi_di,
            flags: sp.flags,
            input: sp.input,
            lead: some(sp.lead),
            lag: some(sp.lag),
            absent: sp.absent,
        }
    }
}

/// One `/timing/<loop>/<i>` message: one loop of one agent, once per simulated second,
/// cumulative.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Timing")]
pub struct TimingMsg {
    pub t: f64,
    pub releases: u64,
    pub responses: u64,
    pub misses: u64,
    /// misses since the previous message
    pub new_misses: u64,
    /// of the misses, those whose window the plant cut short
    pub plant_late: u64,
    pub response_p50_ns: u64,
    pub response_p99_ns: u64,
    pub response_max_ns: u64,
}

impl TimingMsg {
    /// The message of `stats` at sim time `t_ns`, `last_misses` being the misses of the previous
    /// one.
    pub fn of(t_ns: u64, stats: &LoopStats, last_misses: u64) -> Self {
        let r = stats.response.summary();
        Self {
            t: t_ns as f64 * 1e-9,
            releases: stats.releases,
            responses: stats.responses,
            misses: stats.misses,
            new_misses: stats.misses - last_misses,
            plant_late: stats.plant_late,
            response_p50_ns: r.p50_ns,
            response_p99_ns: r.p99_ns,
            response_max_ns: r.max_ns,
        }
    }
}

/// One `/plant/jitter` message.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.PlantJitter")]
pub struct JitterMsg {
    pub t: f64,
    pub tick: u64,
    /// wake time minus ideal tick time
    pub lateness_ns: u64,
    pub overrun: bool,
}

/// One `/miss` message: a deadline miss, why it happened, and the durations it is made of
/// (docs/ARCHITECTURE.md §3.8). A duration the miss has no data for (no setpoint ever came;
/// a lockstep run has no wake-up lateness) is `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Miss")]
pub struct MissMsg {
    /// Sim time of the release, s.
    pub t: f64,
    pub uav: usize,
    /// `mpc` or `inner`.
    #[serde(rename = "loop")]
    pub loop_: String,
    /// The release tick.
    pub tick: u64,
    /// The cause: `fault` (an injected fault of this UAV was active), `plant_late` (the
    /// plant woke late or cut the window short), `no_answer` (none came, and its agent was not
    /// busy with an earlier one), `wake_up`, `queueing`, `solve`, `publish` or `transport` (the
    /// largest share of the answer's time, or of the work it was busy with).
    pub cause: String,
    /// The injected fault active at the release, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// The plant's wake-up lateness at the release tick (realtime), ns.
    pub release_late_ns: Option<u64>,
    /// State publish → the agent's wake-up on it, ns.
    pub wake_ns: Option<u64>,
    /// The agent's wake-up → its computation done, less the solve: waiting behind the other
    /// UAVs of its host, ns.
    pub queue_ns: Option<u64>,
    /// The solve, ns.
    pub solve_ns: Option<u64>,
    /// Computation done → publish (the rest of the host's batch), ns.
    pub publish_ns: Option<u64>,
    /// Publish → received by the monitor, ns.
    pub transport_ns: Option<u64>,
    /// The tick whose setpoint answered the release (late), if one came.
    pub answered_by: Option<u64>,
    /// For a release never answered: the tick of the answer its agent was still computing when
    /// the release's state came (the parts above are then that answer's work).
    #[serde(default)]
    pub busy_with: Option<u64>,
}

/// Misses of one cause in one loop, for the summary and the report's table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.MissCause")]
pub struct MissCauseCount {
    /// `mpc` or `inner`.
    #[serde(rename = "loop")]
    pub loop_: String,
    pub cause: String,
    pub misses: u64,
}

/// One `/target` message.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Target")]
pub struct TargetMsg {
    pub t: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub x: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub y: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub vx: f64,
    #[serde(deserialize_with = "nullable")]
    #[schemars(with = "Nullable")]
    pub vy: f64,
}

impl TargetMsg {
    pub fn of(s: &SwarmState) -> Self {
        let tg = s.target;
        Self {
            t: s.t_ns as f64 * 1e-9,
            x: tg.x,
            y: tg.y,
            vx: tg.vx,
            vy: tg.vy,
        }
    }
}

/// A UAV of a `/fault` message: one index, all of them, or the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum UavRef {
    One(u32),
    All,
    Plant,
}

impl UavRef {
    /// From the contract's `uav` field ([`NO_UAV`] for all, [`PLANT`] for the plant).
    pub fn of(code: u32) -> Self {
        match code {
            NO_UAV => Self::All,
            PLANT => Self::Plant,
            i => Self::One(i),
        }
    }
}

impl std::fmt::Display for UavRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::One(i) => write!(f, "{i}"),
            Self::All => f.write_str("all"),
            Self::Plant => f.write_str("plant"),
        }
    }
}

impl Serialize for UavRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::One(i) => s.serialize_u32(*i),
            Self::All => s.serialize_str("all"),
            Self::Plant => s.serialize_str("plant"),
        }
    }
}

impl<'de> Deserialize<'de> for UavRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            One(u32),
            Word(String),
        }
        match Raw::deserialize(d)? {
            Raw::One(i) => Ok(Self::One(i)),
            Raw::Word(w) if w == "all" => Ok(Self::All),
            Raw::Word(w) if w == "plant" => Ok(Self::Plant),
            Raw::Word(w) => Err(serde::de::Error::custom(format!(
                "uav: expected an index, \"all\" or \"plant\", not {w:?}"
            ))),
        }
    }
}

impl JsonSchema for UavRef {
    fn schema_name() -> Cow<'static, str> {
        "UavRef".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        schemars::json_schema!({
            "description": "the UAV, \"all\" or \"plant\"",
            "oneOf": [
                {"type": "integer", "minimum": 0},
                {"type": "string", "enum": ["all", "plant"]}
            ]
        })
    }
}

/// What a `/fault` message is, and its kind and source: the names the record writes.
pub use encircle_runtime::event::{EventClass, EventKind, EventSource, Reaction};

/// One `/fault` message: an injection, a process event, or a reaction. Fields that do not apply
/// are left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Fault")]
pub struct FaultEvent {
    /// sim time the monitor saw it, s
    pub t: f64,
    /// one of `injection`, `process`, `reaction`
    #[schemars(with = "Cow<'static, str>")]
    #[schemars(extend("enum" = ["injection", "process", "reaction"]))]
    pub event: EventClass,
    // The list is `Reaction::ALL` (a test holds them equal); it is part of the schema, so of the
    // record's bytes.
    /// fault kind (`FaultKind::name`), a lifecycle event (`LifecycleKind::name`), or reaction
    /// (failsafe_entered, failsafe_left, removed, rejoined, landing, landed, took_off,
    /// setpoint_rejected, state_invalid, state_valid_again, hold_entered, hold_left, fallback,
    /// plant_lost, plant_back, input_rejected, tactic_started, tactic_stopped, near_miss)
    #[schemars(with = "Cow<'static, str>")]
    pub kind: EventKind,
    pub uav: UavRef,
    /// timeline, inject, launcher; for a reaction, who reacted: plant, agent, or monitor (what it
    /// saw of the data and of the plant)
    #[schemars(with = "Cow<'static, str>")]
    pub source: EventSource,
    /// the state tick at which a reaction was seen
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
    /// injection: onset, s (a live one's is re-based to the monitor's sim time when received)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<f64>,
    /// injection: how long it lasts, s
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "nullable4_opt"
    )]
    #[schemars(with = "Option<[Nullable; 4]>")]
    pub params: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// process exit: the signal that ended it
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<i32>,
    /// process exit: its exit code, when no signal ended it
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit_code: Option<i32>,
    /// process exit: the pid that ended; restart: the new pid
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<u32>,
    /// the end of an episode (failsafe_left, rejoined, took_off, state_valid_again, hold_left):
    /// how long it lasted, sim s
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lasted_s: Option<f64>,
    /// plant_back: wall time without state samples, s
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_s: Option<f64>,
    /// state_invalid: `invalid` (non-finite or out of range), `stale` (frozen stamp) or
    /// `flagged` (the plant's INVALID_STATE); input_rejected: the `Rejection` name
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<Cow<'static, str>>,
    /// fallback: the solver status
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<u32>,
    /// input_rejected: how many messages were rejected for this reason so far
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
    /// near_miss: the other UAV (the nearest to this one by the published positions)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub other: Option<u32>,
    /// near_miss: the distance between the two by the published positions, m
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// injection of a plant-side kind: false when the run's plant does not apply that kind
    /// (its `plant_faults` declaration, docs/PROTOCOL.md §3.8), so it had no effect
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied: Option<bool>,
}

impl FaultEvent {
    /// An event with only its essentials set.
    pub fn new(
        t: f64,
        event: EventClass,
        kind: impl Into<EventKind>,
        uav: UavRef,
        source: EventSource,
    ) -> Self {
        Self {
            t,
            event,
            kind: kind.into(),
            uav,
            source,
            tick: None,
            at: None,
            duration: None,
            params: None,
            seed: None,
            signal: None,
            exit_code: None,
            pid: None,
            lasted_s: None,
            gap_s: None,
            reason: None,
            status: None,
            count: None,
            other: None,
            distance_m: None,
            applied: None,
        }
    }

    pub fn is_injection(&self) -> bool {
        self.event == EventClass::Injection
    }
}

/// One fault of the run in the `/summary`, with its recovery.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FaultReport {
    /// `timeline`, `inject`, or `launcher` (a process that ended without an injected crash).
    pub source: String,
    pub kind: String,
    pub uav: UavRef,
    /// Onset, sim s.
    pub at: f64,
    pub duration: f64,
    #[serde(deserialize_with = "nullable4")]
    #[schemars(with = "[Nullable; 4]")]
    pub params: [f64; 4],
    pub seed: u64,
    /// False for a plant-side kind the run's plant does not apply: no recovery is measured
    /// for it (it had no effect to recover from).
    #[serde(default = "applied")]
    pub applied: bool,
    #[serde(flatten)]
    pub recovery: Recovery,
}

fn applied() -> bool {
    true
}

/// The `/run` message: what a reader needs to interpret the record alone.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Run")]
pub struct RunInfo {
    pub run_id: String,
    pub n: usize,
    pub r_d: f64,
    pub phi_d: f64,
    pub tick_s: f64,
    /// the resolved scenario, TOML
    pub scenario: String,
}

impl RunInfo {
    pub fn of(run_id: &str, s: &encircle_runtime::scenario::Scenario) -> Self {
        Self {
            run_id: run_id.into(),
            n: s.swarm.n,
            r_d: s.swarm.r_d,
            phi_d: s.swarm.phi_d,
            tick_s: s.tick_s(),
            scenario: encircle_runtime::scenario::ScenarioSource::resolved_toml(s),
        }
    }
}

/// Foxglove's official schema of `/swarm/poses` (record/schemas/foxglove/), verbatim.
pub const POSES_SCHEMA: &str = include_str!("../schemas/foxglove/PosesInFrame.json");
/// Foxglove's official schema of `/target/pose`, verbatim.
pub const POSE_SCHEMA: &str = include_str!("../schemas/foxglove/PoseInFrame.json");

#[derive(Serialize)]
pub(crate) struct Stamp {
    sec: u64,
    nsec: u64,
}

impl Stamp {
    fn of_ns(t_ns: u64) -> Self {
        Self {
            sec: t_ns / 1_000_000_000,
            nsec: t_ns % 1_000_000_000,
        }
    }
}

#[derive(Serialize)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
pub(crate) struct Pose {
    position: Vec3,
    orientation: Quat,
}

impl Pose {
    /// A pose in the plane, heading `theta` about z; `None` if any of its numbers is not finite
    /// (Foxglove's schemas, and its 3D panel, take numbers only).
    fn planar(x: f64, y: f64, theta: f64) -> Option<Self> {
        let h = theta / 2.0;
        let pose = Self {
            position: Vec3 { x, y, z: 0.0 },
            orientation: Quat {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            },
        };
        let (p, q) = (&pose.position, &pose.orientation);
        [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
            .iter()
            .all(|v| v.is_finite())
            .then_some(pose)
    }
}

/// `/swarm/poses` (`foxglove.PosesInFrame`): every UAV whose position and velocity are finite,
/// heading along its velocity.
#[derive(Serialize)]
pub struct PosesMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    poses: Vec<Pose>,
}

impl PosesMsg {
    pub fn of(s: &SwarmState) -> Self {
        Self {
            timestamp: Stamp::of_ns(s.t_ns),
            frame_id: "world",
            poses: s
                .active()
                .iter()
                .filter_map(|u| Pose::planar(u.x, u.y, u.vy.atan2(u.vx)))
                .collect(),
        }
    }
}

/// `/target/pose` (`foxglove.PoseInFrame`).
#[derive(Serialize)]
pub struct PoseMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    pose: Pose,
}

impl PoseMsg {
    /// The target's pose, `None` when its position is not finite.
    pub fn target(s: &SwarmState) -> Option<Self> {
        Some(Self {
            timestamp: Stamp::of_ns(s.t_ns),
            frame_id: "world",
            pose: Pose::planar(s.target.x, s.target.y, 0.0)?,
        })
    }
}

/// Reactions the summary lists (`/fault` holds every one).
pub const SUMMARY_REACTIONS: usize = 500;

/// One host of a run over hosts (docs/ARCHITECTURE.md §8), its agents' figures taken together:
/// what `encircle report` and `encircle campaign` give per host.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HostReport {
    /// Its name in `[[deploy.host]]`.
    pub name: String,
    /// It runs the plant and the monitor (its agents' transport is shared memory).
    pub plant: bool,
    /// The UAVs whose agents it runs.
    pub uavs: Vec<usize>,
    /// State publish → the monitor's receipt of a setpoint, on the plant host's clock, over its
    /// agents, ns.
    pub round_trip: LatencySummary,
    /// The round trip less the agents' own time: the transport's share, ns.
    pub transport: LatencySummary,
    pub inner_releases: u64,
    pub inner_misses: u64,
    pub mpc_releases: u64,
    pub mpc_misses: u64,
    /// Times its UAVs went to failsafe.
    pub failsafe_entries: u64,
    /// Times they left it again: the recoveries.
    pub recoveries: u64,
    /// The faults of this host (a cut of its link, its crash, a fault of one of its UAVs) and
    /// the cuts of every host's link, with the formation's recovery after each.
    pub faults: Vec<HostFault>,
}

/// A fault of a host, as [`HostReport`] lists it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HostFault {
    pub kind: String,
    /// Onset, sim s.
    pub at: f64,
    /// From the onset until the formation is back within the tolerances, s (`None`: never).
    pub recovery_s: Option<f64>,
}

/// The `/summary` message: what `encircle run` prints at the end.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.Summary")]
pub struct Summary {
    pub run_id: String,
    pub scenario: String,
    pub mode: String,
    pub n: usize,
    /// The recorder saw the plant's last sample.
    pub complete: bool,
    pub ticks: u64,
    pub sim_time_s: f64,
    /// Wall time from the first to the last state sample, s.
    pub wall_time_s: f64,
    pub uavs: Vec<UavMetrics>,
    /// What the settle and recovery times are measured against (docs/ARCHITECTURE.md §4.5):
    /// the paper's tolerances, tightened to a fraction of R_D, φ_D and 2π/N for finer
    /// formations. Records from before they scaled read as the paper's.
    #[serde(default)]
    pub tolerances: Tolerances,
    /// When every angle-sorted gap has settled, s after the tactic's start (over the UAVs in
    /// the formation at the end, against 2π/n_live).
    pub gaps_settle_s: Option<f64>,
    /// When the whole formation settled for good: every live UAV within all three tolerances of
    /// docs/ARCHITECTURE.md §4.5, s.
    #[serde(default)]
    pub formation_settle_s: Option<f64>,
    /// When the tactic first started (`timing.start`: 0 unless the run began waiting), sim s;
    /// every settle time above is measured from it. `None`: it never started. Records from
    /// before the start rule read as 0.
    #[serde(default = "started_at_zero")]
    pub tactic_started_s: Option<f64>,
    /// UAVs in the formation (not removed, valid, fresh) at the end.
    #[serde(default)]
    pub n_live: usize,
    /// Every fault of the run, in onset order, with its recovery time: the timeline's and the
    /// live injections, and process exits that no injected crash explains.
    #[serde(default)]
    pub faults: Vec<FaultReport>,
    /// Process events and reactions, in order (the first [`SUMMARY_REACTIONS`]; `/fault` has
    /// them all).
    #[serde(default)]
    pub reactions: Vec<FaultEvent>,
    /// How many of each reaction and process event there were.
    #[serde(default)]
    pub reaction_counts: BTreeMap<String, u64>,
    /// Each UAV's and the swarm's least distance to another over the run, and the near misses.
    #[serde(default)]
    pub separation: Separation,
    /// LMPC solve time over all releases of all agents, ns.
    pub solve_time: LatencySummary,
    /// State publish → setpoint publish, per loop, ns.
    pub response_time_inner: LatencySummary,
    pub response_time_mpc: LatencySummary,
    /// MPC releases whose solver status was not usable (the agent fell back).
    pub solver_fallbacks: u64,
    /// State samples the recorder did not see (realtime mode drops the oldest for a slow reader).
    pub lost_state_samples: u64,
    /// Setpoints the agents sent that the recorder never received (gaps in their sequence
    /// numbers, and a last setpoint the plant took that never arrived).
    #[serde(default)]
    pub lost_setpoints: u64,
    /// UAV-ticks spent in failsafe.
    pub failsafe_ticks: u64,
    /// Times the state did not arrive within 5 plant periods during the run.
    pub plant_silences: u64,
    /// The deadline monitor's figures.
    pub timing: TimingSummary,
    /// How the run broke the checked timing contract; empty when it held.
    pub violations: Vec<String>,
    /// What looks wrong with the run whether or not it is checked (an agent that never made an
    /// MPC release: docs/PROTOCOL.md); also in `violations`.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Each `[[expect]]` rule's result (docs/ARCHITECTURE.md §7.1); the broken ones' violations
    /// are also in `violations`.
    #[serde(default)]
    pub expectations: Vec<crate::expect::ExpectResult>,
    /// The misses of each loop by cause, most first (docs/ARCHITECTURE.md §3.8; each miss is
    /// in `/miss`).
    #[serde(default)]
    pub miss_causes: Vec<MissCauseCount>,
    /// A run over hosts: each host's figures (none for a run on one host).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostReport>,
}

fn started_at_zero() -> Option<f64> {
    Some(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::FaultKind;

    #[test]
    fn the_fault_schema_names_every_reaction_in_order() {
        // The description of `kind` is part of the record's bytes: it stays as written, and
        // this ties its list to the enum the monitor writes from.
        let (_, bytes) = schema::<FaultEvent>();
        let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        let d = v["properties"]["kind"]["description"].as_str().unwrap();
        let d = d.split_whitespace().collect::<Vec<_>>().join(" ");
        let names: Vec<&str> = Reaction::ALL.iter().map(|r| r.as_str()).collect();
        assert!(
            d.ends_with(&format!("or reaction ({})", names.join(", "))),
            "{d}"
        );
        let classes: Vec<&str> = EventClass::ALL.iter().map(|c| c.as_str()).collect();
        assert_eq!(v["properties"]["event"]["enum"], serde_json::json!(classes));
    }

    #[test]
    fn fault_events_and_summaries_round_trip_through_json() {
        let mut e = FaultEvent::new(
            30.0,
            EventClass::Injection,
            FaultKind::Garbage,
            UavRef::All,
            EventSource::Timeline,
        );
        e.at = Some(30.0);
        e.duration = Some(2.0);
        e.params = Some([f64::NAN, 0.0, 1.0, 0.0]);
        e.seed = Some(7);
        let text = serde_json::to_string(&e).unwrap();
        assert!(text.contains(r#""uav":"all""#), "{text}");
        assert!(
            !text.contains("signal"),
            "fields that do not apply are left out: {text}"
        );
        let back: FaultEvent = serde_json::from_str(&text).unwrap();
        assert!(back.params.unwrap()[0].is_nan());
        assert_eq!(
            (back.kind.as_str(), back.uav, back.at),
            ("garbage", UavRef::All, Some(30.0))
        );
        for (u, j) in [(UavRef::One(3), "3"), (UavRef::Plant, r#""plant""#)] {
            assert_eq!(serde_json::to_string(&u).unwrap(), j);
            assert_eq!(serde_json::from_str::<UavRef>(j).unwrap(), u);
        }
        assert!(serde_json::from_str::<UavRef>(r#""some""#).is_err());

        let summary = Summary {
            faults: vec![FaultReport {
                source: "timeline".into(),
                kind: FaultKind::WindGust.name().into(),
                uav: UavRef::One(1),
                at: 30.0,
                duration: 2.0,
                params: [2.0, 0.0, f64::INFINITY, 0.0],
                seed: 1,
                applied: true,
                recovery: Recovery {
                    recovery_s: Some(12.5),
                    max_radius_error_m: 0.3,
                    n_live: 3,
                    window_end_s: 240.0,
                    ..Default::default()
                },
            }],
            reactions: vec![e],
            ..Default::default()
        };
        let text = serde_json::to_string(&summary).unwrap();
        assert!(text.contains(r#""recovery_s":12.5"#), "{text}");
        let back: Summary = serde_json::from_str(&text).unwrap();
        assert_eq!(back.faults[0].recovery, summary.faults[0].recovery);
        assert_eq!(back.faults[0].uav, UavRef::One(1));
        // A state message of garbage reads back as NaN rather than failing.
        let msg: StateMsg = serde_json::from_str(
            r#"{"t":1.0,"tick":100,"x":null,"y":2.0,"vx":0.0,"vy":null,"r":null,"phi":null,"phidot":null,"flags":1}"#,
        )
        .unwrap();
        assert!(msg.x.is_nan() && msg.stamp_tick.is_none());
    }
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    #[test]
    fn every_channel_keeps_its_schema_name_and_its_fields() {
        let names = [
            schema::<StateMsg>().0,
            schema::<SetpointMsg>().0,
            schema::<TargetMsg>().0,
            schema::<TimingMsg>().0,
            schema::<JitterMsg>().0,
            schema::<RunInfo>().0,
            schema::<Summary>().0,
            schema::<FaultEvent>().0,
        ];
        assert_eq!(
            names,
            [
                "encircle.UavState",
                "encircle.Setpoint",
                "encircle.Target",
                "encircle.Timing",
                "encircle.PlantJitter",
                "encircle.Run",
                "encircle.Summary",
                "encircle.Fault",
            ]
        );
        // The schema lists exactly the fields a message has.
        let mut s = Box::new(SwarmState::default());
        s.n = 1;
        s.uavs[0].x = f64::NAN;
        let msg = serde_json::to_value(StateMsg::of(&s, &s.uavs[0])).unwrap();
        let (_, text) = schema::<StateMsg>();
        let sch: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let props = sch["properties"].as_object().unwrap();
        let keys: Vec<_> = msg.as_object().unwrap().keys().collect();
        assert_eq!(keys, props.keys().collect::<Vec<_>>());
        assert_eq!(msg["x"], serde_json::Value::Null, "NaN is written as null");
        assert!(props["x"]["type"]
            .as_array()
            .is_some_and(|t| t.iter().any(|t| t == "null")));
        assert_eq!(props["phi"]["description"], "angle about the target, rad");
        let sp = serde_json::to_value(SetpointMsg::of(&Setpoint::default(), 0, None, None));
        let (_, text) = schema::<SetpointMsg>();
        let sch: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let props = sch["properties"].as_object().unwrap();
        let sp = sp.unwrap();
        let keys: Vec<_> = sp.as_object().unwrap().keys().collect();
        assert_eq!(keys, props.keys().collect::<Vec<_>>());
    }

    #[test]
    fn messages_are_written_as_before() {
        let mut s = Box::new(SwarmState::default());
        s.n = 1;
        s.tick = 7;
        s.t_ns = 70_000_000;
        let u = &mut s.uavs[0];
        (u.x, u.y, u.flags, u.stamp_tick) = (1.5, 0.0, 1, 7);
        (u.setpoint_tick, u.setpoint_mpc_tick) = (NO_SETPOINT, NO_SETPOINT);
        assert_eq!(
            serde_json::to_string(&StateMsg::of(&s, &s.uavs[0])).unwrap(),
            r#"{"t":0.07,"tick":7,"x":1.5,"y":0.0,"vx":0.0,"vy":0.0,"r":1.5,"phi":0.0,"phidot":0.0,"flags":1,"stamp_tick":7,"dropped_setpoints":0,"setpoint_tick":null,"setpoint_mpc_tick":null}"#
        );
        let sp = Setpoint {
            kind: SetpointKind::Mpc as u32,
            tick: 10,
            lead: 2,
            lag: NO_UAV,
            ..Default::default()
        };
        assert_eq!(
            serde_json::to_string(&SetpointMsg::of(&sp, 100_000_000, Some(5), None)).unwrap(),
            r#"{"t":0.1,"tick":10,"reply_tick":0,"seq":0,"kind":"mpc","mpc_tick":0,"release_ns":0,"finish_ns":0,"publish_ns":0,"solve_ns":0,"response_ns":5,"round_trip_ns":null,"transport_ns":null,"status":0,"iterations":0,"cmd":[0.0,0.0],"xd":0.0,"yd":0.0,"v1":0.0,"v2":0.0,"phi_di":0.0,"flags":0,"input":[0.0,0.0,0.0,0.0],"lead":2,"lag":null,"absent":0}"#
        );
    }

    /// The keys of every object in `v`, with their paths, descending into arrays' first items.
    fn key_paths(v: &serde_json::Value, at: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    out.push(format!("{at}/{k}"));
                    key_paths(v, &format!("{at}/{k}"), out);
                }
            }
            serde_json::Value::Array(a) => a.iter().take(1).for_each(|v| key_paths(v, at, out)),
            _ => {}
        }
    }

    /// The property paths the schema `s` lists, resolving `$ref`s into `defs`.
    fn schema_paths(
        s: &serde_json::Value,
        defs: &serde_json::Value,
        at: &str,
        out: &mut Vec<String>,
    ) {
        if let Some(r) = s.get("$ref").and_then(|r| r.as_str()) {
            let name = r.trim_start_matches("#/$defs/");
            return schema_paths(&defs[name], defs, at, out);
        }
        if let Some(items) = s.get("items") {
            schema_paths(items, defs, at, out);
        }
        if let Some(props) = s.get("properties").and_then(|p| p.as_object()) {
            for (k, v) in props {
                out.push(format!("{at}/{k}"));
                schema_paths(v, defs, &format!("{at}/{k}"), out);
            }
        }
    }

    #[test]
    fn the_summary_schema_lists_exactly_the_fields_a_summary_writes() {
        use encircle_runtime::timing::{AgentTimingSummary, TimingSummary};
        let summary = Summary {
            timing: TimingSummary {
                agents: vec![AgentTimingSummary::default()],
                plant: encircle_runtime::timing::PlantTimingSummary {
                    first_unseen: vec![[3, 4]],
                    ..Default::default()
                },
                ..Default::default()
            },
            miss_causes: vec![MissCauseCount::default()],
            hosts: vec![HostReport {
                faults: vec![HostFault::default()],
                ..Default::default()
            }],
            uavs: vec![Default::default()],
            separation: Separation {
                uavs: vec![Default::default()],
                ..Default::default()
            },
            expectations: vec![crate::expect::ExpectResult {
                name: "r".into(),
                rule: "never near_miss".into(),
                status: "held".into(),
                checked: 0,
                violations: Vec::new(),
            }],
            ..Default::default()
        };
        let v = serde_json::to_value(&summary).unwrap();
        let mut written = Vec::new();
        key_paths(&v, "", &mut written);
        let (_, text) = schema::<Summary>();
        let sch: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let mut listed = Vec::new();
        schema_paths(&sch, &sch["$defs"], "", &mut listed);
        // reaction_counts is a map: its keys are data, not fields.
        written.sort();
        listed.sort();
        let missing: Vec<_> = written.iter().filter(|p| !listed.contains(p)).collect();
        let extra: Vec<_> = listed
            .iter()
            .filter(|p| {
                !written.contains(p) && !p.starts_with("/faults") && !p.starts_with("/reactions")
            })
            .collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "not in the schema: {missing:?}; not written: {extra:?}"
        );
        assert!(sch["properties"]["timing"]["$ref"].is_string());
    }

    #[test]
    fn poses_that_are_not_finite_are_left_out() {
        let mut s = Box::new(SwarmState::default());
        s.n = 3;
        for u in s.uavs.iter_mut().take(3) {
            u.flags = encircle_runtime::msg::flags::ACTIVE;
            u.vx = 1.0;
        }
        s.uavs[1].x = f64::NAN;
        s.uavs[2].vy = f64::NAN;
        let v = serde_json::to_value(PosesMsg::of(&s)).unwrap();
        assert_eq!(v["poses"].as_array().unwrap().len(), 1, "{v}");
        assert!(PoseMsg::target(&s).is_some());
        s.target.y = f64::NEG_INFINITY;
        assert!(PoseMsg::target(&s).is_none());
        let official: serde_json::Value = serde_json::from_str(POSES_SCHEMA).unwrap();
        assert_eq!(official["title"], "foxglove.PosesInFrame");
        let official: serde_json::Value = serde_json::from_str(POSE_SCHEMA).unwrap();
        assert_eq!(official["title"], "foxglove.PoseInFrame");
    }
}
