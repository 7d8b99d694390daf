//! Children that die with the process that started them.
//!
//! A run's launcher and the benchmarks start the processes of a run as children; none of them
//! may outlive its parent, or it would fly on (and keep its shared memory) after a Ctrl-C, an
//! error or a SIGKILL of the parent. [`die_with_parent`] arranges that for one command, on
//! every path, including the one where the parent dies between the fork and the prctl.

use std::os::unix::process::CommandExt;
use std::process::Command;

/// Makes the child that `cmd` starts die (SIGKILL) when the process that called this dies, and
/// end at once if that process is already gone when the child starts.
///
/// PR_SET_PDEATHSIG alone leaves a gap: a parent that dies after the fork but before the
/// child's prctl takes effect sends no signal, and the child, re-parented, would run as an
/// orphan. The child therefore compares getppid() with the parent's pid after the prctl: if
/// they differ, the parent died in the gap and the child exits before exec.
pub fn die_with_parent(cmd: &mut Command) {
    let parent = std::process::id();
    // SAFETY: the closure runs in the child between fork and exec and calls only prctl(2),
    // getppid(2) and _exit(2), which are async-signal-safe; it reads `parent`, a u32 copied into
    // the closure before the fork, and touches no other memory of the parent. `_exit` ends the
    // child without running the parent's atexit handlers or flushing its buffers.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if libc::getppid() as u32 != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_of_a_live_parent_runs() {
        let mut cmd = Command::new("true");
        die_with_parent(&mut cmd);
        let status = cmd.status().expect("spawn true");
        assert!(status.success(), "{status:?}");
    }

    /// Set for the re-executed test binary that plays the parent in
    /// [`a_child_dies_with_its_parent`].
    const PARENT_ROLE: &str = "ENCIRCLE_TEST_DIE_WITH_PARENT";

    /// The parent's part: start a sleeper with [`die_with_parent`], say its pid, and wait to be
    /// killed. It does nothing unless started by the test below.
    #[test]
    fn parent_role() {
        if std::env::var_os(PARENT_ROLE).is_none() {
            return;
        }
        let mut cmd = Command::new("sleep");
        cmd.arg("60");
        die_with_parent(&mut cmd);
        let child = cmd.spawn().expect("spawn sleep");
        println!("sleeper {}", child.id());
        std::thread::sleep(std::time::Duration::from_secs(60));
    }

    /// Whether `pid` is gone or a zombie (dead, not yet reaped by whoever adopted it).
    fn ended(pid: u32) -> bool {
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Err(_) => true,
            Ok(stat) => stat
                .rsplit(')')
                .next()
                .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        }
    }

    #[test]
    fn a_child_dies_with_its_parent() {
        use std::io::BufRead;
        let mut parent = Command::new(std::env::current_exe().expect("test binary"))
            .args([
                "--exact",
                "child::tests::parent_role",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(PARENT_ROLE, "1")
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("spawn the parent");
        let out = parent.stdout.take().expect("stdout");
        // libtest prints the test's name first, on the same line.
        let pid: u32 = std::io::BufReader::new(out)
            .lines()
            .map_while(Result::ok)
            .find_map(|l| {
                l.split("sleeper ")
                    .nth(1)
                    .and_then(|p| p.trim().parse().ok())
            })
            .expect("the parent names its sleeper");
        assert!(!ended(pid), "the sleeper runs while its parent lives");
        parent.kill().expect("kill the parent");
        parent.wait().expect("reap the parent");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while !ended(pid) && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let gone = ended(pid);
        if !gone {
            // SAFETY: kill(2) takes no pointers; the pid is the sleeper's, which still runs.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        }
        assert!(gone, "the sleeper {pid} outlived its parent");
    }
}
