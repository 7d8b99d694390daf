//! The two channels that carry the whole swarm, one message per plant tick, as columns: at
//! N = 1000 one message per UAV per tick was 200 000 messages a second, and the columns compress
//! better (docs/ARCHITECTURE.md §6). The readers expand them back into [`StateMsg`] and
//! [`SetpointMsg`], bit for bit what the writer was given.

use encircle_runtime::geometry::polar;
use encircle_runtime::msg::{Setpoint, SetpointKind, SwarmState, MAX_UAVS, NO_SETPOINT, NO_UAV};
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

use crate::msg::{nullable4, Nullable};
use crate::{SetpointMsg, StateMsg};

fn nan(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// A column of numbers that a fault can make non-finite (written as `null`, read as NaN).
fn nullable_vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(nan)
        .collect())
}

fn nullable2_vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
    Ok(Vec::<[Option<f64>; 2]>::deserialize(d)?
        .into_iter()
        .map(|a| a.map(nan))
        .collect())
}

fn nullable4_vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 4]>, D::Error> {
    Ok(Vec::<[Option<f64>; 4]>::deserialize(d)?
        .into_iter()
        .map(|a| a.map(nan))
        .collect())
}

fn bad(msg: String) -> serde_json::Error {
    <serde_json::Error as serde::de::Error>::custom(msg)
}

/// One `/swarm/state` message: every UAV of one plant tick, each column indexed by UAV. Each
/// UAV's r, φ and φ̇ are left out: readers compute them from its position and velocity and the
/// target's, as the writer would have ([`SwarmStateMsg::uav`]).
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.SwarmState")]
pub struct SwarmStateMsg {
    /// sim time, s
    pub t: f64,
    pub tick: u64,
    /// the target's x, y, vx, vy
    #[serde(deserialize_with = "nullable4")]
    #[schemars(with = "[Nullable; 4]")]
    pub target: [f64; 4],
    #[serde(deserialize_with = "nullable_vec")]
    #[schemars(with = "Vec<Nullable>")]
    pub x: Vec<f64>,
    #[serde(deserialize_with = "nullable_vec")]
    #[schemars(with = "Vec<Nullable>")]
    pub y: Vec<f64>,
    #[serde(deserialize_with = "nullable_vec")]
    #[schemars(with = "Vec<Nullable>")]
    pub vx: Vec<f64>,
    #[serde(deserialize_with = "nullable_vec")]
    #[schemars(with = "Vec<Nullable>")]
    pub vy: Vec<f64>,
    /// the plant's flags of each UAV (`msg::flags`)
    pub flags: Vec<u32>,
    /// the tick each entry was measured; frozen (≠ tick) when the sensor is stuck
    pub stamp_tick: Vec<u64>,
    /// setpoints of each UAV the plant dropped on purpose, since it started
    pub dropped_setpoints: Vec<u32>,
    /// state tick of the newest setpoint the plant has taken of each UAV (null before the first)
    pub setpoint_tick: Vec<Option<u64>>,
    /// MPC release tick held by that setpoint
    pub setpoint_mpc_tick: Vec<Option<u64>>,
}

impl SwarmStateMsg {
    /// Room for `n` UAVs, reserved once.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            vx: Vec::with_capacity(n),
            vy: Vec::with_capacity(n),
            flags: Vec::with_capacity(n),
            stamp_tick: Vec::with_capacity(n),
            dropped_setpoints: Vec::with_capacity(n),
            setpoint_tick: Vec::with_capacity(n),
            setpoint_mpc_tick: Vec::with_capacity(n),
            ..Default::default()
        }
    }

    /// The message of sample `s`'s first `n` UAVs, in the room of the previous one: no
    /// allocation once the columns have held `n`.
    pub fn fill(&mut self, s: &SwarmState, n: usize) {
        let held = |tick: u64| (tick != NO_SETPOINT).then_some(tick);
        let tg = s.target;
        self.t = s.t_ns as f64 * 1e-9;
        self.tick = s.tick;
        self.target = [tg.x, tg.y, tg.vx, tg.vy];
        let uavs = &s.active()[..s.active().len().min(n)];
        macro_rules! column {
            ($col:ident, $f:expr) => {
                self.$col.clear();
                self.$col.extend(uavs.iter().map($f));
            };
        }
        column!(x, |u| u.x);
        column!(y, |u| u.y);
        column!(vx, |u| u.vx);
        column!(vy, |u| u.vy);
        column!(flags, |u| u.flags);
        column!(stamp_tick, |u| u.stamp_tick);
        column!(dropped_setpoints, |u| u.dropped_setpoints);
        column!(setpoint_tick, |u| held(u.setpoint_tick));
        column!(setpoint_mpc_tick, |u| held(u.setpoint_mpc_tick));
    }

    /// The UAVs of the message.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Each UAV's entry, or an error if the columns do not all hold one per UAV.
    pub fn uavs(&self) -> Result<Vec<StateMsg>, serde_json::Error> {
        let n = self.len();
        let lens = [
            self.y.len(),
            self.vx.len(),
            self.vy.len(),
            self.flags.len(),
            self.stamp_tick.len(),
            self.dropped_setpoints.len(),
            self.setpoint_tick.len(),
            self.setpoint_mpc_tick.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Err(bad(format!(
                "tick {}: columns of unequal length (x has {n}; y, vx, vy, flags, stamp_tick, \
                 dropped_setpoints, setpoint_tick, setpoint_mpc_tick have {lens:?})",
                self.tick
            )));
        }
        Ok((0..n).map(|i| self.uav(i)).collect())
    }

    /// UAV `i`'s entry, with r, φ, φ̇ about the target computed as [`StateMsg::of`] does.
    /// Panics unless `i < len()` in every column ([`SwarmStateMsg::uavs`] checks).
    fn uav(&self, i: usize) -> StateMsg {
        let [tx, ty, tvx, tvy] = self.target;
        let (x, y, vx, vy) = (self.x[i], self.y[i], self.vx[i], self.vy[i]);
        let p = polar(x - tx, y - ty, vx - tvx, vy - tvy);
        StateMsg {
            t: self.t,
            tick: self.tick,
            x,
            y,
            vx,
            vy,
            r: p.r,
            phi: p.phi,
            phidot: p.phidot,
            flags: self.flags[i],
            stamp_tick: Some(self.stamp_tick[i]),
            dropped_setpoints: self.dropped_setpoints[i],
            setpoint_tick: self.setpoint_tick[i],
            setpoint_mpc_tick: self.setpoint_mpc_tick[i],
        }
    }
}

/// A setpoint's kind, as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum KindName {
    Inner,
    Mpc,
    Skip,
}

impl KindName {
    fn of(kind: u32) -> Self {
        match kind {
            k if k == SetpointKind::Mpc as u32 => Self::Mpc,
            k if k == SetpointKind::Skip as u32 => Self::Skip,
            _ => Self::Inner,
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            Self::Inner => "inner",
            Self::Mpc => "mpc",
            Self::Skip => "skip",
        }
    }
}

/// What a setpoint carries of its agent's last MPC release: the same in every setpoint until
/// the next release, so written only when it changes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held {
    status: u32,
    iterations: u32,
    v: [f64; 2],
    phi_di: f64,
    input: [f64; 4],
    lead: Option<u32>,
    lag: Option<u32>,
    absent: u32,
}

impl Held {
    fn of(sp: &Setpoint) -> Self {
        let some = |v: u32| (v != NO_UAV).then_some(v);
        Self {
            status: sp.status,
            iterations: sp.iterations,
            v: sp.v,
            phi_di: sp.phi_di,
            input: sp.input,
            lead: some(sp.lead),
            lag: some(sp.lag),
            absent: sp.absent,
        }
    }

    /// Equal bit for bit (a NaN equals the same NaN), so that what the reader restores is what
    /// the setpoint held.
    fn same(&self, o: &Self) -> bool {
        let bits = |h: &Self| {
            let f = [
                h.v[0], h.v[1], h.phi_di, h.input[0], h.input[1], h.input[2], h.input[3],
            ];
            f.map(f64::to_bits)
        };
        (
            self.status,
            self.iterations,
            self.lead,
            self.lag,
            self.absent,
        ) == (o.status, o.iterations, o.lead, o.lag, o.absent)
            && bits(self) == bits(o)
    }
}

/// The held solutions of a `/swarm/setpoint` message: one entry for each setpoint whose
/// solution differs from the previous setpoint's of the same UAV in the record (its first, and
/// in practice each MPC release). The other setpoints hold their UAV's last one.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
pub struct HeldColumns {
    /// the index of the setpoint in the message's columns
    pub at: Vec<u32>,
    pub status: Vec<u32>,
    pub iterations: Vec<u32>,
    /// the LMPC's v = (r̈, φ̈), or the NMPC's u = (ω, a)
    #[serde(deserialize_with = "nullable2_vec")]
    #[schemars(with = "Vec<[Nullable; 2]>")]
    pub v: Vec<[f64; 2]>,
    #[serde(deserialize_with = "nullable_vec")]
    #[schemars(with = "Vec<Nullable>")]
    pub phi_di: Vec<f64>,
    /// what the solver was given: r, phi, gap to leader, gap to lagger
    #[serde(deserialize_with = "nullable4_vec")]
    #[schemars(with = "Vec<[Nullable; 4]>")]
    pub input: Vec<[f64; 4]>,
    pub lead: Vec<Option<u32>>,
    pub lag: Vec<Option<u32>>,
    /// UAVs treated as absent
    pub absent: Vec<u32>,
}

impl HeldColumns {
    fn push(&mut self, at: usize, h: &Held) {
        self.at.push(at as u32);
        self.status.push(h.status);
        self.iterations.push(h.iterations);
        self.v.push(h.v);
        self.phi_di.push(h.phi_di);
        self.input.push(h.input);
        self.lead.push(h.lead);
        self.lag.push(h.lag);
        self.absent.push(h.absent);
    }

    fn get(&self, k: usize) -> Option<Held> {
        Some(Held {
            status: *self.status.get(k)?,
            iterations: *self.iterations.get(k)?,
            v: *self.v.get(k)?,
            phi_di: *self.phi_di.get(k)?,
            input: *self.input.get(k)?,
            lead: *self.lead.get(k)?,
            lag: *self.lag.get(k)?,
            absent: *self.absent.get(k)?,
        })
    }
}

/// One `/swarm/setpoint` message: the setpoints the recorder received since the previous state
/// tick, each column indexed by setpoint, in the order received.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "encircle.SwarmSetpoints")]
pub struct SwarmSetpointMsg {
    pub uav: Vec<u32>,
    /// sim time of the state tick each answers, s
    pub t: Vec<f64>,
    pub tick: Vec<u64>,
    /// the newest state tick the agent had read: the tick it answers
    pub reply_tick: Vec<u64>,
    pub seq: Vec<u64>,
    pub kind: Vec<KindName>,
    pub mpc_tick: Vec<u64>,
    pub release_ns: Vec<u64>,
    pub finish_ns: Vec<u64>,
    pub publish_ns: Vec<u64>,
    pub solve_ns: Vec<u64>,
    /// state publish → setpoint publish, ns (null when the monitor could not match its state)
    pub response_ns: Vec<Option<u64>>,
    /// state publish → the monitor's receipt, on the plant host's clock
    pub round_trip_ns: Vec<Option<u64>>,
    /// the round trip less the agent's own wake-up → publish: what shared memory or the link
    /// took
    pub transport_ns: Vec<Option<u64>>,
    /// 1 hold, 2 fallback, 4 delayed state, 8 dropped state
    pub flags: Vec<u32>,
    /// Xd, Yd (Qball-X4) or omega, a (unicycle)
    #[serde(deserialize_with = "nullable2_vec")]
    #[schemars(with = "Vec<[Nullable; 2]>")]
    pub cmd: Vec<[f64; 2]>,
    pub held: HeldColumns,
}

impl SwarmSetpointMsg {
    /// The setpoints in the message.
    pub fn len(&self) -> usize {
        self.uav.len()
    }

    pub fn is_empty(&self) -> bool {
        self.uav.is_empty()
    }

    /// Empties the columns, keeping their room.
    fn clear(&mut self) {
        macro_rules! clear {
            ($($col:ident),*) => { $(self.$col.clear();)* };
        }
        clear!(
            uav,
            t,
            tick,
            reply_tick,
            seq,
            kind,
            mpc_tick,
            release_ns,
            finish_ns,
            publish_ns,
            solve_ns,
            response_ns,
            round_trip_ns,
            transport_ns,
            flags,
            cmd
        );
        let h = &mut self.held;
        macro_rules! clear_held {
            ($($col:ident),*) => { $(h.$col.clear();)* };
        }
        clear_held!(at, status, iterations, v, phi_di, input, lead, lag, absent);
    }

    fn push(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        rt: Option<(u64, u64)>,
    ) {
        self.uav.push(sp.uav);
        self.t.push(tick_ns as f64 * 1e-9);
        self.tick.push(sp.tick);
        self.reply_tick.push(sp.reply_tick);
        self.seq.push(sp.seq);
        self.kind.push(KindName::of(sp.kind));
        self.mpc_tick.push(sp.mpc_tick);
        self.release_ns.push(sp.release_ns);
        self.finish_ns.push(sp.finish_ns);
        self.publish_ns.push(sp.publish_ns);
        self.solve_ns.push(sp.solve_ns);
        self.response_ns.push(response_ns);
        self.round_trip_ns.push(rt.map(|r| r.0));
        self.transport_ns.push(rt.map(|r| r.1));
        self.flags.push(sp.flags);
        self.cmd.push(sp.cmd);
    }

    /// Setpoint `k` with the solution `h` it held, as [`SetpointMsg::of`] writes it.
    fn entry(&self, k: usize, h: &Held) -> Option<SetpointMsg> {
        let cmd = *self.cmd.get(k)?;
        Some(SetpointMsg {
            t: *self.t.get(k)?,
            tick: *self.tick.get(k)?,
            reply_tick: *self.reply_tick.get(k)?,
            seq: *self.seq.get(k)?,
            kind: self.kind.get(k)?.as_str().into(),
            mpc_tick: *self.mpc_tick.get(k)?,
            release_ns: *self.release_ns.get(k)?,
            finish_ns: *self.finish_ns.get(k)?,
            publish_ns: *self.publish_ns.get(k)?,
            solve_ns: *self.solve_ns.get(k)?,
            response_ns: *self.response_ns.get(k)?,
            round_trip_ns: *self.round_trip_ns.get(k)?,
            transport_ns: *self.transport_ns.get(k)?,
            status: h.status,
            iterations: h.iterations,
            cmd,
            xd: cmd[0],
            yd: cmd[1],
            v1: h.v[0],
            v2: h.v[1],
            phi_di: h.phi_di,
            flags: *self.flags.get(k)?,
            input: h.input,
            lead: h.lead,
            lag: h.lag,
            absent: h.absent,
        })
    }
}

/// The writer's side of `/swarm/setpoint`: the setpoints received since the last message, and
/// each UAV's last solution written.
#[derive(Default)]
pub(crate) struct SetpointBatch {
    pub(crate) msg: SwarmSetpointMsg,
    last: Vec<Option<Held>>,
    /// The latest state tick the batch's setpoints answer, ns: the message's publish time.
    pub(crate) newest_ns: u64,
}

impl SetpointBatch {
    /// Room for `n` UAVs' setpoints, a few per UAV before the columns grow.
    pub(crate) fn new(n: usize) -> Self {
        let mut msg = SwarmSetpointMsg::default();
        macro_rules! reserve {
            ($m:expr; $($col:ident),*) => { $($m.$col.reserve(4 * n);)* };
        }
        reserve!(msg; uav, t, tick, reply_tick, seq, kind, mpc_tick, release_ns, finish_ns,
            publish_ns, solve_ns, response_ns, round_trip_ns, transport_ns, flags, cmd);
        reserve!(msg.held; at, status, iterations, v, phi_di, input, lead, lag, absent);
        Self {
            msg,
            last: vec![None; n],
            newest_ns: 0,
        }
    }

    /// Adds one setpoint of a UAV below `n` (others are not recorded); `tick_ns` is the sim
    /// time of its state tick.
    pub(crate) fn push(
        &mut self,
        sp: &Setpoint,
        tick_ns: u64,
        response_ns: Option<u64>,
        rt: Option<(u64, u64)>,
    ) {
        let Some(last) = self.last.get_mut(sp.uav as usize) else {
            return;
        };
        let h = Held::of(sp);
        if !last.is_some_and(|l| l.same(&h)) {
            self.msg.held.push(self.msg.len(), &h);
            *last = Some(h);
        }
        self.msg.push(sp, tick_ns, response_ns, rt);
        self.newest_ns = self.newest_ns.max(tick_ns);
    }

    /// Empties the batch once its message is written.
    pub(crate) fn clear(&mut self) {
        self.msg.clear();
        self.newest_ns = 0;
    }
}

/// The reader's side of `/swarm/setpoint`: each UAV's last solution read, which the setpoints
/// without one of their own held.
#[derive(Debug, Default)]
pub(crate) struct SetpointReader {
    last: Vec<Option<Held>>,
}

impl SetpointReader {
    /// Every setpoint of `m` with its UAV, in the order received.
    pub(crate) fn expand(
        &mut self,
        m: &SwarmSetpointMsg,
    ) -> Result<Vec<(usize, SetpointMsg)>, serde_json::Error> {
        let mut out = Vec::with_capacity(m.len());
        let mut next_held = 0;
        for (k, &uav) in m.uav.iter().enumerate() {
            let i = uav as usize;
            if i >= MAX_UAVS {
                return Err(bad(format!(
                    "setpoint {k}: UAV {i} is not below {MAX_UAVS}"
                )));
            }
            if self.last.len() <= i {
                self.last.resize(i + 1, None);
            }
            if m.held.at.get(next_held) == Some(&(k as u32)) {
                let h = m.held.get(next_held).ok_or_else(|| {
                    bad(format!(
                        "held solution {next_held}: columns of unequal length"
                    ))
                })?;
                self.last[i] = Some(h);
                next_held += 1;
            }
            let h = self.last[i].ok_or_else(|| {
                bad(format!(
                    "setpoint {k} of UAV {i}: no solution held before it"
                ))
            })?;
            let sp = m
                .entry(k, &h)
                .ok_or_else(|| bad(format!("setpoint {k}: columns of unequal length")))?;
            out.push((i, sp));
        }
        if next_held != m.held.at.len() {
            return Err(bad(format!(
                "held.at: {} entries, of which {next_held} name setpoints in increasing order",
                m.held.at.len()
            )));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema;

    /// The properties of the schema of `T`, and the keys of `v`, sorted.
    fn keys<T: JsonSchema>(v: &serde_json::Value, name: &str) -> (Vec<String>, Vec<String>) {
        let (title, text) = schema::<T>();
        assert_eq!(title, name);
        let sch: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let mut props: Vec<String> = sch["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        let mut got: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        props.sort();
        got.sort();
        (props, got)
    }

    #[test]
    fn the_swarm_schemas_list_exactly_the_fields_written() {
        let mut s = Box::new(SwarmState::default());
        s.n = 2;
        s.uavs[1].x = f64::NAN;
        let mut m = SwarmStateMsg::with_capacity(2);
        m.fill(&s, 2);
        let v = serde_json::to_value(&m).unwrap();
        let (props, got) = keys::<SwarmStateMsg>(&v, "encircle.SwarmState");
        assert_eq!(props, got);
        assert_eq!(v["x"][1], serde_json::Value::Null, "NaN is written as null");
        let mut b = SetpointBatch::new(2);
        b.push(&Setpoint::default(), 0, None, None);
        let v = serde_json::to_value(&b.msg).unwrap();
        let (props, got) = keys::<SwarmSetpointMsg>(&v, "encircle.SwarmSetpoints");
        assert_eq!(props, got);
        assert_eq!(v["kind"][0], "inner");
        let held = serde_json::to_value(&b.msg.held).unwrap();
        let (_, text) = schema::<SwarmSetpointMsg>();
        let sch: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let mut listed: Vec<&String> = sch["$defs"]["HeldColumns"]["properties"]
            .as_object()
            .unwrap()
            .keys()
            .collect();
        let mut written: Vec<&String> = held.as_object().unwrap().keys().collect();
        listed.sort();
        written.sort();
        assert_eq!(listed, written);
    }

    #[test]
    fn a_setpoint_without_a_held_solution_before_it_is_an_error() {
        let mut b = SetpointBatch::new(2);
        b.push(&Setpoint::default(), 0, None, None);
        b.push(
            &Setpoint {
                uav: 1,
                ..Default::default()
            },
            0,
            None,
            None,
        );
        let mut m = b.msg.clone();
        m.held.at = vec![0];
        m.held.status.truncate(1);
        let e = SetpointReader::default()
            .expand(&m)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("setpoint 1 of UAV 1: no solution held before it"),
            "{e}"
        );
        assert_eq!(SetpointReader::default().expand(&b.msg).unwrap().len(), 2);
    }
}
