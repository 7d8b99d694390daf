//! `encircle campaign`: a base scenario plus random fault draws ([`draw`]) over K seeds, each
//! run a real lockstep `encircle run --check` child process ([`runner`]), tabulated per fault
//! kind ([`table`]); every failed run shrunk ([`shrink`]) to a self-contained reproducer.
//! docs/ARCHITECTURE.md §6.2.

pub mod draw;
pub mod file;
pub mod runner;
pub mod shrink;
pub mod table;

use std::path::{Path, PathBuf};
use std::time::Duration;

use encircle_runtime::scenario::{FaultKind, Scenario, ScenarioSource};

pub use file::{Campaign, CampaignError};
use runner::{Ran, Spec, Verdict};
use table::{FaultOutcome, RunOutcome};

/// One run of the campaign, planned: its seed, scenario, and where its files go.
#[derive(Debug, Clone)]
pub struct Planned {
    pub seed: u64,
    pub scenario: Scenario,
    pub spec: Spec,
}

/// Every run of `c`, drawn and checked before any starts: each drawn scenario must load as a
/// scenario file of its own (as its reproducer will). Files go under `out/runs/`.
pub fn plan(c: &Campaign, out: &Path, seeds: &[u64]) -> Result<Vec<Planned>, CampaignError> {
    let runs = out.join("runs");
    let tag = format!("cmp{}", std::process::id());
    seeds
        .iter()
        .map(|&seed| {
            let scenario = c.scenario_for(seed);
            check_loads(&scenario).map_err(|message| CampaignError {
                origin: c.path.display().to_string(),
                line: None,
                key: Some(format!("seed {seed}")),
                message: format!("the drawn scenario does not load: {message}"),
            })?;
            Ok(Planned {
                seed,
                scenario,
                spec: Spec {
                    scenario: runs.join(format!("seed-{seed}.toml")),
                    record: runs.join(format!("seed-{seed}.mcap")),
                    run_id: format!("{tag}-{seed}"),
                    check: c.limits.argv(),
                    timeout: Duration::from_secs_f64(c.timeout_s),
                },
            })
        })
        .collect()
}

/// Whether `s`, written out, loads back as itself.
fn check_loads(s: &Scenario) -> Result<(), String> {
    let text = ScenarioSource::resolved_toml(s);
    ScenarioSource::from_str("drawn", &text)
        .and_then(|src| src.load())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Writes `s` as a scenario file, after a `#` comment of `header` lines.
pub fn write_scenario(path: &Path, s: &Scenario, header: &[String]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut text: String = header.iter().map(|l| format!("# {l}\n")).collect();
    text.push_str(&ScenarioSource::resolved_toml(s));
    std::fs::write(path, text)
}

/// The faults of `s` as outcomes not yet measured.
pub fn fault_outcomes(s: &Scenario) -> Vec<FaultOutcome> {
    s.fault
        .iter()
        .map(|f| FaultOutcome {
            kind: f.kind().name().into(),
            uav: table::uav_code(f.uav),
            at: f.at,
            duration: f.duration,
            recovery_s: None,
            max_radius_error_m: None,
            reform_live_s: None,
            reform_rejoin_s: None,
            cut: false,
        })
        .collect()
}

/// Runs one planned run and reads its outcome (and, from its record, the least distance of a
/// UAV to the target).
pub fn run_planned(exe: &Path, p: &Planned) -> (Ran, RunOutcome) {
    let ran = runner::run(exe, &p.spec);
    let mut outcome = RunOutcome::new(
        p.seed,
        &ran.verdict,
        ran.summary.as_ref(),
        fault_outcomes(&p.scenario),
        ran.wall_s,
    );
    if ran.summary.is_some() {
        outcome.min_target_distance_m = crate::report::read(&p.spec.record)
            .ok()
            .and_then(|d| crate::report::min_target_distance(&d));
    }
    (ran, outcome)
}

/// Whether a candidate fails as the original did: the same rule broken (one of them), or, for
/// a failure that broke no rule, the same kind of end.
pub fn fails_the_same(original: &RunOutcome, verdict: &Verdict, cand: &Ran) -> bool {
    if cand.verdict.passed() || cand.verdict == Verdict::Cancelled {
        return false;
    }
    if original.broken_rules.is_empty() {
        return std::mem::discriminant(verdict) == std::mem::discriminant(&cand.verdict);
    }
    cand.summary.as_ref().is_some_and(|s| {
        s.expectations
            .iter()
            .any(|e| e.status == "broken" && original.broken_rules.contains(&e.name))
    })
}

/// `s` without the rules after a fault kind it no longer has (a scenario refuses them).
pub fn prune_rules(mut s: Scenario) -> Scenario {
    let kinds: Vec<FaultKind> = s.fault.iter().map(|f| f.kind()).collect();
    s.expect.retain(|r| file::applies(r, &kinds));
    s
}

/// A failed run shrunk: the smallest scenario that still failed, and the runs it took.
pub struct Shrunk {
    pub scenario: Scenario,
    pub runs: usize,
}

/// Shrinks failed run `p` (whose outcome is `original`), each candidate run under
/// `dir` (its record removed after its verdict).
pub fn shrink_run(
    c: &Campaign,
    exe: &Path,
    dir: &Path,
    p: &Planned,
    original: (&RunOutcome, &Verdict),
) -> Shrunk {
    let mut planner = shrink::Shrinker::new(p.scenario.clone(), c.shrink_runs);
    let mut still_fails = false;
    let mut runs = 0;
    while let Some(cand) = planner.next(still_fails) {
        if runner::CANCEL.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
        let cand = prune_rules(cand);
        let spec = Spec {
            scenario: dir.join(format!("step-{runs}.toml")),
            record: dir.join(format!("step-{runs}.mcap")),
            run_id: format!("{}-s{runs}", p.spec.run_id),
            ..p.spec.clone()
        };
        runs += 1;
        if write_scenario(&spec.scenario, &cand, &[]).is_err() {
            still_fails = false;
            continue;
        }
        let ran = runner::run(exe, &spec);
        // The verdict is all a candidate is run for.
        let _ = std::fs::remove_file(&spec.record);
        let _ = std::fs::remove_file(crate::launch::plant_report_path(&spec.record));
        still_fails = fails_the_same(original.0, original.1, &ran);
    }
    Shrunk {
        scenario: prune_rules(planner.best().clone()),
        runs,
    }
}

/// The header of a reproducer: what it reproduces and the command that shows it.
pub fn reproducer_header(
    c: &Campaign,
    p: &Planned,
    outcome: &RunOutcome,
    shrunk: &Shrunk,
    path: &Path,
) -> Vec<String> {
    let s = &shrunk.scenario;
    let mut h = vec![
        format!(
            "Reproducer of campaign {}, seed {}: {} ({} runs shrank it from {} faults, N = {}, {} s \
             to {} faults, N = {}, {} s).",
            c.name,
            p.seed,
            outcome.verdict,
            shrunk.runs,
            p.scenario.fault.len(),
            p.scenario.swarm.n,
            p.scenario.timing.duration,
            s.fault.len(),
            s.swarm.n,
            s.timing.duration
        ),
        format!(
            "It fails with: encircle run {} {}",
            path.display(),
            c.limits.argv().join(" ")
        ),
    ];
    if !outcome.broken_rules.is_empty() {
        h.push(format!("Broken rules: {}", outcome.broken_rules.join(", ")));
    }
    h.extend(outcome.why.iter().take(3).map(|w| format!("  {w}")));
    h
}

/// A path relative to `base` when it lies under it.
pub fn relative(path: &Path, base: &Path) -> PathBuf {
    path.strip_prefix(base).unwrap_or(path).to_path_buf()
}
