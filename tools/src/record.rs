//! The run's record (DESIGN §6): one MCAP file, JSON messages, a JSON schema per channel, written
//! in compressed chunks so that a crash of the writer still leaves a file readable up to its last
//! chunk. Only the recorder process writes it, never a plant or agent loop.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use encircle_agents::geometry::polar;
use encircle_runtime::msg::{Setpoint, SetpointKind, SwarmState, NO_SETPOINT, NO_UAV, PLANT};
use encircle_runtime::timing::{LatencySummary, Loop, LoopStats, TimingSummary};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::metrics::{Recovery, UavMetrics};

/// Channel names.
pub fn state_topic(i: usize) -> String {
    format!("/uav/{i}/state")
}
pub fn setpoint_topic(i: usize) -> String {
    format!("/uav/{i}/setpoint")
}
pub fn timing_topic(lp: Loop, i: usize) -> String {
    format!("/timing/{}/{i}", lp.as_str())
}
pub const JITTER_TOPIC: &str = "/plant/jitter";
pub const TARGET_TOPIC: &str = "/target";
pub const RUN_TOPIC: &str = "/run";
/// Foxglove's 3D panel shows `foxglove.PosesInFrame` without set-up.
pub const POSES_TOPIC: &str = "/swarm/poses";
pub const TARGET_POSE_TOPIC: &str = "/target/pose";
/// How often the poses are published, in plant ticks (10 Hz at 100 Hz).
const POSES_EVERY: u64 = 10;
pub const SUMMARY_TOPIC: &str = "/summary";
/// Injections, process events and reactions (DESIGN §5, §6).
pub const FAULT_TOPIC: &str = "/fault";

/// Target size of a chunk before compression, bytes. A chunk also ends at every
/// [`Recorder::flush_due`] that finds [`FLUSH_EVERY_NS`] passed.
pub const CHUNK_SIZE: u64 = 256 * 1024;
/// The longest sim or wall time, ns, whose messages may sit in an unfinished chunk: a SIGKILLed
/// recorder loses at most about this much.
pub const FLUSH_EVERY_NS: u64 = 1_000_000_000;

const STATE_SCHEMA: &str = r#"{"type":"object","title":"encircle.UavState","properties":{
"t":{"type":"number","description":"sim time, s"},"x":{"type":"number"},"y":{"type":"number"},
"vx":{"type":"number"},"vy":{"type":"number"},"r":{"type":"number","description":"distance to the target, m"},
"phi":{"type":"number","description":"angle about the target, rad"},"phidot":{"type":"number","description":"angular speed, rad/s"},
"flags":{"type":"integer"},"tick":{"type":"integer"},
"stamp_tick":{"type":"integer","description":"the tick the entry was measured; frozen (≠ tick) when the sensor is stuck"},
"dropped_setpoints":{"type":"integer","description":"setpoints of this UAV the plant dropped on purpose, since it started"},
"setpoint_tick":{"type":["integer","null"],"description":"state tick of the newest setpoint the plant has taken (null before the first)"},
"setpoint_mpc_tick":{"type":["integer","null"],"description":"MPC release tick held by that setpoint"}}}"#;
const SETPOINT_SCHEMA: &str = r#"{"type":"object","title":"encircle.Setpoint","properties":{
"t":{"type":"number"},"tick":{"type":"integer"},"seq":{"type":"integer"},"kind":{"type":"string"},
"mpc_tick":{"type":"integer"},"release_ns":{"type":"integer"},"finish_ns":{"type":"integer"},
"publish_ns":{"type":"integer"},"solve_ns":{"type":"integer"},"response_ns":{"type":["integer","null"]},
"round_trip_ns":{"type":["integer","null"],"description":"state publish → the monitor's receipt, on the plant host's clock"},
"transport_ns":{"type":["integer","null"],"description":"the round trip less the agent's own wake-up → publish: what shared memory or the link took"},
"status":{"type":"integer"},"iterations":{"type":"integer"},"cmd":{"type":"array","items":{"type":"number"},"description":"Xd, Yd (Qball-X4) or omega, a (unicycle)"},"xd":{"type":"number"},"yd":{"type":"number"},
"v1":{"type":"number"},"v2":{"type":"number"},"phi_di":{"type":"number"},
"reply_tick":{"type":"integer","description":"the newest state tick the agent had read: the tick it answers"},
"flags":{"type":"integer","description":"1 hold, 2 fallback, 4 delayed state, 8 dropped state"},
"input":{"type":"array","items":{"type":["number","null"]},"description":"what the solver was given: r, phi, gap to leader, gap to lagger"},
"lead":{"type":["integer","null"]},"lag":{"type":["integer","null"]},"absent":{"type":"integer","description":"UAVs treated as absent"}}}"#;
const TARGET_SCHEMA: &str = r#"{"type":"object","title":"encircle.Target","properties":{
"t":{"type":"number"},"x":{"type":"number"},"y":{"type":"number"},"vx":{"type":"number"},"vy":{"type":"number"}}}"#;
const TIMING_SCHEMA: &str = r#"{"type":"object","title":"encircle.Timing","description":"one loop of one agent, once per simulated second, cumulative",
"properties":{"t":{"type":"number"},"releases":{"type":"integer"},"responses":{"type":"integer"},"misses":{"type":"integer"},
"new_misses":{"type":"integer","description":"misses since the previous message"},
"plant_late":{"type":"integer","description":"of the misses, those whose window the plant cut short"},"response_p50_ns":{"type":"integer"},
"response_p99_ns":{"type":"integer"},"response_max_ns":{"type":"integer"}}}"#;
const JITTER_SCHEMA: &str = r#"{"type":"object","title":"encircle.PlantJitter","properties":{
"t":{"type":"number"},"tick":{"type":"integer"},"lateness_ns":{"type":"integer","description":"wake time minus ideal tick time"},"overrun":{"type":"boolean"}}}"#;
const RUN_SCHEMA: &str = r#"{"type":"object","title":"encircle.Run","properties":{"run_id":{"type":"string"},
"n":{"type":"integer"},"r_d":{"type":"number"},"phi_d":{"type":"number"},"tick_s":{"type":"number"},"scenario":{"type":"string","description":"the resolved scenario, TOML"}}}"#;
const POSES_SCHEMA: &str = r#"{"title":"foxglove.PosesInFrame","type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"frame_id":{"type":"string"},
"poses":{"type":"array","items":{"type":"object","properties":{
"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},
"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}}"#;
const POSE_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"frame_id":{"type":"string"},
"pose":{"type":"object","properties":{
"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},
"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;
const SUMMARY_SCHEMA: &str = r#"{"type":"object","title":"encircle.Summary"}"#;
const FAULT_SCHEMA: &str = r#"{"type":"object","title":"encircle.Fault","description":"an injection, a process event, or a reaction",
"properties":{"t":{"type":"number","description":"sim time the monitor saw it, s"},
"event":{"type":"string","enum":["injection","process","reaction"]},
"kind":{"type":"string","description":"fault kind, process_exit/process_restart, or reaction (failsafe_entered, failsafe_left, removed, rejoined, setpoint_rejected, state_invalid, state_valid_again, hold_entered, hold_left, fallback, plant_lost, plant_back)"},
"uav":{"type":["integer","string"],"description":"the UAV, \"all\" or \"plant\""},
"source":{"type":"string","description":"timeline, inject, launcher; for reactions plant, agent or monitor"},
"tick":{"type":"integer"},"at":{"type":"number","description":"onset, s"},"duration":{"type":"number","description":"s"},
"params":{"type":"array","items":{"type":["number","null"]}},"seed":{"type":"integer"},
"signal":{"type":"integer"},"exit_code":{"type":"integer"},"pid":{"type":"integer"},
"lasted_s":{"type":"number","description":"how long the episode that ends here lasted, sim s"},
"gap_s":{"type":"number","description":"plant_back: wall time without state samples, s"},
"reason":{"type":"string"},"status":{"type":"integer","description":"fallback: the solver status"}}}"#;

/// serde_json writes NaN and ±inf as `null`: read a `null` back as NaN, so that a record of
/// garbage data still reads.
fn nullable<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nullable4<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 4], D::Error> {
    Ok(<[Option<f64>; 4]>::deserialize(d)?.map(|v| v.unwrap_or(f64::NAN)))
}

fn nullable4_opt<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 4]>, D::Error> {
    Ok(Option::<[Option<f64>; 4]>::deserialize(d)?.map(|a| a.map(|v| v.unwrap_or(f64::NAN))))
}

/// One `/uav/<i>/state` message.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateMsg {
    pub t: f64,
    pub tick: u64,
    #[serde(deserialize_with = "nullable")]
    pub x: f64,
    #[serde(deserialize_with = "nullable")]
    pub y: f64,
    #[serde(deserialize_with = "nullable")]
    pub vx: f64,
    #[serde(deserialize_with = "nullable")]
    pub vy: f64,
    #[serde(deserialize_with = "nullable")]
    pub r: f64,
    #[serde(deserialize_with = "nullable")]
    pub phi: f64,
    #[serde(deserialize_with = "nullable")]
    pub phidot: f64,
    pub flags: u32,
    /// The tick the entry was measured (`None` in records older than the fault contract).
    #[serde(default)]
    pub stamp_tick: Option<u64>,
    #[serde(default)]
    pub dropped_setpoints: u32,
    /// The state tick of the newest setpoint the plant has taken (`None` before the first).
    #[serde(default)]
    pub setpoint_tick: Option<u64>,
    /// The MPC release tick that setpoint holds.
    #[serde(default)]
    pub setpoint_mpc_tick: Option<u64>,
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

/// What a `/fault` message is.
pub mod event {
    /// A fault injected from the timeline or live.
    pub const INJECTION: &str = "injection";
    /// A process ended or was restarted (from the launcher).
    pub const PROCESS: &str = "process";
    /// A reaction, derived by the monitor from what the plant and the agents publish.
    pub const REACTION: &str = "reaction";
}

/// One `/fault` message: an injection, a process event or a reaction. Fields that do not apply
/// are left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Sim time at which the monitor saw it, s.
    pub t: f64,
    /// One of [`event`].
    pub event: Cow<'static, str>,
    /// The fault kind (`msg::fault_kind::name`), or the reaction.
    pub kind: Cow<'static, str>,
    pub uav: UavRef,
    /// `timeline`, `inject` or `launcher`; for a reaction, who reacted: `plant`, `agent`, or
    /// `monitor` (what it saw of the data and of the plant).
    pub source: Cow<'static, str>,
    /// The state tick at which a reaction was seen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
    /// Injection: onset (a live one's is re-based to the monitor's sim time when received), s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<f64>,
    /// Injection: how long it lasts, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "nullable4_opt"
    )]
    pub params: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Process exit: the signal that ended it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<i32>,
    /// Process exit: its exit code, when no signal ended it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit_code: Option<i32>,
    /// Process exit: the pid that ended; restart: the new pid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<u32>,
    /// The end of an episode (`failsafe_left`, `rejoined`, `state_valid_again`, `hold_left`):
    /// how long it lasted, sim s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lasted_s: Option<f64>,
    /// `plant_back`: wall time without state samples, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_s: Option<f64>,
    /// `state_invalid`: `invalid` (non-finite or out of range), `stale` (frozen stamp) or
    /// `flagged` (the plant's INVALID_STATE).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<Cow<'static, str>>,
    /// `fallback`: the solver status.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<u32>,
}

impl FaultEvent {
    /// An event with only its essentials set.
    pub fn new(
        t: f64,
        event: &'static str,
        kind: &'static str,
        uav: UavRef,
        source: &'static str,
    ) -> Self {
        Self {
            t,
            event: Cow::Borrowed(event),
            kind: Cow::Borrowed(kind),
            uav,
            source: Cow::Borrowed(source),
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
        }
    }

    pub fn is_injection(&self) -> bool {
        self.event == event::INJECTION
    }
}

/// One fault of the run in the `/summary`, with its recovery.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultReport {
    /// `timeline`, `inject`, or `launcher` (a process that ended without an injected crash).
    pub source: String,
    pub kind: String,
    pub uav: UavRef,
    /// Onset, sim s.
    pub at: f64,
    pub duration: f64,
    #[serde(deserialize_with = "nullable4")]
    pub params: [f64; 4],
    pub seed: u64,
    #[serde(flatten)]
    pub recovery: Recovery,
}

#[derive(Serialize)]
struct SetpointMsg {
    t: f64,
    tick: u64,
    reply_tick: u64,
    seq: u64,
    kind: &'static str,
    mpc_tick: u64,
    release_ns: u64,
    finish_ns: u64,
    publish_ns: u64,
    solve_ns: u64,
    response_ns: Option<u64>,
    round_trip_ns: Option<u64>,
    transport_ns: Option<u64>,
    status: u32,
    iterations: u32,
    /// The command: `Xd, Yd` for the Qball-X4, `ω, a` for the unicycle.
    cmd: [f64; 2],
    xd: f64,
    yd: f64,
    v1: f64,
    v2: f64,
    phi_di: f64,
    flags: u32,
    input: [f64; 4],
    lead: Option<u32>,
    lag: Option<u32>,
    absent: u32,
}

#[derive(Serialize)]
struct TimingMsg {
    t: f64,
    releases: u64,
    responses: u64,
    misses: u64,
    new_misses: u64,
    plant_late: u64,
    response_p50_ns: u64,
    response_p99_ns: u64,
    response_max_ns: u64,
}

#[derive(Serialize)]
struct JitterMsg {
    t: f64,
    tick: u64,
    lateness_ns: u64,
    overrun: bool,
}

#[derive(Serialize)]
struct TargetMsg {
    t: f64,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
}

/// The `/run` message: what a reader needs to interpret the record alone.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RunInfo {
    pub run_id: String,
    pub n: usize,
    pub r_d: f64,
    pub phi_d: f64,
    pub tick_s: f64,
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

#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u64,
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
struct Pose {
    position: Vec3,
    orientation: Quat,
}

impl Pose {
    /// A pose in the plane, heading `theta` about z.
    fn planar(x: f64, y: f64, theta: f64) -> Self {
        let h = theta / 2.0;
        Self {
            position: Vec3 { x, y, z: 0.0 },
            orientation: Quat {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            },
        }
    }
}

#[derive(Serialize)]
struct PosesMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    poses: Vec<Pose>,
}

#[derive(Serialize)]
struct PoseMsg {
    timestamp: Stamp,
    frame_id: &'static str,
    pose: Pose,
}

/// Reactions the summary lists (`/fault` holds every one).
pub const SUMMARY_REACTIONS: usize = 500;

/// The `/summary` message: what `encircle run` prints at the end.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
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
    /// When every angle-sorted gap has settled, s (over the UAVs in the formation at the end,
    /// against 2π/n_live).
    pub gaps_settle_s: Option<f64>,
    /// When the whole formation settled for good: every live UAV within all three tolerances of
    /// DESIGN §4.5, s.
    #[serde(default)]
    pub formation_settle_s: Option<f64>,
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
    /// LMPC solve time over all releases of all agents, ns.
    pub solve_time: LatencySummary,
    /// State publish → setpoint publish, per loop, ns.
    pub response_time_inner: LatencySummary,
    pub response_time_mpc: LatencySummary,
    /// MPC releases whose solver status was not usable (the agent fell back).
    pub solver_fallbacks: u64,
    /// State samples the recorder did not see (realtime mode drops the oldest for a slow reader).
    pub lost_state_samples: u64,
    /// UAV-ticks spent in failsafe.
    pub failsafe_ticks: u64,
    /// Times the state did not arrive within 5 plant periods during the run.
    pub plant_silences: u64,
    /// The deadline monitor's figures.
    pub timing: TimingSummary,
    /// How the run broke the checked timing contract; empty when it held.
    pub violations: Vec<String>,
}

/// Why the record could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The MCAP writer or reader failed (for a reader: not an MCAP file, or damaged).
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
}

/// Writes the record.
pub struct Recorder {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    state_ch: Vec<u16>,
    setpoint_ch: Vec<u16>,
    target_ch: u16,
    summary_ch: u16,
    /// Per UAV: the MPC and inner-loop timing channels, and the misses last written to them.
    timing_ch: Vec<[(u16, u64); 2]>,
    jitter_ch: u16,
    poses_ch: u16,
    target_pose_ch: u16,
    fault_ch: u16,
    buf: Vec<u8>,
    seq: u32,
    /// Messages written since the last flush.
    dirty: bool,
    /// Sim and wall (CLOCK_MONOTONIC) time of the last flush, ns.
    flushed_sim_ns: u64,
    flushed_wall_ns: u64,
}

impl Recorder {
    pub fn create(path: &Path, info: &RunInfo) -> Result<Self, RecordError> {
        let n = info.n;
        let io = |source| RecordError::Io {
            path: path.into(),
            source,
        };
        let mc = |source| RecordError::Mcap {
            path: path.into(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(mc)?;
        let meta = BTreeMap::new();
        let s_state = w
            .add_schema("encircle.UavState", "jsonschema", STATE_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_sp = w
            .add_schema(
                "encircle.Setpoint",
                "jsonschema",
                SETPOINT_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let s_tg = w
            .add_schema("encircle.Target", "jsonschema", TARGET_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_sum = w
            .add_schema("encircle.Summary", "jsonschema", SUMMARY_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_timing = w
            .add_schema("encircle.Timing", "jsonschema", TIMING_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_jitter = w
            .add_schema(
                "encircle.PlantJitter",
                "jsonschema",
                JITTER_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let mut state_ch = Vec::with_capacity(n);
        let mut setpoint_ch = Vec::with_capacity(n);
        for i in 0..n {
            state_ch.push(
                w.add_channel(s_state, &state_topic(i), "json", &meta)
                    .map_err(mc)?,
            );
            setpoint_ch.push(
                w.add_channel(s_sp, &setpoint_topic(i), "json", &meta)
                    .map_err(mc)?,
            );
        }
        let target_ch = w
            .add_channel(s_tg, TARGET_TOPIC, "json", &meta)
            .map_err(mc)?;
        let summary_ch = w
            .add_channel(s_sum, SUMMARY_TOPIC, "json", &meta)
            .map_err(mc)?;
        let mut timing_ch = Vec::with_capacity(n);
        for i in 0..n {
            timing_ch.push([
                (
                    w.add_channel(s_timing, &timing_topic(Loop::Mpc, i), "json", &meta)
                        .map_err(mc)?,
                    0,
                ),
                (
                    w.add_channel(s_timing, &timing_topic(Loop::Inner, i), "json", &meta)
                        .map_err(mc)?,
                    0,
                ),
            ]);
        }
        let jitter_ch = w
            .add_channel(s_jitter, JITTER_TOPIC, "json", &meta)
            .map_err(mc)?;
        let s_run = w
            .add_schema("encircle.Run", "jsonschema", RUN_SCHEMA.as_bytes())
            .map_err(mc)?;
        let s_poses = w
            .add_schema(
                "foxglove.PosesInFrame",
                "jsonschema",
                POSES_SCHEMA.as_bytes(),
            )
            .map_err(mc)?;
        let s_pose = w
            .add_schema("foxglove.PoseInFrame", "jsonschema", POSE_SCHEMA.as_bytes())
            .map_err(mc)?;
        let run_ch = w.add_channel(s_run, RUN_TOPIC, "json", &meta).map_err(mc)?;
        let poses_ch = w
            .add_channel(s_poses, POSES_TOPIC, "json", &meta)
            .map_err(mc)?;
        let target_pose_ch = w
            .add_channel(s_pose, TARGET_POSE_TOPIC, "json", &meta)
            .map_err(mc)?;
        let s_fault = w
            .add_schema("encircle.Fault", "jsonschema", FAULT_SCHEMA.as_bytes())
            .map_err(mc)?;
        let fault_ch = w
            .add_channel(s_fault, FAULT_TOPIC, "json", &meta)
            .map_err(mc)?;
        let json = serde_json::to_vec(info).expect("plain struct serialises");
        let header = mcap::records::MessageHeader {
            channel_id: run_ch,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &json).map_err(mc)?;
        // The header, the schemas, the channels and the run's info are on disk before any data.
        w.flush().map_err(mc)?;
        Ok(Self {
            fault_ch,
            dirty: false,
            flushed_sim_ns: 0,
            flushed_wall_ns: encircle_runtime::clock::monotonic_ns(),
            poses_ch,
            target_pose_ch,
            path: path.into(),
            w,
            state_ch,
            setpoint_ch,
            target_ch,
            summary_ch,
            timing_ch,
            jitter_ch,
            buf: Vec::with_capacity(1024),
            seq: 0,
        })
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("plain structs serialise");
        self.seq = self.seq.wrapping_add(1);
        self.dirty = true;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.w
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| RecordError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Records one state sample: `/uav/<i>/state` for every UAV, and `/target`.
    pub fn state(&mut self, s: &SwarmState) -> Result<(), RecordError> {
        let t = s.t_ns as f64 * 1e-9;
        let tg = s.target;
        for (i, u) in s.active().iter().enumerate().take(self.state_ch.len()) {
            let p = polar(u.x - tg.x, u.y - tg.y, u.vx - tg.vx, u.vy - tg.vy);
            let msg = StateMsg {
                t,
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
                setpoint_tick: (u.setpoint_tick != NO_SETPOINT).then_some(u.setpoint_tick),
                setpoint_mpc_tick: (u.setpoint_mpc_tick != NO_SETPOINT)
                    .then_some(u.setpoint_mpc_tick),
            };
            self.write(self.state_ch[i], s.t_ns, s.publish_ns, &msg)?;
        }
        let msg = TargetMsg {
            t,
            x: tg.x,
            y: tg.y,
            vx: tg.vx,
            vy: tg.vy,
        };
        self.write(self.target_ch, s.t_ns, s.publish_ns, &msg)?;
        if s.tick.is_multiple_of(POSES_EVERY) || s.is_end() {
            let stamp = || Stamp {
                sec: s.t_ns / 1_000_000_000,
                nsec: s.t_ns % 1_000_000_000,
            };
            let poses = s
                .active()
                .iter()
                .map(|u| Pose::planar(u.x, u.y, u.vy.atan2(u.vx)))
                .collect();
            self.write(
                self.poses_ch,
                s.t_ns,
                s.publish_ns,
                &PosesMsg {
                    timestamp: stamp(),
                    frame_id: "world",
                    poses,
                },
            )?;
            let pose = PoseMsg {
                timestamp: stamp(),
                frame_id: "world",
                pose: Pose::planar(tg.x, tg.y, 0.0),
            };
            self.write(self.target_pose_ch, s.t_ns, s.publish_ns, &pose)?;
        }
        Ok(())
    }

    /// Records one setpoint; `tick_ns` is the sim time of its state tick.
    pub fn setpoint(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        round_trip: Option<(u64, u64)>,
    ) -> Result<(), RecordError> {
        let Some(&ch) = self.setpoint_ch.get(sp.uav as usize) else {
            return Ok(());
        };
        let some = |v: u32| (v != NO_UAV).then_some(v);
        let msg = SetpointMsg {
            t: tick_ns as f64 * 1e-9,
            tick: sp.tick,
            reply_tick: sp.reply_tick,
            seq: sp.seq,
            kind: match sp.kind {
                k if k == SetpointKind::Mpc as u32 => "mpc",
                k if k == SetpointKind::Skip as u32 => "skip",
                _ => "inner",
            },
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
        };
        self.write(ch, tick_ns, sp.publish_ns, &msg)
    }

    /// Records the cumulative timing of one loop of agent `uav` at sim time `t_ns`.
    pub fn timing(
        &mut self,
        lp: Loop,
        uav: usize,
        t_ns: u64,
        stats: &LoopStats,
    ) -> Result<(), RecordError> {
        let k = if lp == Loop::Mpc { 0 } else { 1 };
        let Some(&(ch, last)) = self.timing_ch.get(uav).map(|c| &c[k]) else {
            return Ok(());
        };
        let r = stats.response.summary();
        let msg = TimingMsg {
            t: t_ns as f64 * 1e-9,
            releases: stats.releases,
            responses: stats.responses,
            misses: stats.misses,
            new_misses: stats.misses - last,
            plant_late: stats.plant_late,
            response_p50_ns: r.p50_ns,
            response_p99_ns: r.p99_ns,
            response_max_ns: r.max_ns,
        };
        self.timing_ch[uav][k].1 = stats.misses;
        self.write(ch, t_ns, t_ns, &msg)
    }

    /// Records the plant's lateness at one tick.
    pub fn jitter(
        &mut self,
        t_ns: u64,
        tick: u64,
        lateness_ns: u64,
        overrun: bool,
    ) -> Result<(), RecordError> {
        let msg = JitterMsg {
            t: t_ns as f64 * 1e-9,
            tick,
            lateness_ns,
            overrun,
        };
        self.write(self.jitter_ch, t_ns, t_ns, &msg)
    }

    pub fn summary(&mut self, s: &Summary, log_ns: u64) -> Result<(), RecordError> {
        self.write(self.summary_ch, log_ns, log_ns, s)
    }

    /// Records one `/fault` message, logged at sim time `log_ns`.
    pub fn fault(&mut self, e: &FaultEvent, log_ns: u64) -> Result<(), RecordError> {
        self.write(self.fault_ch, log_ns, log_ns, e)
    }

    /// Ends the current chunk and hands everything written so far to the file, so that a
    /// SIGKILL of the recorder loses nothing before this point.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.w.flush().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        self.dirty = false;
        Ok(())
    }

    /// Flushes ([`Recorder::flush`]) if messages were written and [`FLUSH_EVERY_NS`] of sim time
    /// (`sim_ns`) or of wall time (`wall_ns`, CLOCK_MONOTONIC) passed since the last flush.
    /// Returns whether it flushed. Call it after each batch of messages.
    pub fn flush_due(&mut self, sim_ns: u64, wall_ns: u64) -> Result<bool, RecordError> {
        let due = sim_ns.abs_diff(self.flushed_sim_ns) >= FLUSH_EVERY_NS
            || wall_ns.saturating_sub(self.flushed_wall_ns) >= FLUSH_EVERY_NS;
        if !(self.dirty && due) {
            return Ok(false);
        }
        self.flush()?;
        self.flushed_sim_ns = sim_ns;
        self.flushed_wall_ns = wall_ns;
        Ok(true)
    }

    /// Messages written so far (the MCAP sequence number of the newest).
    #[cfg(test)]
    pub fn written(&self) -> u32 {
        self.seq
    }

    /// Writes the summary section and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.w.finish().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }
}

/// Reads the `/summary` of a record.
pub fn read_summary(path: &Path) -> Result<Option<Summary>, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.into(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|source| RecordError::Mcap {
        path: path.into(),
        source,
    })?;
    let mut found = None;
    for msg in stream {
        let msg = msg.map_err(|source| RecordError::Mcap {
            path: path.into(),
            source,
        })?;
        if msg.channel.topic == SUMMARY_TOPIC {
            found = serde_json::from_slice(&msg.data).ok();
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::{fault_kind, flags, SetpointKind};

    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "encircle-record-{tag}-{}-{}",
                std::process::id(),
                encircle_runtime::clock::monotonic_ns()
            ));
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn info(n: usize) -> RunInfo {
        RunInfo {
            run_id: "test".into(),
            n,
            r_d: 1.5,
            phi_d: 0.15,
            tick_s: 0.01,
            scenario: String::new(),
        }
    }

    /// Writes `ticks` plant ticks of 3 UAVs (states, a setpoint each, a fault at tick 500),
    /// calling `after` after each tick with the recorder and the tick's sim time.
    fn write_run(rec: &mut Recorder, ticks: u64, mut after: impl FnMut(&mut Recorder, u64)) {
        let mut s = Box::new(SwarmState::default());
        s.n = 3;
        for tick in 0..ticks {
            s.tick = tick;
            s.t_ns = tick * 10_000_000;
            for (i, u) in s.uavs.iter_mut().take(3).enumerate() {
                let a = i as f64 * 2.1 + 0.0015 * tick as f64;
                u.x = 1.5 * a.cos();
                u.y = 1.5 * a.sin();
                u.flags = flags::ACTIVE;
                u.stamp_tick = tick;
            }
            rec.state(&s).unwrap();
            for i in 0..3 {
                let sp = Setpoint {
                    uav: i,
                    kind: SetpointKind::Inner as u32,
                    tick,
                    reply_tick: tick,
                    seq: tick,
                    cmd: [0.1, -0.2],
                    lead: NO_UAV,
                    lag: NO_UAV,
                    ..Default::default()
                };
                rec.setpoint(&sp, s.t_ns, Some(50_000), Some((60_000, 20_000)))
                    .unwrap();
            }
            if tick == 500 {
                let e = FaultEvent::new(
                    5.0,
                    event::REACTION,
                    "failsafe_entered",
                    UavRef::One(1),
                    "plant",
                );
                rec.fault(&e, s.t_ns).unwrap();
            }
            after(rec, s.t_ns);
        }
    }

    /// The messages a linear read gets before the file ends or breaks off, and whether it broke.
    fn read_linear(bytes: &[u8]) -> (Vec<u32>, bool) {
        let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
        let Ok(stream) = mcap::MessageStream::new_with_options(bytes, options) else {
            return (Vec::new(), true);
        };
        let mut seqs = Vec::new();
        for m in stream {
            match m {
                Ok(m) => seqs.push(m.sequence),
                Err(_) => return (seqs, true),
            }
        }
        (seqs, false)
    }

    #[test]
    fn a_killed_recorder_leaves_every_flushed_chunk_readable() {
        let dir = TempDir::new("kill");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        let mut flushes = Vec::new();
        // 10.5 s of sim time; a flush at least every simulated second.
        write_run(&mut rec, 1050, |rec, t_ns| {
            if rec
                .flush_due(t_ns, encircle_runtime::clock::monotonic_ns())
                .unwrap()
            {
                flushes.push((t_ns, rec.written()));
            }
        });
        assert!(flushes.len() >= 10, "{flushes:?}");
        for w in flushes.windows(2) {
            assert!(
                w[1].0 - w[0].0 <= FLUSH_EVERY_NS + 10_000_000,
                "{flushes:?}"
            );
        }
        let (flushed_ns, flushed_seq) = *flushes.last().unwrap();
        assert!(rec.written() > flushed_seq, "messages after the last flush");
        // SIGKILL: no destructor runs, whatever the writer still buffers is lost.
        std::mem::forget(rec);

        let bytes = std::fs::read(&path).unwrap();
        let (seqs, _) = read_linear(&bytes);
        // Every message up to the last flush, in order, none missing (/run is message 0).
        assert!(
            seqs.len() as u32 > flushed_seq,
            "read {} messages, {} written by the flush at {} s",
            seqs.len(),
            flushed_seq + 1,
            flushed_ns as f64 / 1e9
        );
        assert!(seqs.iter().enumerate().all(|(k, &q)| q == k as u32));
        // The fault of tick 500 is among them, and reads back.
        let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
        let fault = mcap::MessageStream::new_with_options(&bytes, options)
            .unwrap()
            .map_while(Result::ok)
            .find(|m| m.channel.topic == FAULT_TOPIC)
            .expect("the /fault message");
        let e: FaultEvent = serde_json::from_slice(&fault.data).unwrap();
        assert_eq!(
            (e.kind.as_ref(), e.uav),
            ("failsafe_entered", UavRef::One(1))
        );
        // The records of the chunks: all whole.
        let chunks = mcap::read::LinearReader::new_with_options(&bytes, options)
            .unwrap()
            .map_while(Result::ok)
            .filter(|r| matches!(r, mcap::records::Record::Chunk { .. }))
            .count();
        assert!(chunks >= flushes.len(), "{chunks} chunks");
    }

    #[test]
    fn a_record_cut_anywhere_reads_up_to_its_last_complete_chunk() {
        let dir = TempDir::new("cut");
        let path = dir.0.join("run.mcap");
        let mut rec = Recorder::create(&path, &info(3)).unwrap();
        write_run(&mut rec, 600, |rec, t_ns| {
            rec.flush_due(t_ns, 0).unwrap();
        });
        rec.summary(&Summary::default(), 6_000_000_000).unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (all, broke) = read_linear(&bytes);
        assert!(!broke);
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("a summary section");
        let chunks: Vec<(u64, usize)> = summary
            .chunk_indexes
            .iter()
            .map(|c| {
                let n = summary.stream_chunk(&bytes, c).unwrap().count();
                (c.chunk_start_offset + c.chunk_length, n)
            })
            .collect();
        assert!(chunks.len() >= 6, "{} chunks", chunks.len());
        assert_eq!(chunks.iter().map(|c| c.1).sum::<usize>(), all.len());
        // Cut at, around and between the chunk ends, and at arbitrary offsets.
        let mut cuts: Vec<u64> = chunks
            .iter()
            .flat_map(|c| [c.0 - 1, c.0, c.0 + 1, c.0 + 100])
            .collect();
        cuts.extend((1..40).map(|k| bytes.len() as u64 * k / 40));
        for cut in cuts {
            let cut = (cut as usize).min(bytes.len());
            let whole = chunks.iter().filter(|c| c.0 as usize <= cut).count();
            let want: usize = chunks[..whole].iter().map(|c| c.1).sum();
            let (got, _) = read_linear(&bytes[..cut]);
            // Every complete chunk; the streaming reader may also get the first messages of the
            // chunk that was cut, never anything else.
            let most = want + chunks.get(whole).map_or(0, |c| c.1);
            assert!(
                (want..=most).contains(&got.len()),
                "cut at byte {cut} of {}: read {}, complete chunks hold {want}",
                bytes.len(),
                got.len()
            );
            assert!(got.iter().enumerate().all(|(k, &q)| q == k as u32));
        }
    }

    #[test]
    fn fault_events_and_summaries_round_trip_through_json() {
        let mut e = FaultEvent::new(30.0, event::INJECTION, "garbage", UavRef::All, "timeline");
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
            (back.kind.as_ref(), back.uav, back.at),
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
                kind: fault_kind::name(fault_kind::WIND_GUST).into(),
                uav: UavRef::One(1),
                at: 30.0,
                duration: 2.0,
                params: [2.0, 0.0, f64::INFINITY, 0.0],
                seed: 1,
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
