//! `encircle-bench hostile` (test-only, hidden): a hostile peer on a run's services, opened with
//! the run's own parameters through `Domain`, for tests/tests/hostile.rs. What a peer can really
//! do under the one-publisher rule decides its role:
//!
//! - state kinds (`backwards-tick`, `big-n`, `time-jump`): it *is* the run's plant (a plant that
//!   is not ours, as on a HIL bench): it publishes a valid circle formation every tick and, every
//!   10th tick, one hostile sample after it; the last sample is END.
//! - setpoint kinds (`foreign-setpoint`, `future-setpoint`, `flood`): it is the agent of `--uav`
//!   (whose real agent the test does not start): on every state it reads it answers with a
//!   setpoint naming another UAV, one answering a tick not yet published, or a burst of 100.

use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::msg::{flags, run_flags, Setpoint, SetpointKind, SwarmState};
use encircle_runtime::service::{Domain, TransportError, AGENT_BUFFER};

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    BackwardsTick,
    BigN,
    TimeJump,
    ForeignSetpoint,
    FutureSetpoint,
    Flood,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    run: encircle_tools::join::RunArgs,
    /// What to publish.
    #[arg(long, value_enum)]
    kind: Kind,
    /// Setpoint kinds: the UAV whose setpoint service to publish on.
    #[arg(long, default_value_t = 0)]
    uav: usize,
    /// State kinds: ticks to publish, and state subscribers to wait for first.
    #[arg(long, default_value_t = 300)]
    ticks: u64,
    #[arg(long, default_value_t = 1)]
    expect_subscribers: usize,
}

pub fn main(a: Args) -> ExitCode {
    let scenario = match a.run.load() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: hostile: {e}");
            return ExitCode::from(2);
        }
    };
    let result = a.run.domain(&scenario).and_then(|d| match a.kind {
        Kind::BackwardsTick | Kind::BigN | Kind::TimeJump => {
            plant(&d, &a, scenario.swarm.n, scenario.tick_ns())
        }
        _ => agent(&d, &a),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: hostile: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A valid sample of tick `k`: the swarm evenly spaced on the desired circle, at rest.
fn fill(out: &mut SwarmState, k: u64, n: usize, tick_ns: u64) {
    out.tick = k;
    out.t_ns = k * tick_ns;
    out.n = n as u32;
    for (i, u) in out.uavs[..n].iter_mut().enumerate() {
        let phi = std::f64::consts::TAU * i as f64 / n as f64;
        (u.x, u.y) = (1.5 * phi.cos(), 1.5 * phi.sin());
        u.flags = flags::ACTIVE;
        u.stamp_tick = k;
        u.setpoint_tick = u64::MAX;
        u.setpoint_mpc_tick = u64::MAX;
    }
}

fn plant(d: &Domain, a: &Args, n: usize, tick_ns: u64) -> Result<(), TransportError> {
    let node = d.node("plant")?;
    let tx = d.state_tx(&node)?;
    let _ = tx.wait_for_subscribers(a.expect_subscribers, Duration::from_secs(10));
    tx.announce()?;
    std::thread::sleep(Duration::from_millis(100));
    for k in 0..a.ticks {
        tx.publish(|out| fill(out, k, n, tick_ns))?;
        if k % 10 == 5 {
            tx.publish(|out| {
                fill(out, k, n, tick_ns);
                match a.kind {
                    Kind::BackwardsTick => (out.tick, out.t_ns) = (k - 3, (k - 3) * tick_ns),
                    Kind::BigN => out.n = n as u32 + 1,
                    _ => out.t_ns += 7 * tick_ns,
                }
                // Garbage that a solver must never see.
                out.uavs[0].x = 1e3;
            })?;
        }
        std::thread::sleep(Duration::from_nanos(tick_ns));
    }
    tx.publish(|out| {
        fill(out, a.ticks, n, tick_ns);
        out.run_flags = run_flags::END;
    })
}

fn agent(d: &Domain, a: &Args) -> Result<(), TransportError> {
    let node = d.node(&format!("agent-{}", a.uav))?;
    let tx = d.setpoint_tx(&node, a.uav)?;
    let rx = d.state_rx(&node, AGENT_BUFFER)?;
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while std::time::Instant::now() < deadline {
        let Some(s) = rx.latest()? else {
            std::thread::sleep(Duration::from_micros(500));
            continue;
        };
        let st = s.payload();
        if st.run_flags & run_flags::END != 0 {
            return Ok(());
        }
        let mut sp = Setpoint {
            uav: a.uav as u32,
            kind: SetpointKind::Inner as u32,
            tick: st.tick,
            reply_tick: st.tick,
            state_publish_ns: st.publish_ns,
            cmd: [0.0, 0.0],
            ..Default::default()
        };
        let copies = match a.kind {
            Kind::ForeignSetpoint => {
                sp.uav = ((a.uav + 1) % st.n.max(1) as usize) as u32;
                sp.cmd = [9.0, -9.0];
                1
            }
            Kind::FutureSetpoint => {
                sp.tick = st.tick + 1000;
                sp.reply_tick = st.tick + 1000;
                1
            }
            _ => 100,
        };
        for q in 0..copies {
            sp.seq = st.tick * 1000 + q;
            tx.publish(&sp)?;
        }
    }
    Ok(())
}
