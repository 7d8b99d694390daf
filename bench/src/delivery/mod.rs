//! `encircle-bench delivery`: how the state sample reaches the agent hosts.
//!
//! # Method
//!
//! For each swarm size N, the bench process acts as the plant: it publishes one state sample every
//! T = 10 ms (100 Hz), sleeping to absolute deadlines `epoch + k·T`. It starts P reader processes
//! (`encircle-bench delivery-reader`, hidden; by default P = min(N, 10)), which model agent hosts:
//! reader i reads only its share `[i·N/P, (i+1)·N/P)` of the UAVs (it sums their positions and
//! velocities, so that the read is real) and then stamps the latency `now − publish_ns` on
//! CLOCK_MONOTONIC.
//!
//! Every tick goes over exactly one of these *modes*, which take turns in blocks of `--block` ticks
//! (10 by default), so that machine noise hits all of them alike:
//!
//! - **iceoryx2, WaitSet**: `StateTx::publish` (as the plant does it: loan, zero the whole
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
//!   loan plus the zeroing of the whole 98 KB sample), the fill,
//!   and from the end of the fill to the return (send + notify).
//!
//! The first cycle of blocks is a warm-up and is not counted. Readers print one JSON line with
//! their raw latencies at exit; the bench merges them into [`LatencyHistogram`]s. `--load` measures
//! every N a second time with two busy threads competing for the cores.

mod plant;
mod print;
mod reader;
mod spawn;
mod sys;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::msg::{StateHeader, UavState, MAX_UAVS};
use encircle_runtime::paths::RunDir;
use encircle_runtime::service::{termination_requested, Domain};
use encircle_runtime::timing::LatencySummary;
use serde::{Deserialize, Serialize};

use plant::{merge, Plant};
use print::{print_case, print_summary, recommend};
pub use reader::reader_main;
use spawn::{Burner, Readers};
use sys::uds_listen;

/// The plant period, ns (100 Hz).
const PERIOD_NS: u64 = 10_000_000;
/// Bytes of the sample before the UAV entries.
const HEADER: usize = std::mem::offset_of!(Packet, uavs);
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

/// The socket's packet: the header and the entries, contiguous; sent up to the N-th entry.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct Packet {
    head: StateHeader,
    uavs: [UavState; MAX_UAVS],
}

impl Default for Packet {
    fn default() -> Self {
        Self {
            head: StateHeader::default(),
            uavs: [UavState::default(); MAX_UAVS],
        }
    }
}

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

/// One reader process of `delivery` (started by it, not by hand).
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
    /// Inside `StateTx::publish`, wall ns: the call → the start of the fill (the loan of the N
    /// entries).
    loan: LatencySummary,
    fill: LatencySummary,
    send_and_notify: LatencySummary,
    /// Zeroing a private, cache-hot sample of `MAX_UAVS` entries (what every publish did before
    /// the sample was sized to N), thread CPU ns.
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
    let dir = RunDir::new(&run_id);
    std::fs::create_dir_all(dir.root()).map_err(|e| format!("{}: {e}", dir.root().display()))?;
    let socket = dir.file("uds");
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

/// Bytes on the wire for `n` UAVs: the header and `n` entries.
fn wire_len(n: usize) -> usize {
    HEADER + n * std::mem::size_of::<UavState>()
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
    let Ok(dir) = std::fs::read_dir(RunDir::all_runs()) else {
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
