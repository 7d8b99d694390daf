//! `encircle-bench hostile` (test-only, hidden): a hostile peer on a run's services, opened with
//! the run's own parameters through `Domain`, for tests/tests/hostile.rs. What a peer can really
//! do under the one-publisher rule decides its role:
//!
//! - state kinds (`backwards-tick`, `big-n`, `short-sample`, `long-sample`, `time-jump`): it
//!   *is* the run's
//!   plant (a plant that
//!   is not ours, as on a HIL bench): it publishes a valid circle formation every tick and, every
//!   10th tick, one hostile sample after it; the last sample is END.
//! - setpoint kinds (`foreign-setpoint`, `future-setpoint`, `flood`): it is the agent of `--uav`
//!   (whose real agent the test does not start): on every state it reads it answers with a
//!   setpoint naming another UAV, one answering a tick not yet published, or a burst of 100.

use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::msg::{flags, run_flags, Setpoint, SetpointKind, StateHeader, UavState};
use encircle_runtime::service::{Domain, TransportError, AGENT_BUFFER};

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    BackwardsTick,
    BigN,
    ShortSample,
    LongSample,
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
        Kind::BackwardsTick
        | Kind::BigN
        | Kind::ShortSample
        | Kind::LongSample
        | Kind::TimeJump => plant(&d, &a, scenario.swarm.n, scenario.tick_ns()),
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

/// The header of a valid sample of tick `k` of `n` UAVs.
fn header(k: u64, n: usize, tick_ns: u64) -> StateHeader {
    StateHeader {
        tick: k,
        t_ns: k * tick_ns,
        n: n as u32,
        ..StateHeader::default()
    }
}

/// Entry `i` of a valid sample of tick `k`: the swarm evenly spaced on the desired circle, at
/// rest.
fn entry(i: usize, k: u64, n: usize) -> UavState {
    let phi = std::f64::consts::TAU * i as f64 / n as f64;
    UavState {
        x: 1.5 * phi.cos(),
        y: 1.5 * phi.sin(),
        flags: flags::ACTIVE,
        stamp_tick: k,
        setpoint_tick: u64::MAX,
        setpoint_mpc_tick: u64::MAX,
        ..UavState::default()
    }
}

/// The hostile sample after tick `k`, and the entries it carries. Its UAV 0 is garbage that a
/// solver must never see.
fn hostile(kind: Kind, k: u64, n: usize, tick_ns: u64) -> (StateHeader, usize) {
    let mut head = header(k, n, tick_ns);
    let mut entries = n;
    match kind {
        Kind::BackwardsTick => (head.tick, head.t_ns) = (k - 3, (k - 3) * tick_ns),
        Kind::BigN => head.n = n as u32 + 1,
        // A header that counts one UAV more than the sample carries.
        Kind::ShortSample => entries = n - 1,
        // One entry more than the run's N (the header's n is right).
        Kind::LongSample => entries = n + 1,
        _ => head.t_ns += 7 * tick_ns,
    }
    (head, entries)
}

fn plant(d: &Domain, a: &Args, n: usize, tick_ns: u64) -> Result<(), TransportError> {
    let node = d.node("plant")?;
    let tx = d.state_tx_with_room(&node, n + 1)?;
    let _ = tx.wait_for_subscribers(a.expect_subscribers, Duration::from_secs(10));
    tx.announce()?;
    std::thread::sleep(Duration::from_millis(100));
    for k in 0..a.ticks {
        tx.publish(header(k, n, tick_ns), n, |i| entry(i, k, n))?;
        if k % 10 == 5 {
            let (head, entries) = hostile(a.kind, k, n, tick_ns);
            tx.publish_as_is(head, entries, |i| UavState {
                x: if i == 0 { 1e3 } else { entry(i, k, n).x },
                ..entry(i, k, n)
            })?;
        }
        std::thread::sleep(Duration::from_nanos(tick_ns));
    }
    let end = StateHeader {
        run_flags: run_flags::END,
        ..header(a.ticks, n, tick_ns)
    };
    tx.publish(end, n, |i| entry(i, a.ticks, n))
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
        let st = s.user_header();
        if st.is_end() {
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
            tx.publish(std::slice::from_ref(&sp))?;
        }
    }
    Ok(())
}
