//! CPU time per component of a run: the launcher's children (the plant, each agent host, the
//! monitor), read from `/proc/<pid>/stat` while they run. A child's figure is its last reading,
//! taken every [`EVERY`], so what it spent in its last interval before it exited is not counted:
//! the per-component sum is a lower bound of the tree's total (`getrusage`), which the bench
//! prints beside it.

use std::collections::BTreeMap;
use std::process::Child;
use std::time::Duration;

/// How often the children are read.
pub const EVERY: Duration = Duration::from_millis(100);

/// Clock ticks per second of `/proc/<pid>/stat`'s times.
fn clock_ticks() -> f64 {
    // SAFETY: sysconf takes a name and no pointer.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// `(ppid, utime + stime in s)` of process `pid`, if it still exists.
fn stat_of(pid: u32, tick_s: f64) -> Option<(u32, f64)> {
    let raw = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may hold spaces: split after its closing one.
    let rest = &raw[raw.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    // Fields from `state` (3rd of the file): ppid is the 4th, utime the 14th, stime the 15th.
    let ppid = f.get(1)?.parse().ok()?;
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((ppid, (u + s) * tick_s))
}

/// The role of a child from its command line: `plant`, `agent`, `monitor`, or its first words.
fn role_of(pid: u32) -> String {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    let words: Vec<String> = raw
        .split(|b| *b == 0)
        .map(|w| String::from_utf8_lossy(w).into_owned())
        .collect();
    let sub = words.get(1).map(String::as_str).unwrap_or("?");
    match sub {
        "agent" => "agent host".into(),
        other => other.to_string(),
    }
}

/// The CPU seconds of every child of `parent` seen so far, by pid: (role, seconds).
#[derive(Debug, Default)]
pub struct ChildCpu {
    seen: BTreeMap<u32, (String, f64)>,
}

impl ChildCpu {
    /// Reads every live child of `parent` once.
    pub fn sample(&mut self, parent: u32) {
        let tick_s = 1.0 / clock_ticks();
        let Ok(dir) = std::fs::read_dir("/proc") else {
            return;
        };
        for e in dir.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Some((ppid, cpu)) = stat_of(pid, tick_s) else {
                continue;
            };
            if ppid == parent {
                let entry = self.seen.entry(pid).or_insert_with(|| (role_of(pid), 0.0));
                entry.1 = entry.1.max(cpu);
            }
        }
    }

    /// Waits for `child` to end, reading its children every [`EVERY`].
    pub fn follow(&mut self, child: &mut Child) -> std::io::Result<std::process::ExitStatus> {
        loop {
            self.sample(child.id());
            if let Some(status) = child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(EVERY);
        }
    }

    /// CPU seconds per role, and how many processes had it.
    pub fn by_role(&self) -> BTreeMap<String, (usize, f64)> {
        let mut out: BTreeMap<String, (usize, f64)> = BTreeMap::new();
        for (role, cpu) in self.seen.values() {
            let e = out.entry(role.clone()).or_default();
            e.0 += 1;
            e.1 += cpu;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_is_read_with_its_role_and_cpu() {
        // A child that burns a little CPU, then sleeps until it is read.
        let mut child = std::process::Command::new("sh")
            .args([
                "-c",
                "i=0; while [ $i -lt 100000 ]; do i=$((i+1)); done; sleep 0.5",
            ])
            .spawn()
            .unwrap();
        let mut cpu = ChildCpu::default();
        std::thread::sleep(Duration::from_millis(400));
        cpu.sample(std::process::id());
        child.wait().unwrap();
        let roles = cpu.by_role();
        let (count, secs) = roles.get("-c").copied().unwrap_or_default();
        assert_eq!(count, 1, "{roles:?}");
        assert!(secs > 0.0, "{roles:?}");
        assert!(stat_of(std::process::id(), 0.01).is_some());
    }
}
