//! `encircle monitor`: proves the timing contract (docs/ARCHITECTURE.md §3) and writes the run's
//! record (§6).
//!
//! A separate process: it subscribes to the state and to every setpoint service and waits on them
//! in a WaitSet with a deadline attached to the state, so a stalled plant is noticed before its
//! late sample arrives. Reading shared memory costs the plant and the agents nothing, and its file
//! and terminal I/O are never inside their deadlines. It can attach to a run already going
//! (`--domain RUN-ID`), and detaching disturbs nothing.
//!
//! The accounting is a pure [`Book`] (no IPC, no clock: every input comes with its time); a thin
//! loop owns the subscribers, the live view and the record writer, and feeds it.

use std::io::IsTerminal;
use std::process::ExitCode;

use encircle_record::{RecordError, Summary};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::service::{Domain, TransportError};

mod args;
mod book;
pub mod deadlines;
mod faults;
mod hosts;
mod live;
mod misses;
mod reactions;
mod view;
mod watch;

pub use args::{ContractArgs, LiveArgs, Options};
pub use book::{Answer, Book};
pub use reactions::Reactions;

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

/// Monitors the run of `scenario` in `domain` as `args` say, to its end; the exit status says
/// whether the record is complete and, under `--check`, whether the contract held.
pub fn main(args: &Options, scenario: &Scenario, domain: &Domain) -> ExitCode {
    let view = if args.quiet {
        view::View::None
    } else if args.plain || !std::io::stdout().is_terminal() {
        view::View::Plain
    } else {
        view::View::Live { lines: 0 }
    };
    let progress = args
        .progress
        .then(|| view::Progress::new(scenario.total_ticks(), scenario.tick_s()));
    let mut book = Book::new(scenario, domain.run_id(), args.contract.contract());
    book.plant_declaration(domain.run_dir().plant_faults());
    let watch = args
        .live
        .foxglove
        .and_then(|addr| start_watch(addr, scenario, domain));
    match live::run(
        scenario,
        domain,
        args.record.as_deref(),
        book,
        view,
        progress,
        watch,
    ) {
        Ok(summary) => exit_status(args, &summary),
        Err(e) => {
            eprintln!("error: monitor: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The live view at `addr`, or `None` (said once, on stderr) if it cannot start: the monitor
/// proves the run's deadlines and writes its record, which matter more than watching it.
fn start_watch(
    addr: std::net::SocketAddr,
    scenario: &Scenario,
    domain: &Domain,
) -> Option<watch::Watch> {
    match watch::Watch::start(addr, domain.run_id(), scenario) {
        Ok(w) => {
            eprintln!(
                "encircle monitor: live in Foxglove at ws://{}:{} (open it in Foxglove: Open connection, Foxglove WebSocket)",
                addr.ip(),
                w.port()
            );
            Some(w)
        }
        Err(e) => {
            eprintln!("warning: monitor: {e}; going on without the live view");
            None
        }
    }
}

/// Writes `--json`, and says how the run went: the contract broken under `--check`, or a
/// record that ended early.
fn exit_status(args: &Options, summary: &Summary) -> ExitCode {
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(summary).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: monitor: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    for w in &summary.warnings {
        eprintln!("warning: monitor: {w}");
    }
    if args.contract.check && !summary.violations.is_empty() {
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
