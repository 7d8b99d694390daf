//! `encircle`: the one user-facing binary. Each subcommand's command line is a file of its own
//! (under `cli/`); this file only parses the command line and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod campaign;
mod cli;
mod conform;
mod launch;
mod replay;
mod report;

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
    Run(cli::run::Args),
    /// Simulate the vehicles and publish their states (started by `run`, or on its own on a bench).
    Plant(cli::plant::Args),
    /// Control one UAV.
    Agent(cli::agent::Args),
    /// Subscribe to a run and write its record.
    Monitor(cli::monitor::Args),
    /// Report a recorded run: control metrics, timing tables, plots, CSV.
    Report(cli::report::Args),
    /// Run a recorded lockstep run again (or feed a realtime record's states to the controllers
    /// again) and compare with the record, bit for bit: prints "identical" or the first
    /// divergence (exit 0 identical, 1 divergent, 2 error).
    Replay(cli::replay::Args),
    /// Run a fault campaign: a base scenario with random fault draws over K seeds, in lockstep on
    /// --jobs processes; a table per fault kind, JSON, CSV, plots, and a shrunk reproducer for
    /// every failed run (exit 0 all passed, 4 some failed, 2 bad input).
    Campaign(cli::campaign::Args),
    /// List the built-in and shipped scenarios.
    Scenarios(cli::scenarios::Args),
    /// Send a fault into a running swarm: a crash, stall, drop, delay, sensor fault or gust.
    Inject(cli::inject::Args),
    /// Start the tactic of a running swarm (`timing.start = "on_command"`, or after a stop).
    Start(cli::tactic::Args),
    /// Stop the tactic of a running swarm: every UAV hovers where it is, until a start.
    Stop(cli::tactic::Args),
    /// Print the transport contract of this build: payload layouts, constants, services (text,
    /// JSON, Markdown or a C header), or check a running run's services against it.
    Contract(cli::contract::Args),
    /// Test a bench against the protocol: its plant flies fixed lockstep cases to records
    /// compared with ours bit for bit (`conform plant -- CMD …`), or its agent is held to the
    /// answer rules and deadlines (`conform agent --uav I -- CMD …`); exit 0 when all pass.
    Conform(cli::conform::Args),
    /// An FMU as the importer reads it (`info`), or one instance stepped on its own
    /// (`simulate`), for a check against another FMI tool.
    Fmu(cli::fmu::Args),
    /// Remove the shared-memory files and run directories of runs whose every process died.
    Clean(cli::clean::Args),
    /// Make a run's CA and one certificate per host of its `[deploy]`, for a link over TLS.
    Certs(cli::certs::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let _logs = encircle_tools::init_logging();
    match cli.command {
        Command::Run(a) => cli::run::main(a),
        Command::Plant(a) => cli::plant::main(a),
        Command::Agent(a) => cli::agent::main(a),
        Command::Monitor(a) => cli::monitor::main(a),
        Command::Report(a) => cli::report::main(a),
        Command::Replay(a) => cli::replay::main(a),
        Command::Campaign(a) => cli::campaign::main(a),
        Command::Scenarios(a) => cli::scenarios::main(a),
        Command::Inject(a) => cli::inject::main(a),
        Command::Start(a) => cli::tactic::main(a, cli::tactic::Command::Start),
        Command::Stop(a) => cli::tactic::main(a, cli::tactic::Command::Stop),
        Command::Clean(a) => cli::clean::main(a),
        Command::Fmu(a) => cli::fmu::main(a),
        Command::Contract(a) => cli::contract::main(a),
        Command::Conform(a) => cli::conform::main(a),
        Command::Certs(a) => cli::certs::main(a),
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap checks a command line's consistency (unique argument and group names, among
    /// others) only in debug builds, when it is first parsed: this checks it in every build.
    #[test]
    fn the_command_line_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
