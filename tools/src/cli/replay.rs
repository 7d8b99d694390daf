//! `encircle replay RUN.mcap`: runs a recorded lockstep run again, with the recorded scenario
//! (and any `--set` on top), and compares the new run with the record, state by state and
//! setpoint by setpoint; feeds a realtime record's states to the controllers again, open loop,
//! and compares their setpoints (see [`crate::replay`]).
//!
//! The scenario's `[[expect]]` rules (and `--expect FILE`'s) are judged from the replay's record
//! (a realtime record's own, for an open-loop replay) and printed.
//!
//! Exit status: 0 identical; 1 divergent (the first divergence is printed); 2 for an error (the
//! record cannot be read or replayed, or the re-run has no record); 4 with `--check`, identical
//! but a rule broken.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::replay::compare::{first_divergence, Channel, Divergence, Tolerance, Trace};
use encircle_runtime::scenario::{Mode, Scenario};

use crate::replay::{self, ReplayError};

/// Exit status of a replay that differs from its record.
const EXIT_DIVERGENT: u8 = 1;
/// Exit status of a replay that could not compare.
const EXIT_ERROR: u8 = 2;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The record of a run (`runs/<run-id>.mcap`).
    pub record: PathBuf,
    /// Override a key of the recorded scenario (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Compare floats within this bound instead of bit for bit.
    #[arg(long, value_name = "BOUND")]
    pub tolerance: Option<f64>,
    /// Write the replay's record here (and keep it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep the replay's temporary record, and print where it is.
    #[arg(long)]
    pub keep: bool,
    /// The replay's run id (default: replay-<pid>-<time>). It names its iceoryx2 domain.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Also judge the `[[expect]]` rules of this TOML file (nothing else in it), besides the
    /// scenario's own.
    #[arg(long, value_name = "FILE.toml")]
    pub expect: Option<PathBuf>,
    /// Exit with status 4 when the replay is identical but a rule is broken.
    #[arg(long)]
    pub check: bool,
}

/// A replay's verdict: its first divergence, and whether a rule broke.
struct Verdict {
    divergence: Option<Divergence>,
    broken: bool,
}

pub fn main(args: Args) -> ExitCode {
    match replay(&args) {
        Ok(Verdict {
            divergence: Some(_),
            ..
        }) => ExitCode::from(EXIT_DIVERGENT),
        Ok(Verdict { broken: true, .. }) if args.check => {
            ExitCode::from(encircle_monitor::EXIT_CONTRACT_BROKEN)
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// The replay, its verdict printed.
fn replay(args: &Args) -> Result<Verdict, ReplayError> {
    let tolerance = match args.tolerance {
        Some(b) if !(b >= 0.0 && b.is_finite()) => return Err(ReplayError::Tolerance(b)),
        Some(b) => Tolerance::Within(b),
        None => Tolerance::Exact,
    };
    let (recorded, scenario) = prepare(args)?;
    if scenario.timing.mode == Mode::Realtime {
        let divergence = refeed(args, &recorded, &scenario, tolerance)?;
        let broken = judge(args, &args.record)?;
        return Ok(Verdict { divergence, broken });
    }
    let (rerun, broken) = rerun(args, &scenario)?;
    if !rerun.clean {
        eprintln!("warning: the replayed run did not end cleanly (see above)");
    }
    for (run, t) in [
        ("the record", &recorded.trace),
        ("the replay", &rerun.trace),
    ] {
        if t.lost_states + t.lost_setpoints > 0 {
            eprintln!(
                "note: {run}'s recorder missed {} state samples and {} setpoints: what is \
                 missing from it is not compared",
                t.lost_states, t.lost_setpoints
            );
        }
    }
    let divergence = first_divergence(&recorded.trace, &rerun.trace, tolerance);
    let name = &recorded.run.run_id;
    match &divergence {
        None => println!(
            "replay of {name}: identical ({} ticks, {} setpoints; {}); replay wall time {:.3} s",
            recorded.trace.states.len(),
            recorded.trace.setpoints.len(),
            match tolerance {
                Tolerance::Exact => "bit for bit".to_string(),
                Tolerance::Within(b) => format!("within {b:?}"),
            },
            rerun.wall_s
        ),
        Some(d) => print_divergence(name, d, &recorded.trace, Some(&rerun.trace)),
    }
    Ok(Verdict { divergence, broken })
}

/// Judges the rules against `record` and prints their results; true if one broke.
fn judge(args: &Args, record: &std::path::Path) -> Result<bool, ReplayError> {
    let bad = |e: String| ReplayError::Rerun(e);
    let mut data = crate::report::read(record).map_err(|e| bad(e.to_string()))?;
    if let Some(path) = &args.expect {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("{origin}: {e}")))?;
        data.extra_rules = crate::report::extra_rules(&data, &origin, &text).map_err(bad)?;
    }
    let results = crate::report::expectations(&data);
    for line in crate::report::expect_lines(&results) {
        println!("{line}");
    }
    Ok(results.iter().any(|r| !r.violations.is_empty()))
}

/// The record, and the scenario to run again: the recorded one with `--set` on top, refused
/// if it cannot be re-run here, with a warning for what makes it differ by construction.
fn prepare(args: &Args) -> Result<(replay::Recorded, Scenario), ReplayError> {
    let path = &args.record;
    let recorded = replay::read(path)?;
    let mut scenario = replay::scenario(path, &recorded.run, &args.set)?;
    let unsupported = |why: String| ReplayError::Unsupported {
        path: path.clone(),
        why,
    };
    if let Some(why) = replay::unsupported(&scenario) {
        return Err(unsupported(why));
    }
    if let Some(hosts) = replay::on_one_host(&mut scenario) {
        eprintln!("note: the run spanned {hosts} hosts; the replay runs on this one");
    }
    if scenario.timing.mode == Mode::Realtime {
        if let Some(why) = replay::open_loop::refused(&scenario) {
            return Err(unsupported(format!(
                "a realtime record, fed open loop: {why}"
            )));
        }
    }
    if !recorded.complete {
        eprintln!(
            "warning: {}: the recorded run is incomplete (its plant's last sample is not in \
             the record)",
            path.display()
        );
    }
    for why in replay::wall_clock_dependencies(&scenario)
        .into_iter()
        .filter(|_| scenario.timing.mode == Mode::Lockstep)
    {
        eprintln!("warning: not reproducible bit for bit by construction: {why}");
    }
    Ok((recorded, scenario))
}

/// The re-run, into `--out` or a temporary record that is removed unless `--keep`, and whether
/// it broke a rule.
fn rerun(args: &Args, scenario: &Scenario) -> Result<(replay::Rerun, bool), ReplayError> {
    let run_id = (args.run_id.clone()).unwrap_or_else(default_run_id);
    let (record, scratch) = match &args.out {
        Some(out) => (out.clone(), None),
        None => {
            let dir = std::env::temp_dir().join(format!("encircle-replay-{run_id}"));
            (dir.join("replay.mcap"), Some(dir))
        }
    };
    let rerun = replay::rerun(scenario, &run_id, &record);
    let broken = match &rerun {
        Ok(_) => judge(args, &record),
        Err(_) => Ok(false),
    };
    match (&scratch, args.keep) {
        (Some(dir), false) => {
            let _ = std::fs::remove_dir_all(dir);
        }
        _ => eprintln!("replay record: {}", record.display()),
    }
    Ok((rerun?, broken?))
}

/// A realtime record: its states fed again to the controllers, open loop, in this process.
fn refeed(
    args: &Args,
    recorded: &replay::Recorded,
    scenario: &Scenario,
    tolerance: Tolerance,
) -> Result<Option<Divergence>, ReplayError> {
    if args.out.is_some() || args.keep {
        eprintln!("note: a realtime record is fed open loop in this process: no run, no record");
    }
    let t = &recorded.trace;
    if t.lost_setpoints > 0 {
        eprintln!(
            "warning: the record's recorder missed {} setpoints: a controller stepped on a \
             state the record does not show, so the setpoints after it may differ",
            t.lost_setpoints
        );
    }
    let (divergence, count) = replay::open_loop::first_refeed_divergence(scenario, t, tolerance)
        .map_err(|e| ReplayError::Scenario {
            path: args.record.clone(),
            message: e,
        })?;
    let name = &recorded.run.run_id;
    let skipped = match count.no_state {
        0 => String::new(),
        k => format!("; {k} setpoints without their state in the record not compared"),
    };
    match &divergence {
        None => println!(
            "replay of {name} (realtime, open loop): identical ({} setpoints computed again from \
             the recorded states{skipped})",
            count.compared
        ),
        Some(d) => {
            print_divergence(&format!("{name} (realtime, open loop)"), d, t, None);
            println!("  ({} setpoints compared{skipped})", count.compared);
        }
    }
    Ok(divergence)
}

fn default_run_id() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("replay-{secs}-{}", std::process::id())
}

/// The divergence, and what led to it in both runs (in the record only, for an open-loop
/// re-feed, whose inputs are the record's): the UAV's setpoint (its solver input, lead and lag,
/// command) and its state at the tick the setpoint was computed from.
fn print_divergence(name: &str, d: &Divergence, recorded: &Trace, replayed: Option<&Trace>) {
    let what = match (d.channel, d.seq) {
        (Channel::Setpoint, Some(seq)) => format!("setpoint (seq {seq})"),
        _ => d.channel.as_str().into(),
    };
    println!(
        "replay of {name}: DIVERGENT at tick {} (t = {:?} s), UAV {}, {what}, field {}",
        d.tick, d.t, d.uav, d.field
    );
    println!("  recorded: {}", d.recorded);
    println!("  replayed: {}", d.replayed);
    // A state is what the plant made of the setpoint it held since the tick before.
    let from = match d.channel {
        Channel::Setpoint => d.tick,
        Channel::State => d.tick.saturating_sub(1),
    };
    let runs = std::iter::once(("recorded", recorded)).chain(replayed.map(|r| ("replayed", r)));
    for (run, trace) in runs {
        match trace.setpoint_before(from, d.uav) {
            Some(sp) => println!(
                "  {run} setpoint of UAV {} at tick {} (seq {}, {}): input r, phi, gap lead, gap lag = {:?}, lead {:?}, lag {:?}, absent {:#x}, phi_di {:?}, cmd {:?}",
                d.uav, sp.tick, sp.seq, sp.kind, sp.input, sp.lead, sp.lag, sp.absent, sp.phi_di, sp.cmd
            ),
            None => println!("  {run}: no setpoint of UAV {} up to tick {from}", d.uav),
        }
        let tick = trace
            .setpoint_before(from, d.uav)
            .map_or(from, |sp| sp.tick);
        match trace.state(tick, d.uav) {
            Some(s) => println!(
                "  {run} state of UAV {} at tick {tick}: x {:?}, y {:?}, vx {:?}, vy {:?}, flags {:#x}",
                d.uav, s.x, s.y, s.vx, s.vy, s.flags
            ),
            None => println!("  {run}: no state of UAV {} at tick {tick}", d.uav),
        }
    }
}
