//! `encircle-bench`: the benchmarks, apart from the `encircle` binary users run. Each prints its
//! figures against a baseline measured in the same run; speed is measured here, never asserted
//! in tests. The benchmarks that start whole runs start the `encircle` binary next to this one.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod ab;
mod campaign;
mod delivery;
mod encircle;
mod ffi;
mod fmu;
mod foxglove;
mod hil;
mod hostile;
mod link;
mod monitor;
mod record;
mod reform;
mod scaling;
mod soak;
mod solve;

#[derive(Parser)]
#[command(
    name = "encircle-bench",
    version,
    about = "Benchmarks that print ratios against a baseline measured in the same run"
)]
struct Cli {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand, Debug)]
enum What {
    /// LMPC solve time: the solver built once and updated in place, against a fresh solver per
    /// release, on the same QPs of the paper case flown in closed loop (no IPC).
    Lmpc {
        /// Scenario file (default: the built-in paper case).
        scenario: Option<PathBuf>,
        /// Simulated seconds to fly.
        #[arg(long, default_value_t = 240.0)]
        seconds: f64,
    },
    /// NMPC solve time on the paper's NMPC case flown in closed loop (no IPC): the real-time
    /// iteration flies, and a full SQP under its budget solves the same releases alongside.
    Nmpc {
        /// Scenario file (default: scenarios/paper-nmpc.toml).
        scenario: Option<PathBuf>,
        /// Simulated seconds to fly.
        #[arg(long, default_value_t = 240.0)]
        seconds: f64,
    },
    /// What the monitor costs the loops: realtime runs of the paper case with and without a
    /// monitor, alternated in one benchmark run, compared by the response time the plant itself
    /// measures (state publish → setpoint publish).
    Monitor {
        /// Realtime seconds per run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Pairs of runs (with, without); with --foxglove, triples.
        #[arg(long, default_value_t = 2)]
        rounds: usize,
        /// Instead: what the live view in Foxglove costs. Runs with a monitor and no live view,
        /// with `--foxglove` and no client, and with a client subscribed to every channel,
        /// compared by response time and by the monitor's CPU time.
        #[arg(long)]
        foxglove: bool,
    },
    /// State delivery to P reader processes at 100 Hz: iceoryx2 zero-copy against a Unix-socket
    /// baseline, and the readers' wake-up strategies (WaitSet, sleep + yield-poll), in one run.
    Delivery(delivery::Args),
    /// CPU time per control period of whole realtime runs as N grows, the fitted slope, and the
    /// largest N that met every MPC deadline.
    Scaling(scaling::Args),
    /// What the Zenoh link costs: round trips of agents across it against one beside the plant,
    /// in the same realtime runs.
    Link(link::Args),
    /// A bench's plant against ours: realtime paper-case runs with our plant and with the
    /// reference Python plant, or a plant program such as the C example (`--plant-exe`), under
    /// `--external-plant`, alternated; plant lateness and the agents' response times, p50/p99,
    /// medians and the ratio.
    Hil(hil::Args),
    /// libencircle's plant side: ns per tick of the plant's rules over the built-in model and
    /// over a model behind the C ABI, at N = 3, 100, 1000 (no IPC); medians and the ratio.
    Ffi(ffi::Args),
    /// The FMU plant: ns per tick of the plant's rules over the built-in Qball-X4s and over one
    /// FMU co-simulation instance per UAV, at N = 3, 100, 1000 (no IPC); medians and the ratio.
    Fmu(fmu::Args),
    /// This build against another build's `encircle` binary (`--baseline`): paper-case runs of
    /// the two alternated in one benchmark run; response times (inner, MPC, the plant's own) and
    /// wall time, medians and the ratio.
    Ab(ab::Args),
    /// Campaign throughput: simulated seconds per wall second of `encircle campaign` (default:
    /// scenarios/campaign-mixed.toml) on each job count, medians side by side and the ratio.
    Campaign(campaign::Args),
    /// What the recorder costs: N UAVs' states and setpoints fed to the record writer at 100 Hz
    /// (no IPC); CPU per simulated second and record bytes per UAV per simulated second.
    Record(record::Args),
    /// Re-forming after an agent crash at N = 3, 4, 6, 10 against the shortest re-spacing the
    /// bounds allow, and against another build's `encircle` (`--baseline`).
    Reform(reform::Args),
    /// Crash hygiene: K cycles of start a run, SIGKILL a random process of it, start the next;
    /// the files left after the last clean-up, unreadable records, clean-up times.
    Soak(soak::Args),
    /// Test-only: a hostile peer on a run's services (tests/tests/hostile.rs).
    #[command(hide = true)]
    Hostile(hostile::Args),
    /// One reader process of `delivery` (started by it).
    #[command(hide = true)]
    DeliveryReader(delivery::ReaderArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let _logs = encircle_tools::init_logging();
    match cli.what {
        What::Lmpc { scenario, seconds } => solve::lmpc(scenario, seconds),
        What::Nmpc { scenario, seconds } => solve::nmpc(scenario, seconds),
        What::Monitor {
            seconds,
            rounds,
            foxglove: true,
        } => foxglove::main(seconds, rounds),
        What::Monitor {
            seconds, rounds, ..
        } => monitor::main(seconds, rounds),
        What::Delivery(a) => delivery::main(a),
        What::Scaling(a) => scaling::main(a),
        What::Link(a) => link::main(a),
        What::Soak(a) => soak::main(a),
        What::Record(a) => record::main(a),
        What::Hil(a) => hil::main(a),
        What::Ffi(a) => ffi::main(a),
        What::Fmu(a) => fmu::main(a),
        What::Ab(a) => ab::main(a),
        What::Campaign(a) => campaign::main(a),
        What::Reform(a) => reform::main(a),
        What::DeliveryReader(a) => delivery::reader_main(a),
        What::Hostile(a) => hostile::main(a),
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap checks a command line's consistency only in debug builds, when it is first parsed:
    /// this checks it in every build.
    #[test]
    fn the_command_line_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
