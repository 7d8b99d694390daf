//! `encircle`: the one user-facing binary. Each subcommand lives in its own module; this file only
//! parses the command line and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod agent;
mod bench;
mod bench_delivery;
mod bench_link;
mod bench_scaling;
mod common;
mod inject;
mod metrics;
mod monitor;
mod plant;
mod plots;
mod record;
mod report;
mod run;
mod scenarios;

#[derive(Parser)]
#[command(
    name = "encircle",
    version,
    about = "Multi-UAV dynamic encirclement with MPC over iceoryx2 shared memory"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario: the plant, one agent per UAV and the recorder, as child processes.
    Run(run::Args),
    /// Simulate the vehicles and publish their states (started by `run`, or on its own on a bench).
    Plant(plant::Args),
    /// Control one UAV.
    Agent(agent::Args),
    /// Subscribe to a run and write its record.
    Monitor(monitor::Args),
    /// Report a recorded run: control metrics, timing tables, plots, CSV.
    Report(report::Args),
    /// List the built-in and shipped scenarios.
    Scenarios(scenarios::Args),
    /// Benchmarks that print ratios against a baseline measured in the same run.
    Bench(bench::Args),
    /// Send a fault into a running swarm: a crash, stall, drop, delay, sensor fault or gust.
    Inject(inject::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Logs go through a non-blocking writer: a full stderr pipe never stalls a loop.
    let _logs = common::init_logging();
    match cli.command {
        Command::Run(a) => run::main(a),
        Command::Plant(a) => plant::main(a),
        Command::Agent(a) => agent::main(a),
        Command::Monitor(a) => monitor::main(a),
        Command::Report(a) => report::main(a),
        Command::Scenarios(a) => scenarios::main(a),
        Command::Bench(a) => bench::main(a),
        Command::Inject(a) => inject::main(a),
    }
}
