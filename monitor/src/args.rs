//! The monitor's options, and the timing contract's flags, declared once for `monitor` and for
//! `run`, which forwards them to the monitor it starts.

use std::net::SocketAddr;
use std::path::PathBuf;

use encircle_runtime::timing::Contract;

/// The timing contract a run is checked against.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct ContractArgs {
    /// Fail (exit status 4) unless the timing contract held, and print the offending agents
    /// and times.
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
}

impl ContractArgs {
    /// The flags for a child's command line: none without `--check` (the child's defaults then
    /// hold), else `--check` and every limit.
    pub fn argv(&self) -> Vec<String> {
        if !self.check {
            return Vec::new();
        }
        vec![
            "--check".into(),
            "--max-misses".into(),
            self.max_misses.to_string(),
            "--max-inner-miss-rate".into(),
            self.max_inner_miss_rate.to_string(),
            "--max-plant-overrun-rate".into(),
            self.max_plant_overrun_rate.to_string(),
        ]
    }

    /// The limits.
    pub fn contract(&self) -> Contract {
        Contract {
            max_mpc_misses: self.max_misses,
            max_inner_miss_rate: self.max_inner_miss_rate,
            max_plant_overrun_rate: self.max_plant_overrun_rate,
        }
    }
}

/// The live view, declared once for `monitor` and for `run`, which forwards it.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct LiveArgs {
    /// Serve the run live to Foxglove (its WebSocket protocol, plain ws://, no TLS) at ADDR
    /// (`--foxglove=ADDR`; `--foxglove` alone is 127.0.0.1:8765): the record's channels and a
    /// 3D scene of the swarm. If ADDR cannot be bound, the monitor says so and goes on without
    /// it. The `=` is required so that `run --foxglove scenario.toml` reads the scenario as
    /// the scenario, not as an address.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true, default_missing_value = crate::watch::DEFAULT_ADDR)]
    pub foxglove: Option<SocketAddr>,
}

impl LiveArgs {
    /// The flags for a child's command line.
    pub fn argv(&self) -> Vec<String> {
        match self.foxglove {
            Some(a) => vec![format!("--foxglove={a}")],
            None => Vec::new(),
        }
    }
}

/// What `encircle monitor` does with a run it has joined (the run itself is named by the
/// command line's shared run options).
#[derive(clap::Args, Debug)]
pub struct Options {
    /// Write the MCAP record here (a monitor attached to a bench usually records nothing).
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub contract: ContractArgs,
    #[command(flatten)]
    pub live: LiveArgs,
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        contract: ContractArgs,
        #[command(flatten)]
        live: LiveArgs,
    }

    #[test]
    fn the_live_view_is_off_by_default_and_its_address_defaults_and_survives_forwarding() {
        assert_eq!(Cli::parse_from(["x"]).live.foxglove, None);
        assert!(Cli::parse_from(["x"]).live.argv().is_empty());
        let default = Cli::parse_from(["x", "--foxglove"]).live;
        assert_eq!(default.foxglove, Some("127.0.0.1:8765".parse().unwrap()));
        let given = Cli::parse_from(["x", "--foxglove=0.0.0.0:9000"]).live;
        let argv = given.argv();
        assert_eq!(argv, ["--foxglove=0.0.0.0:9000"]);
        let back = Cli::parse_from(std::iter::once("x".to_string()).chain(argv)).live;
        assert_eq!(back, given);
        let bad = Cli::try_parse_from(["x", "--foxglove=localhost"]);
        let Err(e) = bad else {
            panic!("a host name is not an address")
        };
        assert!(e.to_string().contains("--foxglove"), "{e}");
    }

    #[test]
    fn contract_flags_survive_the_round_trip_through_a_childs_argv() {
        let given = [
            "x",
            "--check",
            "--max-misses",
            "3",
            "--max-inner-miss-rate",
            "0.25",
        ];
        let c = Cli::parse_from(given).contract;
        assert_eq!(c.max_plant_overrun_rate, 0.01);
        let argv = c.argv();
        let back = Cli::parse_from(std::iter::once("x".to_string()).chain(argv)).contract;
        assert_eq!(back, c);
        assert_eq!(back.contract().max_mpc_misses, 3);
        // Without --check nothing is forwarded, so the child keeps its defaults.
        let c = Cli::parse_from(["x", "--max-misses", "3"]).contract;
        assert!(c.argv().is_empty());
    }
}
