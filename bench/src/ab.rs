//! `encircle-bench ab --baseline OTHER_ENCIRCLE`: this build against another one (a checkout
//! before a change, built on its own), in one benchmark run. Runs of the paper case alternate
//! between the two `encircle` binaries, so that machine noise hits both alike, and are compared
//! by what every build reports the same way: the deadline monitor's inner-loop and MPC response
//! times (state publish → setpoint publish, the plant's stamps), the plant's own response over
//! every setpoint it took, and the wall time of the run. Medians over the rounds, and the ratio
//! baseline / this build (above 1× means this build is better).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use crate::encircle::{binary_and_scratch, median};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The other build's `encircle` binary.
    #[arg(long)]
    baseline: PathBuf,
    /// `realtime` or `lockstep`.
    #[arg(long, default_value = "realtime")]
    mode: String,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Pairs of runs (baseline, this build).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// A scenario setting for this build's runs only (`--set` of `encircle run`; repeatable):
    /// with `--baseline` the same binary, a setting against the default.
    #[arg(long = "this-set", value_name = "KEY=VALUE")]
    this_set: Vec<String>,
}

/// Figures of one run: inner p50, inner p99, MPC p50, MPC p99, plant p50, plant p99 (µs), and
/// the wall time of the simulation (s).
const COLUMNS: [&str; 7] = [
    "inner p50",
    "inner p99",
    "mpc p50",
    "mpc p99",
    "plant p50",
    "plant p99",
    "wall s",
];

pub fn main(args: Args) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("ab") {
        Ok(v) => v,
        Err(code) => return code,
    };
    let builds = [
        ("baseline", args.baseline.as_path()),
        ("this", exe.as_path()),
    ];
    println!(
        "A/B: paper case, {}, {} s per run, {} rounds; baseline {} against this build {} {}",
        args.mode,
        args.seconds,
        args.rounds,
        args.baseline.display(),
        exe.display(),
        args.this_set.join(" ")
    );
    print!("{:<9} {:>5}", "build", "round");
    COLUMNS.iter().for_each(|c| print!(" {c:>10}"));
    println!();
    let mut all: [Vec<[f64; 7]>; 2] = [Vec::new(), Vec::new()];
    for round in 0..args.rounds {
        for (k, (label, bin)) in builds.iter().enumerate() {
            match run_once(bin, &dir, &args, round, label) {
                Ok(f) => {
                    print!("{label:<9} {round:>5}");
                    f[..6].iter().for_each(|v| print!(" {v:>10.1}"));
                    println!(" {:>10.3}", f[6]);
                    all[k].push(f);
                }
                Err(e) => {
                    eprintln!("error: round {round} ({label}): {e}");
                    let _ = std::fs::remove_dir_all(&dir);
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    print_medians(&all);
    ExitCode::SUCCESS
}

/// The medians of every column, per build, and their ratio baseline / this.
fn print_medians(all: &[Vec<[f64; 7]>; 2]) {
    let med = |k: usize, c: usize| median(&mut all[k].iter().map(|f| f[c]).collect::<Vec<_>>());
    println!("medians over the rounds, and baseline / this build (above 1× is better):");
    for (c, name) in COLUMNS.iter().enumerate() {
        let (a, b) = (med(0, c), med(1, c));
        println!(
            "  {name:<10} baseline {a:>10.3}  this {b:>10.3}  ratio {:.2}×",
            a / b
        );
    }
}

/// One run of `bin`: its figures, from the summary it prints (`--json`) and the plant's report.
fn run_once(
    bin: &Path,
    dir: &Path,
    args: &Args,
    round: usize,
    label: &str,
) -> Result<[f64; 7], String> {
    let record = dir.join(format!("r{round}-{label}.mcap"));
    let mut cmd = Command::new(bin);
    cmd.args(["run", "--json", "--mode", &args.mode]);
    if label == "this" {
        args.this_set.iter().for_each(|kv| {
            cmd.args(["--set", kv]);
        });
    }
    let out = cmd
        .arg("--duration")
        .arg(args.seconds.to_string())
        .arg("--record")
        .arg(&record)
        .args([
            "--run-id",
            &format!("bench-ab-{}-{round}-{label}", std::process::id()),
        ])
        .env("RUST_LOG", "warn")
        .output()
        .map_err(|e| format!("{} did not start: {e}", bin.display()))?;
    let what = format!("{} run", bin.display());
    if !out.status.success() {
        return Err(crate::encircle::child_error(&what, out.status, &out.stderr));
    }
    let summary: serde_json::Value =
        crate::encircle::child_json(&what, out.status, &out.stdout, &out.stderr)?;
    let plant: serde_json::Value = std::fs::read(record.with_extension("plant.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .ok_or("no plant report next to the record")?;
    let us = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN) / 1e3;
    let (inner, mpc, all) = (
        &summary["response_time_inner"],
        &summary["response_time_mpc"],
        &plant["response"],
    );
    Ok([
        us(&inner["p50_ns"]),
        us(&inner["p99_ns"]),
        us(&mpc["p50_ns"]),
        us(&mpc["p99_ns"]),
        us(&all["p50_ns"]),
        us(&all["p99_ns"]),
        summary["wall_time_s"].as_f64().unwrap_or(f64::NAN),
    ])
}
