//! Joining a run: the options of a process that joins one (declared once, flattened into each
//! subcommand's and benchmark's arguments), its domain, and the exit status of bad input.

use std::path::PathBuf;

use encircle_runtime::scenario::{Scenario, ScenarioError};
use encircle_runtime::service::{Domain, TransportError};

use crate::load_scenario;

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
    /// Join the domain of this host of a run over hosts (`[deploy]`), not the plant's.
    #[arg(long)]
    pub host: Option<String>,
    /// Join the two-side form's far host (`--host far`).
    #[arg(long, conflicts_with = "host")]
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
        side_domain(&self.domain, scenario, self.host_name())
    }

    /// The host named by `--host`, or by `--far`.
    pub fn host_name(&self) -> Option<&str> {
        match (&self.host, self.far) {
            (Some(h), _) => Some(h),
            (None, true) => Some(encircle_runtime::deploy::FAR),
            (None, false) => None,
        }
    }

    /// The scenario of a run that is already on this host: `--scenario`, else the one its
    /// launcher left in the run directory. A malformed run id is bad input (exit status 2); a
    /// run with no directory here, or none of its scenario, is an error (exit status 1), said
    /// with `what_then` (what the caller did not do). (The built-in scenario is never guessed:
    /// a run of another one has other services, and opening them would fail obscurely.)
    pub fn existing_run(&self, what_then: &str) -> Result<Scenario, std::process::ExitCode> {
        let id = &self.domain;
        Domain::new(id, 1, false).map_err(bad_input)?;
        let dir = encircle_runtime::paths::RunDir::new(id);
        if !dir.exists() {
            eprintln!(
                "error: no run {id} on this host (no {}){what_then}",
                dir.iceoryx2_root()
            );
            return Err(std::process::ExitCode::FAILURE);
        }
        let left = dir.scenario();
        let path = self
            .scenario
            .clone()
            .or(left.exists().then_some(left.clone()));
        if path.is_none() {
            eprintln!(
                "error: run {id} left no scenario on this host (no {}){what_then}: give the \
                 scenario it was started with, --scenario FILE",
                left.display()
            );
            return Err(std::process::ExitCode::FAILURE);
        }
        load_scenario(path.as_ref(), &self.set).map_err(bad_input)
    }
}

/// The domain of run `run_id` on the plant's host, or on host `host` of a `[deploy]` (the
/// plant's host named is the plant's domain).
pub fn side_domain(
    run_id: &str,
    scenario: &Scenario,
    host: Option<&str>,
) -> Result<Domain, TransportError> {
    Domain::of_scenario(run_id, scenario, host)
}

/// Prints bad input and gives its exit status, 2: nothing was started.
pub fn bad_input(e: impl std::fmt::Display) -> std::process::ExitCode {
    eprintln!("error: {e}");
    std::process::ExitCode::from(2)
}
