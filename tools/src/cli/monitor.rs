//! `encircle monitor --domain RUN-ID`: joins a run and proves its timing contract
//! (docs/ARCHITECTURE.md §3), live, and writes its record (§6) when asked.

use std::process::ExitCode;

use encircle_tools::join::{bad_input, RunArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub monitor: encircle_monitor::Options,
}

pub fn main(args: Args) -> ExitCode {
    // A monitor started with the run's scenario may attach before the run exists; without one
    // it reads the scenario the run's launcher left, or says that there is none.
    let scenario = match &args.run.scenario {
        Some(_) => args.run.load().map_err(bad_input),
        None => args.run.existing_run(": nothing recorded"),
    };
    let scenario = match scenario {
        Ok(s) => s,
        Err(code) => return code,
    };
    match args.run.domain(&scenario) {
        Ok(domain) => encircle_monitor::main(&args.monitor, &scenario, &domain),
        Err(e) => bad_input(e),
    }
}
