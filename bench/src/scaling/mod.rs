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
}

/// One run's figures.
struct Point {
    n: usize,
    cpu_ms_per_period: f64,
    mpc: (u64, u64),
    inner: (u64, u64),
    lost: u64,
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
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start encircle run: {e}"))?;
    let mut stdout = child.stdout.take().expect("piped");
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = std::io::Read::read_to_end(&mut stdout, &mut buf);
        buf
    });
    let mut parts = cpu::ChildCpu::default();
    let status = parts.follow(&mut child).map_err(|e| e.to_string())?;
    let stdout = reader.join().unwrap_or_default();
    let cpu = children_cpu_s() - before;
    let _ = std::fs::remove_dir_all(&dir);
    let v: serde_json::Value = serde_json::from_slice(&stdout)
        .map_err(|e| format!("N = {n}: no summary ({e}); exit {:?}", status.code()))?;
    let t = &v["timing"];
    let u = |x: &serde_json::Value| x.as_u64().unwrap_or(0);
    let periods = args.seconds / 0.1;
    Ok(Point {
        n,
        cpu_ms_per_period: cpu * 1e3 / periods,
        mpc: (u(&t["mpc_releases"]), u(&t["mpc_misses"])),
        inner: (u(&t["inner_releases"]), u(&t["inner_misses"])),
        lost: u(&v["lost_state_samples"]),
        unseen_mpc: u(&t["unseen_mpc_releases"]),
        components: (parts.by_role().into_iter())
            .map(|(role, (count, s))| (role, count, s * 1e3 / periods))
            .collect(),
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
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get()) as f64;
    let budget_ms = cores * 100.0;
    println!(
        "CPU per 100 ms control period of a whole realtime run ({} s each, {}; {cores} CPUs = {budget_ms} ms per period):",
        args.seconds,
        scenario.display()
    );
    println!(
        "{:>6} {:>14} {:>16} {:>18} {:>7} {:>11}  CPU ms/period by component",
        "N", "CPU ms/period", "MPC rel / miss", "inner rel / miss", "lost", "unseen MPC"
    );
    let mut points = Vec::new();
    for &n in &args.n {
        match run_one(&exe, &scenario, n, &args) {
            Ok(p) => {
                print_point(&p);
                points.push(p);
            }
            Err(e) => eprintln!("error: bench scaling: {e}"),
        }
    }
    print_fit(&points, cores, budget_ms);
    match points.iter().filter(|p| met_all(p)).map(|p| p.n).max() {
        Some(n) => println!("largest N with every MPC deadline met and every tick seen: {n}"),
        None => println!("no run met every MPC deadline with every tick seen"),
    }
    ExitCode::SUCCESS
}

/// Whether a run met every MPC deadline that was due: some releases, no miss, and no release
/// left undecided in a tick the monitor never saw.
fn met_all(p: &Point) -> bool {
    p.mpc.0 > 0 && p.mpc.1 == 0 && p.unseen_mpc == 0 && p.lost == 0
}

fn print_point(p: &Point) {
    let parts: Vec<String> = (p.components.iter())
        .map(|(role, count, ms)| format!("{role} ×{count} {ms:.2}"))
        .collect();
    println!(
        "{:>6} {:>14.2} {:>9} / {:<6} {:>10} / {:<7} {:>7} {:>11}  {}",
        p.n,
        p.cpu_ms_per_period,
        p.mpc.0,
        p.mpc.1,
        p.inner.0,
        p.inner.1,
        p.lost,
        p.unseen_mpc,
        parts.join(", ")
    );
}

/// A least-squares line through the runs with CPU to spare (below 90 % of `budget_ms`), and the
/// N at which it reaches the budget; nothing with fewer than two such runs.
fn print_fit(points: &[Point], cores: f64, budget_ms: f64) {
    let fit: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.cpu_ms_per_period < 0.9 * budget_ms)
        .map(|p| (p.n as f64, p.cpu_ms_per_period))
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
        "fit over {} runs: {slope:.3} ms per UAV per period + {icpt:.2} ms (r² {:.4}); the {cores} CPUs run out at N ≈ {:.0}",
        fit.len(),
        1.0 - res / ss.max(f64::MIN_POSITIVE),
        (budget_ms - icpt) / slope
    );
}
