//! The replay of a realtime record: its recorded states fed again to the controllers, in this
//! process and open loop (the plant is not run), each UAV stepped on exactly the state ticks its
//! recorded setpoints were computed from, and the new setpoints compared with the recorded ones
//! ([`super::compare::SETPOINT_FIELDS`]). This is the controllers' determinism with the timing
//! taken out: which ticks an agent answered, and how late, are the record's.
//!
//! What the record does not hold cannot be fed: the target's acceleration and the unicycle's
//! heading and speed are not in `/swarm/state`, so the re-feed is refused for the NMPC and for a
//! target that accelerates ([`refused`]).

use encircle_agents::agent::{Controller, StateView};
use encircle_record::{SetpointMsg, StateMsg};
use encircle_runtime::msg::{setpoint_flags, Setpoint, TargetState, UavState, NO_SETPOINT};
use encircle_runtime::scenario::{ControllerKind, Scenario, TargetMotion};

use super::compare::{same, Channel, Divergence, Tolerance, Trace, Value, SETPOINT_FIELDS};

/// Why the recorded states of `s` cannot be fed again exactly; `None`: they can.
pub fn refused(s: &Scenario) -> Option<String> {
    if s.controller.kind == ControllerKind::Nmpc {
        return Some(
            "the NMPC reads each unicycle's heading and speed, which the record does not hold"
                .into(),
        );
    }
    if matches!(
        s.target.motion,
        TargetMotion::Circle | TargetMotion::RandomWalk
    ) {
        return Some(
            "the target accelerates, and the record does not hold its acceleration".into(),
        );
    }
    None
}

/// What a re-feed compared, and what it could not.
#[derive(Debug, Default, PartialEq)]
pub struct Refeed {
    /// Setpoints computed again and compared.
    pub compared: usize,
    /// Setpoints whose state tick is not in the record (a sample its recorder missed).
    pub no_state: usize,
}

/// The entry the plant published for `s` (heading and speed from the velocity, as the Qball's
/// plant computes them; the applied command is not read by the LMPC).
fn uav_state(s: &StateMsg) -> UavState {
    UavState {
        x: s.x,
        y: s.y,
        vx: s.vx,
        vy: s.vy,
        theta: s.vy.atan2(s.vx),
        speed: s.vx.hypot(s.vy),
        stamp_tick: s.stamp_tick.unwrap_or(s.tick),
        setpoint_tick: s.setpoint_tick.unwrap_or(NO_SETPOINT),
        setpoint_mpc_tick: s.setpoint_mpc_tick.unwrap_or(NO_SETPOINT),
        flags: s.flags,
        dropped_setpoints: s.dropped_setpoints,
        ..Default::default()
    }
}

/// The recorded setpoints of `uav`, in the order its agent sent them.
fn setpoints_of(trace: &Trace, uav: usize) -> Vec<&SetpointMsg> {
    let mut all: Vec<&SetpointMsg> = (trace.setpoints.iter())
        .filter(|((_, u, _), _)| *u == uav)
        .map(|(_, sp)| sp)
        .collect();
    all.sort_by_key(|sp| sp.seq);
    all
}

/// Feeds UAV `uav`'s controller the recorded states its setpoints answered, in order; the first
/// setpoint that differs from the record.
fn refeed_uav(
    s: &Scenario,
    trace: &Trace,
    uav: usize,
    tol: Tolerance,
    count: &mut Refeed,
) -> Result<Option<Divergence>, String> {
    let mut controller = Controller::new(s, uav).map_err(|e| e.to_string())?;
    let tick_ns = s.tick_ns();
    let mut entries = Vec::with_capacity(s.swarm.n);
    for rec in setpoints_of(trace, uav) {
        // A skip answers the newest sample; every other setpoint was computed from `tick`.
        let skip = rec.kind == "skip";
        let tick = if skip { rec.reply_tick } else { rec.tick };
        let (Some(states), Some(target)) = (trace.states.get(&tick), trace.targets.get(&tick))
        else {
            count.no_state += 1;
            continue;
        };
        entries.clear();
        entries.extend(states.iter().map(uav_state));
        let view = StateView {
            tick,
            publish_ns: 0,
            target: TargetState {
                x: target[0],
                y: target[1],
                vx: target[2],
                vy: target[3],
                ..Default::default()
            },
            uavs: &entries,
        };
        count.compared += 1;
        let Some(sp) = step_as_recorded(&mut controller, rec, &view) else {
            return Ok(Some(divergence(rec, uav, "present", "present", "absent")));
        };
        let new = SetpointMsg::of(&sp, tick * tick_ns, None, None);
        if let Some(d) = compare_one(rec, &new, uav, tol) {
            return Ok(Some(d));
        }
    }
    Ok(None)
}

/// What the agent's task asked of the controller for the recorded setpoint `rec`: a skip, the
/// wait's idle command, or a step (on a delayed state, answering a newer sample).
fn step_as_recorded(
    c: &mut Controller,
    rec: &SetpointMsg,
    view: &StateView<'_>,
) -> Option<Setpoint> {
    if rec.kind == "skip" {
        Some(c.skip(view, 0, rec.flags))
    } else if rec.flags & setpoint_flags::WAITING != 0 {
        c.wait(view, 0)
    } else {
        c.step(view, 0).map(|mut sp| {
            sp.reply_tick = rec.reply_tick;
            sp.flags |= rec.flags & setpoint_flags::DELAYED_STATE;
            sp
        })
    }
}

/// The first field on which the recomputed setpoint `new` differs from the recorded `rec`.
fn compare_one(
    rec: &SetpointMsg,
    new: &SetpointMsg,
    uav: usize,
    tol: Tolerance,
) -> Option<Divergence> {
    if new.seq != rec.seq || new.tick != rec.tick {
        // The agent sent setpoints the record does not hold.
        let (a, b) = (
            format!("{}/{}", rec.tick, rec.seq),
            format!("{}/{}", new.tick, new.seq),
        );
        return Some(divergence(rec, uav, "tick/seq", &a, &b));
    }
    SETPOINT_FIELDS.iter().find_map(|(name, get)| {
        let (a, b) = (get(rec), get(new));
        (!same(&a, &b, tol)).then_some(Divergence {
            tick: rec.tick,
            t: rec.t,
            uav,
            channel: Channel::Setpoint,
            seq: Some(rec.seq),
            field: name,
            recorded: a,
            replayed: b,
        })
    })
}

fn divergence(rec: &SetpointMsg, uav: usize, field: &'static str, a: &str, b: &str) -> Divergence {
    Divergence {
        tick: rec.tick,
        t: rec.t,
        uav,
        channel: Channel::Setpoint,
        seq: Some(rec.seq),
        field,
        recorded: Value::Text(a.into()),
        replayed: Value::Text(b.into()),
    }
}

/// The re-feed of every UAV: the earliest divergence by tick (then UAV), and the counts.
pub fn first_refeed_divergence(
    s: &Scenario,
    trace: &Trace,
    tol: Tolerance,
) -> Result<(Option<Divergence>, Refeed), String> {
    let mut count = Refeed::default();
    let mut first: Option<Divergence> = None;
    for uav in 0..s.swarm.n {
        if let Some(d) = refeed_uav(s, trace, uav, tol, &mut count)? {
            if first
                .as_ref()
                .is_none_or(|f| (d.tick, d.uav) < (f.tick, f.uav))
            {
                first = Some(d);
            }
        }
    }
    Ok((first, count))
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;

    fn load(text: &str) -> Scenario {
        ScenarioSource::from_str("t", text).unwrap().load().unwrap()
    }

    #[test]
    fn what_the_record_lacks_refuses_a_re_feed() {
        assert!(refused(&Scenario::default()).is_none());
        assert!(refused(&load("[target]\nmotion = \"line\"\nvx = 0.1\n")).is_none());
        let circle = load("[target]\nmotion = \"circle\"\nradius = 1.0\nomega = 0.02\n");
        assert!(refused(&circle).unwrap().contains("acceleration"));
        let nmpc = load(include_str!("../../../scenarios/paper-nmpc.toml"));
        assert!(refused(&nmpc).unwrap().contains("heading"));
    }

    /// A record of `ticks` ticks of the default scenario's UAVs held at their initial
    /// positions, with the setpoints their controllers computed from every tick.
    fn recorded(s: &Scenario, ticks: u64) -> Trace {
        let mut trace = Trace::default();
        let mut controllers: Vec<Controller> = (0..s.swarm.n)
            .map(|i| Controller::new(s, i).unwrap())
            .collect();
        for k in 0..ticks {
            let states: Vec<StateMsg> = (s.plant.initial.iter())
                .map(|p| StateMsg {
                    t: k as f64 * s.tick_s(),
                    tick: k,
                    x: p[0],
                    y: p[1],
                    vx: 0.0,
                    vy: 0.0,
                    r: 0.0,
                    phi: 0.0,
                    phidot: 0.0,
                    flags: 1,
                    stamp_tick: Some(k),
                    dropped_setpoints: 0,
                    setpoint_tick: None,
                    setpoint_mpc_tick: None,
                })
                .collect();
            let entries: Vec<UavState> = states.iter().map(uav_state).collect();
            let view = StateView {
                tick: k,
                publish_ns: 7,
                target: TargetState::default(),
                uavs: &entries,
            };
            for (i, c) in controllers.iter_mut().enumerate() {
                let sp = c.step(&view, 11).unwrap();
                let msg = SetpointMsg::of(&sp, k * s.tick_ns(), Some(5), None);
                trace.setpoints.insert((k, i, sp.seq), msg);
            }
            trace.states.insert(k, states);
            trace.targets.insert(k, [0.0; 4]);
        }
        trace
    }

    #[test]
    fn the_recorded_states_fed_again_give_the_recorded_setpoints() {
        let s = Scenario::default();
        let mut trace = recorded(&s, 25);
        let (d, count) = first_refeed_divergence(&s, &trace, Tolerance::Exact).unwrap();
        assert_eq!((d, count.compared, count.no_state), (None, 75, 0));
        // A changed gain differs at the first release.
        let mut beta = s.clone();
        beta.controller.beta *= 2.0;
        let (d, _) = first_refeed_divergence(&beta, &trace, Tolerance::Exact).unwrap();
        assert_eq!(d.map(|d| (d.tick, d.uav)), Some((0, 0)));
        // A changed command in the record: found at its tick and UAV.
        let sp = trace.setpoints.get_mut(&(13, 2, 13)).unwrap();
        sp.cmd[1] += 1e-12;
        let (d, _) = first_refeed_divergence(&s, &trace, Tolerance::Exact).unwrap();
        let d = d.unwrap();
        assert_eq!((d.tick, d.uav, d.field, d.seq), (13, 2, "cmd[1]", Some(13)));
        assert!(first_refeed_divergence(&s, &trace, Tolerance::Within(1e-9))
            .unwrap()
            .0
            .is_none());
        // A tick whose states the recorder missed: its setpoints are not compared, and the
        // controller, which did step on it, holds a solution the re-feed never computed.
        trace.states.remove(&10);
        let (_, count) = first_refeed_divergence(&s, &trace, Tolerance::Within(1e-9)).unwrap();
        assert_eq!(count.no_state, 3);
    }

    #[test]
    fn a_recorded_state_is_the_entry_the_plant_published() {
        let s = StateMsg {
            t: 0.5,
            tick: 50,
            x: 1.0,
            y: 2.0,
            vx: 0.0,
            vy: -0.5,
            r: 0.0,
            phi: 0.0,
            phidot: 0.0,
            flags: 1,
            stamp_tick: Some(49),
            dropped_setpoints: 2,
            setpoint_tick: None,
            setpoint_mpc_tick: Some(40),
        };
        let u = uav_state(&s);
        assert_eq!((u.x, u.y, u.vy, u.speed), (1.0, 2.0, -0.5, 0.5));
        assert_eq!(u.theta, -std::f64::consts::FRAC_PI_2);
        assert_eq!(
            (u.stamp_tick, u.setpoint_tick, u.setpoint_mpc_tick),
            (49, NO_SETPOINT, 40)
        );
        assert_eq!((u.flags, u.dropped_setpoints), (1, 2));
    }
}
