//! The comparison of two runs of one scenario, tick by tick (pure: parsed messages in, the first
//! divergence out).
//!
//! A run is reduced to its [`Trace`]: every UAV's state per plant tick, and every setpoint keyed
//! by (state tick, UAV, seq), so that the recorder's grouping of setpoints into
//! `/swarm/setpoint` messages (which depends on when it read them) does not matter. Only the
//! fields a lockstep run determines are compared ([`STATE_FIELDS`], [`SETPOINT_FIELDS`]); the
//! wall-clock stamps (`release_ns`, `finish_ns`, `publish_ns`, `solve_ns`, `response_ns`,
//! `round_trip_ns`, `transport_ns`) differ from run to run and are left out.

use std::collections::BTreeMap;

use encircle_record::{Message, SetpointMsg, StateMsg};

/// A run's states and setpoints, in tick order.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Every UAV's state, by plant tick.
    pub states: BTreeMap<u64, Vec<StateMsg>>,
    /// Every setpoint, by (state tick, UAV, seq).
    pub setpoints: BTreeMap<(u64, usize, u64), SetpointMsg>,
    /// State samples and setpoints the recorder missed (its summary's counts): when not 0, a
    /// tick or setpoint absent from this trace may be one it did not record, and is not compared.
    pub lost_states: u64,
    pub lost_setpoints: u64,
    /// The target's x, y, vx, vy, by plant tick (`/target`; not compared: the states' r, φ, φ̇
    /// are computed from it).
    pub targets: BTreeMap<u64, [f64; 4]>,
}

impl Trace {
    /// The trace of a record's messages, in file order.
    pub fn of<'a>(messages: impl IntoIterator<Item = &'a Message>) -> Self {
        let mut trace = Self::default();
        // `/target` is matched to its tick by its sim time, computed as the states' is.
        let mut targets = std::collections::HashMap::new();
        for m in messages {
            match m {
                Message::Target(t) => {
                    targets.insert(t.t.to_bits(), [t.x, t.y, t.vx, t.vy]);
                }
                Message::States(all) => {
                    if let Some(first) = all.first() {
                        trace.states.insert(first.tick, all.clone());
                    }
                }
                Message::Setpoints(all) => {
                    for (uav, sp) in all {
                        trace.setpoints.insert((sp.tick, *uav, sp.seq), sp.clone());
                    }
                }
                Message::Summary(s) => {
                    trace.lost_states = s.lost_state_samples;
                    trace.lost_setpoints = s.lost_setpoints;
                }
                _ => {}
            }
        }
        for (tick, states) in &trace.states {
            if let Some(t) = states.first().and_then(|s| targets.get(&s.t.to_bits())) {
                trace.targets.insert(*tick, *t);
            }
        }
        trace
    }

    /// UAV `uav`'s state at `tick`.
    pub fn state(&self, tick: u64, uav: usize) -> Option<&StateMsg> {
        self.states.get(&tick)?.get(uav)
    }

    /// UAV `uav`'s newest setpoint computed from a state tick up to `tick`: for a setpoint, the
    /// setpoint itself; for a state, the command the plant last had.
    pub fn setpoint_before(&self, tick: u64, uav: usize) -> Option<&SetpointMsg> {
        (self.setpoints.range(..=(tick, usize::MAX, u64::MAX)))
            .rev()
            .find(|((_, u, _), _)| *u == uav)
            .map(|(_, sp)| sp)
    }
}

/// How close two floats must be. Integers, text and the presence of a tick always compare
/// exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tolerance {
    /// The same bits (NaN equals NaN: the record writes every NaN as `null`).
    Exact,
    /// |recorded − replayed| ≤ the bound (NaN equals only NaN, ±inf only itself).
    Within(f64),
}

impl Tolerance {
    pub fn accepts(self, a: f64, b: f64) -> bool {
        if a.is_nan() || b.is_nan() {
            return a.is_nan() && b.is_nan();
        }
        match self {
            Self::Exact => a.to_bits() == b.to_bits(),
            Self::Within(bound) => a == b || (a - b).abs() <= bound,
        }
    }
}

/// One field's value, as the record holds it.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    F64(f64),
    U64(u64),
    /// An optional integer of the record (`lead`, `setpoint_tick`…) that is null.
    Null,
    Text(String),
    /// The tick, UAV or setpoint is not in this run.
    Absent,
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // `{:?}` prints the shortest text that reads back to the same bits.
            Self::F64(v) => write!(f, "{v:?}"),
            Self::U64(v) => write!(f, "{v}"),
            Self::Null => write!(f, "null"),
            Self::Text(s) => write!(f, "{s:?}"),
            Self::Absent => write!(f, "absent"),
        }
    }
}

/// Which of a tick's messages differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    State,
    Setpoint,
}

impl Channel {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::State => "state",
            Self::Setpoint => "setpoint",
        }
    }
}

/// The first place where two runs differ.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub tick: u64,
    /// Sim time of the tick, s.
    pub t: f64,
    pub uav: usize,
    pub channel: Channel,
    /// The setpoint's seq (for a setpoint).
    pub seq: Option<u64>,
    pub field: &'static str,
    pub recorded: Value,
    pub replayed: Value,
}

/// A compared field: its name and how to read it.
pub type Field<T> = (&'static str, fn(&T) -> Value);

fn opt(v: Option<u64>) -> Value {
    v.map_or(Value::Null, Value::U64)
}

/// Every field of a state a lockstep run determines: all of them (r, φ, φ̇ are computed from
/// x, y, vx, vy and the target by the reader, and compared too).
pub const STATE_FIELDS: &[Field<StateMsg>] = &[
    ("t", |s| Value::F64(s.t)),
    ("x", |s| Value::F64(s.x)),
    ("y", |s| Value::F64(s.y)),
    ("vx", |s| Value::F64(s.vx)),
    ("vy", |s| Value::F64(s.vy)),
    ("r", |s| Value::F64(s.r)),
    ("phi", |s| Value::F64(s.phi)),
    ("phidot", |s| Value::F64(s.phidot)),
    ("flags", |s| Value::U64(s.flags.into())),
    ("stamp_tick", |s| opt(s.stamp_tick)),
    ("dropped_setpoints", |s| {
        Value::U64(s.dropped_setpoints.into())
    }),
    ("setpoint_tick", |s| opt(s.setpoint_tick)),
    ("setpoint_mpc_tick", |s| opt(s.setpoint_mpc_tick)),
];

/// Every field of a setpoint a lockstep run determines: all but the wall-clock stamps.
pub const SETPOINT_FIELDS: &[Field<SetpointMsg>] = &[
    ("t", |s| Value::F64(s.t)),
    ("reply_tick", |s| Value::U64(s.reply_tick)),
    ("kind", |s| Value::Text(s.kind.to_string())),
    ("mpc_tick", |s| Value::U64(s.mpc_tick)),
    // What the controller was given, then what it made of it.
    ("input.r", |s| Value::F64(s.input[0])),
    ("input.phi", |s| Value::F64(s.input[1])),
    ("input.gap_lead", |s| Value::F64(s.input[2])),
    ("input.gap_lag", |s| Value::F64(s.input[3])),
    ("lead", |s| opt(s.lead.map(u64::from))),
    ("lag", |s| opt(s.lag.map(u64::from))),
    ("absent", |s| Value::U64(s.absent.into())),
    ("cmd[0]", |s| Value::F64(s.cmd[0])),
    ("cmd[1]", |s| Value::F64(s.cmd[1])),
    ("v1", |s| Value::F64(s.v1)),
    ("v2", |s| Value::F64(s.v2)),
    ("phi_di", |s| Value::F64(s.phi_di)),
    ("status", |s| Value::U64(s.status.into())),
    ("iterations", |s| Value::U64(s.iterations.into())),
    ("flags", |s| Value::U64(s.flags.into())),
];

pub(super) fn same(a: &Value, b: &Value, tol: Tolerance) -> bool {
    match (a, b) {
        (Value::F64(x), Value::F64(y)) => tol.accepts(*x, *y),
        _ => a == b,
    }
}

/// The first field of `fields` on which `a` and `b` differ: (field, a's value, b's value).
fn first_field<T>(
    a: &T,
    b: &T,
    fields: &[Field<T>],
    tol: Tolerance,
) -> Option<(&'static str, Value, Value)> {
    fields.iter().find_map(|(name, get)| {
        let (x, y) = (get(a), get(b));
        (!same(&x, &y, tol)).then_some((*name, x, y))
    })
}

/// The first divergence of `replayed` from `recorded`, in tick order; within a tick, the states
/// (by UAV) before the setpoints computed from them (by UAV, then seq); within a message, the
/// fields in the order of [`STATE_FIELDS`] and [`SETPOINT_FIELDS`]. A tick, UAV or setpoint that
/// only one run has is a divergence on the field `present`, unless the run that lacks it lost
/// samples or setpoints in its recorder (then it may just not be in its record, and is skipped;
/// what the lost message did to the run shows in the states that follow).
pub fn first_divergence(recorded: &Trace, replayed: &Trace, tol: Tolerance) -> Option<Divergence> {
    let ticks = recorded
        .states
        .keys()
        .chain(replayed.states.keys())
        .copied();
    let sp_ticks = (recorded.setpoints.keys().chain(replayed.setpoints.keys())).map(|k| k.0);
    let mut all: Vec<u64> = ticks.chain(sp_ticks).collect();
    all.sort_unstable();
    all.dedup();
    all.into_iter().find_map(|tick| {
        state_divergence(recorded, replayed, tick, tol)
            .or_else(|| setpoint_divergence(recorded, replayed, tick, tol))
    })
}

fn presence(present: bool) -> Value {
    if present {
        Value::Text("present".into())
    } else {
        Value::Absent
    }
}

fn state_divergence(a: &Trace, b: &Trace, tick: u64, tol: Tolerance) -> Option<Divergence> {
    let (sa, sb) = (a.states.get(&tick), b.states.get(&tick));
    let n = sa.map_or(0, Vec::len).max(sb.map_or(0, Vec::len));
    (0..n).find_map(|uav| {
        let (x, y) = (sa.and_then(|s| s.get(uav)), sb.and_then(|s| s.get(uav)));
        let (field, recorded, replayed) = match (x, y) {
            (Some(x), Some(y)) => first_field(x, y, STATE_FIELDS, tol)?,
            (None, _) if a.lost_states > 0 => return None,
            (_, None) if b.lost_states > 0 => return None,
            _ => ("present", presence(x.is_some()), presence(y.is_some())),
        };
        let t = x.or(y).map_or(f64::NAN, |s| s.t);
        Some(Divergence {
            tick,
            t,
            uav,
            channel: Channel::State,
            seq: None,
            field,
            recorded,
            replayed,
        })
    })
}

fn setpoint_divergence(a: &Trace, b: &Trace, tick: u64, tol: Tolerance) -> Option<Divergence> {
    let range = |t: &Trace| {
        (t.setpoints
            .range((tick, 0, 0)..=(tick, usize::MAX, u64::MAX)))
        .map(|(k, _)| *k)
        .collect::<Vec<_>>()
    };
    let mut keys = range(a);
    keys.extend(range(b));
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter().find_map(|key| {
        let (x, y) = (a.setpoints.get(&key), b.setpoints.get(&key));
        let (field, recorded, replayed) = match (x, y) {
            (Some(x), Some(y)) => first_field(x, y, SETPOINT_FIELDS, tol)?,
            (None, _) if a.lost_setpoints > 0 => return None,
            (_, None) if b.lost_setpoints > 0 => return None,
            _ => ("present", presence(x.is_some()), presence(y.is_some())),
        };
        Some(Divergence {
            tick,
            t: x.or(y).map_or(f64::NAN, |s| s.t),
            uav: key.1,
            channel: Channel::Setpoint,
            seq: Some(key.2),
            field,
            recorded,
            replayed,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    fn state(tick: u64, x: f64) -> StateMsg {
        StateMsg {
            t: tick as f64 * 0.01,
            tick,
            x,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
            r: x.abs(),
            phi: 0.0,
            phidot: 0.0,
            flags: 1,
            stamp_tick: Some(tick),
            dropped_setpoints: 0,
            setpoint_tick: tick.checked_sub(1),
            setpoint_mpc_tick: None,
        }
    }

    fn setpoint(tick: u64, cmd: f64, publish_ns: u64) -> SetpointMsg {
        SetpointMsg {
            t: tick as f64 * 0.01,
            tick,
            reply_tick: tick,
            seq: tick,
            kind: Cow::Borrowed("inner"),
            mpc_tick: tick,
            release_ns: publish_ns,
            finish_ns: publish_ns,
            publish_ns,
            solve_ns: publish_ns,
            response_ns: Some(publish_ns),
            round_trip_ns: None,
            transport_ns: None,
            status: 0,
            iterations: 5,
            cmd: [cmd, 0.0],
            xd: cmd,
            yd: 0.0,
            v1: 0.0,
            v2: 0.0,
            phi_di: 0.15,
            flags: 0,
            input: [1.5, 0.0, 2.0, 2.0],
            lead: Some(1),
            lag: None,
            absent: 0,
        }
    }

    /// Two UAVs over `ticks`; UAV 1's x and command at tick k are k + 0.5.
    fn trace(ticks: u64, publish_ns: u64) -> Trace {
        let mut messages = Vec::new();
        for k in 0..ticks {
            let x = k as f64 + 0.5;
            messages.push(Message::States(vec![state(k, -1.0), state(k, x)]));
            let sps = vec![
                (0, setpoint(k, 0.0, publish_ns)),
                (1, setpoint(k, x, publish_ns)),
            ];
            messages.push(Message::Setpoints(sps));
        }
        Trace::of(&messages)
    }

    #[test]
    fn identical_runs_do_not_diverge_whatever_their_wall_clock() {
        let (a, b) = (trace(50, 1_000), trace(50, 987_654));
        assert_eq!(first_divergence(&a, &b, Tolerance::Exact), None);
        // NaN in both is no divergence (the record writes it as null).
        let (mut a, mut b) = (a, b);
        a.states.get_mut(&3).unwrap()[1].x = f64::NAN;
        b.states.get_mut(&3).unwrap()[1].x = f64::NAN;
        assert_eq!(first_divergence(&a, &b, Tolerance::Exact), None);
    }

    #[test]
    fn the_first_divergence_is_the_earliest_tick_state_before_setpoint() {
        let (a, mut b) = (trace(50, 0), trace(50, 0));
        // A later state and an earlier setpoint: the setpoint's tick comes first.
        b.states.get_mut(&30).unwrap()[0].y = 1.0;
        let sp = b.setpoints.get_mut(&(20, 1, 20)).unwrap();
        sp.cmd[0] = f64::from_bits(sp.cmd[0].to_bits() + 1);
        let d = first_divergence(&a, &b, Tolerance::Exact).unwrap();
        assert_eq!(
            (d.tick, d.uav, d.channel, d.seq, d.field),
            (20, 1, Channel::Setpoint, Some(20), "cmd[0]")
        );
        assert_eq!(d.recorded, Value::F64(20.5));
        assert_eq!(d.replayed.to_string(), "20.500000000000004");
        // At the same tick, the state comes before the setpoint computed from it.
        b.states.get_mut(&20).unwrap()[1].vx = 0.25;
        let d = first_divergence(&a, &b, Tolerance::Exact).unwrap();
        assert_eq!(
            (d.tick, d.uav, d.channel, d.field),
            (20, 1, Channel::State, "vx")
        );
        assert_eq!(
            (d.recorded, d.replayed),
            (Value::F64(0.0), Value::F64(0.25))
        );
    }

    #[test]
    fn a_tolerance_accepts_small_differences_only() {
        let (a, mut b) = (trace(10, 0), trace(10, 0));
        b.states.get_mut(&4).unwrap()[1].x += 1e-9;
        assert!(first_divergence(&a, &b, Tolerance::Exact).is_some());
        assert_eq!(first_divergence(&a, &b, Tolerance::Within(1e-6)), None);
        b.states.get_mut(&6).unwrap()[0].x += 1e-3;
        let d = first_divergence(&a, &b, Tolerance::Within(1e-6)).unwrap();
        assert_eq!((d.tick, d.uav, d.field), (6, 0, "x"));
        // Integers compare exactly under any tolerance; NaN never equals a number.
        b.states.get_mut(&5).unwrap()[0].flags = 3;
        let d = first_divergence(&a, &b, Tolerance::Within(1.0)).unwrap();
        assert_eq!((d.tick, d.field, d.replayed), (5, "flags", Value::U64(3)));
        assert!(!Tolerance::Within(1e9).accepts(f64::NAN, 0.0));
        assert!(!Tolerance::Within(1e9).accepts(f64::INFINITY, 0.0));
        assert!(Tolerance::Within(0.0).accepts(f64::INFINITY, f64::INFINITY));
    }

    #[test]
    fn missing_ticks_and_setpoints_are_divergences() {
        let (a, mut b) = (trace(20, 0), trace(20, 0));
        b.setpoints.remove(&(7, 0, 7));
        let d = first_divergence(&a, &b, Tolerance::Exact).unwrap();
        assert_eq!(
            (d.tick, d.uav, d.channel, d.field),
            (7, 0, Channel::Setpoint, "present")
        );
        assert_eq!(d.replayed, Value::Absent);
        // A shorter replay: its first missing tick.
        let short = trace(12, 0);
        let d = first_divergence(&a, &short, Tolerance::Exact).unwrap();
        assert_eq!(
            (d.tick, d.uav, d.channel, d.field),
            (12, 0, Channel::State, "present")
        );
        assert_eq!(d.recorded.to_string(), "\"present\"");
        // And a longer one.
        let d = first_divergence(&short, &a, Tolerance::Exact).unwrap();
        assert_eq!((d.tick, d.recorded), (12, Value::Absent));
        // A setpoint its recorder lost is not compared; a changed one after it still is.
        b.lost_setpoints = 1;
        assert_eq!(first_divergence(&a, &b, Tolerance::Exact), None);
        b.setpoints.get_mut(&(9, 1, 9)).unwrap().lead = None;
        let d = first_divergence(&a, &b, Tolerance::Exact).unwrap();
        assert_eq!((d.tick, d.field, d.replayed), (9, "lead", Value::Null));
    }

    #[test]
    fn the_inputs_of_a_divergence_are_the_newest_setpoint_up_to_its_tick() {
        let a = trace(20, 0);
        assert_eq!(a.setpoint_before(9, 1).map(|s| s.tick), Some(9));
        assert_eq!(a.setpoint_before(9, 0).map(|s| s.cmd[0]), Some(0.0));
        assert_eq!(a.state(9, 1).map(|s| s.x), Some(9.5));
        assert!(a.setpoint_before(9, 2).is_none() && a.state(99, 0).is_none());
    }
}
