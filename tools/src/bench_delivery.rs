//! `encircle bench delivery`: how the state sample reaches the agent hosts (issue 7, item 4).
//!
//! # Method
//!
//! For each swarm size N, the bench process acts as the plant: it publishes one state sample every
//! T = 10 ms (100 Hz), sleeping to absolute deadlines `epoch + k·T`. It starts P reader processes
//! (`encircle bench delivery-reader`, hidden; by default P = min(N, 10)), which model agent hosts:
//! reader i reads only its share `[i·N/P, (i+1)·N/P)` of the UAVs (it sums their positions and
//! velocities, so that the read is real) and then stamps the latency `now − publish_ns` on
//! CLOCK_MONOTONIC.
//!
//! Every tick goes over exactly one of these *modes*, which take turns in blocks of `--block` ticks
//! (10 by default), so that machine noise hits all of them alike:
//!
//! - **iceoryx2, WaitSet**: `StateTx::publish` (as the plant does it today: loan, zero the whole
//!   sample, write the header and the N entries, send, notify); each reader blocks on the state
//!   event in a WaitSet (`service::react`, the agents' loop) and reads the sample in place.
//! - **iceoryx2, sleep + yield-poll**: the same publish; each reader sleeps
//!   (`clock_nanosleep(TIMER_ABSTIME)`) until `--lead-us` before the tick's known time (the epoch
//!   comes from the first sample's `ideal_ns`), then polls `receive()` with `sched_yield` between
//!   tries. After `--poll-max-us` past the tick's time it gives up and blocks on the listener.
//! - **Unix domain socket** (the baseline): one `SOCK_SEQPACKET` connection per reader. The plant
//!   writes the same header and N entries into its buffer once, then sends those bytes to every
//!   reader (non-blocking: a full socket is a drop, counted). Each reader blocks in `recv()`.
//!   SEQPACKET rather than STREAM: it keeps message boundaries, so a whole sample (up to 98 KB)
//!   arrives in one `recv()` with no framing or partial reads, and it is connection-oriented like a
//!   stream, so a dead peer shows as end-of-file.
//!
//! Measured:
//! - the plant's CPU time to deliver one tick to all P readers (`CLOCK_THREAD_CPUTIME_ID` around the
//!   delivery), and its minor page faults;
//! - the wake-to-read latency of every reader, per mode;
//! - each reader's CPU per tick, per mode: the thread CPU clock between two processed samples is
//!   charged to the mode of the second (sleeping and polling included). `getrusage` of each reader
//!   at exit is reported as a cross-check;
//! - inside `StateTx::publish`, wall times: from the call to the start of the caller's fill (the
//!   loan plus the zeroing of the whole 98 KB sample, which a planned change removes), the fill,
//!   and from the end of the fill to the return (send + notify).
//!
//! The first cycle of blocks is a warm-up and is not counted. Readers print one JSON line with
//! their raw latencies at exit; the bench merges them into [`LatencyHistogram`]s. `--load` measures
//! every N a second time with two busy threads competing for the cores.

use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use encircle_runtime::clock::{monotonic_ns, Clock, MonotonicClock};
use encircle_runtime::msg::{flags, run_flags, SwarmState, UavState, MAX_UAVS};
use encircle_runtime::service::{
    react, termination_requested, Domain, Flow, ReactEnd, Source, StateRx, StateTx, Wake,
    AGENT_BUFFER,
};
use encircle_runtime::timing::{LatencyHistogram, LatencySummary};
use serde::{Deserialize, Serialize};

/// The plant period, ns (100 Hz).
const PERIOD_NS: u64 = 10_000_000;
/// Bytes of the sample before the UAV entries.
const HEADER: usize = std::mem::offset_of!(SwarmState, uavs);
/// Busy threads of `--load`.
const BURNERS: usize = 2;
/// A reader's socket receive time-out, and its WaitSet's time-out.
const RX_TIMEOUT: Duration = Duration::from_secs(1);
/// Time-outs in a row after which a reader gives up.
const MAX_TIMEOUTS: u32 = 10;
/// Gaps a reader reports the place of.
const KEPT_GAPS: usize = 8;
/// How long the bench waits for its readers to connect, and to report at the end.
const START_LIMIT: Duration = Duration::from_secs(30);

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Swarm sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [3usize, 100, 1000])]
    n: Vec<usize>,
    /// Reader processes (agent hosts), each reading its share of the N UAVs [default: min(N, 10)].
    #[arg(long)]
    readers: Option<usize>,
    /// Measured seconds per N (after a warm-up cycle), shared by the modes.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Wake-up strategies of the iceoryx2 readers to measure.
    #[arg(long, value_enum, default_value_t = WakeChoice::Both)]
    wake: WakeChoice,
    /// Ticks per block: the modes take turns in blocks of this many ticks.
    #[arg(long, default_value_t = 10)]
    block: u64,
    /// Sleep + poll: wake this many µs before the tick's known time.
    #[arg(long, default_value_t = 300)]
    lead_us: u64,
    /// Sleep + poll: poll at most this many µs past the tick's known time, then block.
    #[arg(long, default_value_t = 1000)]
    poll_max_us: u64,
    /// Measure every N a second time under load: two busy threads competing for the cores.
    #[arg(long)]
    load: bool,
    /// Also write the figures to this JSON file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One reader process of `bench delivery` (started by it, not by hand).
#[derive(clap::Args, Debug)]
pub struct ReaderArgs {
    #[arg(long)]
    domain: String,
    #[arg(long)]
    socket: PathBuf,
    #[arg(long)]
    n: usize,
    #[arg(long)]
    readers: usize,
    #[arg(long)]
    index: usize,
    /// Ticks the plant publishes, warm-up included.
    #[arg(long)]
    ticks: u64,
    #[arg(long, value_enum)]
    wake: WakeChoice,
    #[arg(long)]
    block: u64,
    #[arg(long)]
    lead_us: u64,
    #[arg(long)]
    poll_max_us: u64,
}

/// Which wake-up strategies the iceoryx2 readers use.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeChoice {
    /// Both, in turns: WaitSet and sleep + yield-poll.
    Both,
    /// Blocking WaitSet on the state event.
    Wait,
    /// Sleep until just before the known tick time, then yield-poll.
    Sleep,
}

impl WakeChoice {
    fn as_arg(self) -> &'static str {
        match self {
            Self::Both => "both",
            Self::Wait => "wait",
            Self::Sleep => "sleep",
        }
    }
}

/// How one tick is delivered and awaited.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// iceoryx2, readers blocked in a WaitSet.
    Wait = 0,
    /// iceoryx2, readers sleeping, then yield-polling.
    Sleep = 1,
    /// Unix domain socket, readers blocked in `recv()`.
    Uds = 2,
}

const MODES: [Mode; 3] = [Mode::Wait, Mode::Sleep, Mode::Uds];

impl Mode {
    fn idx(self) -> usize {
        self as usize
    }
    fn label(self) -> &'static str {
        match self {
            Self::Wait => "iceoryx2, WaitSet",
            Self::Sleep => "iceoryx2, sleep + yield-poll",
            Self::Uds => "UDS (SEQPACKET), recv()",
        }
    }
}

/// Which mode each tick uses: blocks of `block` ticks, taking turns. The plant and the readers
/// compute it alike from the tick number.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    modes: &'static [Mode],
    block: u64,
}

impl Schedule {
    fn new(wake: WakeChoice, block: u64) -> Self {
        let modes: &'static [Mode] = match wake {
            WakeChoice::Both => &[Mode::Wait, Mode::Uds, Mode::Sleep],
            WakeChoice::Wait => &[Mode::Wait, Mode::Uds],
            WakeChoice::Sleep => &[Mode::Sleep, Mode::Uds],
        };
        Self {
            modes,
            block: block.max(1),
        }
    }
    fn mode(&self, tick: u64) -> Mode {
        self.modes[((tick / self.block) % self.modes.len() as u64) as usize]
    }
    /// Ticks of the uncounted warm-up: one full cycle of blocks.
    fn warm_up(&self) -> u64 {
        self.block * self.modes.len() as u64
    }
    fn has(&self, m: Mode) -> bool {
        self.modes.contains(&m)
    }
}

/// What a reader prints at exit (one JSON line). Arrays are indexed by [`Mode`].
#[derive(Debug, Default, Serialize, Deserialize)]
struct ReaderReport {
    index: usize,
    /// Publish → share read, ns, of every counted sample.
    latency_ns: [Vec<u64>; 3],
    /// Thread CPU charged to each mode, ns, and the samples it was charged over.
    cpu_ns: [u64; 3],
    cpu_samples: [u64; 3],
    /// Samples processed, warm-up included.
    samples: u64,
    /// Ticks never seen, and samples older than one already seen.
    skipped: u64,
    /// The first ticks seen after a gap (at most [`KEPT_GAPS`]).
    gaps: Vec<u64>,
    stale: u64,
    /// Sleep + poll: ticks that fell back to blocking, and `sched_yield`s.
    fallbacks: u64,
    polls: u64,
    /// getrusage(RUSAGE_SELF) user + system time at exit, ns.
    rusage_ns: u64,
    /// Thread CPU of one WaitSet set-up, empty wait and tear-down, ns (once per WaitSet block).
    waitset_setup_ns: u64,
}

// ---------------------------------------------------------------------------------------------
// The bench (the plant's side)
// ---------------------------------------------------------------------------------------------

pub fn main(args: Args) -> ExitCode {
    sweep_dead_runs();
    let sched = Schedule::new(args.wake, args.block);
    let mut results = Vec::new();
    let loads: &[bool] = if args.load { &[false, true] } else { &[false] };
    println!(
        "state delivery at 100 Hz, {} s measured per case, blocks of {} ticks taking turns: {}",
        args.seconds,
        sched.block,
        sched
            .modes
            .iter()
            .map(|m| m.label())
            .collect::<Vec<_>>()
            .join(" → ")
    );
    for (i, &n) in args.n.iter().enumerate() {
        for &load in loads {
            let case = Case {
                index: results.len(),
                n: n.clamp(1, MAX_UAVS),
                readers: args.readers.unwrap_or(n.min(10)).clamp(1, 64),
                load,
                ticks: sched.warm_up() + (args.seconds * 1e9 / PERIOD_NS as f64).ceil() as u64,
                load_average: load_average(),
            };
            match run_case(&case, &args, sched) {
                Ok(r) => {
                    print_case(&r, &args, sched);
                    results.push(r);
                }
                Err(e) => {
                    eprintln!("error: bench delivery, N = {} (case {i}): {e}", case.n);
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    let advice = recommend(&results, sched);
    print_summary(&results, &advice);
    if let Some(path) = &args.json {
        let doc = serde_json::json!({ "cases": results, "recommendation": advice });
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// One measurement: N UAVs, P readers, with or without load.
struct Case {
    index: usize,
    n: usize,
    readers: usize,
    load: bool,
    /// Ticks to publish, warm-up included.
    ticks: u64,
    load_average: f64,
}

/// A mode's figures in one case.
#[derive(Debug, Serialize)]
struct Row {
    mode: &'static str,
    /// The plant's thread CPU per tick to deliver to all readers, ns.
    publisher_cpu: LatencySummary,
    /// Wake-to-read latency over all readers, ns.
    latency: LatencySummary,
    /// Mean reader CPU per sample, per reader, ns.
    reader_cpu_per_tick_ns: f64,
    /// The plant's minor page faults per delivered tick.
    minor_faults_per_tick: f64,
}

#[derive(Debug, Serialize)]
struct CaseResult {
    n: usize,
    readers: usize,
    load: bool,
    /// Indexed by [`Mode`]; `None` for a mode not measured.
    rows: [Option<Row>; 3],
    /// Load average (1 min) when the case started: other work on the host.
    load_average: f64,
    /// Inside `StateTx::publish`, wall ns: the call → the start of the fill (loan + zeroing the
    /// whole 98 KB sample), the fill, and the end of the fill → the return (send + notify).
    loan_and_zeroing: LatencySummary,
    fill: LatencySummary,
    send_and_notify: LatencySummary,
    /// The same zeroing of a private, cache-hot 98 KB sample, thread CPU ns.
    zeroing_hot: LatencySummary,
    waitset_setup_ns: u64,
    sleep_ticks: u64,
    sleep_fallbacks: u64,
    sleep_polls: u64,
    skipped: u64,
    /// (reader, tick) of the first samples seen after a gap.
    gaps: Vec<(usize, u64)>,
    stale: u64,
    uds_drops: u64,
    /// The readers' getrusage total over all samples they processed, ns per sample.
    rusage_per_tick_ns: f64,
}

impl CaseResult {
    fn row(&self, m: Mode) -> Option<&Row> {
        self.rows[m.idx()].as_ref()
    }
    /// The iceoryx2 row the baseline is compared with: the WaitSet if measured.
    fn reference(&self) -> Option<&Row> {
        self.row(Mode::Wait).or(self.row(Mode::Sleep))
    }
}

fn run_case(case: &Case, args: &Args, sched: Schedule) -> Result<CaseResult, String> {
    let run_id = format!("bdl-{}-{}-{}", std::process::id(), case.n, case.index);
    Domain::remove_files(&run_id);
    let _files = DomainFiles(run_id.clone());
    let domain = Domain::new(&run_id, case.readers, false).map_err(|e| e.to_string())?;
    let node = domain.node("plant").map_err(|e| e.to_string())?;
    let tx = domain.state_tx(&node).map_err(|e| e.to_string())?;
    let root = PathBuf::from(Domain::root_for(&run_id));
    std::fs::create_dir_all(&root).map_err(|e| format!("{}: {e}", root.display()))?;
    let socket = root.join("uds");
    let listener = uds_listen(&socket)?;
    let mut readers = Readers::spawn(case, args, &run_id, &socket)?;
    readers.wait_subscribed(&tx, case.readers)?;
    let fds = readers.accept_all(&listener, case.readers)?;
    let mut plant = Plant::new(&tx, fds, case.n, sched);
    let burner = case.load.then(|| Burner::start(BURNERS));
    if let Err(e) = plant.run(case.ticks) {
        // On Ctrl-C the readers get SIGINT too, and may end before the plant notices.
        if termination_requested() {
            return Err("interrupted".into());
        }
        std::thread::sleep(Duration::from_millis(100));
        return Err(format!("{e}; exited: [{}]", readers.exited()));
    }
    drop(burner);
    let reports = readers.collect(case.readers)?;
    Ok(merge(case, sched, &plant, &reports))
}

/// Removes a run's iceoryx2 files when dropped (declared first, so dropped last).
struct DomainFiles(String);

impl Drop for DomainFiles {
    fn drop(&mut self) {
        Domain::remove_files(&self.0);
    }
}

/// The reader processes of a case. Dropping it kills and reaps every one that is left; each also
/// dies with the bench (PR_SET_PDEATHSIG), so none outlives an error, a Ctrl-C or a SIGKILL.
struct Readers {
    children: Vec<Child>,
    outputs: mpsc::Receiver<(usize, String)>,
}

impl Readers {
    fn spawn(case: &Case, args: &Args, run_id: &str, socket: &Path) -> Result<Self, String> {
        let exe = own_binary()?;
        let (send, outputs) = mpsc::channel();
        let mut readers = Self {
            children: Vec::with_capacity(case.readers),
            outputs,
        };
        for index in 0..case.readers {
            let mut cmd = Command::new(&exe);
            cmd.arg0("encircle")
                .args(["bench", "delivery-reader", "--domain", run_id, "--socket"])
                .arg(socket)
                .args(["--n", &case.n.to_string()])
                .args(["--readers", &case.readers.to_string()])
                .args(["--index", &index.to_string()])
                .args(["--ticks", &case.ticks.to_string()])
                .args(["--wake", args.wake.as_arg()])
                .args(["--block", &args.block.to_string()])
                .args(["--lead-us", &args.lead_us.to_string()])
                .args(["--poll-max-us", &args.poll_max_us.to_string()])
                .env(
                    "RUST_LOG",
                    std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
                )
                .stdin(Stdio::null())
                .stdout(Stdio::piped());
            let parent = std::process::id();
            // SAFETY: prctl, getppid and _exit are async-signal-safe. The child dies with the
            // bench; if the bench died before the prctl took effect, the child ends at once.
            unsafe {
                cmd.pre_exec(move || {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                    if libc::getppid() as u32 != parent {
                        libc::_exit(1);
                    }
                    Ok(())
                });
            }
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
    fn exited(&mut self) -> String {
        let mut out = Vec::new();
        for (i, c) in self.children.iter_mut().enumerate() {
            if let Ok(Some(status)) = c.try_wait() {
                out.push(format!("reader {i} ({status})"));
            }
        }
        out.join(", ")
    }

    fn wait_subscribed(&mut self, tx: &StateTx, readers: usize) -> Result<(), String> {
        let start = Instant::now();
        while tx.subscribers() < readers {
            self.check_alive()?;
            if start.elapsed() > START_LIMIT || termination_requested() {
                return Err(format!(
                    "only {} of {readers} readers subscribed",
                    tx.subscribers()
                ));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }

    fn accept_all(&mut self, listener: &OwnedFd, readers: usize) -> Result<Vec<OwnedFd>, String> {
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
    fn collect(&mut self, readers: usize) -> Result<Vec<ReaderReport>, String> {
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

/// This very binary, for the readers: `/proc/self/exe` names the running build even when a
/// concurrent `cargo build` has replaced the file that `current_exe()` points to.
fn own_binary() -> Result<PathBuf, String> {
    let proc_exe = PathBuf::from("/proc/self/exe");
    if proc_exe.exists() {
        return Ok(proc_exe);
    }
    std::env::current_exe().map_err(|e| format!("cannot find the encircle binary: {e}"))
}

/// Busy threads that compete with the plant and the readers for the cores.
struct Burner {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Burner {
    fn start(count: usize) -> Self {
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

/// The plant's side: its own state, the UDS send buffer, the ports and the histograms. Everything
/// is allocated in [`Plant::new`].
struct Plant<'a> {
    tx: &'a StateTx,
    fds: Vec<OwnedFd>,
    n: usize,
    sched: Schedule,
    /// The vehicles' state, as the plant's integrator leaves it.
    own: Box<SwarmState>,
    /// The plant's buffer for the socket baseline.
    wire: Box<SwarmState>,
    cpu: [LatencyHistogram; 3],
    faults: [u64; 3],
    ticks: [u64; 3],
    /// Inside `StateTx::publish`, wall ns: [loan + zeroing, fill, send + notify].
    split: [LatencyHistogram; 3],
    uds_drops: u64,
}

/// Where one iceoryx2 publish spends its time, wall ns.
struct PublishSplit {
    /// From the call to the start of the fill: the loan and the zeroing of the whole sample.
    loan_and_zeroing: u64,
    /// Writing the header and the N entries.
    fill: u64,
    /// From the end of the fill to the return: send and notify.
    send_and_notify: u64,
}

impl<'a> Plant<'a> {
    fn new(tx: &'a StateTx, fds: Vec<OwnedFd>, n: usize, sched: Schedule) -> Self {
        let mut own = Box::new(SwarmState::default());
        for (i, u) in own.uavs[..n].iter_mut().enumerate() {
            let phi = i as f64 * std::f64::consts::TAU / n as f64;
            *u = UavState {
                x: 1.5 * phi.cos(),
                y: 1.5 * phi.sin(),
                vx: -0.2 * phi.sin(),
                vy: 0.2 * phi.cos(),
                flags: flags::ACTIVE,
                ..Default::default()
            };
        }
        let hist = || LatencyHistogram::new(1_000_000_000);
        Self {
            tx,
            fds,
            n,
            sched,
            own,
            wire: Box::new(SwarmState::default()),
            cpu: [hist(), hist(), hist()],
            faults: [0; 3],
            ticks: [0; 3],
            split: [hist(), hist(), hist()],
            uds_drops: 0,
        }
    }

    /// Publishes ticks `0..ticks` at `epoch + k·T`, then the end sample on both transports.
    fn run(&mut self, ticks: u64) -> Result<(), String> {
        let clock = MonotonicClock::default();
        let epoch = (monotonic_ns() / PERIOD_NS + 5) * PERIOD_NS;
        for k in 0..ticks {
            if termination_requested() {
                return Err("interrupted".into());
            }
            let ideal = epoch + k * PERIOD_NS;
            clock.sleep_until(ideal);
            self.tick(k, ideal, monotonic_ns())?;
        }
        self.end(ticks)
    }

    fn tick(&mut self, k: u64, ideal: u64, wake: u64) -> Result<(), String> {
        let mode = self.sched.mode(k);
        for u in &mut self.own.uavs[..self.n] {
            u.stamp_tick = k;
        }
        let faults0 = minor_faults();
        let cpu0 = thread_cpu_ns();
        let split = match mode {
            Mode::Uds => self.deliver_uds(k, ideal, wake).map(|()| None),
            Mode::Wait | Mode::Sleep => self.deliver_ipc(k, ideal, wake).map(Some),
        };
        let cpu1 = thread_cpu_ns();
        let faults1 = minor_faults();
        let split = split?;
        if k >= self.sched.warm_up() {
            let m = mode.idx();
            self.cpu[m].record(cpu1.saturating_sub(cpu0));
            self.faults[m] += faults1.saturating_sub(faults0);
            self.ticks[m] += 1;
            if let Some(p) = split {
                self.split[0].record(p.loan_and_zeroing);
                self.split[1].record(p.fill);
                self.split[2].record(p.send_and_notify);
            }
        }
        Ok(())
    }

    /// Publishes over iceoryx2, as the plant does, and says where the time went.
    fn deliver_ipc(&self, k: u64, ideal: u64, wake: u64) -> Result<PublishSplit, String> {
        let (own, n) = (&*self.own, self.n);
        let (mut fill_start, mut fill_end) = (0, 0);
        let called = monotonic_ns();
        self.tx
            .publish(|s| {
                fill_start = monotonic_ns();
                write_header(s, own, k, ideal, wake, n);
                s.uavs[..n].copy_from_slice(&own.uavs[..n]);
                fill_end = monotonic_ns();
            })
            .map_err(|e| e.to_string())?;
        let returned = monotonic_ns();
        Ok(PublishSplit {
            loan_and_zeroing: fill_start.saturating_sub(called),
            fill: fill_end.saturating_sub(fill_start),
            send_and_notify: returned.saturating_sub(fill_end),
        })
    }

    /// Writes the same bytes into the plant's buffer once, and sends them to every reader.
    fn deliver_uds(&mut self, k: u64, ideal: u64, wake: u64) -> Result<(), String> {
        let n = self.n;
        write_header(&mut self.wire, &self.own, k, ideal, wake, n);
        self.wire.uavs[..n].copy_from_slice(&self.own.uavs[..n]);
        self.wire.publish_ns = monotonic_ns();
        for fd in &self.fds {
            if !send_packet(fd, &self.wire, wire_len(n), libc::MSG_DONTWAIT)? {
                self.uds_drops += 1;
            }
        }
        Ok(())
    }

    /// The end sample, on both transports: every reader is waiting on one of them.
    fn end(&mut self, ticks: u64) -> Result<(), String> {
        let now = monotonic_ns();
        self.tx
            .publish(|s| {
                s.tick = ticks;
                s.ideal_ns = now;
                s.run_flags = run_flags::END;
            })
            .map_err(|e| e.to_string())?;
        self.wire.tick = ticks;
        self.wire.n = 0;
        self.wire.run_flags = run_flags::END;
        for fd in &self.fds {
            // Blocking (with the socket's send time-out). A reader that took the iceoryx2 end
            // sample may have closed its socket already: that is no error.
            let _ = send_packet(fd, &self.wire, HEADER, 0);
        }
        Ok(())
    }
}

fn write_header(s: &mut SwarmState, own: &SwarmState, k: u64, ideal: u64, wake: u64, n: usize) {
    s.tick = k;
    s.t_ns = k * PERIOD_NS;
    s.wake_ns = wake;
    s.ideal_ns = ideal;
    s.n = n as u32;
    s.run_flags = 0;
    s.target = own.target;
}

/// Bytes on the wire for `n` UAVs: the header and `n` entries.
fn wire_len(n: usize) -> usize {
    HEADER + n * std::mem::size_of::<UavState>()
}

/// Zeroing a private, cache-hot sample, as `placement_default` does the loaned one: thread CPU.
fn zeroing_hot() -> LatencySummary {
    let mut s = Box::new(SwarmState::default());
    let mut h = LatencyHistogram::new(1_000_000_000);
    for k in 0..200u64 {
        let t0 = thread_cpu_ns();
        s.uavs.fill(UavState::default());
        s.tick = k;
        std::hint::black_box(&mut *s);
        h.record(thread_cpu_ns().saturating_sub(t0));
    }
    h.summary()
}

fn merge(case: &Case, sched: Schedule, plant: &Plant, reports: &[ReaderReport]) -> CaseResult {
    let rows = MODES.map(|m| {
        sched.has(m).then(|| {
            let i = m.idx();
            let mut lat = LatencyHistogram::new(10_000_000_000);
            for v in reports.iter().flat_map(|r| &r.latency_ns[i]) {
                lat.record(*v);
            }
            let cpu: u64 = reports.iter().map(|r| r.cpu_ns[i]).sum();
            let samples: u64 = reports.iter().map(|r| r.cpu_samples[i]).sum();
            Row {
                mode: m.label(),
                publisher_cpu: plant.cpu[i].summary(),
                latency: lat.summary(),
                reader_cpu_per_tick_ns: cpu as f64 / samples.max(1) as f64,
                minor_faults_per_tick: plant.faults[i] as f64 / plant.ticks[i].max(1) as f64,
            }
        })
    });
    let sum = |f: fn(&ReaderReport) -> u64| reports.iter().map(f).sum::<u64>();
    let samples = sum(|r| r.samples);
    CaseResult {
        n: case.n,
        readers: case.readers,
        load: case.load,
        rows,
        load_average: case.load_average,
        loan_and_zeroing: plant.split[0].summary(),
        fill: plant.split[1].summary(),
        send_and_notify: plant.split[2].summary(),
        zeroing_hot: zeroing_hot(),
        waitset_setup_ns: sum(|r| r.waitset_setup_ns) / reports.len().max(1) as u64,
        sleep_ticks: sum(|r| r.cpu_samples[Mode::Sleep.idx()]),
        sleep_fallbacks: sum(|r| r.fallbacks),
        sleep_polls: sum(|r| r.polls),
        skipped: sum(|r| r.skipped),
        gaps: reports
            .iter()
            .flat_map(|r| r.gaps.iter().map(|t| (r.index, *t)))
            .take(KEPT_GAPS)
            .collect(),
        stale: sum(|r| r.stale),
        uds_drops: plant.uds_drops,
        rusage_per_tick_ns: sum(|r| r.rusage_ns) as f64 / samples.max(1) as f64,
    }
}

// ---------------------------------------------------------------------------------------------
// Printing
// ---------------------------------------------------------------------------------------------

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn ratio(a: u64, b: u64) -> f64 {
    a as f64 / b.max(1) as f64
}

fn print_case(r: &CaseResult, args: &Args, sched: Schedule) {
    println!();
    println!(
        "N = {} UAVs, P = {} reader processes ({} UAVs each), {} (host load average {:.1} at start):",
        r.n,
        r.readers,
        r.n.div_ceil(r.readers),
        if r.load {
            "under load (2 busy threads)"
        } else {
            "no added load"
        },
        r.load_average
    );
    println!(
        "{:<30} {:>19} {:>29} {:>15}",
        "", "plant CPU/tick µs", "wake-to-read latency µs", "reader CPU µs"
    );
    println!(
        "{:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>15}",
        "transport, wake", "p50", "p99", "p50", "p99", "max", "per tick"
    );
    for row in r.rows.iter().flatten() {
        println!(
            "{:<30} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>15.1}",
            row.mode,
            us(row.publisher_cpu.p50_ns),
            us(row.publisher_cpu.p99_ns),
            us(row.latency.p50_ns),
            us(row.latency.p99_ns),
            us(row.latency.max_ns),
            row.reader_cpu_per_tick_ns / 1e3
        );
    }
    if let (Some(i), Some(u)) = (r.reference(), r.row(Mode::Uds)) {
        println!(
            "UDS / {}: plant CPU p50 {:.1}×, p99 {:.1}×; latency p50 {:.2}×, p99 {:.2}×",
            i.mode,
            ratio(u.publisher_cpu.p50_ns, i.publisher_cpu.p50_ns),
            ratio(u.publisher_cpu.p99_ns, i.publisher_cpu.p99_ns),
            ratio(u.latency.p50_ns, i.latency.p50_ns),
            ratio(u.latency.p99_ns, i.latency.p99_ns)
        );
    }
    print_notes(r, args, sched);
}

fn print_notes(r: &CaseResult, args: &Args, sched: Schedule) {
    let (z, f, s) = (&r.loan_and_zeroing, &r.fill, &r.send_and_notify);
    println!(
        "  iceoryx2 publish, wall p50 (p99) µs: loan + zeroing the whole {} KB sample {:.1} ({:.1}), \
         fill {:.1} ({:.1}), send + notify {:.1} ({:.1}); a cache-hot memset of the sample takes {:.1}",
        std::mem::size_of::<SwarmState>() / 1000,
        us(z.p50_ns),
        us(z.p99_ns),
        us(f.p50_ns),
        us(f.p99_ns),
        us(s.p50_ns),
        us(s.p99_ns),
        us(r.zeroing_hot.p50_ns),
    );
    let faults: Vec<_> = r
        .rows
        .iter()
        .flatten()
        .filter(|row| row.minor_faults_per_tick >= 0.05)
        .map(|row| format!("{:.1} ({})", row.minor_faults_per_tick, row.mode))
        .collect();
    if !faults.is_empty() {
        println!("  plant minor page faults per tick: {}", faults.join(", "));
    }
    if sched.has(Mode::Sleep) {
        println!(
            "  sleep + poll (wake {} µs early, poll ≤ {} µs late): {} of {} ticks fell back to \
             blocking; {:.1} yields per tick",
            args.lead_us,
            args.poll_max_us,
            r.sleep_fallbacks,
            r.sleep_ticks,
            r.sleep_polls as f64 / r.sleep_ticks.max(1) as f64
        );
    }
    if sched.has(Mode::Wait) {
        println!(
            "  the WaitSet row's reader CPU includes one WaitSet set-up + tear-down per block of {} \
             ticks ({:.1} µs, {:.1} µs per tick); an agent builds it once",
            sched.block,
            us(r.waitset_setup_ns),
            us(r.waitset_setup_ns) / sched.block as f64
        );
    }
    println!(
        "  readers' getrusage: {:.1} µs per sample (all modes, start-up included); \
         skipped ticks {}, stale samples {}, UDS drops {}",
        r.rusage_per_tick_ns / 1e3,
        r.skipped,
        r.stale,
        r.uds_drops
    );
    if !r.gaps.is_empty() {
        let gaps: Vec<_> = r
            .gaps
            .iter()
            .map(|(i, t)| format!("reader {i} at tick {t} ({})", sched.mode(*t).label()))
            .collect();
        println!("  ticks first seen after a gap: {}", gaps.join("; "));
    }
}

/// Which wake-up strategy to make the default, and why.
#[derive(Debug, Serialize)]
struct Advice {
    default: &'static str,
    reason: String,
}

/// Sleep + poll wins only if its p99 holds against the WaitSet's in every case measured under
/// load, and if it costs the readers at most 1.5× the CPU (DESIGN §9: spinning starves solvers).
fn recommend(results: &[CaseResult], sched: Schedule) -> Advice {
    if !(sched.has(Mode::Wait) && sched.has(Mode::Sleep)) {
        return Advice {
            default: Mode::Wait.label(),
            reason: "only one strategy was measured (use --wake both)".into(),
        };
    }
    let pairs: Vec<_> = results
        .iter()
        .filter_map(|r| Some((r, r.row(Mode::Wait)?, r.row(Mode::Sleep)?)))
        .collect();
    let tail_holds = |loaded: bool| {
        pairs
            .iter()
            .filter(|(r, ..)| r.load == loaded)
            .all(|(_, w, s)| s.latency.p99_ns <= w.latency.p99_ns)
    };
    let cpu_ok = pairs
        .iter()
        .all(|(_, w, s)| s.reader_cpu_per_tick_ns <= 1.5 * w.reader_cpu_per_tick_ns);
    let loaded = results.iter().any(|r| r.load);
    let figures = pairs
        .iter()
        .map(|(r, w, s)| {
            format!(
                "N={}{}: p99 {:.0} vs {:.0} µs, CPU {:.1} vs {:.1} µs/tick",
                r.n,
                if r.load { " loaded" } else { "" },
                us(w.latency.p99_ns),
                us(s.latency.p99_ns),
                w.reader_cpu_per_tick_ns / 1e3,
                s.reader_cpu_per_tick_ns / 1e3
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let mut against = Vec::new();
    if !loaded {
        against.push("it was not measured under load (run with --load)");
    } else if !tail_holds(true) {
        against.push("its p99 under load is worse than the WaitSet's");
    }
    if !tail_holds(false) {
        against.push("its p99 without load is worse than the WaitSet's");
    }
    if !cpu_ok {
        against
            .push("it costs the readers more than 1.5× the WaitSet's CPU, which the solvers need");
    }
    let (default, why) =
        if against.is_empty() {
            (
            Mode::Sleep,
            "sleep + poll keeps a p99 no worse than the WaitSet's, with and without load, at a CPU \
             cost within 1.5×"
                .to_string(),
        )
        } else {
            (
            Mode::Wait,
            format!("the WaitSet stays: sleep + poll wins only if its tail holds and its CPU stays \
                     within 1.5×, and {}", against.join("; ")),
        )
        };
    Advice {
        default: default.label(),
        reason: format!("{why} (WaitSet vs sleep + poll: {figures})"),
    }
}

fn print_summary(results: &[CaseResult], advice: &Advice) {
    println!();
    println!(
        "summary, UDS / iceoryx2 (WaitSet, or sleep + poll if only that ran), in the same runs:"
    );
    println!(
        "{:>6} {:>4} {:>8} {:>14} {:>14} {:>14} {:>14}",
        "N", "P", "load", "plant CPU p50", "plant CPU p99", "latency p50", "latency p99"
    );
    for r in results {
        let (Some(i), Some(u)) = (r.reference(), r.row(Mode::Uds)) else {
            continue;
        };
        println!(
            "{:>6} {:>4} {:>8} {:>13.1}× {:>13.1}× {:>13.2}× {:>13.2}×",
            r.n,
            r.readers,
            if r.load { "yes" } else { "no" },
            ratio(u.publisher_cpu.p50_ns, i.publisher_cpu.p50_ns),
            ratio(u.publisher_cpu.p99_ns, i.publisher_cpu.p99_ns),
            ratio(u.latency.p50_ns, i.latency.p50_ns),
            ratio(u.latency.p99_ns, i.latency.p99_ns)
        );
    }
    println!(
        "recommended default wake-up: {}: {}",
        advice.default, advice.reason
    );
}

// ---------------------------------------------------------------------------------------------
// The reader processes
// ---------------------------------------------------------------------------------------------

pub fn reader_main(args: ReaderArgs) -> ExitCode {
    match run_reader(&args) {
        Ok(report) => match serde_json::to_string(&report) {
            Ok(line) => {
                println!("{line}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: reader {}: {e}", args.index);
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("error: bench delivery reader {}: {e}", args.index);
            ExitCode::FAILURE
        }
    }
}

fn run_reader(a: &ReaderArgs) -> Result<ReaderReport, String> {
    let domain = Domain::new(&a.domain, a.readers, false).map_err(|e| e.to_string())?;
    let node = domain
        .node(&format!("reader-{}", a.index))
        .map_err(|e| e.to_string())?;
    let rx = domain
        .state_rx(&node, AGENT_BUFFER)
        .map_err(|e| e.to_string())?;
    let waitset_setup_ns = waitset_setup_cost(&rx);
    let socket = uds_connect(&a.socket)?;
    let mut buf = Box::new(SwarmState::default());
    let mut r = Reader::new(a);
    r.report.waitset_setup_ns = waitset_setup_ns;
    r.cpu_mark = thread_cpu_ns();
    while !r.done && !termination_requested() {
        match r.sched.mode(r.next) {
            Mode::Wait => r.wait_block(&rx)?,
            Mode::Sleep => r.sleep_tick(&rx)?,
            Mode::Uds => r.uds_tick(&socket, &mut buf)?,
        }
    }
    tracing::debug!(
        reader = a.index,
        next = r.next,
        end = ?r.end,
        termination = termination_requested(),
        "reader ends"
    );
    r.report.rusage_ns = rusage_ns();
    Ok(r.report)
}

/// Thread CPU of one `react` call that builds a WaitSet, waits with a zero time-out and tears it
/// down, averaged over a few calls.
fn waitset_setup_cost(rx: &StateRx) -> u64 {
    const TRIES: u64 = 20;
    let t0 = thread_cpu_ns();
    for _ in 0..TRIES {
        let source = Source {
            listener: rx.listener(),
            deadline: None,
        };
        let _ = react(&[source], Duration::ZERO, |_| Flow::Stop);
    }
    thread_cpu_ns().saturating_sub(t0) / TRIES
}

/// A reader's state: what it expects next, and what it measured. Allocated in [`Reader::new`].
struct Reader {
    sched: Schedule,
    /// Its share of the UAVs.
    lo: usize,
    hi: usize,
    lead_ns: u64,
    poll_max_ns: u64,
    /// The next tick it expects.
    next: u64,
    /// The plant's tick epoch, from the first sample's `ideal_ns`.
    epoch: Option<u64>,
    done: bool,
    /// Why it is done.
    end: Option<&'static str>,
    /// Thread CPU at the end of the last processed sample.
    cpu_mark: u64,
    timeouts: u32,
    sink: f64,
    report: ReaderReport,
}

impl Reader {
    fn new(a: &ReaderArgs) -> Self {
        let share = |i: usize| i * a.n / a.readers.max(1);
        let capacity = a.ticks as usize + 1;
        Self {
            sched: Schedule::new(a.wake, a.block),
            lo: share(a.index),
            hi: share(a.index + 1),
            lead_ns: a.lead_us * 1000,
            poll_max_ns: a.poll_max_us * 1000,
            next: 0,
            epoch: None,
            done: false,
            end: None,
            cpu_mark: 0,
            timeouts: 0,
            sink: 0.0,
            report: ReaderReport {
                index: a.index,
                latency_ns: std::array::from_fn(|_| Vec::with_capacity(capacity)),
                gaps: Vec::with_capacity(KEPT_GAPS),
                ..Default::default()
            },
        }
    }

    fn finish(&mut self, why: &'static str) {
        self.done = true;
        self.end = Some(why);
    }

    /// Reads this reader's share of `s`, stamps the latency and charges the CPU since the last
    /// sample to the mode of `s`'s tick.
    fn on_sample(&mut self, s: &SwarmState) {
        if s.is_end() {
            self.finish("end sample");
            return;
        }
        let t = s.tick;
        if t < self.next {
            self.report.stale += 1;
            return;
        }
        let hi = self.hi.min(s.n as usize);
        let lo = self.lo.min(hi);
        let sum: f64 = s.uavs[lo..hi].iter().map(|u| u.x + u.y + u.vx + u.vy).sum();
        let now = monotonic_ns();
        self.sink += std::hint::black_box(sum);
        let cpu = thread_cpu_ns();
        if t > self.next && self.report.gaps.len() < KEPT_GAPS {
            self.report.gaps.push(t);
        }
        self.report.skipped += t - self.next;
        self.report.samples += 1;
        self.next = t + 1;
        self.timeouts = 0;
        if self.epoch.is_none() && s.ideal_ns >= t * PERIOD_NS {
            self.epoch = Some(s.ideal_ns - t * PERIOD_NS);
        }
        if t >= self.sched.warm_up() {
            let m = self.sched.mode(t).idx();
            let lat = &mut self.report.latency_ns[m];
            if lat.len() < lat.capacity() {
                lat.push(now.saturating_sub(s.publish_ns));
            }
            self.report.cpu_ns[m] += cpu.saturating_sub(self.cpu_mark);
            self.report.cpu_samples[m] += 1;
        }
        self.cpu_mark = cpu;
    }

    /// Processes every buffered iceoryx2 sample; returns how many.
    fn drain_samples(&mut self, rx: &StateRx) -> Result<usize, String> {
        let mut count = 0;
        while let Some(s) = rx.receive().map_err(|e| e.to_string())? {
            self.on_sample(s.payload());
            count += 1;
        }
        Ok(count)
    }

    fn timed_out(&mut self) -> Result<(), String> {
        self.timeouts += 1;
        if self.timeouts >= MAX_TIMEOUTS {
            return Err(format!("no state sample for {MAX_TIMEOUTS} s"));
        }
        Ok(())
    }

    /// A block of WaitSet ticks: one WaitSet (the agents' `react` loop) until the next tick
    /// expected belongs to another mode.
    fn wait_block(&mut self, rx: &StateRx) -> Result<(), String> {
        drain_listener(rx)?;
        self.drain_samples(rx)?;
        if self.done || self.sched.mode(self.next) != Mode::Wait {
            return Ok(());
        }
        let mut failure = None;
        let source = Source {
            listener: rx.listener(),
            deadline: None,
        };
        let end = react(&[source], RX_TIMEOUT, |wake| {
            let step = match wake {
                Wake::Event { .. } => self.drain_samples(rx).map(|_| ()),
                Wake::MissedDeadline { .. } | Wake::Timeout => self.timed_out(),
            };
            if let Err(e) = step {
                failure = Some(e);
                return Flow::Stop;
            }
            if self.done || self.sched.mode(self.next) != Mode::Wait {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .map_err(|e| e.to_string())?;
        // The tear-down belongs to this block, not to the next mode's first tick.
        let cpu = thread_cpu_ns();
        if self.next > self.sched.warm_up() {
            self.report.cpu_ns[Mode::Wait.idx()] += cpu.saturating_sub(self.cpu_mark);
        }
        self.cpu_mark = cpu;
        if end == ReactEnd::TerminationRequest {
            self.finish("termination request (WaitSet)");
        }
        failure.map_or(Ok(()), Err)
    }

    /// One sleep + poll tick: sleep until `lead` before the tick's known time, then yield-poll;
    /// block on the listener if the sample is more than `poll_max` late.
    fn sleep_tick(&mut self, rx: &StateRx) -> Result<(), String> {
        // Wake-ups of earlier samples, so that none is left for a later WaitSet block.
        drain_listener(rx)?;
        if self.drain_samples(rx)? > 0 {
            return Ok(());
        }
        let Some(epoch) = self.epoch else {
            return self.block_until_sample(rx);
        };
        let due = epoch + self.next * PERIOD_NS;
        MonotonicClock::default().sleep_until(due.saturating_sub(self.lead_ns));
        let give_up = due + self.poll_max_ns;
        while self.drain_samples(rx)? == 0 {
            if monotonic_ns() > give_up {
                self.report.fallbacks += 1;
                return self.block_until_sample(rx);
            }
            self.report.polls += 1;
            std::thread::yield_now();
        }
        Ok(())
    }

    /// Blocks on the state event until a sample arrives (bounded).
    fn block_until_sample(&mut self, rx: &StateRx) -> Result<(), String> {
        while self.drain_samples(rx)? == 0 {
            let woken = rx
                .listener()
                .timed_wait(|_| {}, RX_TIMEOUT)
                .map_err(|e| format!("waiting on the state event: {e:?}"))?;
            if termination_requested() {
                self.finish("termination request");
                return Ok(());
            }
            if woken == 0 {
                self.timed_out()?;
            }
        }
        Ok(())
    }

    /// One socket tick: block in `recv()` for one whole sample.
    fn uds_tick(&mut self, fd: &OwnedFd, buf: &mut SwarmState) -> Result<(), String> {
        match recv_packet(fd, buf)? {
            Received::Packet(len) => {
                let n = buf.n as usize;
                if len < HEADER || n > MAX_UAVS || len != wire_len(n) {
                    return Err(format!("a {len}-byte packet does not hold {n} UAVs"));
                }
                self.on_sample(buf);
            }
            Received::TimedOut => self.timed_out()?,
            Received::Interrupted => {}
            Received::Closed => self.finish("socket closed"),
        }
        Ok(())
    }
}

/// Takes every pending wake-up of the state event, without blocking.
fn drain_listener(rx: &StateRx) -> Result<(), String> {
    rx.listener()
        .try_wait(|_| {})
        .map(|_| ())
        .map_err(|e| format!("draining the state event: {e:?}"))
}

// ---------------------------------------------------------------------------------------------
// Clocks and sockets (libc)
// ---------------------------------------------------------------------------------------------

fn timespec_ns(ts: &libc::timespec) -> u64 {
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of the calling thread, ns.
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; this clock always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    timespec_ns(&ts)
}

fn rusage(who: libc::c_int) -> libc::rusage {
    // SAFETY: all-zero bytes are a valid rusage (integers only).
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    unsafe { libc::getrusage(who, &mut ru) };
    ru
}

/// User + system CPU of this process, ns.
fn rusage_ns() -> u64 {
    let ru = rusage(libc::RUSAGE_SELF);
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// Minor page faults of the calling thread so far.
fn minor_faults() -> u64 {
    rusage(libc::RUSAGE_THREAD).ru_minflt as u64
}

/// The host's 1-minute load average (NaN if unknown).
fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Removes the files of earlier benches that were SIGKILLed (their run ids hold their pid).
fn sweep_dead_runs() {
    let roots = PathBuf::from(Domain::root_for("bdl"));
    let Some(Ok(dir)) = roots.parent().map(std::fs::read_dir) else {
        return;
    };
    for entry in dir.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let pid = name.strip_prefix("bdl-").and_then(|r| r.split('-').next());
        if let Some(pid) = pid.filter(|p| !Path::new("/proc").join(p).exists()) {
            tracing::debug!(run = %name, pid, "removing the files of a dead bench");
            Domain::remove_files(&name);
        }
    }
}

fn os_error(what: &str) -> String {
    format!("{what}: {}", std::io::Error::last_os_error())
}

fn seqpacket_socket() -> Result<OwnedFd, String> {
    // SAFETY: plain socket(2); the descriptor is checked, then owned.
    let fd = unsafe { libc::socket(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0) };
    if fd < 0 {
        return Err(os_error("socket(AF_UNIX, SOCK_SEQPACKET)"));
    }
    // SAFETY: `fd` is a fresh descriptor that nothing else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

fn socket_address(path: &Path) -> Result<libc::sockaddr_un, String> {
    let mut addr = libc::sockaddr_un {
        sun_family: libc::AF_UNIX as libc::sa_family_t,
        sun_path: [0; 108],
    };
    let bytes = path.as_os_str().as_bytes();
    if bytes.len() >= addr.sun_path.len() {
        return Err(format!("socket path too long: {}", path.display()));
    }
    for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
        *d = *s as libc::c_char;
    }
    Ok(addr)
}

fn set_option<T>(fd: &OwnedFd, name: libc::c_int, value: &T) -> Result<(), String> {
    // SAFETY: `value` points to a live T of the given size, as the option expects.
    let rc = unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            libc::SOL_SOCKET,
            name,
            (value as *const T).cast(),
            std::mem::size_of::<T>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        return Err(os_error("setsockopt"));
    }
    Ok(())
}

const SECOND: libc::timeval = libc::timeval {
    tv_sec: 1,
    tv_usec: 0,
};

fn uds_listen(path: &Path) -> Result<OwnedFd, String> {
    let fd = seqpacket_socket()?;
    let addr = socket_address(path)?;
    let len = std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes.
    let rc = unsafe {
        libc::bind(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_un).cast(),
            len,
        )
    };
    if rc != 0 {
        return Err(os_error(&format!("bind {}", path.display())));
    }
    // SAFETY: `fd` is a bound socket.
    if unsafe { libc::listen(fd.as_raw_fd(), 64) } != 0 {
        return Err(os_error("listen"));
    }
    Ok(fd)
}

/// One pending connection, or `None` after 50 ms without one. The plant's side of it gets a
/// send buffer for a few whole samples, and a send time-out.
fn uds_accept(listener: &OwnedFd) -> Result<Option<OwnedFd>, String> {
    let mut pfd = libc::pollfd {
        fd: listener.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: `pfd` is one valid pollfd.
    if unsafe { libc::poll(&mut pfd, 1, 50) } <= 0 {
        return Ok(None);
    }
    // SAFETY: accept4 on a listening socket; null address arguments are allowed.
    let fd = unsafe {
        libc::accept4(
            listener.as_raw_fd(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            libc::SOCK_CLOEXEC,
        )
    };
    if fd < 0 {
        return Err(os_error("accept"));
    }
    // SAFETY: `fd` is a fresh descriptor that nothing else owns.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    let sndbuf = (4 * std::mem::size_of::<SwarmState>()) as libc::c_int;
    set_option(&fd, libc::SO_SNDBUF, &sndbuf)?;
    set_option(&fd, libc::SO_SNDTIMEO, &SECOND)?;
    Ok(Some(fd))
}

fn uds_connect(path: &Path) -> Result<OwnedFd, String> {
    let fd = seqpacket_socket()?;
    let addr = socket_address(path)?;
    let len = std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes.
    let rc = unsafe {
        libc::connect(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_un).cast(),
            len,
        )
    };
    if rc != 0 {
        return Err(os_error(&format!("connect {}", path.display())));
    }
    set_option(&fd, libc::SO_RCVTIMEO, &SECOND)?;
    Ok(fd)
}

/// Sends the first `len` bytes of `s` as one packet; `false` if the socket was full.
fn send_packet(
    fd: &OwnedFd,
    s: &SwarmState,
    len: usize,
    flags: libc::c_int,
) -> Result<bool, String> {
    debug_assert!(len <= std::mem::size_of::<SwarmState>());
    // SAFETY: `s` is a live, fully initialised #[repr(C)] value without padding, of at least
    // `len` bytes.
    let sent = unsafe {
        libc::send(
            fd.as_raw_fd(),
            (s as *const SwarmState).cast(),
            len,
            flags | libc::MSG_NOSIGNAL,
        )
    };
    if sent == len as isize {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if sent < 0 && e.kind() == std::io::ErrorKind::WouldBlock {
        return Ok(false);
    }
    Err(format!("send to a reader: {e}"))
}

enum Received {
    Packet(usize),
    TimedOut,
    Interrupted,
    Closed,
}

/// Blocks (up to the socket's time-out) for one packet, written into `buf`.
fn recv_packet(fd: &OwnedFd, buf: &mut SwarmState) -> Result<Received, String> {
    // SAFETY: `buf` is a valid, writable SwarmState of the given size, and any bytes make a valid
    // SwarmState (integers and floats only).
    let got = unsafe {
        libc::recv(
            fd.as_raw_fd(),
            (buf as *mut SwarmState).cast(),
            std::mem::size_of::<SwarmState>(),
            0,
        )
    };
    if got > 0 {
        return Ok(Received::Packet(got as usize));
    }
    if got == 0 {
        return Ok(Received::Closed);
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock => Ok(Received::TimedOut),
        std::io::ErrorKind::Interrupted => Ok(Received::Interrupted),
        _ => Err(format!("recv: {e}")),
    }
}
