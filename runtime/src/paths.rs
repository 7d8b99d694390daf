//! The files of a run on its host, in one place: every process that writes or reads one names it
//! through [`RunDir`], so that the names are one protocol.
//!
//! A run's directory is iceoryx2's root directory of its domain (`/tmp/iox2e/<key>/`, where the
//! key is the run id, or `<run id>.far` for the far side of a link). It is short because iceoryx2
//! puts Unix sockets under it, whose paths hold at most 107 bytes; the launcher removes it with
//! the domain's other files when the run ends.

use std::path::{Path, PathBuf};

/// The directory that holds every run's directory.
pub const RUNS_ROOT: &str = "/tmp/iox2e";

/// The directory of one run's domain on this host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The directory of the domain `key` (a run id, or the far side's key).
    pub fn new(key: &str) -> Self {
        Self {
            root: Path::new(RUNS_ROOT).join(key),
        }
    }

    /// The directory that holds every run's directory.
    pub fn all_runs() -> &'static Path {
        Path::new(RUNS_ROOT)
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The directory as iceoryx2's root path: with a trailing `/`.
    pub fn iceoryx2_root(&self) -> String {
        format!("{}/", self.root.display())
    }

    /// Whether the run exists on this host (its launcher or a process of it made the directory).
    pub fn exists(&self) -> bool {
        self.root.is_dir()
    }

    /// The resolved scenario the launcher leaves for processes that attach later (`encircle
    /// monitor`, `encircle inject`).
    pub fn scenario(&self) -> PathBuf {
        self.root.join("scenario.toml")
    }

    /// The plant's epoch (CLOCK_MONOTONIC ns of tick 0, as decimal text): a restarted plant
    /// resumes its clock from it, and the tunnel maps the timeline's sim times onto it.
    pub fn plant_epoch(&self) -> PathBuf {
        self.root.join("plant.epoch")
    }

    /// Reads the plant's epoch, once a realtime plant has written it.
    pub fn read_plant_epoch(&self) -> Option<u64> {
        std::fs::read_to_string(self.plant_epoch())
            .ok()?
            .trim()
            .parse()
            .ok()
    }

    /// How many state subscribers the plant waits for before its first tick (decimal text),
    /// written by the launcher for an external plant (docs/PROTOCOL.md).
    pub fn expected_subscribers(&self) -> PathBuf {
        self.root.join("expect_subscribers")
    }

    /// A file of the run's own that the contract does not name (a bench's socket, say).
    pub fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_runs_files_are_under_its_domain_root() {
        let d = RunDir::new("r1");
        assert_eq!(d.root(), Path::new("/tmp/iox2e/r1"));
        assert_eq!(d.iceoryx2_root(), "/tmp/iox2e/r1/");
        assert_eq!(d.scenario(), Path::new("/tmp/iox2e/r1/scenario.toml"));
        assert_eq!(d.plant_epoch(), Path::new("/tmp/iox2e/r1/plant.epoch"));
        assert_eq!(RunDir::new("r1.far").root(), Path::new("/tmp/iox2e/r1.far"));
        assert_eq!(d.root().parent(), Some(RunDir::all_runs()));
    }
}
