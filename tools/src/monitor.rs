//! `encircle monitor`: subscribes to a run's state and setpoints, writes the record, and measures
//! what the summary reports. It runs in its own process: reading shared memory costs the plant and
//! the agents nothing, and its file I/O is never inside their deadlines.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{control, flags};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::service::{
    react, Domain, Flow, Source, TransportError, Wake, RECORDER_BUFFER,
};
use encircle_runtime::timing::LatencyHistogram;

use crate::common::RunArgs;
use crate::metrics::FormationMetrics;
use crate::record::{RecordError, Recorder, Summary};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// Where to write the MCAP record.
    #[arg(long)]
    pub record: PathBuf,
}

/// Why the monitor stopped early.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Record(#[from] RecordError),
}

pub fn main(args: Args) -> ExitCode {
    let scenario = match args.run.load() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let domain = match args.run.domain(&scenario) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    match monitor(&scenario, &domain, &args.record) {
        Ok(s) if s.complete => ExitCode::SUCCESS,
        Ok(_) => {
            eprintln!("warning: monitor: the run ended before the plant's last sample; the record is complete up to there");
            ExitCode::from(3)
        }
        Err(e) => {
            eprintln!("error: monitor: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Ticks of state publish times kept for matching setpoints to their state.
const PUBLISH_RING: usize = 1024;

struct Accounts {
    metrics: FormationMetrics,
    solve: LatencyHistogram,
    inner: LatencyHistogram,
    mpc: LatencyHistogram,
    /// (tick, publish_ns, t_ns) of recent state samples, indexed by tick mod PUBLISH_RING.
    published: Vec<(u64, u64, u64)>,
    fallbacks: u64,
    lost: u64,
    failsafe_ticks: u64,
    last_tick: Option<u64>,
    first_wall: Option<u64>,
    last_wall: u64,
    ticks: u64,
    complete: bool,
}

fn monitor(scenario: &Scenario, domain: &Domain, path: &std::path::Path) -> Result<Summary, MonitorError> {
    let n = scenario.swarm.n;
    let node = domain.node("monitor")?;
    // The recorder drains the setpoints whenever a state sample arrives, rather than waking on
    // every setpoint: one wake-up per tick instead of N + 1.
    let setpoints = domain.setpoint_rx(&node, n, RECORDER_BUFFER, false)?;
    let control_rx = domain.control_rx(&node)?;
    let mut rec = Recorder::create(path, n)?;
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain.state_rx(&node, RECORDER_BUFFER)?;
    let mut acc = Accounts {
        metrics: FormationMetrics::new(n, scenario.swarm.r_d, scenario.swarm.phi_d),
        solve: LatencyHistogram::new(1_000_000_000),
        inner: LatencyHistogram::new(10_000_000_000),
        mpc: LatencyHistogram::new(10_000_000_000),
        published: vec![(u64::MAX, 0, 0); PUBLISH_RING],
        fallbacks: 0,
        lost: 0,
        failsafe_ticks: 0,
        last_tick: None,
        first_wall: None,
        last_wall: 0,
        ticks: 0,
        complete: false,
    };
    let tick_ns = scenario.tick_ns();
    let mut error: Option<MonitorError> = None;

    let sources = [
        Source {
            listener: state_rx.listener(),
            deadline: None,
        },
        Source {
            listener: control_rx.listener(),
            deadline: None,
        },
    ];

    let drain = |acc: &mut Accounts, rec: &mut Recorder| -> Result<(), MonitorError> {
        // States first, so that every setpoint finds the publish time of its tick.
        while let Some(sample) = state_rx.receive()? {
            let s = sample.payload();
            if let Some(last) = acc.last_tick {
                if s.tick > last + 1 {
                    acc.lost += s.tick - last - 1;
                }
            }
            acc.last_tick = Some(s.tick);
            acc.published[(s.tick as usize) % PUBLISH_RING] = (s.tick, s.publish_ns, s.t_ns);
            let now = monotonic_ns();
            acc.first_wall.get_or_insert(now);
            acc.last_wall = now;
            acc.ticks = s.tick;
            acc.failsafe_ticks +=
                s.active().iter().filter(|u| u.has(flags::FAILSAFE)).count() as u64;
            acc.metrics.observe(s);
            rec.state(s)?;
            if s.is_end() {
                acc.complete = true;
            }
        }
        for uav in 0..setpoints.len() {
            let mut result = Ok(());
            setpoints.drain(uav, |sp| {
                let slot = acc.published[(sp.tick as usize) % PUBLISH_RING];
                let (response, t_ns) = if slot.0 == sp.tick {
                    (Some(sp.publish_ns.saturating_sub(slot.1)), slot.2)
                } else {
                    (None, sp.tick * tick_ns)
                };
                if sp.is_mpc() {
                    acc.solve.record(sp.solve_ns);
                    if sp.status > 1 {
                        acc.fallbacks += 1;
                    }
                }
                if let Some(r) = response {
                    if sp.is_mpc() {
                        acc.mpc.record(r)
                    } else {
                        acc.inner.record(r)
                    }
                }
                if result.is_ok() {
                    result = rec.setpoint(sp, t_ns, response);
                }
            })?;
            result?;
        }
        Ok(())
    };

    let end = react(&sources, Duration::from_millis(500), |wake| {
        match wake {
            Wake::Event { source: 1, id } if id == control::SHUTDOWN => return Flow::Stop,
            Wake::Event { source: 1, .. } => return Flow::Continue,
            _ => {}
        }
        if let Err(e) = drain(&mut acc, &mut rec) {
            error = Some(e);
            return Flow::Stop;
        }
        if acc.complete {
            Flow::Stop
        } else {
            Flow::Continue
        }
    });
    // Whatever ended the loop, keep what arrived: the last setpoints, then the summary.
    let drained = drain(&mut acc, &mut rec);
    let results = acc.metrics.results();
    let gaps_settle_s = results
        .iter()
        .map(|u| u.settle_gap_s)
        .try_fold(0.0f64, |m, s| s.map(|s| m.max(s)));
    let summary = Summary {
        run_id: domain.run_id().into(),
        scenario: scenario.name.clone(),
        mode: scenario.timing.mode.as_str().into(),
        n,
        complete: acc.complete,
        ticks: acc.ticks,
        sim_time_s: acc.metrics.last_t,
        wall_time_s: acc
            .first_wall
            .map(|f| (acc.last_wall - f) as f64 * 1e-9)
            .unwrap_or(0.0),
        uavs: results,
        gaps_settle_s,
        solve_time: acc.solve.summary(),
        response_time_inner: acc.inner.summary(),
        response_time_mpc: acc.mpc.summary(),
        solver_fallbacks: acc.fallbacks,
        lost_state_samples: acc.lost,
        failsafe_ticks: acc.failsafe_ticks,
    };
    rec.summary(&summary, acc.ticks * tick_ns)?;
    rec.finish()?;
    if let Some(e) = error {
        return Err(e);
    }
    drained?;
    end?;
    Ok(summary)
}
