//! The reader processes of a case, started from this very binary, and the busy threads of `--load`.

use std::io::Read;
use std::os::fd::OwnedFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use encircle_runtime::service::termination_requested;

use super::schedule::wake_arg;
use super::sys::uds_accept;
use super::{Args, Case, ReaderReport, START_LIMIT};

/// The reader processes of a case. Dropping it kills and reaps every one that is left; each also
/// dies with the bench (PR_SET_PDEATHSIG), so none outlives an error, a Ctrl-C or a SIGKILL.
pub(super) struct Readers {
    children: Vec<Child>,
    outputs: mpsc::Receiver<(usize, String)>,
}

impl Readers {
    pub(super) fn spawn(
        case: &Case,
        args: &Args,
        run_id: &str,
        socket: &Path,
    ) -> Result<Self, String> {
        let exe = own_binary()?;
        let (send, outputs) = mpsc::channel();
        let mut readers = Self {
            children: Vec::with_capacity(case.readers),
            outputs,
        };
        for index in 0..case.readers {
            let mut cmd = reader_command(&exe, case, args, run_id, socket, index);
            encircle_runtime::child::die_with_parent(&mut cmd);
            let mut child = cmd
                .spawn()
                .map_err(|e| format!("cannot start reader {index}: {e}"))?;
            if let Some(mut out) = child.stdout.take() {
                let send = send.clone();
                std::thread::spawn(move || {
                    let mut text = String::new();
                    let _ = out.read_to_string(&mut text);
                    let _ = send.send((index, text));
                });
            }
            readers.children.push(child);
        }
        Ok(readers)
    }

    /// An error if a reader has already exited.
    fn check_alive(&mut self) -> Result<(), String> {
        match self.exited() {
            e if e.is_empty() => Ok(()),
            e => Err(format!("readers exited early: {e}")),
        }
    }

    /// The readers that have exited, with their status.
    pub(super) fn exited(&mut self) -> String {
        let mut out = Vec::new();
        for (i, c) in self.children.iter_mut().enumerate() {
            if let Ok(Some(status)) = c.try_wait() {
                out.push(format!("reader {i} ({status})"));
            }
        }
        out.join(", ")
    }

    /// Waits until `subscribers()` of service `what` counts every reader.
    pub(super) fn wait_subscribed(
        &mut self,
        subscribers: impl Fn() -> usize,
        what: &str,
        readers: usize,
    ) -> Result<(), String> {
        let start = Instant::now();
        while subscribers() < readers {
            self.check_alive()?;
            if start.elapsed() > START_LIMIT || termination_requested() {
                return Err(format!(
                    "only {} of {readers} readers subscribed to the {what} service",
                    subscribers()
                ));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }

    pub(super) fn accept_all(
        &mut self,
        listener: &OwnedFd,
        readers: usize,
    ) -> Result<Vec<OwnedFd>, String> {
        let start = Instant::now();
        let mut fds = Vec::with_capacity(readers);
        while fds.len() < readers {
            self.check_alive()?;
            if start.elapsed() > START_LIMIT || termination_requested() {
                return Err(format!("only {} of {readers} readers connected", fds.len()));
            }
            if let Some(fd) = uds_accept(listener)? {
                fds.push(fd);
            }
        }
        Ok(fds)
    }

    /// Every reader's report, parsed from the last JSON line it printed.
    pub(super) fn collect(&mut self, readers: usize) -> Result<Vec<ReaderReport>, String> {
        let deadline = Instant::now() + START_LIMIT;
        let mut reports = Vec::with_capacity(readers);
        for _ in 0..readers {
            let left = deadline.saturating_duration_since(Instant::now());
            let (i, text) = self
                .outputs
                .recv_timeout(left)
                .map_err(|_| "a reader did not report in time".to_string())?;
            let line = text.lines().rev().find(|l| l.starts_with('{'));
            let report = line
                .and_then(|l| serde_json::from_str::<ReaderReport>(l).ok())
                .ok_or_else(|| format!("reader {i} printed no report"))?;
            reports.push(report);
        }
        for c in &mut self.children {
            let _ = c.wait();
        }
        Ok(reports)
    }
}

impl Drop for Readers {
    fn drop(&mut self) {
        for c in &mut self.children {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// The command line of reader `index`: its share, and the bench's wake-up settings.
fn reader_command(
    exe: &Path,
    case: &Case,
    args: &Args,
    run_id: &str,
    socket: &Path,
    index: usize,
) -> Command {
    let mut cmd = Command::new(exe);
    cmd.arg0("encircle-bench")
        .args(["delivery-reader", "--domain", run_id, "--socket"])
        .arg(socket)
        .args(["--n", &case.n.to_string()])
        .args(["--readers", &case.readers.to_string()])
        .args(["--index", &index.to_string()])
        .args(["--ticks", &case.ticks.to_string()])
        .args(["--wake", &wake_arg(&args.wake)])
        .args(["--block", &args.block.to_string()])
        .args(["--lead-us", &args.lead_us.to_string()])
        .args(["--poll-max-us", &args.poll_max_us.to_string()])
        .args(["--margin-us", &args.margin_us.to_string()])
        .args(["--spin-us", &args.spin_us.to_string()])
        .args(["--pause", args.pause.as_arg()])
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    cmd
}

/// This very binary, for the readers: `/proc/self/exe` names the running build even when a
/// concurrent `cargo build` has replaced the file that `current_exe()` points to.
fn own_binary() -> Result<PathBuf, String> {
    let proc_exe = PathBuf::from("/proc/self/exe");
    if proc_exe.exists() {
        return Ok(proc_exe);
    }
    std::env::current_exe().map_err(|e| format!("cannot find the encircle-bench binary: {e}"))
}

/// Busy threads that compete with the plant and the readers for the cores.
pub(super) struct Burner {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Burner {
    pub(super) fn start(count: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..count)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                        }
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Burner {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
