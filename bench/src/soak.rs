//! Crash-hygiene soak: K cycles of starting a run, SIGKILLing one of its processes (launcher,
//! plant, agent, agent host, monitor or the tunnel of a run over a link, drawn from a seed) and starting the next run, whose start
//! must sweep what the killed one left. It reports what is left after the last clean-up (must be
//! nothing), the records `encircle report` cannot read, and how long each clean-up took: from the
//! next start's spawn to the moment the killed run's last file was gone (0 when its own launcher,
//! still alive after a child's kill, removed them at its end).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use encircle_runtime::paths::RunDir;
use encircle_runtime::service::Domain;

use crate::encircle::binary;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Cycles of start → SIGKILL → next start.
    #[arg(long, default_value_t = 10)]
    pub cycles: usize,
    /// Seed of the victims and of the kill times.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Realtime seconds of each run (its kill comes within the first few).
    #[arg(long, default_value_t = 6.0)]
    pub duration: f64,
}

/// The process a cycle kills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Victim {
    Launcher,
    Plant,
    Agent,
    AgentHost,
    Monitor,
    /// The near side's tunnel of a run over a loopback Zenoh link (`scenarios/link-paper.toml`).
    Tunnel,
}

const VICTIMS: [Victim; 6] = [
    Victim::Launcher,
    Victim::Plant,
    Victim::Agent,
    Victim::AgentHost,
    Victim::Monitor,
    Victim::Tunnel,
];

impl Victim {
    /// What the run it is drawn for adds to `encircle run`: hosts of two UAVs, so that a host can
    /// be killed; a link, so that a tunnel can.
    fn run_args(self) -> Result<Vec<String>, String> {
        Ok(match self {
            Self::AgentHost => vec!["--set".into(), "swarm.agents_per_process=2".into()],
            Self::Tunnel => {
                let link = encircle_tools::shipped_scenario("link-paper.toml")
                    .ok_or("scenarios/link-paper.toml not found: run from the repository")?;
                vec![link.display().to_string()]
            }
            _ => Vec::new(),
        })
    }
}

/// SplitMix64: a seeded stream, enough to draw victims and delays reproducibly.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// One cycle's outcome.
struct Cycle {
    id: String,
    victim: Victim,
    record: PathBuf,
    /// Files of the killed run left when the next start began.
    left_at_next_start: u64,
    cleanup: Duration,
}

/// Files and bytes of domain `key` on the host: `/dev/shm/<prefix>*` and its run directory.
fn leftover(key: &str) -> (u64, u64) {
    let prefix = Domain::prefix_for(key);
    let mut n = 0;
    let mut bytes = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                n += 1;
                bytes += e.metadata().map_or(0, |m| m.len());
            }
        }
    }
    let (dn, db) = tree(RunDir::new(key).root());
    let dir_itself = u64::from(RunDir::new(key).exists());
    (n + dn + dir_itself, bytes + db)
}

fn tree(dir: &Path) -> (u64, u64) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return (0, 0);
    };
    entries.flatten().fold((0, 0), |(n, b), e| {
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            let (n2, b2) = tree(&e.path());
            (n + n2 + 1, b + b2)
        } else {
            (n + 1, b + e.metadata().map_or(0, |m| m.len()))
        }
    })
}

/// Starts a realtime run fit for killing `victim` (see [`Victim::run_args`]).
fn start(
    bin: &Path,
    id: &str,
    record: &Path,
    duration: f64,
    victim: Victim,
) -> Result<Child, String> {
    let mut cmd = Command::new(bin);
    cmd.arg("run")
        .args(victim.run_args()?)
        .args(["--mode", "realtime", "--quiet", "--run-id", id])
        .arg("--duration")
        .arg(duration.to_string())
        .arg("--record")
        .arg(record);
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("{}: {e}", bin.display()))
}

/// The pid of the victim in run `id`, once it is up (at most 30 s).
fn victim_pid(id: &str, victim: Victim, launcher: u32) -> Option<u32> {
    let domain = Domain::new(id, 3, false).ok()?;
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        // The run is up once its plant is.
        if domain.node_pid("plant").ok().flatten().is_some() {
            let pid = match victim {
                Victim::Launcher => Some(launcher),
                Victim::Plant => domain.node_pid("plant").ok().flatten(),
                Victim::Monitor => domain.node_pid("monitor").ok().flatten(),
                Victim::Tunnel => domain.node_pid("tunnel-near").ok().flatten(),
                Victim::Agent | Victim::AgentHost => {
                    domain.agent_node(0).ok().flatten().map(|(p, _)| p)
                }
            };
            if pid.is_some() {
                return pid;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// Waits for `child` to end, at most `limit`; SIGKILLs it past that.
fn reap(child: &mut Child, limit: Duration) {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if matches!(child.try_wait(), Ok(Some(_))) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Polls until the files of `key` are gone (at most 30 s); the time it took.
fn wait_clean(key: &str, since: Instant) -> Duration {
    let deadline = Instant::now() + Duration::from_secs(30);
    while leftover(key).0 > 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(2));
    }
    since.elapsed()
}

pub fn main(a: Args) -> ExitCode {
    match soak(&a) {
        Ok(clean) if clean => ExitCode::SUCCESS,
        Ok(_) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn soak(a: &Args) -> Result<bool, String> {
    let bin = binary()?;
    let scratch = std::env::temp_dir().join(format!("encircle-soak-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
    let mut rng = Rng(a.seed);
    let mut cycles: Vec<Cycle> = Vec::new();
    println!("cycle  victim     left at next start  clean-up");
    for k in 0..=a.cycles {
        let id = format!("soak-{}-{k}", std::process::id());
        let record = scratch.join(format!("{k}.mcap"));
        let victim = VICTIMS[rng.below(VICTIMS.len())];
        let spawned = Instant::now();
        let mut child = start(&bin, &id, &record, a.duration, victim)?;
        if let Some(prev) = cycles.last_mut() {
            prev.left_at_next_start = leftover(&prev.id).0;
            prev.cleanup = wait_clean(&prev.id, spawned);
            print_cycle(k - 1, prev);
        }
        if k == a.cycles {
            // The last start is only the next start of the last killed run.
            reap(&mut child, Duration::from_secs_f64(a.duration + 60.0));
            break;
        }
        let pid = victim_pid(&id, victim, child.id());
        std::thread::sleep(Duration::from_millis(500 + rng.below(2000) as u64));
        match pid {
            // SAFETY: kill(2) only sends a signal, to a process of the run this benchmark started.
            Some(pid) => unsafe {
                libc::kill(pid as i32, libc::SIGKILL);
            },
            None => {
                reap(&mut child, Duration::ZERO);
                return Err(format!(
                    "cycle {k}: no {victim:?} of run {id} found to kill"
                ));
            }
        }
        reap(&mut child, Duration::from_secs_f64(a.duration + 60.0));
        cycles.push(Cycle {
            id,
            victim,
            record,
            left_at_next_start: 0,
            cleanup: Duration::ZERO,
        });
    }
    Ok(summarise(&bin, &cycles, &scratch))
}

fn print_cycle(k: usize, c: &Cycle) {
    println!(
        "{k:>5}  {:<10} {:>12} files  {:>7.1} ms{}",
        format!("{:?}", c.victim),
        c.left_at_next_start,
        c.cleanup.as_secs_f64() * 1e3,
        if c.left_at_next_start == 0 {
            " (its own launcher cleaned up)"
        } else {
            ""
        }
    );
}

/// Prints the figures; whether nothing leaked.
fn summarise(bin: &Path, cycles: &[Cycle], scratch: &Path) -> bool {
    let (mut files, mut bytes) = (0, 0);
    for c in cycles {
        for key in [c.id.clone(), Domain::far_key(&c.id)] {
            let (n, b) = leftover(&key);
            files += n;
            bytes += b;
        }
    }
    let mut missing = 0;
    let mut unreadable = 0;
    for c in cycles {
        if !c.record.exists() {
            missing += 1;
            continue;
        }
        let ok = Command::new(bin)
            .args(["report", "--no-plots", "--format", "json"])
            .arg(&c.record)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        unreadable += usize::from(!ok);
    }
    let mut times: Vec<f64> = cycles
        .iter()
        .filter(|c| c.left_at_next_start > 0)
        .map(|c| c.cleanup.as_secs_f64() * 1e3)
        .collect();
    let swept = times.len();
    let max = times.iter().copied().fold(f64::NAN, f64::max);
    let p50 = crate::encircle::median(&mut times);
    println!("cycles: {}", cycles.len());
    println!("leaked after the last clean-up: {files} files, {bytes} bytes");
    println!(
        "records encircle report cannot read: {unreadable} of {} ({missing} missing)",
        cycles.len() - missing
    );
    println!(
        "clean-up by the next start ({swept} cycles): p50 {p50:.1} ms, max {max:.1} ms \
         (spawn of the next run to the killed run's last file gone)"
    );
    let _ = std::fs::remove_dir_all(scratch);
    files == 0
}
