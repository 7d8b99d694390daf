//! What every subcommand shares: logging, and loading the scenario a child process is given.

use std::path::PathBuf;

use encircle_runtime::scenario::{Scenario, ScenarioError, ScenarioSource};
use encircle_runtime::service::{Domain, TransportError};
use tracing_subscriber::EnvFilter;

/// `RUST_LOG`-style filtering (default `info`), to stderr, through a non-blocking writer whose
/// worker thread does the I/O. Keep the guard until the end of `main`: dropping it flushes.
pub fn init_logging() -> tracing_appender::non_blocking::WorkerGuard {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let (writer, guard) = tracing_appender::non_blocking(std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
    guard
}

/// The arguments of a process that joins a run: its domain and its scenario.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// The run id whose domain to join (printed by `encircle run`).
    #[arg(long)]
    pub domain: String,
    /// The resolved scenario file of the run (default: the built-in paper case).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Join the far side's domain of a run over a link (`[deploy]`), not the near side's.
    #[arg(long)]
    pub far: bool,
}

impl RunArgs {
    pub fn load(&self) -> Result<Scenario, ScenarioError> {
        load_scenario(self.scenario.as_ref(), &self.set)
    }

    /// The scenario and the domain of the run, or the exit status of bad input (its message
    /// printed).
    pub fn open(&self) -> Result<(Scenario, Domain), std::process::ExitCode> {
        let scenario = self.load().map_err(bad_input)?;
        let domain = self.domain(&scenario).map_err(bad_input)?;
        Ok((scenario, domain))
    }

    pub fn domain(&self, scenario: &Scenario) -> Result<Domain, TransportError> {
        side_domain(&self.domain, scenario, self.far)
    }
}

/// The domain of run `run_id` on its near side, or on its far side (`far`) of a `[deploy]` link.
pub fn side_domain(run_id: &str, scenario: &Scenario, far: bool) -> Result<Domain, TransportError> {
    let d = Domain::new(
        run_id,
        scenario.swarm.n,
        scenario.timing.mode == encircle_runtime::scenario::Mode::Lockstep,
    )?;
    if scenario.deploy.is_split() {
        d.bridged(far)
    } else if far {
        Err(TransportError::InvalidRunId(format!(
            "{run_id}: --far joins the far side of a link, and this scenario has none \
             (deploy.far_agents is empty)"
        )))
    } else {
        Ok(d)
    }
}

/// Loads a scenario file (or the built-in default) and applies `--set` overrides.
pub fn load_scenario(path: Option<&PathBuf>, sets: &[String]) -> Result<Scenario, ScenarioError> {
    let mut source = match path {
        Some(p) => ScenarioSource::from_file(p)?,
        None => ScenarioSource::builtin(),
    };
    for s in sets {
        source.set(s)?;
    }
    source.load()
}

/// Prints bad input and gives its exit status, 2: nothing was started.
pub fn bad_input(e: impl std::fmt::Display) -> std::process::ExitCode {
    eprintln!("error: {e}");
    std::process::ExitCode::from(2)
}

/// A scenario shipped in `scenarios/`: from the working directory, or from the source tree the
/// binary was built from.
pub fn shipped_scenario(name: &str) -> Option<PathBuf> {
    [
        PathBuf::from("scenarios").join(name),
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios")).join(name),
    ]
    .into_iter()
    .find(|p| p.exists())
}
