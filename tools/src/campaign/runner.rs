//! A campaign's runs: each one `encircle run FILE --check --json --record …` child process of
//! this executable, with a run id (so an iceoryx2 domain) of its own, bounded in wall time, and
//! ended on Ctrl-C; a pool runs up to `--jobs` at once.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use encircle_record::Summary;
use encircle_runtime::service::Domain;

/// Set by SIGINT or SIGTERM: every run is ended, and no more start.
pub static CANCEL: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    CANCEL.store(true, Ordering::SeqCst);
}

/// Routes Ctrl-C and SIGTERM to [`CANCEL`].
pub fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// How long a child has to end after its SIGTERM before it is SIGKILLed.
const TERM_GRACE: Duration = Duration::from_secs(5);
const POLL: Duration = Duration::from_millis(10);
/// `encircle run --check`: the contract or a rule did not hold.
const EXIT_CHECK_FAILED: i32 = 4;

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Passed,
    /// `--check` failed: the timing contract or an `[[expect]]` rule did not hold.
    CheckFailed,
    /// Any other end: a crash, an error, a record without a summary.
    Crashed(String),
    /// Killed past the campaign's timeout.
    TimedOut,
    /// Ended by Ctrl-C before it finished.
    Cancelled,
}

impl Verdict {
    pub fn passed(&self) -> bool {
        *self == Self::Passed
    }
    /// A word for tables and files.
    pub fn word(&self) -> &'static str {
        match self {
            Self::Passed => "passed",
            Self::CheckFailed => "check failed",
            Self::Crashed(_) => "crashed",
            Self::TimedOut => "timed out",
            Self::Cancelled => "cancelled",
        }
    }
}

/// What one run needs: its scenario file, where its record and logs go, its run id.
#[derive(Debug, Clone)]
pub struct Spec {
    pub scenario: PathBuf,
    pub record: PathBuf,
    pub run_id: String,
    pub check: Vec<String>,
    pub timeout: Duration,
}

/// A run's end: its verdict, its `--json` summary (when it printed one), wall time.
#[derive(Debug, Clone)]
pub struct Ran {
    pub verdict: Verdict,
    pub summary: Option<Summary>,
    pub wall_s: f64,
}

/// `<record>` with `ext` appended: `seed-3.mcap.json`.
pub fn beside(record: &Path, ext: &str) -> PathBuf {
    let mut p = record.as_os_str().to_owned();
    p.push(ext);
    PathBuf::from(p)
}

/// Runs one scenario to its end (or its timeout, or Ctrl-C) as a child of `exe`; its standard
/// output (the summary) and error go to `<record>.json` and `<record>.log`.
pub fn run(exe: &Path, spec: &Spec) -> Ran {
    let started = Instant::now();
    let ran = |verdict, summary| Ran {
        verdict,
        summary,
        wall_s: started.elapsed().as_secs_f64(),
    };
    if CANCEL.load(Ordering::SeqCst) {
        return ran(Verdict::Cancelled, None);
    }
    let (json, log) = (beside(&spec.record, ".json"), beside(&spec.record, ".log"));
    let child = File::create(&json).and_then(|out| {
        let err = File::create(&log)?;
        Command::new(exe)
            .arg("run")
            .arg(&spec.scenario)
            .args(["--quiet", "--json", "--record"])
            .arg(&spec.record)
            .args(["--run-id", &spec.run_id])
            .args(&spec.check)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
    });
    let mut child = match child {
        Ok(c) => c,
        Err(e) => return ran(Verdict::Crashed(format!("cannot start: {e}")), None),
    };
    let verdict = match wait(&mut child, started + spec.timeout) {
        Ended::Exited(status) => classify(status),
        Ended::Killed(v) => {
            // A killed launcher cannot remove its run's files.
            Domain::remove_files(&spec.run_id);
            v
        }
    };
    let summary = std::fs::read_to_string(&json)
        .ok()
        .and_then(|t| serde_json::from_str::<Summary>(&t).ok());
    let verdict = match (verdict, &summary) {
        (Verdict::CheckFailed, None) => Verdict::Crashed("exit status 4 without a summary".into()),
        (v, _) => v,
    };
    ran(verdict, summary)
}

enum Ended {
    Exited(ExitStatus),
    Killed(Verdict),
}

/// Waits for `child` until `deadline` or Ctrl-C; past either, ends it (SIGTERM, then SIGKILL).
fn wait(child: &mut Child, deadline: Instant) -> Ended {
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Ended::Exited(status),
            Ok(None) => {}
            Err(e) => {
                end(child);
                return Ended::Killed(Verdict::Crashed(format!("cannot wait for it: {e}")));
            }
        }
        let why = if CANCEL.load(Ordering::SeqCst) {
            Some(Verdict::Cancelled)
        } else if Instant::now() >= deadline {
            Some(Verdict::TimedOut)
        } else {
            None
        };
        if let Some(v) = why {
            end(child);
            return Ended::Killed(v);
        }
        std::thread::sleep(POLL);
    }
}

/// SIGTERM (the launcher then ends its own children), SIGKILL after [`TERM_GRACE`], reaped.
fn end(child: &mut Child) {
    // SAFETY: kill(2) of our own child, not yet reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let until = Instant::now() + TERM_GRACE;
    while Instant::now() < until {
        if matches!(child.try_wait(), Ok(Some(_))) {
            return;
        }
        std::thread::sleep(POLL);
    }
    let _ = child.kill();
    let _ = child.wait();
}

fn classify(status: ExitStatus) -> Verdict {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => Verdict::Passed,
        (Some(EXIT_CHECK_FAILED), _) => Verdict::CheckFailed,
        (Some(c), _) => Verdict::Crashed(format!("exit status {c}")),
        (None, Some(s)) => Verdict::Crashed(format!("killed by signal {s}")),
        (None, None) => Verdict::Crashed("ended without a status".into()),
    }
}

/// Runs `work` on every item, `jobs` at a time on threads of their own, and hands each result
/// to `done` on this thread as it comes (in the order they finish). After Ctrl-C no item
/// starts; those not started are not handed on.
pub fn pool<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    work: impl Fn(&T) -> R + Sync,
    mut done: impl FnMut(usize, R),
) {
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            let tx = tx.clone();
            let (next, work) = (&next, &work);
            scope.spawn(move || loop {
                if CANCEL.load(Ordering::SeqCst) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(item) = items.get(i) else { break };
                if tx.send((i, work(item))).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for (i, r) in rx {
            done(i, r);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pool_hands_on_every_result_once_and_runs_at_most_jobs_at_once() {
        let running = AtomicUsize::new(0);
        let most = AtomicUsize::new(0);
        let items: Vec<u32> = (0..20).collect();
        let mut seen = Vec::new();
        pool(
            &items,
            3,
            |&x| {
                let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                most.fetch_max(now, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(2));
                running.fetch_sub(1, Ordering::SeqCst);
                x * 2
            },
            |i, r| seen.push((i, r)),
        );
        seen.sort_unstable();
        assert_eq!(
            seen,
            (0..20).map(|i| (i as usize, i * 2)).collect::<Vec<_>>()
        );
        assert!(most.load(Ordering::SeqCst) <= 3);
    }

    #[test]
    fn a_child_past_its_deadline_is_ended_and_reaped() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let ended = wait(&mut child, Instant::now() + Duration::from_millis(50));
        assert!(matches!(ended, Ended::Killed(Verdict::TimedOut)));
        assert!(child.try_wait().unwrap().is_some(), "reaped");
        // One that ignores SIGTERM is SIGKILLed after the grace.
        let mut stubborn = Command::new("sh")
            .args(["-c", "trap '' TERM; exec sleep 30"])
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        end(&mut stubborn);
        let status = stubborn.try_wait().unwrap().expect("reaped");
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGKILL));
    }

    #[test]
    fn exit_statuses_are_classified() {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(classify(ExitStatus::from_raw(0)), Verdict::Passed);
        assert_eq!(classify(ExitStatus::from_raw(4 << 8)), Verdict::CheckFailed);
        assert!(matches!(
            classify(ExitStatus::from_raw(1 << 8)),
            Verdict::Crashed(_)
        ));
        assert!(matches!(
            classify(ExitStatus::from_raw(9)),
            Verdict::Crashed(_)
        ));
    }
}
