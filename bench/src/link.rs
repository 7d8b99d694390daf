//! `encircle-bench link`: what the Zenoh link costs, against shared memory and against Zenoh's
//! own round trip, measured in the same run.
//!
//! For each K of `--hosts` and N of `--n`, each round runs a realtime scenario generated from a
//! shipped one (`paper-lmpc.toml` at N = 3, `scale-100.toml` above, with spread releases): N UAVs
//! in agent hosts of ⌊N/(K+1)⌋, the first ones on the plant's host (near: over shared memory), the
//! rest spread over K other hosts (far: each across its own tunnel to the plant host's), all
//! started by `encircle run` on this machine over loopback TCP, as a user would. Then, in the same
//! round, a plain Zenoh ping-pong (`encircle-tunnel ping`: the same crate and the tunnels' own
//! session configuration, one ping of a state's size per plant tick).
//!
//! From the run's summary it takes the round trips (the plant's publish of a state → the
//! monitor's receipt of the setpoint, both on the plant host's clock) and inner-loop misses, near
//! and per far host; from the tunnels' figures (`encircle-tunnel --stats`) the outbound leg part
//! by part (the plant's publish → its tunnel's wake-up → handed to Zenoh → in the far host's
//! memory) and each tunnel's CPU per tick. It prints each round, and the medians over rounds.

use std::path::Path;
use std::process::{Command, ExitCode, Stdio};

use crate::encircle::{binary_and_scratch, median};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Realtime seconds per run.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Rounds per (K, N).
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// K: the hosts besides the plant's, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1])]
    pub hosts: Vec<usize>,
    /// N: the UAVs, comma-separated; N > K (every host runs at least one agent).
    #[arg(long, value_delimiter = ',', default_values_t = [3])]
    pub n: Vec<usize>,
    /// Seconds of Zenoh's own ping-pong per round.
    #[arg(long, default_value_t = 10.0)]
    pub ping_seconds: f64,
    /// A scenario override for every run (`encircle run --set`), e.g.
    /// `timing.realtime.fifo_priority=50`; repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// The bytes of one UAV's entry in the state sample (docs/PROTOCOL.md §3).
const STATE_BYTES_PER_UAV: usize = 128;
/// The plant's tick, ms (both shipped scenarios run at 100 Hz).
const TICK_MS: f64 = 10.0;

/// How a run of N UAVs is spread over the plant's host and K others.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    /// `swarm.agents_per_process`.
    batch: usize,
    /// The UAVs of each host besides the plant's (whole agent hosts).
    far: Vec<Vec<usize>>,
    /// The UAVs whose agents run beside the plant.
    near: Vec<usize>,
}

impl Layout {
    /// ⌊N/(K+1)⌋ UAVs an agent host, the hosts' agent hosts contiguous, the first on the plant's.
    fn of(n: usize, k: usize) -> Option<Self> {
        if k == 0 || n <= k {
            return None;
        }
        let batch = n / (k + 1);
        let groups = n.div_ceil(batch);
        let uavs = |g0: usize, g1: usize| (g0 * batch..(g1 * batch).min(n)).collect::<Vec<_>>();
        let first = |h: usize| h * groups / (k + 1);
        Some(Self {
            batch,
            near: uavs(0, first(1)),
            far: (1..=k).map(|h| uavs(first(h), first(h + 1))).collect(),
        })
    }

    /// The scenario file: the shipped base with these hosts.
    fn scenario(&self, base: &str) -> String {
        let mut text = format!("{base}\n\n[[deploy.host]]\nname = \"sim\"\nplant = true\n");
        text.push_str("endpoint = \"tcp/127.0.0.1:0\"\n");
        for (h, uavs) in self.far.iter().enumerate() {
            let list: Vec<String> = uavs.iter().map(|u| u.to_string()).collect();
            text.push_str(&format!(
                "\n[[deploy.host]]\nname = \"h{}\"\nagents = [{}]\n",
                h + 1,
                list.join(", ")
            ));
        }
        text
    }
}

/// One round's figures, µs (counts where named).
#[derive(Debug, Clone, Default)]
struct Round {
    near_p50: f64,
    near_p99: f64,
    /// Per far host: round trip p50, p99.
    far: Vec<(f64, f64)>,
    far_misses: u64,
    far_releases: u64,
    near_misses: u64,
    zenoh_p50: f64,
    zenoh_p99: f64,
    /// The plant's publish → its tunnel's wake-up, → the state handed to Zenoh (p50).
    out_woke: f64,
    out_moved: f64,
    /// The plant's publish → the state in a far host's memory (p50, median over hosts).
    far_in: f64,
    /// A far agent's publish → its setpoint in the plant's memory (p50).
    ret_in: f64,
    /// CPU per plant tick: the plant host's tunnel, the mean of the others'.
    cpu_plant: f64,
    cpu_far: f64,
    load: [f64; 2],
}

impl Round {
    fn far_p50(&self) -> f64 {
        median(&mut self.far.iter().map(|f| f.0).collect::<Vec<_>>())
    }

    /// The worst far host's p99.
    fn far_p99(&self) -> f64 {
        self.far.iter().map(|f| f.1).fold(f64::NAN, f64::max)
    }
}

/// The 1-minute load average.
fn load() -> f64 {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    text.split_whitespace()
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(f64::NAN)
}

fn json(path: &Path) -> Result<serde_json::Value, String> {
    let text = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn us(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN) / 1e3
}

/// Runs one scenario file over its hosts; its summary.
fn fly(
    exe: &Path,
    file: &Path,
    record: &Path,
    layout: &Layout,
    a: &Args,
) -> Result<serde_json::Value, String> {
    let mut cmd = Command::new(exe);
    cmd.arg("run").arg(file);
    let n = layout.near.len() + layout.far.iter().map(Vec::len).sum::<usize>();
    let realtime = [
        format!("swarm.n={n}"),
        format!("swarm.agents_per_process={}", layout.batch),
        "swarm.agent_threads=1".into(),
        "timing.mode=\"realtime\"".into(),
    ];
    for s in &realtime {
        cmd.args(["--set", s]);
    }
    if n > 3 {
        cmd.args(["--set", "timing.releases=\"spread\""]);
    }
    for s in &a.set {
        cmd.args(["--set", s]);
    }
    let out = cmd
        .args([
            "--duration",
            &a.seconds.to_string(),
            "--json",
            "--quiet",
            "--record",
        ])
        .arg(record)
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run encircle: {e}"))?;
    if !out.status.success() {
        return Err(crate::encircle::child_error(
            "the run failed",
            out.status,
            &out.stderr,
        ));
    }
    crate::encircle::child_json("the run", out.status, &out.stdout, &out.stderr)
}

/// Zenoh's own round trip, p50 and p99 µs: `encircle-tunnel ping` over loopback.
fn zenoh_ping(tunnel: &Path, seconds: f64, size: usize) -> Result<(f64, f64), String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| format!("no free loopback port: {e}"))?
        .port();
    let out = Command::new(tunnel)
        .args(["ping", "--endpoint", &format!("tcp/127.0.0.1:{port}")])
        .args([
            "--seconds",
            &seconds.to_string(),
            "--period-ms",
            &TICK_MS.to_string(),
        ])
        .args(["--size", &size.to_string()])
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {}: {e}", tunnel.display()))?;
    if !out.status.success() {
        return Err(format!(
            "the ping failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let r: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("the ping's report: {e}"))?;
    Ok((us(&r["p50_ns"]), us(&r["p99_ns"])))
}

/// The figures of the run's summary `s` and of its tunnels' files next to `record`.
fn read_round(s: &serde_json::Value, record: &Path, r: &mut Round) -> Result<(), String> {
    let hosts = s["hosts"].as_array().ok_or("no hosts in the summary")?;
    let ticks = s["ticks"].as_f64().unwrap_or(f64::NAN);
    let mut far_in = Vec::new();
    let (mut cpu_far, mut far_hosts) = (0.0, 0.0);
    for h in hosts {
        let name = h["name"].as_str().unwrap_or("?");
        let plant = h["plant"].as_bool().unwrap_or(false);
        let (misses, releases) = (
            h["inner_misses"].as_u64().unwrap_or(0),
            h["inner_releases"].as_u64().unwrap_or(0),
        );
        let stats = match plant {
            true => json(&record.with_extension("tunnel.json"))?,
            false => json(&record.with_extension(format!("{name}.tunnel.json")))?,
        };
        let cpu = stats["cpu_s"].as_f64().unwrap_or(f64::NAN) * 1e6 / ticks;
        if plant {
            (r.near_p50, r.near_p99) = (
                us(&h["round_trip"]["p50_ns"]),
                us(&h["round_trip"]["p99_ns"]),
            );
            r.near_misses = misses;
            r.out_woke = us(&stats["state_woke"]["p50_ns"]);
            r.out_moved = us(&stats["state_moved"]["p50_ns"]);
            r.ret_in = us(&stats["setpoint_in"]["p50_ns"]);
            r.cpu_plant = cpu;
            continue;
        }
        r.far.push((
            us(&h["round_trip"]["p50_ns"]),
            us(&h["round_trip"]["p99_ns"]),
        ));
        r.far_misses += misses;
        r.far_releases += releases;
        far_in.push(us(&stats["state_moved"]["p50_ns"]));
        cpu_far += cpu;
        far_hosts += 1.0;
    }
    r.far_in = median(&mut far_in);
    r.cpu_far = cpu_far / far_hosts;
    Ok(())
}

/// One round of (K, N): the run, then Zenoh's ping.
fn round(
    exe: &Path,
    tunnel: &Path,
    dir: &Path,
    layout: &Layout,
    n: usize,
    a: &Args,
    tag: &str,
) -> Result<Round, String> {
    let base_name = if n == 3 {
        "paper-lmpc.toml"
    } else {
        "scale-100.toml"
    };
    let base = encircle_tools::shipped_scenario(base_name)
        .ok_or(format!("scenarios/{base_name} not found"))?;
    let base = std::fs::read_to_string(&base).map_err(|e| format!("{}: {e}", base.display()))?;
    let file = dir.join(format!("{tag}.toml"));
    std::fs::write(&file, layout.scenario(&base))
        .map_err(|e| format!("{}: {e}", file.display()))?;
    let record = dir.join(format!("{tag}.mcap"));
    let mut r = Round {
        load: [load(), 0.0],
        ..Round::default()
    };
    let s = fly(exe, &file, &record, layout, a)?;
    read_round(&s, &record, &mut r)?;
    (r.zenoh_p50, r.zenoh_p99) = zenoh_ping(tunnel, a.ping_seconds, n * STATE_BYTES_PER_UAV)?;
    r.load[1] = load();
    Ok(r)
}

pub fn main(a: Args) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("link") {
        Ok(v) => v,
        Err(code) => return code,
    };
    let tunnel = exe.with_file_name("encircle-tunnel");
    if !tunnel.exists() {
        eprintln!(
            "error: {} is missing: build the workspace (cargo build --release --workspace)",
            tunnel.display()
        );
        return ExitCode::FAILURE;
    }
    println!(
        "bench link: {} rounds of {} s realtime per (K, N), loopback TCP{}; each round then {} s of Zenoh's own ping-pong (a state's bytes, one per {TICK_MS} ms tick). µs.",
        a.rounds,
        a.seconds,
        a.set.iter().map(|s| format!(", --set {s}")).collect::<String>(),
        a.ping_seconds
    );
    print_header();
    let mut table = Vec::new();
    let mut code = ExitCode::SUCCESS;
    for &k in &a.hosts {
        for &n in &a.n {
            let Some(layout) = Layout::of(n, k) else {
                eprintln!("skipped K = {k}, N = {n}: every host needs an agent (N > K ≥ 1)");
                continue;
            };
            let mut rounds = Vec::new();
            for i in 0..a.rounds {
                match round(
                    &exe,
                    &tunnel,
                    &dir,
                    &layout,
                    n,
                    &a,
                    &format!("k{k}-n{n}-r{i}"),
                ) {
                    Ok(r) => {
                        print_row(&format!("{k} {n} r{i}"), &r);
                        rounds.push(r);
                    }
                    Err(e) => {
                        eprintln!("error: K = {k}, N = {n}, round {i}: {e}");
                        code = ExitCode::FAILURE;
                    }
                }
            }
            if !rounds.is_empty() {
                table.push((k, n, medians(&rounds)));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("\nmedians over the rounds:");
    print_header();
    for (k, n, r) in &table {
        print_row(&format!("{k} {n}"), r);
    }
    code
}

fn print_header() {
    println!(
        "{:>10} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>15} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>11}",
        "K N", "near50", "near99", "far50", "far99", "zen50", "zen99", "extra50", "far misses", "n.mis", "o.wake", "o.zen", "f.in", "r.in", "cpu.p", "cpu.f load"
    );
}

fn print_row(label: &str, r: &Round) {
    let far50 = r.far_p50();
    println!(
        "{label:>10} {:>7.0} {:>7.0} {:>7.0} {:>7.0} {:>7.0} {:>7.0} {:>8.0} {:>8}/{:<6} {:>6} {:>6.0} {:>6.0} {:>6.0} {:>6.0} {:>6.0} {:>6.0} {:.1}-{:.1}",
        r.near_p50, r.near_p99, far50, r.far_p99(), r.zenoh_p50, r.zenoh_p99,
        far50 - r.near_p50 - r.zenoh_p50, r.far_misses, r.far_releases, r.near_misses,
        r.out_woke, r.out_moved, r.far_in, r.ret_in, r.cpu_plant, r.cpu_far, r.load[0], r.load[1]
    );
}

/// The median of each figure over `rounds` (the far hosts' as one host of medians).
fn medians(rounds: &[Round]) -> Round {
    let m = |f: &dyn Fn(&Round) -> f64| median(&mut rounds.iter().map(f).collect::<Vec<_>>());
    let mc = |f: &dyn Fn(&Round) -> u64| m(&|r| f(r) as f64) as u64;
    Round {
        near_p50: m(&|r| r.near_p50),
        near_p99: m(&|r| r.near_p99),
        far: vec![(m(&|r| r.far_p50()), m(&|r| r.far_p99()))],
        far_misses: mc(&|r| r.far_misses),
        far_releases: mc(&|r| r.far_releases),
        near_misses: mc(&|r| r.near_misses),
        zenoh_p50: m(&|r| r.zenoh_p50),
        zenoh_p99: m(&|r| r.zenoh_p99),
        out_woke: m(&|r| r.out_woke),
        out_moved: m(&|r| r.out_moved),
        far_in: m(&|r| r.far_in),
        ret_in: m(&|r| r.ret_in),
        cpu_plant: m(&|r| r.cpu_plant),
        cpu_far: m(&|r| r.cpu_far),
        load: [m(&|r| r.load[0]), m(&|r| r.load[1])],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_give_every_host_whole_agent_hosts_and_the_plant_the_first() {
        let l = Layout::of(3, 1).unwrap();
        assert_eq!(
            (l.batch, l.near.clone(), l.far.clone()),
            (1, vec![0], vec![vec![1, 2]])
        );
        let l = Layout::of(3, 2).unwrap();
        assert_eq!(l.far, [vec![1], vec![2]]);
        for (n, k) in [(10, 8), (100, 8), (100, 1), (100, 4), (10, 4)] {
            let l = Layout::of(n, k).unwrap();
            assert_eq!(l.far.len(), k);
            assert!(
                !l.near.is_empty() && l.far.iter().all(|h| !h.is_empty()),
                "{n} {k}: {l:?}"
            );
            let all: Vec<usize> = l
                .near
                .iter()
                .chain(l.far.iter().flatten())
                .copied()
                .collect();
            assert_eq!(all, (0..n).collect::<Vec<_>>());
            assert!(l.far.iter().all(|h| h[0] % l.batch == 0), "{n} {k}: {l:?}");
        }
        assert!(Layout::of(3, 4).is_none() && Layout::of(3, 0).is_none());
    }

    #[test]
    fn the_scenario_lists_the_plant_host_and_each_other() {
        let text = Layout::of(3, 2).unwrap().scenario("name = \"x\"");
        assert_eq!(text.matches("[[deploy.host]]").count(), 3, "{text}");
        assert!(text.contains("name = \"sim\"\nplant = true\n"), "{text}");
        assert!(text.contains("name = \"h2\"\nagents = [2]\n"), "{text}");
    }
}
