//! `encircle-bench reform [--baseline OTHER_ENCIRCLE] [--n 3,4,6,10]`: how long the survivors
//! of an agent crash take to re-form, against the shortest re-spacing the controllers' bounds
//! allow (docs/ARCHITECTURE.md §5.2), and against another build. Each run is N UAVs evenly spaced
//! on a circle (φ_D = 0.15 rad/s, d_min 0.8 m), in lockstep, UAV 0's agent SIGKILLed at 15 s, each
//! build with its own defaults. The circle is the paper's (R_D = 1.5 m) up to N = 8 and, beyond,
//! as large as keeps neighbours the arc apart they are at N = 8 (`--radius` fixes one for all):
//! on 1.5 m nine or ten UAVs fly at the limit of the separation's pair halves (§5.2). Lockstep runs are deterministic, so one
//! run per build and N: a second would repeat it bit for bit.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

use encircle_agents::respace::{bound, bound_landing, Limits, Obstruction};
use encircle_record::Summary;
use encircle_runtime::scenario::ScenarioSource;

use crate::encircle::binary_and_scratch;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Another build's `encircle` binary (before a change), run on the same scenarios.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// The swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "3,4,6,10")]
    n: Vec<usize>,
    /// One circle radius for every N, m (default: 1.5 m, widened beyond N = 8 to keep the arc
    /// between neighbours that of N = 8).
    #[arg(long)]
    radius: Option<f64>,
}

/// The circle of N UAVs: `fixed`, or the paper's 1.5 m widened past N = 8 so neighbours stay
/// 1.5 m × 2π/8 apart along it.
fn radius(n: usize, fixed: Option<f64>) -> f64 {
    fixed.unwrap_or(1.5 * (n as f64 / 8.0).max(1.0))
}

/// The crash's onset and the run's length, s.
const CRASH_AT: f64 = 15.0;
const SECONDS: f64 = 35.0;

/// N UAVs evenly spaced on the circle, UAV 0 crashed at [`CRASH_AT`]: keys every build knows.
fn scenario(n: usize, r_d: f64) -> String {
    let at: Vec<String> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            format!("[{:.6}, {:.6}]", r_d * a.cos(), r_d * a.sin())
        })
        .collect();
    format!(
        "name = \"reform-{n}\"\n[swarm]\nn = {n}\nr_d = {r_d}\n[plant]\ninitial = [{}]\n[timing]\n\
         mode = \"lockstep\"\nduration = {SECONDS}\nlockstep_timeout = 0.5\n[supervisor]\n\
         restart = false\n[[fault]]\nat = {CRASH_AT}\nuav = 0\nkind = \"agent_crash\"\n",
        at.join(", ")
    )
}

/// What one run shows of the crash.
struct Reformed {
    /// From the crash, and from the removal (when the survivors learn of it), s.
    from_crash: Option<f64>,
    from_removal: Option<f64>,
    near_misses: u64,
    least_m: Option<f64>,
    /// The largest |r − R_D| of the live UAVs from the crash to the re-forming (or the end).
    worst_r_m: f64,
}

fn run(exe: &Path, file: &Path) -> Result<Reformed, String> {
    let out = Command::new(exe)
        .arg("run")
        .arg(file)
        .args(["--json", "--quiet"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{}: {e}", exe.display()))?;
    let what = format!("{} run {}", exe.display(), file.display());
    let s: Summary = crate::encircle::child_json(&what, out.status, &out.stdout, &out.stderr)?;
    let crash = s
        .faults
        .iter()
        .find(|f| f.kind == "agent_crash")
        .ok_or("no crash")?;
    let removed = s
        .reactions
        .iter()
        .find(|e| e.kind == "removed")
        .map(|e| e.t - crash.at);
    let r = &crash.recovery;
    Ok(Reformed {
        from_crash: r.reform_live_s,
        from_removal: r.reform_live_s.zip(removed).map(|(a, b)| a - b),
        near_misses: s.separation.near_misses,
        least_m: s.separation.min_distance_m,
        worst_r_m: r.max_radius_error_m,
    })
}

fn secs(v: Option<f64>) -> String {
    v.map_or_else(|| "never".into(), |v| format!("{v:.2}"))
}

fn line(r: &Reformed) -> String {
    format!(
        "{:>7} {:>7} {:>5} {:>7} {:>8.3}",
        secs(r.from_crash),
        secs(r.from_removal),
        r.near_misses,
        r.least_m.map_or("-".into(), |d| format!("{d:.3}")),
        r.worst_r_m
    )
}

/// The table's row of N: the bounds, the baseline's figures (if any) and this build's.
fn row(
    n: usize,
    r_d: f64,
    dir: &Path,
    exe: &Path,
    baseline: Option<&Path>,
) -> Result<String, String> {
    let file = dir.join(format!("reform-{n}.toml"));
    std::fs::write(&file, scenario(n, r_d)).map_err(|e| format!("{}: {e}", file.display()))?;
    let sc = ScenarioSource::from_file(&file)
        .and_then(|s| s.load())
        .map_err(|e| format!("the scenario does not load: {e}"))?;
    let limits = Limits::of(&sc);
    let t = &sc.timing;
    let obstruction = Obstruction {
        hover_s: t.removal_timeout - t.setpoint_timeout,
        descent_s: sc.plant.landing.descent,
        theta: 2.0 * (sc.d_min() / (2.0 * sc.swarm.r_d)).min(1.0).asin(),
    };
    let b = bound(n, &limits).unwrap_or(f64::NAN);
    let bl = bound_landing(n, &limits, &obstruction).unwrap_or(f64::NAN);
    let mut out = format!("{n:>3} {r_d:>5.3} {b:>7.3} {bl:>7.3}");
    if let Some(base) = baseline {
        let r = run(base, &file).map_err(|e| format!("the baseline: {e}"))?;
        out.push_str(&format!(" |       {}", line(&r)));
    }
    let r = run(exe, &file).map_err(|e| format!("this build: {e}"))?;
    let ratio = r
        .from_removal
        .map_or("-".into(), |t| format!("{:.2}", t / b.max(bl)));
    out.push_str(&format!(" |           {} {ratio:>6}", line(&r)));
    Ok(out)
}

pub fn main(args: Args) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("reform") {
        Ok(v) => v,
        Err(code) => return code,
    };
    println!(
        "re-forming after an agent crash: N UAVs evenly spaced on R_D m, UAV 0 crashed at \
         {CRASH_AT} s, lockstep, {SECONDS} s; re-form s from the crash and from the removal"
    );
    let cols = "  crash removal  near least m max|r-Rd|";
    let before = args
        .baseline
        .as_ref()
        .map(|_| format!(" | before{cols}"))
        .unwrap_or_default();
    println!(
        "{:>3} {:>5} {:>7} {:>7}{before} | this build{cols} {:>6}",
        "N", "R_D", "bound", "landing", "ratio"
    );
    let mut failed = false;
    for &n in &args.n {
        match row(
            n,
            radius(n, args.radius),
            &dir,
            &exe,
            args.baseline.as_deref(),
        ) {
            Ok(line) => println!("{line}"),
            Err(e) => {
                eprintln!("error: N = {n}: {e}");
                failed = true;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "bound: the shortest re-spacing the bounds allow (§5.2); landing: with the crashed \
         vehicle in the way until it is down; ratio: this build's re-forming from the removal \
         over the larger"
    );
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
