//! `encircle-bench scaling`: the CPU time a whole realtime run costs per control period, as N
//! grows, with a straight line fitted through it.
//!
//! For each N it runs `encircle run SCENARIO --set swarm.n=N --duration S --json` as a child
//! process (the plant, the agent hosts and the monitor, exactly as a user would run them), and
//! takes the CPU time of that whole process tree from `getrusage(RUSAGE_CHILDREN)` (the launcher
//! waits for its children, so their time is included) and the deadline figures from the run's
//! summary. The fit uses the runs that left CPU to spare (below 90 % of the machine); the largest N
//! that met every MPC deadline is printed with it: a run counts only if the monitor saw every
//! tick, since a release in an unseen tick is neither met nor missed. The CPU of each component
//! (the plant, the agent hosts, the monitor) is read from `/proc` while the run goes ([`cpu`]).

mod cpu;

use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};

use crate::encircle::binary;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Swarm sizes to run.
    #[arg(long, value_delimiter = ',', default_value = "3,10,30,100,300,1000")]
    pub n: Vec<usize>,
    /// Realtime seconds per run.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// The scenario to scale (default: scenarios/scale-1000.toml, whose initial positions are
    /// drawn for any N).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Another build's `encircle` binary, run in turn with this one at every N and round, so
    /// that both are measured in the same benchmark run on the same machine state.
    #[arg(long, value_name = "ENCIRCLE")]
    pub baseline: Option<PathBuf>,
    /// The scenario the baseline runs (default: the same): for a baseline that predates a key
    /// the scenario uses.
    #[arg(long, requires = "baseline")]
    pub baseline_scenario: Option<PathBuf>,
    /// Rounds per N (per build); the medians over them are compared.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

/// One run's figures.
struct Point {
    n: usize,
    cpu_ms_per_period: f64,
    mpc: (u64, u64),
    inner: (u64, u64),
    lost: u64,
    /// Setpoints the recorder never received (0 from a build that does not count them).
    lost_setpoints: u64,
    /// MPC releases due in the ticks the monitor never saw.
    unseen_mpc: u64,
    /// CPU ms per period by component: (role, processes, ms).
    components: Vec<(String, usize, f64)>,
}

fn children_cpu_s() -> f64 {
    // SAFETY: all-zero bytes are a valid rusage (integers only).
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru) };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

fn run_one(
    exe: &std::path::Path,
    scenario: &std::path::Path,
    n: usize,
    args: &Args,
) -> Result<Point, String> {
    let dir = std::env::temp_dir().join(format!("encircle-scaling-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let before = children_cpu_s();
    let mut child = Command::new(exe)
        .arg("run")
        .arg(scenario)
        .args([
            "--set",
            &format!("swarm.n={n}"),
            "--mode",
            "realtime",
            "--quiet",
            "--json",
        ])
        .args(["--duration", &args.seconds.to_string(), "--record"])
        .arg(dir.join("run.mcap"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start encircle run: {e}"))?;
    let stdout = read_all(child.stdout.take());
    let stderr = read_all(child.stderr.take());
    let mut parts = cpu::ChildCpu::default();
    let status = parts.follow(&mut child).map_err(|e| e.to_string())?;
    let (stdout, stderr) = (stdout.join(), stderr.join());
    let cpu = children_cpu_s() - before;
    let _ = std::fs::remove_dir_all(&dir);
    let what = format!("N = {n}: encircle run");
    let v: serde_json::Value = crate::encircle::child_json(
        &what,
        status,
        &stdout.unwrap_or_default(),
        &stderr.unwrap_or_default(),
    )?;
    let t = &v["timing"];
    let u = |x: &serde_json::Value| x.as_u64().unwrap_or(0);
    let periods = args.seconds / 0.1;
    Ok(Point {
        n,
        cpu_ms_per_period: cpu * 1e3 / periods,
        mpc: (u(&t["mpc_releases"]), u(&t["mpc_misses"])),
        inner: (u(&t["inner_releases"]), u(&t["inner_misses"])),
        lost: u(&v["lost_state_samples"]),
        lost_setpoints: u(&v["lost_setpoints"]),
        unseen_mpc: u(&t["unseen_mpc_releases"]),
        components: (parts.by_role().into_iter())
            .map(|(role, (count, s))| (role, count, s * 1e3 / periods))
            .collect(),
    })
}

/// Reads a child's pipe to its end on a thread of its own, so that neither pipe fills while the
/// other is read.
fn read_all(pipe: Option<impl std::io::Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_end(&mut buf);
        }
        buf
    })
}

pub fn main(args: Args) -> ExitCode {
    let Some(scenario) = args
        .scenario
        .clone()
        .or_else(|| encircle_tools::shipped_scenario("scale-1000.toml"))
    else {
        eprintln!("error: bench scaling: no scenarios/scale-1000.toml here: pass --scenario");
        return ExitCode::from(2);
    };
    let exe = match binary() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: bench scaling: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut builds = vec![("this", exe, scenario.clone())];
    if let Some(b) = &args.baseline {
        let theirs = args.baseline_scenario.clone().unwrap_or(scenario.clone());
        builds.push(("baseline", b.clone(), theirs));
    }
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get()) as f64;
    let budget_ms = cores * 100.0;
    println!(
        "CPU per 100 ms control period of a whole realtime run ({} s each, {}; {cores} CPUs = {budget_ms} ms per period):",
        args.seconds,
        scenario.display()
    );
    println!(
        "{:>8} {:>6} {:>14} {:>16} {:>18} {:>7} {:>8} {:>11}  CPU ms/period by component",
        "build",
        "N",
        "CPU ms/period",
        "MPC rel / miss",
        "inner rel / miss",
        "lost",
        "lost sp",
        "unseen MPC"
    );
    let runs = run_all(&builds, &args);
    let this: Vec<&Point> = runs
        .iter()
        .filter(|(b, _)| *b == 0)
        .map(|(_, p)| p)
        .collect();
    let medians: Vec<(f64, f64)> = (args.n.iter())
        .map(|&n| (n as f64, median_cpu(&runs, 0, n)))
        .filter(|m| m.1.is_finite())
        .collect();
    print_fit(&medians, cores, budget_ms);
    print_largest(&this);
    if builds.len() > 1 || args.repeat > 1 {
        print_medians(&runs, &args.n, builds.len());
    }
    ExitCode::SUCCESS
}

/// Every N, `repeat` rounds, each build (its binary and its scenario) in turn within a round;
/// (build index, point).
fn run_all(builds: &[(&str, PathBuf, PathBuf)], args: &Args) -> Vec<(usize, Point)> {
    let mut runs = Vec::new();
    for &n in &args.n {
        for _ in 0..args.repeat.max(1) {
            for (b, (label, exe, scenario)) in builds.iter().enumerate() {
                match run_one(exe, scenario, n, args) {
                    Ok(p) => {
                        print_point(label, &p);
                        runs.push((b, p));
                    }
                    Err(e) => eprintln!("error: bench scaling: {label}: {e}"),
                }
            }
        }
    }
    runs
}

/// Build `b`'s median CPU ms per period at `n` (NaN without a run).
fn median_cpu(runs: &[(usize, Point)], b: usize, n: usize) -> f64 {
    let mut v: Vec<f64> = (runs.iter())
        .filter(|(i, p)| *i == b && p.n == n)
        .map(|(_, p)| p.cpu_ms_per_period)
        .collect();
    crate::encircle::median(&mut v)
}

/// Per N: each build's median CPU ms per period (per UAV too), and the baseline's over this
/// build's.
fn print_medians(runs: &[(usize, Point)], ns: &[usize], builds: usize) {
    println!("medians over the rounds (CPU ms per period; per UAV):");
    for &n in ns {
        let med = |b: usize| median_cpu(runs, b, n);
        let this = med(0);
        let mut line = format!(
            "N = {n:>5}: this {this:.2} ({:.4} per UAV)",
            this / n as f64
        );
        if builds > 1 {
            let base = med(1);
            line += &format!(
                ", baseline {base:.2} ({:.4} per UAV), baseline / this {:.2}x",
                base / n as f64,
                base / this
            );
        }
        println!("{line}");
    }
}

/// Whether a run met every MPC deadline that was due: some releases, no miss, and no release
/// left undecided in a tick the monitor never saw, and no state sample or setpoint lost.
fn met_all(p: &Point) -> bool {
    p.mpc.0 > 0 && p.mpc.1 == 0 && p.unseen_mpc == 0 && p.lost == 0 && p.lost_setpoints == 0
}

/// The largest N of this build's runs that met every MPC deadline, and the whole contract.
fn print_largest(this: &[&Point]) {
    match this.iter().filter(|p| met_all(p)).map(|p| p.n).max() {
        Some(n) => println!("largest N with every MPC deadline met and every tick seen: {n}"),
        None => println!("no run met every MPC deadline with every tick seen"),
    }
    match this.iter().filter(|p| met_contract(p)).map(|p| p.n).max() {
        Some(n) => println!(
            "largest N that met the whole contract (that, and inner-loop misses ≤ 0.1 %): {n}"
        ),
        None => println!("no run met the whole contract"),
    }
}

/// Whether a run met the whole contract of `--check`'s defaults that the bench can see:
/// [`met_all`], and inner-loop misses at most 0.1 % of the inner releases.
fn met_contract(p: &Point) -> bool {
    met_all(p) && p.inner.0 > 0 && p.inner.1 * 1000 <= p.inner.0
}

fn print_point(build: &str, p: &Point) {
    let parts: Vec<String> = (p.components.iter())
        .map(|(role, count, ms)| format!("{role} ×{count} {ms:.2}"))
        .collect();
    println!(
        "{build:>8} {:>6} {:>14.2} {:>9} / {:<6} {:>10} / {:<7} {:>7} {:>8} {:>11}  {}",
        p.n,
        p.cpu_ms_per_period,
        p.mpc.0,
        p.mpc.1,
        p.inner.0,
        p.inner.1,
        p.lost,
        p.lost_setpoints,
        p.unseen_mpc,
        parts.join(", ")
    );
}

/// A least-squares line through the (N, median CPU ms per period) of the sizes with CPU to spare
/// (below 90 % of `budget_ms`), and the N at which it reaches the budget; nothing with fewer than
/// two such sizes.
fn print_fit(medians: &[(f64, f64)], cores: f64, budget_ms: f64) {
    let fit: Vec<(f64, f64)> = (medians.iter().copied())
        .filter(|p| p.1 < 0.9 * budget_ms)
        .collect();
    if fit.len() < 2 {
        return;
    }
    let k = fit.len() as f64;
    let (mx, my) = (
        fit.iter().map(|p| p.0).sum::<f64>() / k,
        fit.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxx: f64 = fit.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let slope = fit.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let icpt = my - slope * mx;
    let ss: f64 = fit.iter().map(|p| (p.1 - my).powi(2)).sum();
    let res: f64 = fit.iter().map(|p| (p.1 - slope * p.0 - icpt).powi(2)).sum();
    println!(
        "fit over {} sizes: {slope:.3} ms per UAV per period + {icpt:.2} ms (r² {:.4}); the {cores} CPUs run out at N ≈ {:.0}",
        fit.len(),
        1.0 - res / ss.max(f64::MIN_POSITIVE),
        (budget_ms - icpt) / slope
    );
}
