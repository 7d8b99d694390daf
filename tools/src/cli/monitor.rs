//! `encircle monitor --domain RUN-ID`: joins a run and proves its timing contract
//! (docs/ARCHITECTURE.md §3), live, and writes its record (§6) when asked.

use std::process::ExitCode;

use encircle_runtime::paths::RunDir;
use encircle_runtime::scenario::Scenario;

use encircle_tools::join::{bad_input, RunArgs};
use encircle_tools::load_scenario;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub monitor: encircle_monitor::Options,
}

pub fn main(args: Args) -> ExitCode {
    let scenario = match attach_scenario(&args.run) {
        Ok(s) => s,
        Err(e) => return bad_input(e),
    };
    match args.run.domain(&scenario) {
        Ok(domain) => encircle_monitor::main(&args.monitor, &scenario, &domain),
        Err(e) => bad_input(e),
    }
}

/// The scenario of a run to attach to: `--scenario`, else the one its launcher left in the
/// run's directory, else the built-in default, saying so (a run of another scenario has other
/// services, and opening them then fails with what differs).
fn attach_scenario(args: &RunArgs) -> Result<Scenario, String> {
    if args.scenario.is_some() {
        return args.load().map_err(|e| e.to_string());
    }
    let left = RunDir::new(&args.domain).scenario();
    let path = left.exists().then_some(left.clone());
    if path.is_none() {
        eprintln!(
            "encircle monitor: run {} left no scenario on this host (no {}): using the built-in \
             one; give --scenario FILE if the run was started with another",
            args.domain,
            left.display()
        );
    }
    load_scenario(path.as_ref(), &args.set).map_err(|e| e.to_string())
}
