//! `encircle-bench monitor`: what the monitor costs the loops. Realtime runs of the paper case
//! with and without a monitor alternate in one benchmark run, and are compared by the response
//! time the plant itself measures (state publish → setpoint publish).

use std::path::Path;
use std::process::{Command, ExitCode, Stdio};

use crate::encircle::{binary_and_scratch, median};

pub fn main(seconds: f64, rounds: usize) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("monitor") {
        Ok(v) => v,
        Err(code) => return code,
    };
    let (mut with, mut without) = (Vec::new(), Vec::new());
    println!("monitor overhead: paper case, realtime, {seconds} s per run, {rounds} rounds");
    println!(
        "{:<16} {:>6} {:>12} {:>12}",
        "run", "round", "p50 µs", "p99 µs"
    );
    for round in 0..rounds {
        for monitored in [true, false] {
            let Some((p50, p99)) = run_once(&exe, &dir, seconds, round, monitored) else {
                eprintln!("error: run {round} (monitor: {monitored}) failed");
                return ExitCode::FAILURE;
            };
            println!(
                "{:<16} {:>6} {:>12.1} {:>12.1}",
                if monitored { "with monitor" } else { "without" },
                round,
                p50,
                p99
            );
            if monitored {
                with.push(p50)
            } else {
                without.push(p50)
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (a, b) = (median(&mut with), median(&mut without));
    println!(
        "median response p50: with {a:.1} µs, without {b:.1} µs; ratio with / without {:.2}",
        a / b
    );
    ExitCode::SUCCESS
}

/// One realtime run of the paper case, recorded into `dir`: the response time p50 and p99 (µs)
/// from the plant's own report, or `None` if the run failed.
fn run_once(
    exe: &Path,
    dir: &Path,
    seconds: f64,
    round: usize,
    monitored: bool,
) -> Option<(f64, f64)> {
    let record = dir.join(format!("r{round}-{monitored}.mcap"));
    let mut cmd = Command::new(exe);
    cmd.args([
        "run",
        "--mode",
        "realtime",
        "--duration",
        &seconds.to_string(),
        "--record",
    ])
    .arg(&record);
    cmd.args([
        "--run-id",
        &format!("bench-mon-{}-{round}-{monitored}", std::process::id()),
    ]);
    if !monitored {
        cmd.arg("--no-monitor");
    }
    let ok = cmd
        .stdout(Stdio::null())
        .env("RUST_LOG", "warn")
        .status()
        .is_ok_and(|s| s.success());
    let report: serde_json::Value = std::fs::read(record.with_extension("plant.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .filter(|_| ok)?;
    let us = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN) / 1e3;
    Some((
        us(&report["response"]["p50_ns"]),
        us(&report["response"]["p99_ns"]),
    ))
}
