//! The spawner: the only code that starts processes.

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use super::plan::{ChildPlan, Program};

/// Starts the children of a plan from the executables next to this one.
pub struct Spawner {
    encircle: PathBuf,
    tunnel: PathBuf,
}

impl Spawner {
    /// Finds the executables; `link` if this side runs a tunnel (which must then exist).
    pub fn new(link: bool) -> Result<Self, String> {
        let encircle =
            std::env::current_exe().map_err(|e| format!("cannot find the encircle binary: {e}"))?;
        let tunnel = encircle.with_file_name("encircle-tunnel");
        if link && !tunnel.exists() {
            return Err(format!(
                "a run over a link needs {} (cargo build --release --workspace builds it)",
                tunnel.display()
            ));
        }
        Ok(Self { encircle, tunnel })
    }

    /// `encircle-tunnel`, next to this executable.
    pub fn tunnel(&self) -> &std::path::Path {
        &self.tunnel
    }

    /// Starts `child` (`resumed`: as a restart). Its stdin is closed, and it dies with the
    /// launcher.
    pub fn spawn(&self, child: &ChildPlan, resumed: bool) -> Result<Child, String> {
        let argv = child.argv(resumed);
        let mut cmd = match &child.program {
            Program::Encircle => {
                let mut c = Command::new(&self.encircle);
                c.arg0("encircle");
                c
            }
            Program::Tunnel => Command::new(&self.tunnel),
            Program::EncircleIn(netns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", netns]).arg(&self.encircle);
                c
            }
        };
        cmd.args(argv).stdin(Stdio::null());
        // It dies with the launcher, so that no orphan outlives a killed run.
        encircle_runtime::child::die_with_parent(&mut cmd);
        cmd.spawn()
            .map_err(|e| format!("cannot start {}: {e}", child.role))
    }
}

/// Sends SIGTERM to a child of ours.
pub fn terminate(child: &Child) {
    // SAFETY: kill(2) takes no pointers; the pid is our own child's, which we have not yet
    // reaped (its status is unknown to us), so it names that child and no other process.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
}
