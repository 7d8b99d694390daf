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

use std::borrow::Cow;
use std::collections::BTreeMap;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{
    control, fault_kind, fault_source, flags, setpoint_flags, FaultCommand, Setpoint, SwarmState,
    MAX_UAVS, NO_SETPOINT, PLANT,
};
use encircle_runtime::scenario::{Fault, Mode, Scenario};
use encircle_runtime::service::{
    react, Domain, Flow, Source, TransportError, Wake, RECORDER_BUFFER,
};
use encircle_runtime::timing::{Contract, DeadlineBook, LatencyHistogram, Loop, TimingSummary};

use crate::common::RunArgs;
use crate::metrics::{FormationMetrics, RecoveryBook, MAX_TRACKED_FAULTS};
use crate::record::{
    event, FaultEvent, FaultReport, RecordError, Recorder, RunInfo, Summary, UavRef,
    SUMMARY_REACTIONS,
};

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
    /// With --check: plant ticks allowed to wake more than one period late (a host stall), as a
    /// fraction of its ticks. The misses such a tick causes are plant-late, not the agents'.
    #[arg(long, default_value_t = 0.01)]
    pub max_plant_overrun_rate: f64,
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
        max_plant_overrun_rate: args.max_plant_overrun_rate,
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

/// After the final sample: how long the recorder waits for setpoints the plant took but it has
/// not received yet.
const END_GRACE: Duration = Duration::from_secs(1);

/// Everything the monitor accumulates; allocated before the loop.
struct Accounts {
    metrics: FormationMetrics,
    book: DeadlineBook,
    solve_all: LatencyHistogram,
    inner_all: LatencyHistogram,
    mpc_all: LatencyHistogram,
    /// (tick, t_ns) of recent state samples, indexed by tick mod PUBLISH_RING.
    published: Vec<(u64, u64)>,
    /// Per UAV: 1 + the newest tick of a (non-skip) setpoint taken, 0 before the first.
    taken: Vec<u64>,
    /// Per UAV, from the final state: 1 + the tick of the newest setpoint the plant took.
    owed: Vec<u64>,
    fallbacks: u64,
    failsafe_ticks: u64,
    first_wall: Option<u64>,
    last_wall: u64,
    last_state_wall: u64,
    ticks: u64,
    /// Sim time of the newest state sample, ns: "now" for a live injection.
    sim_ns: u64,
    complete: bool,
    plant_silences: u64,
    reactions: Reactions,
    faults: Faults,
    /// No state sample for longer than the plant-lost limit: `plant_lost` was reported.
    plant_lost: bool,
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
    let fault_rx = domain.fault_rx(&node)?;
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
    // The plant is lost after a setpoint timeout without a sample; in lockstep it may wait that
    // long for a silent agent on purpose, so allow for that too.
    let lost_after_ns = ((scenario.timing.setpoint_timeout
        + if lockstep {
            scenario.timing.lockstep_timeout
        } else {
            0.0
        })
        * 1e9) as u64;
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
        taken: vec![0; n],
        owed: vec![0; n],
        fallbacks: 0,
        failsafe_ticks: 0,
        first_wall: None,
        last_wall: 0,
        last_state_wall: 0,
        ticks: 0,
        sim_ns: 0,
        complete: false,
        plant_silences: 0,
        reactions: Reactions::new(n),
        faults: Faults::new(&scenario.fault),
        plant_lost: false,
    };
    acc.book.set_far(&scenario.deploy.far_agents);
    let mut error: Option<MonitorError> = None;
    let mut last_view = monotonic_ns();
    let timing_every = scenario.plant.rate_hz.round().max(1.0) as u64;

    let poll_faults =
        |acc: &mut Accounts, rec: &mut Option<Recorder>| -> Result<(), MonitorError> {
            let mut result = Ok(());
            fault_rx.poll(|cmd| {
                if result.is_ok() {
                    result = acc.faults.received(cmd, acc.sim_ns, rec);
                }
            })?;
            Ok(result?)
        };

    // Every buffered setpoint of every UAV. Called after each state sample, not after a batch of
    // them: in lockstep a recorder that is behind keeps finding a next state (each one it reads
    // frees a slot for the plant's next), and would leave its setpoint buffers unread. A buffer
    // never read is not yet connected, and iceoryx2 drops what overflows it, even in lockstep:
    // at N = 1000 one host's setpoints of tick 64 were missing from the record.
    let take_setpoints =
        |acc: &mut Accounts, rec: &mut Option<Recorder>| -> Result<(), MonitorError> {
            // Receipt times are this pass's, on this host's (the plant's) clock: round trips
            // need no other clock.
            let recv_ns = monotonic_ns();
            for uav in 0..setpoints.len() {
                let mut result = Ok(());
                setpoints.drain(uav, |sp| {
                    if !sp.is_skip() {
                        let seen = &mut acc.taken[uav];
                        *seen = (*seen).max(sp.tick + 1);
                    }
                    // A skip answers `reply_tick`; it holds no computation of its own.
                    let tick = if sp.is_skip() { sp.reply_tick } else { sp.tick };
                    let slot = acc.published[(tick as usize) % PUBLISH_RING];
                    let t_ns = if slot.0 == tick {
                        slot.1
                    } else {
                        tick * tick_ns
                    };
                    let response = acc.book.on_setpoint(sp, recv_ns);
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
                    let faults = &mut acc.faults;
                    acc.reactions.on_setpoint(sp, t_ns, |e| {
                        if result.is_ok() {
                            result = faults.emit(e, t_ns, rec);
                        }
                    });
                    if let Some(rec) = rec.as_mut() {
                        if result.is_ok() {
                            let link = DeadlineBook::round_trip(sp, recv_ns);
                            result = rec.setpoint(sp, t_ns, response, link);
                        }
                    }
                })?;
                result?;
            }
            Ok(())
        };

    let drain = |acc: &mut Accounts, rec: &mut Option<Recorder>| -> Result<(), MonitorError> {
        // Each state, then the setpoints that arrived with it, so that most setpoints find the
        // time of their tick (a later one falls back to tick × period, which is the same).
        while let Some(sample) = state_rx.receive()? {
            let s = sample.payload();
            acc.published[(s.tick as usize) % PUBLISH_RING] = (s.tick, s.t_ns);
            let now = monotonic_ns();
            if acc.plant_lost {
                acc.plant_lost = false;
                let mut e = FaultEvent::new(
                    s.t_ns as f64 / 1e9,
                    event::REACTION,
                    "plant_back",
                    UavRef::Plant,
                    "monitor",
                );
                e.tick = Some(s.tick);
                e.gap_s = Some(now.saturating_sub(acc.last_state_wall) as f64 / 1e9);
                acc.faults.emit(e, s.t_ns, rec)?;
            }
            acc.first_wall.get_or_insert(now);
            acc.last_wall = now;
            acc.last_state_wall = now;
            acc.ticks = s.tick;
            acc.sim_ns = s.t_ns;
            acc.faults.due(s.t_ns, rec)?;
            acc.failsafe_ticks +=
                s.active().iter().filter(|u| u.has(flags::FAILSAFE)).count() as u64;
            acc.book.on_state(s, |_| {});
            let formation = acc.metrics.observe(s);
            acc.faults.recovery.observe(&formation);
            let mut result = Ok(());
            let faults = &mut acc.faults;
            acc.reactions.on_state(s, |e| {
                if result.is_ok() {
                    result = faults.emit(e, s.t_ns, rec);
                }
            });
            result?;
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
                // What the plant took last, per UAV: the record must hold it too.
                for (owed, u) in acc.owed.iter_mut().zip(s.active()) {
                    *owed = if u.setpoint_tick == NO_SETPOINT {
                        0
                    } else {
                        u.setpoint_tick + 1
                    };
                }
            }
            drop(sample);
            take_setpoints(acc, rec)?;
        }
        take_setpoints(acc, rec)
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
            Wake::MissedDeadline { source: 0 } if acc.first_wall.is_some() && !acc.complete => {
                acc.plant_silences += 1;
            }
            _ => {}
        }
        let step = poll_faults(&mut acc, &mut rec).and_then(|_| drain(&mut acc, &mut rec));
        if let Err(e) = step {
            error = Some(e);
            return Flow::Stop;
        }
        let now = monotonic_ns();
        if acc.first_wall.is_some()
            && !acc.complete
            && !acc.plant_lost
            && now.saturating_sub(acc.last_state_wall) > lost_after_ns
        {
            acc.plant_lost = true;
            let mut e = FaultEvent::new(
                acc.sim_ns as f64 / 1e9,
                event::REACTION,
                "plant_lost",
                UavRef::Plant,
                "monitor",
            );
            e.tick = Some(acc.ticks);
            if let Err(e) = acc.faults.emit(e, acc.sim_ns, &mut rec) {
                error = Some(e.into());
                return Flow::Stop;
            }
        }
        if let Some(r) = rec.as_mut() {
            if let Err(e) = r.flush_due(acc.sim_ns, now) {
                error = Some(e.into());
                return Flow::Stop;
            }
        }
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
    // Whatever ended the loop, keep what arrived: the last faults and setpoints, then the summary.
    let mut drained = poll_faults(&mut acc, &mut rec).and_then(|_| drain(&mut acc, &mut rec));
    if acc.complete {
        // A setpoint reaches the plant's buffer and then the recorder's: the plant may have
        // published its last sample before the last setpoints were in this one's. Wait for them,
        // for at most END_GRACE.
        let until = monotonic_ns() + END_GRACE.as_nanos() as u64;
        let owed = |acc: &Accounts| (0..n).filter(|&i| acc.taken[i] < acc.owed[i]).count();
        while drained.is_ok() && owed(&acc) > 0 && monotonic_ns() < until {
            std::thread::sleep(Duration::from_millis(1));
            drained = take_setpoints(&mut acc, &mut rec);
        }
        let missing = owed(&acc);
        if missing > 0 {
            tracing::warn!(
                uavs = missing,
                "the record lacks the last setpoint the plant took of some UAVs (not received within {END_GRACE:?})"
            );
        }
    }
    if let Some(p) = progress.take() {
        p.finish();
    }
    show(&mut view, &mut acc, tick_s, monotonic_ns());
    let results = acc.metrics.results();
    let gaps_settle_s = crate::metrics::gaps_settle(&results);
    let timing = acc.book.summary();
    let violations = timing.violations(contract, tick_s);
    let faults = acc.faults.reports();
    // Setpoints are drained after the states they answer; list the reactions in sim time.
    acc.faults.reactions.sort_by(|a, b| a.t.total_cmp(&b.t));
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
            .map(|f| (acc.last_wall - f) as f64 / 1e9)
            .unwrap_or(0.0),
        n_live: acc.metrics.last().n_live,
        formation_settle_s: acc.metrics.formation_settle(),
        uavs: results,
        gaps_settle_s,
        faults,
        reactions: std::mem::take(&mut acc.faults.reactions),
        reaction_counts: std::mem::take(&mut acc.faults.counts),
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

/// The reactions (DESIGN §5) the monitor derives from what it reads: the plant's per-UAV flags
/// and the validity of the published state, and the agents' setpoint flags. Only changes are
/// reported. All memory is allocated in [`Reactions::new`]; a sample costs a few comparisons per
/// UAV.
pub struct Reactions {
    uavs: Vec<Watch>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Watch {
    /// Flags of the previous sample.
    flags: u32,
    failsafe_since: u64,
    removed_since: u64,
    /// The entry is invalid or stale, since `bad_since`.
    bad: bool,
    bad_since: u64,
    /// The agent holds its last good command (setpoint HOLD), since `hold_since`.
    hold: bool,
    hold_since: u64,
    /// In a run of FALLBACK setpoints.
    fallback: bool,
}

impl Reactions {
    pub fn new(n: usize) -> Self {
        Self {
            uavs: vec![Watch::default(); n.min(MAX_UAVS)],
        }
    }

    /// The plant's reactions and the state's validity in sample `s`.
    pub fn on_state(&mut self, s: &SwarmState, mut emit: impl FnMut(FaultEvent)) {
        let t_ns = s.t_ns;
        let t = t_ns as f64 / 1e9;
        let lasted = |since: u64| Some(t_ns.saturating_sub(since) as f64 / 1e9);
        for (i, u) in s.active().iter().enumerate().take(self.uavs.len()) {
            let w = &mut self.uavs[i];
            let uav = UavRef::One(i as u32);
            let ev = |kind: &'static str, source: &'static str| {
                let mut e = FaultEvent::new(t, event::REACTION, kind, uav, source);
                e.tick = Some(s.tick);
                e
            };
            let changed = u.flags ^ w.flags;
            if changed != 0 {
                if changed & flags::FAILSAFE != 0 {
                    if u.has(flags::FAILSAFE) {
                        w.failsafe_since = t_ns;
                        emit(ev("failsafe_entered", "plant"));
                    } else {
                        let mut e = ev("failsafe_left", "plant");
                        e.lasted_s = lasted(w.failsafe_since);
                        emit(e);
                    }
                }
                if changed & flags::REMOVED != 0 {
                    if u.has(flags::REMOVED) {
                        w.removed_since = t_ns;
                        emit(ev("removed", "plant"));
                    } else {
                        let mut e = ev("rejoined", "plant");
                        e.lasted_s = lasted(w.removed_since);
                        emit(e);
                    }
                }
                if changed & flags::INVALID_SETPOINT != 0 && u.has(flags::INVALID_SETPOINT) {
                    emit(ev("setpoint_rejected", "plant"));
                }
                w.flags = u.flags;
            }
            let reason = if u.has(flags::INVALID_STATE) {
                Some("flagged")
            } else if !u.is_valid() {
                Some("invalid")
            } else if u.stamp_tick != s.tick {
                Some("stale")
            } else {
                None
            };
            if reason.is_some() != w.bad {
                w.bad = reason.is_some();
                if let Some(r) = reason {
                    w.bad_since = t_ns;
                    let mut e = ev("state_invalid", "monitor");
                    e.reason = Some(Cow::Borrowed(r));
                    emit(e);
                } else {
                    let mut e = ev("state_valid_again", "monitor");
                    e.lasted_s = lasted(w.bad_since);
                    emit(e);
                }
            }
        }
    }

    /// The agent's reactions in setpoint `sp`, which answers a state of sim time `t_ns`.
    pub fn on_setpoint(&mut self, sp: &Setpoint, t_ns: u64, mut emit: impl FnMut(FaultEvent)) {
        let Some(w) = self.uavs.get_mut(sp.uav as usize) else {
            return;
        };
        let t = t_ns as f64 / 1e9;
        let ev = |kind: &'static str| {
            let mut e = FaultEvent::new(t, event::REACTION, kind, UavRef::One(sp.uav), "agent");
            e.tick = Some(if sp.is_skip() { sp.reply_tick } else { sp.tick });
            e
        };
        let hold = sp.flags & setpoint_flags::HOLD != 0;
        // A skip for a dropped or late sample says nothing about a hold; a held skip does.
        if (!sp.is_skip() || hold) && hold != w.hold {
            w.hold = hold;
            if hold {
                w.hold_since = t_ns;
                emit(ev("hold_entered"));
            } else {
                let mut e = ev("hold_left");
                e.lasted_s = Some(t_ns.saturating_sub(w.hold_since) as f64 / 1e9);
                emit(e);
            }
        }
        if !sp.is_skip() {
            let fallback = sp.flags & setpoint_flags::FALLBACK != 0;
            if fallback && !w.fallback {
                let mut e = ev("fallback");
                e.status = Some(sp.status);
                emit(e);
            }
            w.fallback = fallback;
        }
    }
}

/// How long after an injected crash the launcher's report of that process's exit is taken as
/// its consequence rather than a fault of its own, sim ns.
const CRASH_EXPLAINS_NS: u64 = 10_000_000_000;

/// How far ahead of the monitor's sim time a timeline crash may explain a reported exit, ns:
/// the crashed process acted on a sample the monitor has not read yet.
const CRASH_AHEAD_NS: u64 = 1_000_000_000;

/// One fault of the run.
struct FaultEntry {
    cmd: FaultCommand,
    source: &'static str,
    track: Option<usize>,
}

/// The faults of the run: the scenario's timeline, released as sim time reaches each onset, the
/// live ones from the `fault` service, and what they led to.
struct Faults {
    /// The timeline still to come, by onset.
    timeline: Vec<FaultCommand>,
    next: usize,
    /// The scenario's own timeline, to recognise a copy of it sent on the `fault` service.
    scenario: Vec<FaultCommand>,
    entries: Vec<FaultEntry>,
    recovery: RecoveryBook,
    /// Process events and reactions, for the summary (the first SUMMARY_REACTIONS).
    reactions: Vec<FaultEvent>,
    counts: BTreeMap<String, u64>,
    /// A `side_ready` was recorded (the far launcher repeats it).
    side_ready: bool,
}

fn same_fault(a: &FaultCommand, b: &FaultCommand) -> bool {
    (a.kind, a.uav, a.at_ns, a.duration_ns, a.seed)
        == (b.kind, b.uav, b.at_ns, b.duration_ns, b.seed)
}

impl Faults {
    fn new(timeline: &[Fault]) -> Self {
        let mut cmds: Vec<FaultCommand> = timeline.iter().map(Fault::command).collect();
        cmds.sort_by_key(|c| c.at_ns);
        Self {
            scenario: cmds.clone(),
            timeline: cmds,
            next: 0,
            entries: Vec::with_capacity(MAX_TRACKED_FAULTS),
            recovery: RecoveryBook::new(),
            reactions: Vec::new(),
            counts: BTreeMap::new(),
            side_ready: false,
        }
    }

    /// Writes `e` to the record, and keeps a process event or a reaction for the summary.
    fn emit(
        &mut self,
        e: FaultEvent,
        log_ns: u64,
        rec: &mut Option<Recorder>,
    ) -> Result<(), RecordError> {
        if let Some(rec) = rec.as_mut() {
            rec.fault(&e, log_ns)?;
        }
        if !e.is_injection() {
            match self.counts.get_mut(e.kind.as_ref()) {
                Some(c) => *c += 1,
                None => {
                    self.counts.insert(e.kind.to_string(), 1);
                }
            }
            if self.reactions.len() < SUMMARY_REACTIONS {
                self.reactions.push(e);
            }
        }
        Ok(())
    }

    /// A fault starts: into the record, and its recovery window opens.
    fn inject(
        &mut self,
        cmd: FaultCommand,
        source: &'static str,
        now_ns: u64,
        rec: &mut Option<Recorder>,
    ) -> Result<(), RecordError> {
        let at = cmd.at_ns as f64 / 1e9;
        let mut e = FaultEvent::new(
            now_ns.max(cmd.at_ns) as f64 / 1e9,
            event::INJECTION,
            fault_kind::name(cmd.kind),
            UavRef::of(cmd.uav),
            source,
        );
        e.at = Some(at);
        e.duration = Some(cmd.duration_ns as f64 / 1e9);
        e.params = Some(cmd.params);
        e.seed = Some(cmd.seed);
        self.emit(e, cmd.at_ns.max(now_ns), rec)?;
        self.track(cmd, source);
        Ok(())
    }

    fn track(&mut self, cmd: FaultCommand, source: &'static str) {
        if self.entries.len() < MAX_TRACKED_FAULTS {
            let track = self
                .recovery
                .onset(cmd.at_ns as f64 / 1e9, cmd.duration_ns as f64 / 1e9);
            self.entries.push(FaultEntry { cmd, source, track });
        }
    }

    /// Releases the timeline's faults whose onset sim time `t_ns` has reached.
    fn due(&mut self, t_ns: u64, rec: &mut Option<Recorder>) -> Result<(), RecordError> {
        while let Some(&cmd) = self.timeline.get(self.next).filter(|c| c.at_ns <= t_ns) {
            self.next += 1;
            self.inject(cmd, "timeline", cmd.at_ns, rec)?;
        }
        Ok(())
    }

    /// A command from the `fault` service, received at sim time `now_ns`.
    fn received(
        &mut self,
        cmd: &FaultCommand,
        now_ns: u64,
        rec: &mut Option<Recorder>,
    ) -> Result<(), RecordError> {
        let mut cmd = *cmd;
        if cmd.kind >= fault_kind::PROCESS_EXIT {
            return self.process(cmd, now_ns, rec);
        }
        if cmd.source == fault_source::TIMELINE {
            if self.scenario.iter().any(|c| same_fault(c, &cmd)) {
                // The launcher's copy of our own timeline.
                return Ok(());
            }
            if cmd.at_ns > now_ns {
                let at = self.timeline[self.next..].partition_point(|c| c.at_ns <= cmd.at_ns);
                self.timeline.insert(self.next + at, cmd);
                return Ok(());
            }
            return self.inject(cmd, "timeline", now_ns, rec);
        }
        // A live injection starts now: re-base it to this monitor's sim time.
        cmd.at_ns = now_ns;
        self.inject(cmd, "inject", now_ns, rec)
    }

    /// A process event from the launcher.
    fn process(
        &mut self,
        cmd: FaultCommand,
        now_ns: u64,
        rec: &mut Option<Recorder>,
    ) -> Result<(), RecordError> {
        let exit = cmd.kind == fault_kind::PROCESS_EXIT;
        if cmd.kind == fault_kind::SIDE_READY {
            // Repeated by the far launcher until the plant starts: the first one is the news.
            if std::mem::replace(&mut self.side_ready, true) {
                return Ok(());
            }
        }
        let t_ns = if cmd.at_ns > 0 { cmd.at_ns } else { now_ns };
        let mut e = FaultEvent::new(
            t_ns as f64 / 1e9,
            event::PROCESS,
            fault_kind::name(cmd.kind),
            UavRef::of(cmd.uav),
            if cmd.source == fault_source::LINK {
                "link"
            } else {
                "launcher"
            },
        );
        let code = cmd.params[0];
        if exit {
            if code > 0.0 {
                e.signal = Some(code as i32);
            } else {
                e.exit_code = Some((-code) as i32);
            }
        }
        if cmd.params[1] > 0.0 {
            e.pid = Some(cmd.params[1] as u32);
        }
        self.emit(e, t_ns, rec)?;
        // A process that died without an injected crash to explain it is a fault of its own.
        let crash = if cmd.uav == PLANT {
            fault_kind::PLANT_CRASH
        } else {
            fault_kind::AGENT_CRASH
        };
        let released = self.entries.iter().map(|f| &f.cmd);
        // The crash's sample may not have reached this monitor yet when the launcher reports.
        let coming = self.timeline[self.next..]
            .iter()
            .take_while(|c| c.at_ns <= t_ns + CRASH_AHEAD_NS);
        let explained = released.chain(coming).any(|c| {
            c.kind == crash
                && c.uav == cmd.uav
                && c.at_ns <= t_ns + CRASH_AHEAD_NS
                && t_ns.saturating_sub(c.at_ns) <= CRASH_EXPLAINS_NS
        });
        if exit && code != 0.0 && !explained {
            let mut c = cmd;
            c.at_ns = t_ns;
            self.track(c, "launcher");
        }
        Ok(())
    }

    /// Every fault with its recovery.
    fn reports(&self) -> Vec<FaultReport> {
        let rec = self.recovery.results();
        self.entries
            .iter()
            .map(|f| FaultReport {
                source: f.source.into(),
                kind: fault_kind::name(f.cmd.kind).into(),
                uav: UavRef::of(f.cmd.uav),
                at: f.cmd.at_ns as f64 / 1e9,
                duration: f.cmd.duration_ns as f64 / 1e9,
                params: f.cmd.params,
                seed: f.cmd.seed,
                recovery: f
                    .track
                    .and_then(|k| rec.get(k).copied())
                    .unwrap_or_default(),
            })
            .collect()
    }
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
    // Across a link: each agent's round trip on the plant host's clock, and the transport's
    // share of it (the link and tunnels for a far agent, shared memory for a near one).
    if t.agents.iter().any(|a| a.far) {
        for a in &t.agents {
            let share = if a.round_trip.p50_ns > 0 {
                100.0 * a.transport.p50_ns as f64 / a.round_trip.p50_ns as f64
            } else {
                0.0
            };
            rows.push((
                format!(
                    "{:>4} {:<4} round trip p50 {:>8.1} p99 {:>8.1} µs; transport p50 {:>8.1} p99 {:>8.1} µs ({share:.0} %)",
                    a.uav,
                    if a.far { "far" } else { "near" },
                    us(a.round_trip.p50_ns),
                    us(a.round_trip.p99_ns),
                    us(a.transport.p50_ns),
                    us(a.transport.p99_ns),
                ),
                false,
            ));
        }
    }
    // Misses no agent could have avoided: the plant published the deadline's sample early.
    let (mpc_late, inner_late) = t.agents.iter().fold((0, 0), |(m, i), a| {
        (m + a.mpc.plant_late, i + a.inner.plant_late)
    });
    if mpc_late + inner_late > 0 {
        rows.push((
            format!(
                "of the misses, plant-late (windows the plant cut short): mpc {mpc_late}, inner {inner_late}"
            ),
            false,
        ));
    }
    // Misses against the setpoints the plant dropped on purpose: each drop costs a miss.
    if t.dropped_setpoints > 0 {
        let hit: Vec<_> = t
            .agents
            .iter()
            .filter(|a| a.dropped_setpoints > 0)
            .collect();
        let misses: u64 = hit.iter().map(|a| a.inner.misses).sum();
        rows.push((
            format!(
                "injected setpoint drops {} on {} agent(s); their inner-loop misses {}",
                t.dropped_setpoints,
                hit.len(),
                misses
            ),
            false,
        ));
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::{fault_source, SetpointKind};
    use encircle_runtime::scenario::ScenarioSource;

    fn sample(tick: u64, n: usize) -> Box<SwarmState> {
        let mut s = Box::new(SwarmState::default());
        s.tick = tick;
        s.t_ns = tick * 10_000_000;
        s.n = n as u32;
        for (i, u) in s.uavs.iter_mut().take(n).enumerate() {
            u.x = 1.5 * (i as f64).cos();
            u.y = 1.5 * (i as f64).sin();
            u.flags = flags::ACTIVE;
            u.stamp_tick = tick;
        }
        s
    }

    fn kinds(events: &[FaultEvent]) -> Vec<(u64, String, String)> {
        events
            .iter()
            .map(|e| (e.tick.unwrap(), e.uav.to_string(), e.kind.to_string()))
            .collect()
    }

    #[test]
    fn reactions_are_the_changes_of_the_plants_flags_and_of_the_states_validity() {
        let mut r = Reactions::new(2);
        let mut out = Vec::new();
        for tick in 0..100u64 {
            let mut s = sample(tick, 2);
            let u = &mut s.uavs[0];
            if (20..60).contains(&tick) {
                u.flags |= flags::FAILSAFE | flags::STALE_SETPOINT;
            }
            if (40..60).contains(&tick) {
                u.flags |= flags::REMOVED;
            }
            if (70..72).contains(&tick) {
                u.flags |= flags::INVALID_SETPOINT;
            }
            let u = &mut s.uavs[1];
            if (10..15).contains(&tick) {
                u.x = f64::NAN;
            }
            if (15..30).contains(&tick) {
                u.stamp_tick = 14;
            }
            if (50..55).contains(&tick) {
                u.y = 2.0e4;
            }
            r.on_state(&s, |e| out.push(e));
        }
        let k = |t: u64, u: &str, kind: &str| (t, u.to_string(), kind.to_string());
        assert_eq!(
            kinds(&out),
            vec![
                k(10, "1", "state_invalid"),
                // NaN then a frozen stamp: one run of bad samples.
                k(20, "0", "failsafe_entered"),
                k(30, "1", "state_valid_again"),
                k(40, "0", "removed"),
                k(50, "1", "state_invalid"),
                k(55, "1", "state_valid_again"),
                k(60, "0", "failsafe_left"),
                k(60, "0", "rejoined"),
                k(70, "0", "setpoint_rejected"),
            ]
        );
        assert_eq!(out[0].reason.as_deref(), Some("invalid"));
        assert_eq!(out[2].lasted_s, Some(0.2));
        assert_eq!(out[4].reason.as_deref(), Some("invalid"));
        assert!((out[6].lasted_s.unwrap() - 0.4).abs() < 1e-9);
        assert!((out[7].lasted_s.unwrap() - 0.2).abs() < 1e-9);
        assert!(out.iter().all(|e| e.event == event::REACTION));
        assert_eq!(out[1].source, "plant");

        // A stuck sensor alone: the stamp freezes while the values stay valid.
        let mut r = Reactions::new(1);
        let mut out = Vec::new();
        for tick in 0..10u64 {
            let mut s = sample(tick, 1);
            if tick >= 5 {
                s.uavs[0].stamp_tick = 4;
            }
            r.on_state(&s, |e| out.push(e));
        }
        assert_eq!(kinds(&out), vec![k(5, "0", "state_invalid")]);
        assert_eq!(out[0].reason.as_deref(), Some("stale"));
    }

    #[test]
    fn agent_reactions_hold_and_fallback_once_per_episode() {
        let mut r = Reactions::new(1);
        let mut out = Vec::new();
        let sp = |tick: u64, kind: SetpointKind, fl: u32| Setpoint {
            uav: 0,
            kind: kind as u32,
            tick,
            reply_tick: tick,
            flags: fl,
            status: if fl & setpoint_flags::FALLBACK != 0 {
                5
            } else {
                0
            },
            ..Default::default()
        };
        let seq = [
            sp(1, SetpointKind::Inner, 0),
            sp(2, SetpointKind::Inner, setpoint_flags::HOLD),
            sp(3, SetpointKind::Skip, setpoint_flags::DROPPED_STATE),
            sp(4, SetpointKind::Inner, setpoint_flags::HOLD),
            sp(5, SetpointKind::Inner, 0),
            sp(6, SetpointKind::Mpc, setpoint_flags::FALLBACK),
            sp(7, SetpointKind::Inner, setpoint_flags::FALLBACK),
            sp(8, SetpointKind::Skip, setpoint_flags::DELAYED_STATE),
            sp(9, SetpointKind::Inner, setpoint_flags::FALLBACK),
            sp(10, SetpointKind::Mpc, 0),
            sp(20, SetpointKind::Mpc, setpoint_flags::FALLBACK),
            // A held skip (own state invalid before any good command) is a hold.
            sp(21, SetpointKind::Skip, setpoint_flags::HOLD),
        ];
        for s in &seq {
            r.on_setpoint(s, s.tick * 10_000_000, |e| out.push(e));
        }
        let k = |t: u64, kind: &str| (t, "0".to_string(), kind.to_string());
        assert_eq!(
            kinds(&out),
            vec![
                k(2, "hold_entered"),
                k(5, "hold_left"),
                k(6, "fallback"),
                k(20, "fallback"),
                k(21, "hold_entered"),
            ]
        );
        assert_eq!(out[2].status, Some(5));
        assert!((out[1].lasted_s.unwrap() - 0.03).abs() < 1e-9);
        assert!(out.iter().all(|e| e.source == "agent"));
    }

    #[test]
    fn timeline_live_and_process_faults_are_recorded_once_and_tracked() {
        let text = "[swarm]\nn = 3\n\n[[fault]]\nat = 30.0\nduration = 10.0\nkind = \"setpoint_drop\"\nprobability = 0.2\n\n\
                    [[fault]]\nat = 5.0\nuav = 1\nkind = \"agent_crash\"\n";
        let s = ScenarioSource::from_str("f.toml", text)
            .unwrap()
            .load()
            .unwrap();
        let mut f = Faults::new(&s.fault);
        let mut rec = None;
        let s_ns = 1_000_000_000u64;
        // The launcher's copy of the timeline is not recorded twice.
        f.received(&s.fault[0].command(), 0, &mut rec).unwrap();
        f.due(4 * s_ns, &mut rec).unwrap();
        assert!(f.entries.is_empty());
        // Agent 1's exit reported a little before this monitor reads the crash's sample.
        let early = FaultCommand {
            kind: fault_kind::PROCESS_EXIT,
            uav: 1,
            params: [9.0, 4241.0, 0.0, 0.0],
            source: fault_source::LAUNCHER,
            ..Default::default()
        };
        f.received(&early, 4 * s_ns + 990_000_000, &mut rec)
            .unwrap();
        assert!(f.entries.is_empty(), "explained by the crash to come");
        f.due(5 * s_ns, &mut rec).unwrap();
        assert_eq!(f.entries.len(), 1);
        // The crashed agent's exit, SIGKILL: explained by the injected crash.
        let exit = FaultCommand {
            kind: fault_kind::PROCESS_EXIT,
            uav: 1,
            params: [9.0, 4242.0, 0.0, 0.0],
            source: fault_source::LAUNCHER,
            ..Default::default()
        };
        f.received(&exit, 5 * s_ns + 10_000_000, &mut rec).unwrap();
        assert_eq!(f.entries.len(), 1, "explained by the crash");
        // An exit of agent 2 that nothing explains is a fault of its own.
        f.received(&FaultCommand { uav: 2, ..exit }, 12 * s_ns, &mut rec)
            .unwrap();
        assert_eq!(f.entries.len(), 2);
        // A live injection starts at the monitor's sim time.
        let live = FaultCommand {
            kind: fault_kind::WIND_GUST,
            uav: 0,
            duration_ns: 2 * s_ns,
            params: [1.0, 0.0, 0.0, 0.0],
            source: fault_source::INJECT,
            ..Default::default()
        };
        f.received(&live, 17 * s_ns, &mut rec).unwrap();
        f.due(31 * s_ns, &mut rec).unwrap();
        let reports = f.reports();
        let got: Vec<_> = reports
            .iter()
            .map(|r| (r.kind.as_str(), r.uav.to_string(), r.at, r.source.as_str()))
            .collect();
        assert_eq!(
            got,
            vec![
                ("agent_crash", "1".into(), 5.0, "timeline"),
                ("process_exit", "2".into(), 12.0, "launcher"),
                ("wind_gust", "0".into(), 17.0, "inject"),
                ("setpoint_drop", "all".into(), 30.0, "timeline"),
            ]
        );
        // The process events are kept for the summary, with their signal and pid.
        assert_eq!(f.counts.get("process_exit"), Some(&3));
        assert_eq!(f.reactions[1].signal, Some(9));
        assert_eq!(f.reactions[1].pid, Some(4242));
        // Every recovery window closes at the next onset.
        assert_eq!(reports[0].recovery.window_end_s, 12.0);
        assert_eq!(reports[2].recovery.window_end_s, 30.0);
    }
}
