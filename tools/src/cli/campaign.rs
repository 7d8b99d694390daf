//! `encircle campaign CAMPAIGN.toml`: a base scenario plus random fault draws over K seeds,
//! each a lockstep `encircle run --check` child, up to `--jobs` at a time; a table per fault
//! kind, `campaign.json`, `campaign.csv`, plots, and a shrunk reproducer for every failed run
//! (see [`crate::campaign`], docs/ARCHITECTURE.md §6.2).
//!
//! Exit status: 0 every run passed; 4 some run failed (its reproducer written); 2 bad input
//! (nothing ran); 1 otherwise (interrupted, or the outputs could not be written).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;

use crate::campaign::runner::{self, Verdict};
use crate::campaign::table::{self, KindRow, RunOutcome};
use crate::campaign::{self, Campaign, Planned};

const EXIT_FAILED_RUNS: u8 = 4;
const EXIT_BAD_INPUT: u8 = 2;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The campaign file (docs/ARCHITECTURE.md §6.2).
    pub campaign: PathBuf,
    /// Runs at a time (default: the cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run this many seeds instead of the file's `seeds` (from its `first_seed`).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Output folder (default: campaign-<name>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No PNGs.
    #[arg(long)]
    pub no_plots: bool,
    /// No progress on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Keep every run's record (by default only failed runs' and the worst run's are kept).
    #[arg(long)]
    pub keep_runs: bool,
    /// Write failed runs' reproducers unshrunk (a timed-out run's always is).
    #[arg(long)]
    pub no_shrink: bool,
}

/// The runs' end: each run's verdict and outcome, by plan index.
struct Done {
    runs: Vec<Option<(Verdict, RunOutcome)>>,
    wall_s: f64,
}

pub fn main(args: Args) -> ExitCode {
    let (c, out, planned) = match prepare(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    runner::install_signal_handlers();
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: cannot find this executable to run the campaign's runs: {e}");
            return ExitCode::FAILURE;
        }
    };
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get));
    let mut done = run_all(&exe, &planned, jobs, &args);
    let cancelled = || runner::CANCEL.load(std::sync::atomic::Ordering::SeqCst);
    if !cancelled() {
        // Ctrl-C while shrinking writes the smallest failing scenario found so far.
        reproducers(&c, &exe, &out, &planned, &mut done, jobs, &args);
    }
    match finish(&c, &out, &planned, &done, jobs, &args) {
        Ok(_) if cancelled() => {
            eprintln!(
                "encircle campaign: interrupted; the finished runs are in {}",
                out.display()
            );
            ExitCode::FAILURE
        }
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(EXIT_FAILED_RUNS),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The campaign, its output folder and its runs, planned and written, before any starts.
fn prepare(args: &Args) -> Result<(Campaign, PathBuf, Vec<Planned>), String> {
    let mut c = Campaign::load(&args.campaign).map_err(|e| e.to_string())?;
    if let Some(k) = args.seeds {
        if k == 0 || k > campaign::file::MAX_SEEDS {
            return Err(format!(
                "--seeds {k}: allowed 1..={}",
                campaign::file::MAX_SEEDS
            ));
        }
        c.seeds = k;
    }
    if args.jobs == Some(0) {
        return Err("--jobs 0: allowed ≥ 1".into());
    }
    let out = (args.out.clone()).unwrap_or_else(|| PathBuf::from(format!("campaign-{}", c.name)));
    let planned = campaign::plan(&c, &out, &c.seed_list()).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_dir_all(out.join("failures"));
    for p in &planned {
        let header = [format!("Campaign {}, seed {}.", c.name, p.seed)];
        campaign::write_scenario(&p.spec.scenario, &p.scenario, &header)
            .map_err(|e| format!("{}: cannot write: {e}", p.spec.scenario.display()))?;
    }
    Ok((c, out, planned))
}

/// Progress on stderr: a bar on a terminal, a line per run otherwise, nothing with `--quiet`.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    lines: bool,
    done: usize,
    failed: usize,
    total: usize,
}

impl Progress {
    /// `what` names the bar, `items` what it counts.
    fn new(total: usize, what: &str, items: &str, quiet: bool) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal && total > 0).then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            let template = format!("{what} {{bar:30}} {{pos}}/{{len}} {items}{{msg}}, ETA {{eta}}");
            bar.set_style(
                indicatif::ProgressStyle::with_template(&template)
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar.set_message(if items == "runs" { ", 0 failed" } else { "" });
            bar
        });
        Self {
            bar,
            lines: !quiet && !terminal,
            done: 0,
            failed: 0,
            total,
        }
    }

    fn finished(&mut self, line: &str, failed: Option<bool>) {
        self.done += 1;
        self.failed += usize::from(failed == Some(true));
        if let Some(bar) = &self.bar {
            if failed.is_some() {
                bar.set_message(format!(", {} failed", self.failed));
            }
            bar.inc(1);
        } else if self.lines {
            let failures = match failed {
                Some(_) => format!(", {} failed", self.failed),
                None => String::new(),
            };
            eprintln!(
                "campaign: {line} ({}/{} done{failures})",
                self.done, self.total
            );
        }
    }

    fn end(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn run_all(exe: &Path, planned: &[Planned], jobs: usize, args: &Args) -> Done {
    let started = Instant::now();
    let mut progress = Progress::new(planned.len(), "campaign", "runs", args.quiet);
    let mut runs = vec![None; planned.len()];
    runner::pool(
        planned,
        jobs,
        |p| campaign::run_planned(exe, p),
        |i, (ran, outcome)| {
            let line = format!(
                "seed {} {} in {:.1} s",
                outcome.seed, outcome.verdict, ran.wall_s
            );
            progress.finished(&line, Some(!ran.verdict.passed()));
            if ran.verdict != Verdict::Cancelled {
                runs[i] = Some((ran.verdict, outcome));
            }
        },
    );
    progress.end();
    Done {
        runs,
        wall_s: started.elapsed().as_secs_f64(),
    }
}

/// Shrinks every failed run (`jobs` failures at a time) and writes its reproducer to
/// `failures/seed-<s>.toml`.
fn reproducers(
    c: &Campaign,
    exe: &Path,
    out: &Path,
    planned: &[Planned],
    done: &mut Done,
    jobs: usize,
    args: &Args,
) {
    let failed: Vec<(usize, Verdict, RunOutcome)> = (done.runs.iter().enumerate())
        .filter_map(|(i, r)| r.as_ref().map(|(v, o)| (i, v.clone(), o.clone())))
        .filter(|(_, v, _)| !v.passed())
        .collect();
    let mut progress = Progress::new(failed.len(), "shrinking", "failed runs", args.quiet);
    runner::pool(
        &failed,
        jobs,
        |(i, verdict, outcome)| {
            let p = &planned[*i];
            // A hang is reproduced whole: each candidate would cost the whole timeout.
            let shrunk = if args.no_shrink || *verdict == Verdict::TimedOut {
                campaign::Shrunk {
                    scenario: p.scenario.clone(),
                    runs: 0,
                }
            } else {
                let dir = out.join("shrink").join(format!("seed-{}", p.seed));
                campaign::shrink_run(c, exe, &dir, p, (outcome, verdict))
            };
            let path = out.join("failures").join(format!("seed-{}.toml", p.seed));
            let header = campaign::reproducer_header(c, p, outcome, &shrunk, &path);
            let written = campaign::write_scenario(&path, &shrunk.scenario, &header);
            (*i, shrunk, path, written)
        },
        |_, (i, shrunk, path, written)| {
            let Some((_, outcome)) = done.runs[i].as_mut() else {
                return;
            };
            let line = match written {
                Ok(()) => {
                    outcome.reproducer = Some(campaign::relative(&path, out).display().to_string());
                    outcome.reproducer_faults = Some(shrunk.scenario.fault.len());
                    outcome.reproducer_uavs = Some(shrunk.scenario.swarm.n);
                    outcome.reproducer_duration_s = Some(shrunk.scenario.timing.duration);
                    format!("seed {}: reproducer {}", outcome.seed, path.display())
                }
                Err(e) => format!(
                    "seed {}: cannot write {}: {e}",
                    outcome.seed,
                    path.display()
                ),
            };
            progress.finished(&line, None);
        },
    );
    progress.end();
}

#[derive(Serialize)]
struct CampaignJson<'a> {
    campaign: &'a str,
    file: String,
    seeds: u64,
    first_seed: u64,
    jobs: usize,
    passed: usize,
    failed: usize,
    /// Wall time of the runs (not the shrinking), s.
    wall_s: f64,
    sim_s: f64,
    /// Simulated seconds per wall second over the runs.
    sim_per_wall: f64,
    limits: &'a campaign::file::Limits,
    kinds: &'a [KindRow],
    runs: Vec<&'a RunOutcome>,
    plots: Vec<String>,
}

/// Prints the table, writes the JSON, CSV and plots; `Ok(true)`: every run passed.
fn finish(
    c: &Campaign,
    out: &Path,
    planned: &[Planned],
    done: &Done,
    jobs: usize,
    args: &Args,
) -> Result<bool, String> {
    let runs: Vec<RunOutcome> = done.runs.iter().flatten().map(|(_, o)| o.clone()).collect();
    let rows = table::rows(&runs);
    let failed = runs.iter().filter(|r| !r.passed).count();
    let sim_s: f64 = runs.iter().map(|r| r.sim_time_s).sum();
    print_table(c, &runs, &rows, jobs);
    let plots = if args.no_plots {
        Vec::new()
    } else {
        draw_plots(out, &runs, planned)
    };
    print_failures(out, &runs);
    let json = CampaignJson {
        campaign: &c.name,
        file: c.path.display().to_string(),
        seeds: c.seeds,
        first_seed: c.first_seed,
        jobs,
        passed: runs.len() - failed,
        failed,
        wall_s: done.wall_s,
        sim_s,
        sim_per_wall: sim_s / done.wall_s.max(1e-9),
        limits: &c.limits,
        kinds: &rows,
        runs: runs.iter().collect(),
        plots: plots.iter().map(|p| p.display().to_string()).collect(),
    };
    write(
        &out.join("campaign.json"),
        &serde_json::to_string_pretty(&json).unwrap_or_default(),
    )?;
    write(&out.join("campaign.csv"), &table::csv(&runs))?;
    println!(
        "{sim_s:.1} simulated s in {:.1} wall s: {:.1} simulated s per wall s; results in {}",
        done.wall_s,
        json.sim_per_wall,
        out.join("campaign.json").display()
    );
    if !args.keep_runs {
        remove_passed_records(planned, &runs, table::worst(&runs).map(|w| w.seed));
    }
    Ok(failed == 0)
}

fn print_table(c: &Campaign, runs: &[RunOutcome], rows: &[KindRow], jobs: usize) {
    let failed = runs.iter().filter(|r| !r.passed).count();
    println!(
        "campaign {}: {} runs of {} ({} UAVs, {} s each, lockstep) on {jobs} jobs: {} passed, \
         {failed} failed",
        c.name,
        runs.len(),
        c.base.name,
        c.base.swarm.n,
        c.base.timing.duration,
        runs.len() - failed
    );
    for line in table::table(rows) {
        println!("{line}");
    }
    println!(
        "recovered: of the faults judged (a crash: its survivors re-formed); cut: not judged, a \
         later fault started before the formation returned (quiet_after_crash = {} s)",
        c.quiet_after_crash
    );
}

fn print_failures(out: &Path, runs: &[RunOutcome]) {
    for r in runs.iter().filter(|r| !r.passed) {
        let why = r.why.first().map_or("", String::as_str);
        let repro = r.reproducer.as_deref().unwrap_or("(no reproducer)");
        println!(
            "FAILED seed {}: {} — {why}; reproducer {}",
            r.seed,
            r.verdict,
            out.join(repro).display()
        );
    }
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// The recovery histogram and the worst run's plots; a plot that cannot be drawn is a warning.
fn draw_plots(out: &Path, runs: &[RunOutcome], planned: &[Planned]) -> Vec<PathBuf> {
    let mut kinds: Vec<(String, Vec<f64>)> = Vec::new();
    for f in runs.iter().flat_map(|r| &r.faults) {
        let Some(t) = f.recovered_s() else { continue };
        match kinds.iter_mut().find(|(k, _)| *k == f.kind) {
            Some((_, v)) => v.push(t),
            None => kinds.push((f.kind.clone(), vec![t])),
        }
    }
    kinds.sort_by(|a, b| a.0.cmp(&b.0));
    let mut paths = Vec::new();
    match crate::report::recovery_histogram(&out.join("recovery-histogram.png"), &kinds) {
        Ok(p) => paths.push(p),
        Err(e) => eprintln!("warning: {e}"),
    }
    let worst = table::worst(runs).and_then(|w| planned.iter().find(|p| p.seed == w.seed));
    if let Some(p) = worst {
        let dir = out.join(format!("worst-seed-{}", p.seed));
        let plotted = crate::report::read(&p.spec.record)
            .and_then(|d| crate::report::draw_plots(&d, &p.spec.record, Some(&dir)));
        match plotted {
            Ok(v) => paths.extend(v),
            Err(e) => eprintln!("warning: the worst run's plots: {e}"),
        }
    }
    for p in &paths {
        println!("plot: {}", p.display());
    }
    paths
}

/// Removes the records of the passed runs but the worst (kept for its plots).
fn remove_passed_records(planned: &[Planned], runs: &[RunOutcome], keep: Option<u64>) {
    for p in planned {
        let passed = runs.iter().any(|r| r.seed == p.seed && r.passed);
        if passed && Some(p.seed) != keep {
            let _ = std::fs::remove_file(&p.spec.record);
        }
    }
}
