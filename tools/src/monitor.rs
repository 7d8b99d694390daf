//! `encircle monitor`: proves the timing contract (DESIGN §3) and writes the run's record.
//!
//! A separate process: it subscribes to the state and to every setpoint service and waits on them
//! in a WaitSet with a deadline attached to the state, so a stalled plant is noticed before its
//! late sample arrives. Reading shared memory costs the plant and the agents nothing, and its file
//! and terminal I/O are never inside their deadlines. It can attach to a run already going
//! (`--domain RUN-ID`), and detaching disturbs nothing.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{control, flags};
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_runtime::service::{
    react, Domain, Flow, Source, TransportError, Wake, RECORDER_BUFFER,
};
use encircle_runtime::timing::{Contract, DeadlineBook, LatencyHistogram, Loop, TimingSummary};

use crate::common::RunArgs;
use crate::metrics::FormationMetrics;
use crate::record::{RecordError, Recorder, RunInfo, Summary};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// Write the MCAP record here (a monitor attached to a bench usually records nothing).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Exit with status 4 unless the timing contract held; print the offending agents and times.
    #[arg(long)]
    pub check: bool,
    /// With --check: MPC-loop misses allowed, over all agents.
    #[arg(long, default_value_t = 0)]
    pub max_misses: u64,
    /// With --check: inner-loop misses allowed per agent, as a fraction of its releases.
    #[arg(long, default_value_t = 0.001)]
    pub max_inner_miss_rate: f64,
    /// Write the final report (the summary with its timing section) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print the table as plain text lines, for logs.
    #[arg(long)]
    pub plain: bool,
    /// No live view.
    #[arg(long)]
    pub quiet: bool,
    /// Show the run's progress on stderr: a progress bar in a terminal, a line every 5 s
    /// otherwise (what `encircle run` uses).
    #[arg(long)]
    pub progress: bool,
}

/// Exit status when `--check` finds the contract broken.
pub const EXIT_CONTRACT_BROKEN: u8 = 4;
/// Exit status when the record ended before the plant's last sample.
pub const EXIT_INCOMPLETE: u8 = 3;

/// Why the monitor stopped early.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// The scenario of a run to attach to: `--scenario`, else the one its launcher left in the
/// domain's directory, else the built-in default.
fn attach_scenario(args: &RunArgs) -> Result<Scenario, String> {
    if args.scenario.is_some() {
        return args.load().map_err(|e| e.to_string());
    }
    let left = PathBuf::from(Domain::root_for(&args.domain)).join("scenario.toml");
    let path = left.exists().then_some(left);
    crate::common::load_scenario(path.as_ref(), &args.set).map_err(|e| e.to_string())
}

pub fn main(args: Args) -> ExitCode {
    let scenario = match attach_scenario(&args.run) {
        Ok(s) => s,
        Err(e) => return crate::common::bad_input(e),
    };
    let domain = match args.run.domain(&scenario) {
        Ok(d) => d,
        Err(e) => return crate::common::bad_input(e),
    };
    let view = if args.quiet {
        View::None
    } else if args.plain || !std::io::stdout().is_terminal() {
        View::Plain
    } else {
        View::Live { lines: 0 }
    };
    let contract = Contract {
        max_mpc_misses: args.max_misses,
        max_inner_miss_rate: args.max_inner_miss_rate,
    };
    let progress = args
        .progress
        .then(|| Progress::new(scenario.total_ticks(), scenario.tick_s()));
    match monitor(
        &scenario,
        &domain,
        args.record.as_deref(),
        view,
        &contract,
        progress,
    ) {
        Ok(summary) => {
            if let Some(path) = &args.json {
                let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
                if let Err(e) = std::fs::write(path, text) {
                    eprintln!("error: monitor: {}: {e}", path.display());
                    return ExitCode::FAILURE;
                }
            }
            if args.check && !summary.violations.is_empty() {
                eprintln!("encircle monitor: the timing contract did not hold:");
                for v in &summary.violations {
                    eprintln!("  {v}");
                }
                return ExitCode::from(EXIT_CONTRACT_BROKEN);
            }
            if args.record.is_some() && !summary.complete {
                eprintln!("warning: monitor: the run ended before the plant's last sample; the record is complete up to there");
                return ExitCode::from(EXIT_INCOMPLETE);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: monitor: {e}");
            ExitCode::FAILURE
        }
    }
}

/// How the monitor shows the contract while the run goes on.
#[derive(Debug, Clone, Copy)]
enum View {
    None,
    Plain,
    /// A table redrawn in place; `lines` is the height of the last one.
    Live {
        lines: usize,
    },
}

/// Ticks of state times kept for matching setpoints to their state.
const PUBLISH_RING: usize = 1024;

/// Everything the monitor accumulates; allocated before the loop.
struct Accounts {
    metrics: FormationMetrics,
    book: DeadlineBook,
    solve_all: LatencyHistogram,
    inner_all: LatencyHistogram,
    mpc_all: LatencyHistogram,
    /// (tick, t_ns) of recent state samples, indexed by tick mod PUBLISH_RING.
    published: Vec<(u64, u64)>,
    fallbacks: u64,
    failsafe_ticks: u64,
    first_wall: Option<u64>,
    last_wall: u64,
    last_state_wall: u64,
    ticks: u64,
    complete: bool,
    plant_silences: u64,
}

fn monitor(
    scenario: &Scenario,
    domain: &Domain,
    record: Option<&Path>,
    mut view: View,
    contract: &Contract,
    mut progress: Option<Progress>,
) -> Result<Summary, MonitorError> {
    let n = scenario.swarm.n;
    let lockstep = scenario.timing.mode == Mode::Lockstep;
    let node = domain.node("monitor")?;
    // In realtime the monitor also wakes on every setpoint; in lockstep it drains them with each
    // state sample, which keeps it to one wake-up per tick.
    let setpoints = domain.setpoint_rx(&node, n, RECORDER_BUFFER, !lockstep)?;
    let control_rx = domain.control_rx(&node)?;
    let mut rec = match record {
        Some(p) => Some(Recorder::create(
            p,
            &RunInfo::of(domain.run_id(), scenario),
        )?),
        None => None,
    };
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain.state_rx(&node, RECORDER_BUFFER)?;
    let tick_ns = scenario.tick_ns();
    let tick_s = scenario.tick_s();
    let mut acc = Accounts {
        metrics: FormationMetrics::new(n, scenario.swarm.r_d, scenario.swarm.phi_d),
        book: DeadlineBook::new(
            n,
            scenario.ticks_per_control(),
            scenario.mpc_deadline_ticks(),
            tick_ns,
        ),
        solve_all: LatencyHistogram::new(10_000_000_000),
        inner_all: LatencyHistogram::new(10_000_000_000),
        mpc_all: LatencyHistogram::new(10_000_000_000),
        published: vec![(u64::MAX, 0); PUBLISH_RING],
        fallbacks: 0,
        failsafe_ticks: 0,
        first_wall: None,
        last_wall: 0,
        last_state_wall: 0,
        ticks: 0,
        complete: false,
        plant_silences: 0,
    };
    let mut error: Option<MonitorError> = None;
    let mut last_view = monotonic_ns();
    let timing_every = scenario.plant.rate_hz.round().max(1.0) as u64;

    let drain = |acc: &mut Accounts, rec: &mut Option<Recorder>| -> Result<(), MonitorError> {
        // States first, so that every setpoint finds the time of its tick.
        while let Some(sample) = state_rx.receive()? {
            let s = sample.payload();
            acc.published[(s.tick as usize) % PUBLISH_RING] = (s.tick, s.t_ns);
            let now = monotonic_ns();
            acc.first_wall.get_or_insert(now);
            acc.last_wall = now;
            acc.last_state_wall = now;
            acc.ticks = s.tick;
            acc.failsafe_ticks +=
                s.active().iter().filter(|u| u.has(flags::FAILSAFE)).count() as u64;
            acc.book.on_state(s, |_| {});
            acc.metrics.observe(s);
            if let Some(rec) = rec.as_mut() {
                rec.state(s)?;
                if s.ideal_ns > 0 {
                    rec.jitter(
                        s.t_ns,
                        s.tick,
                        s.wake_ns.saturating_sub(s.ideal_ns),
                        s.wake_ns.saturating_sub(s.ideal_ns) > tick_ns,
                    )?;
                }
                if s.tick % timing_every == 0 || s.is_end() {
                    for (i, a) in acc.book.agents.iter().enumerate() {
                        for (lp, stats) in [(Loop::Mpc, &a.mpc), (Loop::Inner, &a.inner)] {
                            rec.timing(lp, i, s.t_ns, stats)?;
                        }
                    }
                }
            }
            if s.is_end() {
                acc.complete = true;
            }
        }
        for uav in 0..setpoints.len() {
            let mut result = Ok(());
            setpoints.drain(uav, |sp| {
                let slot = acc.published[(sp.tick as usize) % PUBLISH_RING];
                let t_ns = if slot.0 == sp.tick {
                    slot.1
                } else {
                    sp.tick * tick_ns
                };
                let response = acc.book.on_setpoint(sp);
                if sp.is_mpc() {
                    acc.solve_all.record(sp.solve_ns);
                    // MaxIterations (3) and MaxTime (4) still carry a usable iterate.
                    if matches!(sp.status, 2 | 5 | 6) {
                        acc.fallbacks += 1;
                    }
                }
                if let Some(r) = response {
                    if sp.is_mpc() {
                        acc.mpc_all.record(r)
                    } else {
                        acc.inner_all.record(r)
                    }
                }
                if let Some(rec) = rec.as_mut() {
                    if result.is_ok() {
                        result = rec.setpoint(sp, t_ns, response);
                    }
                }
            })?;
            result?;
        }
        Ok(())
    };

    let state_deadline = Duration::from_nanos(tick_ns * 5);
    let mut sources = vec![
        Source {
            listener: state_rx.listener(),
            deadline: Some(state_deadline),
        },
        Source {
            listener: control_rx.listener(),
            deadline: None,
        },
    ];
    if let Some(l) = setpoints.listener() {
        sources.push(Source {
            listener: l,
            deadline: None,
        });
    }
    let end = react(&sources, Duration::from_millis(500), |wake| {
        match wake {
            Wake::Event { source: 1, id } if id == control::SHUTDOWN => return Flow::Stop,
            Wake::Event { source: 1, .. } => return Flow::Continue,
            Wake::MissedDeadline { source: 0 } => {
                if acc.first_wall.is_some() && !acc.complete {
                    acc.plant_silences += 1;
                }
            }
            _ => {}
        }
        if let Err(e) = drain(&mut acc, &mut rec) {
            error = Some(e);
            return Flow::Stop;
        }
        let now = monotonic_ns();
        if let Some(p) = progress.as_mut() {
            let misses = acc
                .book
                .agents
                .iter()
                .map(|a| a.mpc.misses + a.inner.misses)
                .sum();
            p.update(now, acc.ticks, acc.metrics.worst_now(), misses);
        }
        if now - last_view >= 1_000_000_000 {
            last_view = now;
            show(&mut view, &mut acc, tick_s, now);
        }
        if acc.complete {
            Flow::Stop
        } else {
            Flow::Continue
        }
    });
    // Whatever ended the loop, keep what arrived: the last setpoints, then the summary.
    let drained = drain(&mut acc, &mut rec);
    if let Some(p) = progress.take() {
        p.finish();
    }
    show(&mut view, &mut acc, tick_s, monotonic_ns());
    let results = acc.metrics.results();
    let gaps_settle_s = crate::metrics::gaps_settle(&results);
    let timing = acc.book.summary();
    let violations = timing.violations(contract, tick_s);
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
        solve_time: acc.solve_all.summary(),
        response_time_inner: acc.inner_all.summary(),
        response_time_mpc: acc.mpc_all.summary(),
        solver_fallbacks: acc.fallbacks,
        lost_state_samples: timing.plant.unseen_ticks,
        failsafe_ticks: acc.failsafe_ticks,
        plant_silences: acc.plant_silences,
        timing,
        violations,
    };
    if let Some(mut rec) = rec {
        rec.summary(&summary, acc.ticks * tick_ns)?;
        rec.finish()?;
    }
    if let Some(e) = error {
        return Err(e);
    }
    drained?;
    end?;
    Ok(summary)
}

/// One line per agent and loop, and the plant's line; at most 80 columns.
pub fn table(t: &TimingSummary, new_misses: &[[u64; 2]]) -> Vec<(String, bool)> {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut rows = vec![(
        format!(
            "{:>4} {:<5} {:>8} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9}",
            "uav", "loop", "releases", "misses", "new", "p50 µs", "p99 µs", "max µs", "solve p99"
        ),
        false,
    )];
    for (i, a) in t.agents.iter().enumerate() {
        for (k, (name, l)) in [("mpc", &a.mpc), ("inner", &a.inner)]
            .into_iter()
            .enumerate()
        {
            let new = new_misses.get(i).map(|m| m[k]).unwrap_or(0);
            let solve = if k == 0 {
                format!("{:>9.1}", us(a.solve.p99_ns))
            } else {
                String::new()
            };
            rows.push((
                format!(
                    "{:>4} {:<5} {:>8} {:>8} {:>+6} {:>9.1} {:>9.1} {:>9.1} {}",
                    a.uav,
                    name,
                    l.releases,
                    l.misses,
                    new,
                    us(l.response.p50_ns),
                    us(l.response.p99_ns),
                    us(l.response.max_ns),
                    solve
                ),
                l.misses > 0,
            ));
        }
    }
    let p = &t.plant;
    rows.push((
        format!(
            "plant ticks {:>8}  late p50 {:>7.1} p99 {:>7.1} max {:>8.1} µs  overruns {}",
            p.ticks,
            us(p.lateness.p50_ns),
            us(p.lateness.p99_ns),
            us(p.lateness.max_ns),
            p.overruns
        ),
        p.overruns > 0,
    ));
    rows
}

fn show(view: &mut View, acc: &mut Accounts, tick_s: f64, now: u64) {
    if matches!(view, View::None) {
        return;
    }
    // The change in misses since the last report, per agent and loop.
    let new: Vec<[u64; 2]> = acc
        .book
        .agents
        .iter_mut()
        .map(|a| [a.mpc.take_new_misses(), a.inner.take_new_misses()])
        .collect();
    let t = acc.book.summary();
    let rows = table(&t, &new);
    let mut out = std::io::stdout().lock();
    let silent =
        acc.first_wall.is_some() && !acc.complete && now - acc.last_state_wall > 500_000_000;
    match view {
        View::Plain => {
            let _ = writeln!(
                out,
                "t = {:.1} s{}",
                acc.ticks as f64 * tick_s,
                if silent {
                    " (no state: is the plant stalled?)"
                } else {
                    ""
                }
            );
            for (line, _) in &rows {
                let _ = writeln!(out, "{line}");
            }
        }
        View::Live { lines } => {
            if *lines > 0 {
                let _ = write!(out, "\x1b[{}A", lines);
            }
            let _ = writeln!(
                out,
                "\x1b[2Kencircle monitor: t = {:.1} s{}",
                acc.ticks as f64 * tick_s,
                if silent {
                    "  \x1b[31mno state: plant stalled?\x1b[0m"
                } else {
                    ""
                }
            );
            for (line, missed) in &rows {
                if *missed {
                    let _ = writeln!(out, "\x1b[2K\x1b[1;31m{line}\x1b[0m");
                } else {
                    let _ = writeln!(out, "\x1b[2K{line}");
                }
            }
            *lines = rows.len() + 1;
        }
        View::None => {}
    }
    let _ = out.flush();
}

/// The run's progress on stderr: simulated time, real-time factor, worst errors, misses.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    tick_s: f64,
    total: u64,
    started: u64,
    last: u64,
}

impl Progress {
    fn new(total_ticks: u64, tick_s: f64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total_ticks);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Self {
            bar,
            tick_s,
            total: total_ticks,
            started: monotonic_ns(),
            last: 0,
        }
    }

    fn update(&mut self, now: u64, tick: u64, worst: [f64; 3], misses: u64) {
        let every = if self.bar.is_some() {
            100_000_000
        } else {
            5_000_000_000
        };
        if now - self.last < every {
            return;
        }
        self.last = now;
        let sim = tick as f64 * self.tick_s;
        let wall = (now - self.started) as f64 * 1e-9;
        let msg = format!(
            "t {sim:.1}/{:.0} s  ×{:.1} real time  worst |r−R_D| {:.3} m  |φ̇−φ_D| {:.4} rad/s  |gap−2π/N| {:.3} rad  misses {misses}",
            self.total as f64 * self.tick_s,
            sim / wall.max(1e-9),
            worst[0],
            worst[1],
            worst[2]
        );
        match &self.bar {
            Some(bar) => {
                bar.set_position(tick);
                bar.set_message(msg);
            }
            None => eprintln!("progress: {msg}"),
        }
    }

    fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
