//! A bench's own controller for one UAV, in Rust, in place of Encircle's MPC agent.
//!
//!     encircle run --external-agent 1 --run-id bench1 &
//!     example-agent bench1 1
//!
//! The law is examples/cpp/agent.cpp's: the paper's spacing rule φ_Di = φ_D + (γ/3)(Δlead − Δlag)
//! (eq. 33) with a PD loop instead of the MPC, within the MPC's input bounds, through the inverse
//! of the Qball-X4's model. The seat is docs/PROTOCOL.md §4: the setpoint publisher, then the
//! state subscriber (the plant counts it); every state through the accept rules; one answer per
//! state, an MPC setpoint on the UAV's releases and an inner-loop one between.

use std::error::Error;
use std::process::ExitCode;
use std::time::Duration;

use encircle_agents::geometry::{adaptive_phi_d, polar, Ring};
use encircle_runtime::accept::accept_state;
use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{
    setpoint_flags, Setpoint, SetpointKind, StateHeader, UavState, NO_UAV,
};
use encircle_runtime::paths::RunDir;
use encircle_runtime::scenario::{Scenario, ScenarioSource};
use encircle_runtime::service::{termination_requested, Domain, AGENT_BUFFER};

/// Radius stiffness and damping, angular-speed gain.
const K_R: f64 = 1.0;
const D_R: f64 = 1.8;
const K_W: f64 = 1.5;

/// UAV `me`'s command `Xd, Yd` from the state sample `uavs`.
fn law(
    sc: &Scenario,
    me: usize,
    head: &StateHeader,
    uavs: &[UavState],
    ring: &mut Ring,
) -> [f64; 2] {
    let (t, u, c) = (&head.target, &uavs[me], &sc.controller);
    let rel = |u: &UavState| polar(u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy);
    ring.rebuild(
        uavs.iter()
            .enumerate()
            .filter(|(_, u)| u.is_live(head.tick))
            .map(|(i, u)| (i, rel(u).phi)),
    );
    let p = rel(u);
    let phi_di = ring.neighbours(me).map_or(sc.swarm.phi_d, |nb| {
        adaptive_phi_d(sc.swarm.phi_d, sc.swarm.gamma, nb.d_lead, nb.d_lag)
    });
    let r_dd = (-K_R * (p.r - sc.swarm.r_d) - D_R * p.rdot).clamp(-c.v1_max, c.v1_max);
    let phi_dd = (-K_W * (p.phidot - phi_di)).clamp(-c.v2_max, c.v2_max);
    let radial = r_dd - p.r * p.phidot * p.phidot;
    let tangential = p.r * phi_dd + 2.0 * p.rdot * p.phidot;
    let (sin, cos) = p.phi.sin_cos();
    let ax = radial * cos - tangential * sin + t.ax;
    let ay = radial * sin + tangential * cos + t.ay;
    let m = &c.model;
    [
        (ax + m.kx * u.x + m.cx * u.vx) / m.bx,
        (ay + m.ky * u.y + m.cy * u.vy) / m.by,
    ]
}

/// Flies UAV `me` of run `run_id` until the run's END sample; returns the answers sent.
fn fly(run_id: &str, me: usize) -> Result<u64, Box<dyn Error>> {
    let sc = ScenarioSource::from_file(&RunDir::new(run_id).scenario())?.load()?;
    if me >= sc.swarm.n {
        return Err(format!("the run has UAVs 0..{}", sc.swarm.n).into());
    }
    let domain = Domain::of_scenario(run_id, &sc, None)?;
    let node = domain.join(&format!("agent-{me}"))?;
    let tx = domain.setpoint_tx(&node, domain.shape().setpoint_group_of(me))?;
    let rx = domain.state_rx(&node, AGENT_BUFFER)?;
    let (grid, mut ring) = (sc.release_grid(), Ring::with_capacity(sc.swarm.n));
    let (mut last, mut release, mut seq, mut hold) = (None, None, 0, None);
    while !termination_requested() {
        let Some(sample) = rx.latest()? else {
            if last.is_none() {
                tx.connect()?; // the plant's announcement: connect before the first deadline
            }
            let _ = rx.listener().timed_wait(|_| {}, Duration::from_secs(1));
            continue;
        };
        let (head, uavs, release_ns) = (sample.user_header(), sample.payload(), monotonic_ns());
        if accept_state(last, head, uavs.len(), sc.swarm.n, sc.tick_ns()).is_err() {
            continue;
        }
        last = Some(head.tick);
        if head.is_end() {
            return Ok(seq);
        }
        let mpc = !head.is_waiting() && grid.releases_at(me, head.tick, release);
        release = if mpc { Some(head.tick) } else { release };
        let u = &uavs[me];
        // Waiting (before the start, after a STOP): hover where the wait found the vehicle.
        hold = head.is_waiting().then(|| hold.unwrap_or([u.x, u.y]));
        let m = &sc.controller.model;
        let cmd = match hold {
            Some([x, y]) => [m.kx * x / m.bx, m.ky * y / m.by],
            None => law(&sc, me, head, uavs, &mut ring),
        };
        let kind = [SetpointKind::Inner, SetpointKind::Mpc][usize::from(mpc)];
        tx.publish(&[Setpoint {
            uav: me as u32,
            kind: kind as u32,
            tick: head.tick,
            reply_tick: head.tick,
            seq,
            mpc_tick: release.unwrap_or(0),
            state_publish_ns: head.publish_ns,
            release_ns,
            finish_ns: monotonic_ns(),
            cmd,
            lead: NO_UAV,
            lag: NO_UAV,
            flags: setpoint_flags::WAITING * u32::from(head.is_waiting()),
            ..Default::default()
        }])?;
        seq += 1;
    }
    Ok(seq)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(run_id), Some(Ok(uav))) = (args.get(1), args.get(2).map(|a| a.parse())) else {
        eprintln!("usage: example-agent RUN_ID UAV");
        return ExitCode::from(2);
    };
    let said = fly(run_id, uav).map(|n| format!("{n} answers; the run ended"));
    let text = said.as_ref().map_or_else(|e| e.to_string(), String::clone);
    eprintln!("agent: UAV {uav}: {text}");
    ExitCode::from(u8::from(said.is_err()))
}
