//! A campaign's figures: each run's outcome, read from its summary, and the table per fault
//! kind (pure; docs/ARCHITECTURE.md §6.2), the CSV, and the JSON.

use serde::Serialize;

use encircle_record::Summary;
use encircle_runtime::msg::FaultKind;

/// One drawn (or base) fault of a run, with its recovery as the run's summary measured it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultOutcome {
    pub kind: String,
    /// The UAV index, or -1 for all.
    pub uav: i64,
    pub at: f64,
    pub duration: f64,
    /// From the onset until the formation is back within the tolerances, s; `None`: not in
    /// the run.
    pub recovery_s: Option<f64>,
    /// The largest |r − R_D| of the live UAVs from the onset to the recovery, m.
    pub max_radius_error_m: Option<f64>,
    /// A crash: from the onset until the survivors re-formed (`Recovery::reform_live_s`), s.
    #[serde(default)]
    pub reform_live_s: Option<f64>,
    /// A crash: from the rejoin until the swarm re-formed with the rejoined UAV, s.
    #[serde(default)]
    pub reform_rejoin_s: Option<f64>,
    /// Whether the window of this fault was cut by a later fault's onset before it recovered:
    /// its recovery is not judged (neither recovered nor not).
    #[serde(default)]
    pub cut: bool,
}

impl FaultOutcome {
    /// The recovery figure this fault is judged by: the survivors' re-forming for a crash
    /// (its rejoin, if any, is judged apart), the formation's return otherwise.
    pub fn recovered_s(&self) -> Option<f64> {
        if self.kind == FaultKind::AgentCrash.name() {
            self.reform_live_s
        } else {
            self.recovery_s
        }
    }
}

/// One run of a campaign.
#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    pub seed: u64,
    /// `passed`, `check failed`, `crashed`, `timed out`, `cancelled`.
    pub verdict: String,
    pub passed: bool,
    /// Why it failed: the exit, or the contract's and the rules' violations.
    pub why: Vec<String>,
    pub faults: Vec<FaultOutcome>,
    pub sim_time_s: f64,
    pub wall_s: f64,
    /// The largest |r − R_D| over its faults' windows, m.
    pub worst_radius_error_m: Option<f64>,
    /// The least distance of a live UAV to the target over the run, m.
    pub min_target_distance_m: Option<f64>,
    /// The least distance between two UAVs, m.
    pub min_separation_m: Option<f64>,
    /// Violations of the timing contract and of the rules (the summary's `violations`).
    pub violations: usize,
    /// The `[[expect]]` rules the run broke.
    pub broken_rules: Vec<String>,
    /// The shrunk reproducer of a failed run, relative to the output folder.
    pub reproducer: Option<String>,
    /// Its faults, UAVs and duration, for comparison with the run's.
    pub reproducer_faults: Option<usize>,
    pub reproducer_uavs: Option<usize>,
    pub reproducer_duration_s: Option<f64>,
}

impl RunOutcome {
    /// The outcome of a run from its verdict and summary; `faults` are its scenario's, which
    /// the summary's timeline entries follow in onset order.
    pub fn new(
        seed: u64,
        verdict: &super::runner::Verdict,
        summary: Option<&Summary>,
        faults: Vec<FaultOutcome>,
        wall_s: f64,
    ) -> Self {
        let mut faults = faults;
        let mut why = Vec::new();
        if let super::runner::Verdict::Crashed(w) = verdict {
            why.push(w.clone());
        }
        if let Some(s) = summary {
            let timeline = s.faults.iter().filter(|f| f.source == "timeline");
            for (f, r) in faults.iter_mut().zip(timeline) {
                let rec = &r.recovery;
                f.recovery_s = rec.recovery_s;
                f.max_radius_error_m = Some(rec.max_radius_error_m);
                f.reform_live_s = rec.reform_live_s;
                f.reform_rejoin_s = rec.reform_rejoin_s;
                // A window that closed before the run's last sample was closed by a later
                // onset (docs/ARCHITECTURE.md §5).
                f.cut = f.recovered_s().is_none() && rec.window_end_s < s.sim_time_s - 1e-6;
            }
            if !verdict.passed() {
                why.extend(s.violations.iter().cloned());
            }
        }
        let worst = faults
            .iter()
            .filter_map(|f| f.max_radius_error_m)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let broken = summary.map_or_else(Vec::new, |s| {
            let broken = s.expectations.iter().filter(|e| e.status == "broken");
            broken.map(|e| e.name.clone()).collect()
        });
        Self {
            seed,
            verdict: verdict.word().into(),
            passed: verdict.passed(),
            why,
            faults,
            sim_time_s: summary.map_or(0.0, |s| s.sim_time_s),
            wall_s,
            worst_radius_error_m: worst,
            min_target_distance_m: None,
            min_separation_m: summary.and_then(|s| s.separation.min_distance_m),
            violations: summary.map_or(0, |s| s.violations.len()),
            broken_rules: broken,
            reproducer: None,
            reproducer_faults: None,
            reproducer_uavs: None,
            reproducer_duration_s: None,
        }
    }
}

/// The UAV of a scenario fault as the outcome writes it.
pub fn uav_code(u: encircle_runtime::scenario::UavSelect) -> i64 {
    match u {
        encircle_runtime::scenario::UavSelect::One(i) => i as i64,
        encircle_runtime::scenario::UavSelect::All(_) => -1,
    }
}

/// One row of the table: the runs that had a fault of `kind` (or every run, for `all`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KindRow {
    pub kind: String,
    pub runs: usize,
    pub failed_runs: usize,
    pub faults: usize,
    /// Faults whose window a later fault cut before they recovered: not judged.
    pub not_judged: usize,
    pub recovered: usize,
    /// Recovery (a crash's: the survivors' re-forming) over the recovered faults, nearest rank.
    pub recovery_p50_s: Option<f64>,
    pub recovery_p95_s: Option<f64>,
    pub recovery_max_s: Option<f64>,
    /// Crashes whose UAV rejoined and re-formed with the swarm, and those times from the rejoin.
    pub rejoins: usize,
    pub rejoin_p50_s: Option<f64>,
    pub rejoin_p95_s: Option<f64>,
    pub rejoin_max_s: Option<f64>,
    pub worst_radius_error_m: Option<f64>,
    pub min_target_distance_m: Option<f64>,
    pub violations: usize,
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn max_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// A row over `runs`, counting the faults `counts` picks.
fn row(kind: &str, runs: &[&RunOutcome], counts: impl Fn(&FaultOutcome) -> bool) -> KindRow {
    let faults: Vec<&FaultOutcome> = runs
        .iter()
        .flat_map(|r| r.faults.iter().filter(|f| counts(f)))
        .collect();
    let mut rec: Vec<f64> = faults.iter().filter_map(|f| f.recovered_s()).collect();
    rec.sort_by(f64::total_cmp);
    let mut rejoin: Vec<f64> = faults.iter().filter_map(|f| f.reform_rejoin_s).collect();
    rejoin.sort_by(f64::total_cmp);
    let worst = faults
        .iter()
        .fold(None, |m, f| max_opt(m, f.max_radius_error_m));
    KindRow {
        kind: kind.into(),
        runs: runs.len(),
        failed_runs: runs.iter().filter(|r| !r.passed).count(),
        faults: faults.len(),
        not_judged: faults.iter().filter(|f| f.cut).count(),
        recovered: rec.len(),
        recovery_p50_s: percentile(&rec, 50.0),
        recovery_p95_s: percentile(&rec, 95.0),
        recovery_max_s: rec.last().copied(),
        rejoins: rejoin.len(),
        rejoin_p50_s: percentile(&rejoin, 50.0),
        rejoin_p95_s: percentile(&rejoin, 95.0),
        rejoin_max_s: rejoin.last().copied(),
        worst_radius_error_m: worst,
        min_target_distance_m: runs
            .iter()
            .fold(None, |m, r| min_opt(m, r.min_target_distance_m)),
        violations: runs.iter().map(|r| r.violations).sum(),
    }
}

/// A row per fault kind drawn (by name), one for runs without faults if any, and `all`.
pub fn rows(runs: &[RunOutcome]) -> Vec<KindRow> {
    let mut kinds: Vec<&str> = runs
        .iter()
        .flat_map(|r| r.faults.iter().map(|f| f.kind.as_str()))
        .collect();
    kinds.sort_unstable();
    kinds.dedup();
    let mut out: Vec<KindRow> = kinds
        .iter()
        .map(|k| {
            let with: Vec<&RunOutcome> = runs
                .iter()
                .filter(|r| r.faults.iter().any(|f| f.kind == *k))
                .collect();
            row(k, &with, |f| f.kind == *k)
        })
        .collect();
    let none: Vec<&RunOutcome> = runs.iter().filter(|r| r.faults.is_empty()).collect();
    if !none.is_empty() {
        out.push(row("(no fault)", &none, |_| true));
    }
    let all: Vec<&RunOutcome> = runs.iter().collect();
    out.push(row("all", &all, |_| true));
    out
}

fn secs(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.2}"))
}

fn metres(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.3}"))
}

/// The table, as lines: per kind, the faults recovered of those judged (a fault whose window a
/// later fault cut before it recovered is counted apart, `cut`), and for crashes whose UAV
/// rejoined a second line with the re-forming after the rejoin.
pub fn table(rows: &[KindRow]) -> Vec<String> {
    let line = |kind: &str,
                runs: String,
                failed: String,
                rec: String,
                cut: String,
                t: [Option<f64>; 3],
                err: String,
                min_r: String,
                viol: String| {
        format!(
            "{:<16} {:>5} {:>6} {:>11} {:>4} {:>8} {:>8} {:>8} {:>12} {:>11} {:>10}",
            kind,
            runs,
            failed,
            rec,
            cut,
            secs(t[0]),
            secs(t[1]),
            secs(t[2]),
            err,
            min_r,
            viol
        )
    };
    let mut out = vec![format!(
        "{:<16} {:>5} {:>6} {:>11} {:>4} {:>8} {:>8} {:>8} {:>12} {:>11} {:>10}",
        "fault kind",
        "runs",
        "failed",
        "recovered",
        "cut",
        "rec p50",
        "rec p95",
        "rec max",
        "max|r-R_D| m",
        "min r m",
        "violations"
    )];
    for r in rows {
        out.push(line(
            &r.kind,
            r.runs.to_string(),
            r.failed_runs.to_string(),
            format!("{}/{}", r.recovered, r.faults - r.not_judged),
            r.not_judged.to_string(),
            [r.recovery_p50_s, r.recovery_p95_s, r.recovery_max_s],
            metres(r.worst_radius_error_m),
            metres(r.min_target_distance_m),
            r.violations.to_string(),
        ));
        if r.rejoins > 0 {
            out.push(line(
                "  after rejoin",
                String::new(),
                String::new(),
                r.rejoins.to_string(),
                String::new(),
                [r.rejoin_p50_s, r.rejoin_p95_s, r.rejoin_max_s],
                String::new(),
                String::new(),
                String::new(),
            ));
        }
    }
    out
}

/// `campaign.csv`: a header and one line per run.
pub fn csv(runs: &[RunOutcome]) -> String {
    let opt = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v}"));
    let mut out = String::from(
        "seed,verdict,faults,kinds,recovered,worst_recovery_s,worst_radius_error_m,\
         min_target_distance_m,min_separation_m,violations,broken_rules,sim_time_s,wall_s,\
         reproducer\n",
    );
    for r in runs {
        let kinds: Vec<&str> = r.faults.iter().map(|f| f.kind.as_str()).collect();
        let worst_rec = r
            .faults
            .iter()
            .fold(None, |m, f| max_opt(m, f.recovered_s()));
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{}\n",
            r.seed,
            r.verdict,
            r.faults.len(),
            kinds.join(";"),
            r.faults
                .iter()
                .filter(|f| f.recovered_s().is_some())
                .count(),
            opt(worst_rec),
            opt(r.worst_radius_error_m),
            opt(r.min_target_distance_m),
            opt(r.min_separation_m),
            r.violations,
            r.broken_rules.join(";"),
            r.sim_time_s,
            r.wall_s,
            r.reproducer.as_deref().unwrap_or("")
        ));
    }
    out
}

/// The run to plot: the largest |r − R_D|, a failed run first.
pub fn worst(runs: &[RunOutcome]) -> Option<&RunOutcome> {
    let key = |r: &RunOutcome| {
        (
            !r.passed,
            r.worst_radius_error_m.unwrap_or(f64::NEG_INFINITY),
        )
    };
    runs.iter().filter(|r| r.sim_time_s > 0.0).max_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: &str, rec: Option<f64>, err: f64) -> FaultOutcome {
        FaultOutcome {
            kind: kind.into(),
            uav: 1,
            at: 1.0,
            duration: 1.0,
            recovery_s: rec,
            max_radius_error_m: Some(err),
            reform_live_s: rec,
            reform_rejoin_s: None,
            cut: false,
        }
    }

    fn run(seed: u64, passed: bool, faults: Vec<FaultOutcome>, min_r: f64) -> RunOutcome {
        let v = if passed {
            super::super::runner::Verdict::Passed
        } else {
            super::super::runner::Verdict::CheckFailed
        };
        let mut r = RunOutcome::new(seed, &v, None, faults, 1.0);
        r.min_target_distance_m = Some(min_r);
        r.sim_time_s = 10.0;
        r.violations = usize::from(!passed);
        r
    }

    #[test]
    fn the_table_has_a_row_per_kind_with_its_figures() {
        let runs = vec![
            run(1, true, vec![fault("agent_crash", Some(2.0), 0.1)], 1.4),
            run(
                2,
                false,
                vec![
                    fault("agent_crash", None, 0.5),
                    fault("state_drop", Some(1.0), 0.05),
                ],
                1.2,
            ),
            run(3, true, vec![], 1.45),
        ];
        let rows = rows(&runs);
        let kinds: Vec<&str> = rows.iter().map(|r| r.kind.as_str()).collect();
        assert_eq!(kinds, ["agent_crash", "state_drop", "(no fault)", "all"]);
        let crash = &rows[0];
        assert_eq!(
            (crash.runs, crash.failed_runs, crash.faults, crash.recovered),
            (2, 1, 2, 1)
        );
        assert_eq!(crash.recovery_max_s, Some(2.0));
        assert_eq!(crash.worst_radius_error_m, Some(0.5));
        assert_eq!(crash.min_target_distance_m, Some(1.2));
        assert_eq!(crash.violations, 1);
        let all = rows.last().unwrap();
        assert_eq!((all.runs, all.faults, all.recovered), (3, 3, 2));
        assert_eq!(all.recovery_p50_s, Some(1.0));
        assert_eq!(all.recovery_p95_s, Some(2.0));
        assert_eq!(table(&rows).len(), 5);
        assert_eq!(worst(&runs).unwrap().seed, 2);
        let csv = csv(&runs);
        assert_eq!(csv.lines().count(), 4);
        assert!(csv
            .lines()
            .nth(2)
            .unwrap()
            .starts_with("2,check failed,2,agent_crash;state_drop,1,1,0.5,1.2,"));
    }

    #[test]
    fn a_crash_is_judged_by_its_survivors_re_forming_and_a_cut_window_is_not_judged() {
        let crash = |live: Option<f64>, rejoin: Option<f64>, cut: bool| FaultOutcome {
            reform_live_s: live,
            reform_rejoin_s: rejoin,
            cut,
            // The whole formation's return is not what a crash is judged by.
            recovery_s: None,
            ..fault("agent_crash", None, 0.02)
        };
        let runs = vec![
            run(1, true, vec![crash(Some(2.8), Some(3.2), false)], 1.4),
            run(2, true, vec![crash(Some(3.0), None, false)], 1.4),
            run(3, true, vec![crash(None, None, true)], 1.4),
            run(4, true, vec![crash(None, None, false)], 1.4),
        ];
        let rows = rows(&runs);
        let c = &rows[0];
        assert_eq!((c.faults, c.not_judged, c.recovered), (4, 1, 2));
        assert_eq!((c.recovery_p50_s, c.recovery_max_s), (Some(2.8), Some(3.0)));
        assert_eq!((c.rejoins, c.rejoin_max_s), (1, Some(3.2)));
        let lines = table(&rows);
        assert!(
            lines[1].contains("2/3") && lines[1].contains(" 1 "),
            "{}",
            lines[1]
        );
        assert!(
            lines[2].starts_with("  after rejoin") && lines[2].contains("3.20"),
            "{lines:?}"
        );
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 50.0), Some(10.0));
        assert_eq!(percentile(&v, 95.0), Some(19.0));
        assert_eq!(percentile(&[], 50.0), None);
    }
}
