//! `encircle-bench delivery`: how the state sample reaches the agent hosts.
//!
//! # Method
//!
//! For each swarm size N, the bench process acts as the plant: it publishes one state sample every
//! T = 10 ms (100 Hz), sleeping to absolute deadlines `epoch + k·T`. It starts P reader processes
//! (`encircle-bench delivery-reader`, hidden; by default P = min(N, 10)), which model agent hosts:
//! reader i reads only its share `[i·N/P, (i+1)·N/P)` of the UAVs (it sums their positions and
//! velocities, so that the read is real) and then stamps the latency `now − publish_ns` on
//! CLOCK_MONOTONIC. The readers run with a timer slack of 1 µs, so that the modes that sleep to an
//! absolute time wake on it.
//!
//! Every tick goes over exactly one *mode*; the modes `--wake` names (comma-separated, the socket
//! baseline always added, second) take turns in blocks of `--block` ticks (10 by default), so that
//! machine noise hits all of them alike:
//!
//! - **iceoryx2, WaitSet** (`wait`): `StateTx::publish` (as the plant does it: loan a slice of
//!   N entries, write them and the header in place, send, notify); each reader blocks on the
//!   state event in a WaitSet (`service::react`, the agents' loop) and reads the sample in place.
//! - **iceoryx2, sleep + yield-poll** (`sleep`): the same publish; each reader sleeps
//!   (`clock_nanosleep(TIMER_ABSTIME)`) until `--lead-us` before the tick's known time (the epoch
//!   comes from the first sample's `ideal_ns`), then polls `receive()` with `sched_yield` between
//!   tries. After `--poll-max-us` past the tick's time it gives up and blocks on the listener.
//! - **iceoryx2, learned time** (`learn`): the same publish; each reader learns when the plant
//!   publishes with the agents' own learner (`encircle_runtime::wake::Schedule`: a low quantile
//!   of `publish_ns − ideal_ns` over its last 32 iceoryx2 samples of any mode), sleeps until `--margin-us` before that, polls `receive()` for at most `--spin-us`
//!   (`--pause`: `sched_yield` between polls, `spin_loop`, or a 10 µs nap), then blocks on the
//!   listener (`timed_wait`). A reader that got its sample by polling leaves the wake-up pending:
//!   iceoryx2 0.10 does not signal a listener whose last notification is still untaken (its
//!   notification state is NOTIFIED), so the plant's notify to a reader that polled costs a
//!   compare-and-swap instead of a `sendto`. **learned, drained** (`learn-drain`, not in the
//!   default list) takes every wake-up, as `sleep` does, to measure that saving alone.
//! - **iceoryx2-sem, sem_wait** (`sem`): a service type of the bench's own, `ipc::Service` in all
//!   but the event, which is iceoryx2's `SemaphoreShmCountingBitSet` (a process-shared POSIX
//!   semaphore in shared memory): separate pub-sub and event services of that type, same payload
//!   and parameters, published by the same steps as `StateTx::publish`. A notify is `sem_post`:
//!   an atomic increment, and a futex wake only if the reader is blocked. Readers block in
//!   `sem_wait` (`blocking_wait`: the semaphore's timed wait in iceoryx2 0.10 is an adaptive busy
//!   wait, and it has no descriptor for a WaitSet).
//! - **iceoryx2-sem, learned time** (`sem-learn`): the semaphore service with the learned time;
//!   its fallback blocks in `sem_wait`.
//! - **Unix domain socket** (the baseline): one `SOCK_SEQPACKET` connection per reader. The plant
//!   writes the same header and N entries into its buffer once, then sends those bytes to every
//!   reader (non-blocking: a full socket is a drop, counted). Each reader blocks in `recv()`.
//!   SEQPACKET rather than STREAM: it keeps message boundaries, so a whole sample (up to 96 KB)
//!   arrives in one `recv()` with no framing or partial reads, and it is connection-oriented like a
//!   stream, so a dead peer shows as end-of-file.
//!
//! Every mode keeps the agents' guarantees: one wake-up per reader and tick (counted: `waits`),
//! the realtime buffer (the oldest sample dropped), and no busy core when idle (a polling reader
//! polls a bounded time per tick, then blocks).
//!
//! Measured:
//! - the plant's CPU time to deliver one tick to all P readers (`CLOCK_THREAD_CPUTIME_ID` around the
//!   delivery), and its minor page faults;
//! - the wake-to-read latency of every reader, per mode;
//! - each reader's CPU per tick, per mode: the thread CPU clock between two processed samples is
//!   charged to the mode of the second (sleeping and polling included). `getrusage` of each reader
//!   at exit is reported as a cross-check; also its blocking waits, polls and fall-backs per tick;
//! - inside the publish, per service type, wall times: from the call to the first entry written
//!   (the loan of the N entries), the fill (to the last entry), and from there to the return
//!   (the header, send + notify); and, for comparison, a cache-hot memset of a sample of
//!   `MAX_UAVS` entries, which every publish zeroed before the sample was sized to N.
//!
//! The first cycle of blocks is a warm-up and is not counted. Readers print one JSON line with
//! their raw latencies at exit; the bench merges them into [`LatencyHistogram`]s. `--load` measures
//! every N a second time with two busy threads competing for the cores. `--repeat R` (3 by
//! default) runs the whole measurement R times; the tables show, per case and mode, the median
//! over the runs of each figure, and the ratios UDS / mode are computed from those medians. The
//! recommendation (module `advice`) applies a stated rule to them. `--json` writes every run and
//! the medians.
//!
//! [`LatencyHistogram`]: encircle_runtime::timing::LatencyHistogram

mod advice;
mod plant;
mod print;
mod reader;
mod runs;
mod schedule;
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

use advice::recommend;
use encircle_runtime::service::sem::SemServices;
use plant::{merge, Plant};
use print::{print_case, print_summary};
pub use reader::reader_main;
use runs::merge_runs;
pub use schedule::WakeChoice;
use schedule::{Mode, Schedule, DEFAULT_WAKE, MODES, NMODES};
use spawn::{Burner, Readers};
use sys::uds_listen;

/// The plant period, ns (100 Hz).
const PERIOD_NS: u64 = 10_000_000;
/// Bytes of the sample before the UAV entries.
const HEADER: usize = std::mem::offset_of!(Packet, uavs);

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
    /// Measured seconds per N and run (after a warm-up cycle), shared by the modes.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Wake-up strategies of the iceoryx2 readers to measure, comma-separated; the socket
    /// baseline always runs.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = DEFAULT_WAKE)]
    wake: Vec<WakeChoice>,
    /// Ticks per block: the modes take turns in blocks of this many ticks.
    #[arg(long, default_value_t = 10)]
    block: u64,
    /// Sleep + poll: wake this many µs before the tick's known time.
    #[arg(long, default_value_t = 300)]
    lead_us: u64,
    /// Sleep + poll: poll at most this many µs past the tick's known time, then block.
    #[arg(long, default_value_t = 1000)]
    poll_max_us: u64,
    /// Learned time: wake this many µs before the learned publish time.
    #[arg(long, default_value_t = 30)]
    margin_us: u64,
    /// Learned time: poll at most this many µs after waking, then block.
    #[arg(long, default_value_t = 200)]
    spin_us: u64,
    /// Learned time: what a reader does between two polls.
    #[arg(long, value_enum, default_value_t = Pause::Yield)]
    pause: Pause,
    /// Runs of the whole measurement; the figures printed are the medians over the runs.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Measure every N a second time under load: two busy threads competing for the cores.
    #[arg(long)]
    load: bool,
    /// Also write the figures (every run, and the medians) to this JSON file.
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
    #[arg(long, value_enum, value_delimiter = ',')]
    wake: Vec<WakeChoice>,
    #[arg(long)]
    block: u64,
    #[arg(long)]
    lead_us: u64,
    #[arg(long)]
    poll_max_us: u64,
    #[arg(long)]
    margin_us: u64,
    #[arg(long)]
    spin_us: u64,
    #[arg(long, value_enum)]
    pause: Pause,
}

/// What a polling reader of the learned time does between two polls.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pause {
    /// `sched_yield`: gives the core to any runnable task.
    Yield,
    /// `spin_loop` hints: keeps the core.
    Spin,
    /// A 10 µs `clock_nanosleep`: leaves the core, but as a sleeper, not a yielder.
    Nap,
}

impl Pause {
    fn as_arg(self) -> &'static str {
        match self {
            Self::Yield => "yield",
            Self::Spin => "spin",
            Self::Nap => "nap",
        }
    }
}

/// What a reader prints at exit (one JSON line). Arrays are indexed by [`Mode`].
#[derive(Debug, Default, Serialize, Deserialize)]
struct ReaderReport {
    index: usize,
    /// Publish → share read, ns, of every counted sample.
    latency_ns: [Vec<u64>; NMODES],
    /// Thread CPU charged to each mode, ns, and the samples it was charged over.
    cpu_ns: [u64; NMODES],
    cpu_samples: [u64; NMODES],
    /// Samples processed, warm-up included.
    samples: u64,
    /// Ticks never seen, and samples older than one already seen.
    skipped: u64,
    /// The first ticks seen after a gap (at most [`KEPT_GAPS`]).
    gaps: Vec<u64>,
    stale: u64,
    /// Polling modes: ticks that fell back to blocking, and polls (`receive()` tries).
    fallbacks: [u64; NMODES],
    polls: [u64; NMODES],
    /// Blocking waits (WaitSet wake-ups, listener waits, `recv()` calls), counted ticks only.
    waits: [u64; NMODES],
    /// The learned publish offset at exit, ns (0: none learned).
    learned_offset_ns: u64,
    /// getrusage(RUSAGE_SELF) user + system time at exit, ns.
    rusage_ns: u64,
    /// Thread CPU of one WaitSet set-up, empty wait and tear-down, ns (once per WaitSet block).
    waitset_setup_ns: u64,
}

pub fn main(args: Args) -> ExitCode {
    sweep_dead_runs();
    let sched = Schedule::new(&args.wake, args.block);
    let repeat = args.repeat.max(1);
    println!(
        "state delivery at 100 Hz, {} s measured per case and run, {repeat} run(s), blocks of {} \
         ticks taking turns: {}",
        args.seconds,
        sched.block,
        sched
            .modes()
            .iter()
            .map(|m| m.label())
            .collect::<Vec<_>>()
            .join(" → ")
    );
    let mut runs = Vec::with_capacity(repeat);
    for run in 0..repeat {
        match run_all(&args, sched, run) {
            Ok(r) => runs.push(r),
            Err(e) => {
                eprintln!("error: bench delivery, run {}: {e}", run + 1);
                return ExitCode::FAILURE;
            }
        }
    }
    let medians = merge_runs(&runs);
    for c in &medians {
        print_case(c, &args, sched);
    }
    let advice = recommend(&medians, sched);
    print_summary(&medians, sched, &advice);
    if let Some(path) = &args.json {
        let doc = serde_json::json!({ "runs": runs, "medians": medians, "recommendation": advice });
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// One run: every N, without and (with `--load`) with load.
fn run_all(args: &Args, sched: Schedule, run: usize) -> Result<Vec<CaseResult>, String> {
    let loads: &[bool] = if args.load { &[false, true] } else { &[false] };
    let mut results = Vec::new();
    for &n in &args.n {
        for &load in loads {
            let case = Case {
                index: run * 100 + results.len(),
                n: n.clamp(1, MAX_UAVS),
                readers: args.readers.unwrap_or(n.min(10)).clamp(1, 64),
                load,
                ticks: sched.warm_up() + (args.seconds * 1e9 / PERIOD_NS as f64).ceil() as u64,
                load_average: load_average(),
            };
            let r = run_case(&case, args, sched).map_err(|e| format!("N = {}: {e}", case.n))?;
            println!(
                "  run {}, N = {}{}: done (load average {:.1}; skipped {}, stale {}, UDS drops {})",
                run + 1,
                r.n,
                if load { ", under load" } else { "" },
                r.load_average,
                r.skipped,
                r.stale,
                r.uds_drops
            );
            results.push(r);
        }
    }
    Ok(results)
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
    /// Samples the readers counted in this mode (all readers).
    reader_ticks: u64,
    /// Polling modes: the share of ticks that fell back to blocking, and polls per tick.
    fallback_share: f64,
    polls_per_tick: f64,
    /// Blocking waits per reader and tick: 1 for a mode that blocks once per tick.
    waits_per_tick: f64,
}

/// Where one iceoryx2 publish spends its time, wall ns, over a case.
#[derive(Debug, Default, Serialize)]
struct SplitSummary {
    /// The call → the start of the fill: the loan of the N entries.
    loan: LatencySummary,
    /// Writing the header and the N entries.
    fill: LatencySummary,
    /// The end of the fill → the return: send and notify.
    send_and_notify: LatencySummary,
}

#[derive(Debug, Serialize)]
struct CaseResult {
    n: usize,
    readers: usize,
    load: bool,
    /// Indexed by [`Mode`]; `None` for a mode not measured.
    rows: [Option<Row>; NMODES],
    /// Load average (1 min) when the case started: other work on the host.
    load_average: f64,
    /// Inside the publish, per event concept: `StateTx::publish` (`ipc::Service`), and the same
    /// steps on the semaphore service type (none if not measured).
    split_ipc: SplitSummary,
    split_sem: Option<SplitSummary>,
    /// Zeroing a private, cache-hot sample of `MAX_UAVS` entries (what every publish did before
    /// the sample was sized to N), thread CPU ns.
    zeroing_hot: LatencySummary,
    waitset_setup_ns: u64,
    /// The readers' learned publish offset at their exit, mean, ns.
    learned_offset_ns: u64,
    skipped: u64,
    /// (reader, tick) of the first samples seen after a gap.
    gaps: Vec<(usize, u64)>,
    stale: u64,
    uds_drops: u64,
    /// The readers' getrusage total over all samples they processed, ns per sample.
    rusage_per_tick_ns: f64,
}

fn run_case(case: &Case, args: &Args, sched: Schedule) -> Result<CaseResult, String> {
    let run_id = format!("bdl-{}-{}-{}", std::process::id(), case.n, case.index);
    Domain::remove_files(&run_id);
    let _files = DomainFiles(run_id.clone());
    let domain = Domain::new(&run_id, case.n, false).map_err(|e| e.to_string())?;
    let node = domain.node("plant").map_err(|e| e.to_string())?;
    let tx = domain.state_tx(&node).map_err(|e| e.to_string())?;
    let sem = match sched.has_sem() {
        true => Some(SemServices::open(&domain, "plant-sem")?),
        false => None,
    };
    let sem_tx = sem.as_ref().map(SemServices::tx).transpose()?;
    // The node made the run's directory (private to this user).
    let socket = RunDir::new(&run_id).file("uds");
    let listener = uds_listen(&socket)?;
    let mut readers = Readers::spawn(case, args, &run_id, &socket)?;
    readers.wait_subscribed(|| tx.subscribers(), "state", case.readers)?;
    if let Some(sem) = &sem {
        readers.wait_subscribed(|| sem.subscribers(), "semaphore state", case.readers)?;
    }
    let fds = readers.accept_all(&listener, case.readers)?;
    let mut plant = Plant::new(&tx, sem_tx.as_ref(), fds, case.n, sched);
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
        let id = entry.file_name().to_string_lossy().into_owned();
        let Some(name) = RunDir::of_id(&id).read_key() else {
            continue;
        };
        let pid = name.strip_prefix("bdl-").and_then(|r| r.split('-').next());
        if let Some(pid) = pid.filter(|p| !Path::new("/proc").join(p).exists()) {
            tracing::debug!(run = %name, pid, "removing the files of a dead bench");
            Domain::remove_files(&name);
        }
    }
}
