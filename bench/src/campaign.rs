//! `encircle-bench campaign`: campaign throughput, simulated seconds per wall second, of a
//! campaign (default: the shipped `scenarios/campaign-mixed.toml`) on each `--jobs` count,
//! alternated over the rounds in one benchmark run; the medians side by side and their ratio
//! against the first count. The figures are the campaign's own (`campaign.json`: the runs'
//! simulated time over the wall time of the runs, shrinking excluded).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

use clap::Args as ClapArgs;

use crate::encircle::{binary_and_scratch, median};

#[derive(ClapArgs, Debug)]
pub struct Args {
    /// The campaign file (default: the shipped campaign-mixed.toml).
    pub campaign: Option<PathBuf>,
    /// The job counts to compare; the first is the baseline.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub jobs: Vec<usize>,
    /// Rounds (each runs the campaign once per job count).
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Seeds per campaign instead of the file's.
    #[arg(long)]
    pub seeds: Option<u64>,
}

pub fn main(args: Args) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("campaign") {
        Ok(v) => v,
        Err(code) => return code,
    };
    let Some(file) = args
        .campaign
        .clone()
        .or_else(|| encircle_tools::shipped_scenario("campaign-mixed.toml"))
    else {
        eprintln!("error: scenarios/campaign-mixed.toml not found: give a campaign file");
        return ExitCode::FAILURE;
    };
    println!(
        "campaign throughput: {}, jobs {:?}, {} rounds (simulated s per wall s)",
        file.display(),
        args.jobs,
        args.rounds
    );
    println!(
        "{:<6} {:>6} {:>10} {:>10} {:>12}",
        "jobs", "round", "sim s", "wall s", "sim/wall"
    );
    let mut rates: Vec<Vec<f64>> = vec![Vec::new(); args.jobs.len()];
    for round in 0..args.rounds {
        for (k, &jobs) in args.jobs.iter().enumerate() {
            let out = dir.join(format!("r{round}-j{jobs}"));
            let Some((sim, wall)) = run_once(&exe, &file, &out, jobs, args.seeds) else {
                eprintln!("error: the campaign on {jobs} jobs (round {round}) did not finish");
                return ExitCode::FAILURE;
            };
            let _ = std::fs::remove_dir_all(&out);
            println!(
                "{jobs:<6} {round:>6} {sim:>10.1} {wall:>10.2} {:>12.1}",
                sim / wall
            );
            rates[k].push(sim / wall);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let medians: Vec<f64> = rates.iter_mut().map(|r| median(r)).collect();
    let side: Vec<String> = (args.jobs.iter().zip(&medians))
        .map(|(j, m)| format!("{j} jobs {m:.1}"))
        .collect();
    let ratios: Vec<String> = (args.jobs.iter().zip(&medians).skip(1))
        .map(|(j, m)| format!("{j} jobs / {} jobs {:.2}", args.jobs[0], m / medians[0]))
        .collect();
    println!(
        "median simulated s per wall s: {}; ratio {}",
        side.join(", "),
        ratios.join(", ")
    );
    ExitCode::SUCCESS
}

/// One campaign (no plots, no shrinking): its simulated and wall seconds, from its JSON. A
/// campaign whose runs failed still measures (exit 4).
fn run_once(
    exe: &Path,
    file: &Path,
    out: &Path,
    jobs: usize,
    seeds: Option<u64>,
) -> Option<(f64, f64)> {
    let mut cmd = Command::new(exe);
    cmd.arg("campaign")
        .arg(file)
        .args([
            "--quiet",
            "--no-plots",
            "--no-shrink",
            "--jobs",
            &jobs.to_string(),
            "--out",
        ])
        .arg(out);
    if let Some(k) = seeds {
        cmd.args(["--seeds", &k.to_string()]);
    }
    let status = cmd.stdout(Stdio::null()).status().ok()?;
    if !matches!(status.code(), Some(0 | 4)) {
        return None;
    }
    let text = std::fs::read_to_string(out.join("campaign.json")).ok()?;
    let j: serde_json::Value = serde_json::from_str(&text).ok()?;
    Some((j["sim_s"].as_f64()?, j["wall_s"].as_f64()?))
}
