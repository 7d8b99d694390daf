//! What the `encircle` subcommands and the benchmarks (`encircle-bench`) share: the logging
//! set-up, loading a scenario with its `--set` overrides, and finding a shipped scenario.

pub mod join;

use std::path::{Path, PathBuf};

use encircle_runtime::scenario::{Scenario, ScenarioError, ScenarioSource};
use tracing_subscriber::EnvFilter;

/// `RUST_LOG`-style filtering (default `info`), to stderr, through a non-blocking writer whose
/// worker thread does the I/O, so that a full stderr pipe never stalls a loop. Keep the guard
/// until the end of `main`: dropping it flushes.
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

/// Loads a scenario file (or the built-in default) and applies `--set` overrides, in order.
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

/// Where the shipped scenarios may be, in order: `./scenarios`, then the folder of the source
/// tree the binary was built from.
fn shipped_dirs() -> [PathBuf; 2] {
    [
        PathBuf::from("scenarios"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios"),
    ]
}

/// The first folder of shipped scenarios that exists.
pub fn shipped_dir() -> Option<PathBuf> {
    shipped_dirs().into_iter().find(|d| d.is_dir())
}

/// A scenario shipped in `scenarios/`: from the working directory, or from the source tree the
/// binary was built from.
pub fn shipped_scenario(name: &str) -> Option<PathBuf> {
    shipped_dirs()
        .into_iter()
        .map(|d| d.join(name))
        .find(|p| p.exists())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_shipped_scenario_and_refuses_a_missing_one() {
        let p = shipped_scenario("paper-nmpc.toml").expect("scenarios/paper-nmpc.toml");
        assert!(p.ends_with("scenarios/paper-nmpc.toml"));
        assert!(shipped_scenario("no-such-scenario.toml").is_none());
        assert!(shipped_dir().is_some_and(|d| d.join("paper-lmpc.toml").exists()));
    }

    #[test]
    fn loads_the_built_in_case_with_overrides() {
        let s = load_scenario(None, &["swarm.gamma=0.3".into()]).unwrap();
        assert_eq!(s.swarm.gamma, 0.3);
        let e = load_scenario(None, &["swarm.no_such_key=1".into()]).unwrap_err();
        assert!(e.to_string().contains("no_such_key"), "{e}");
    }
}
