//! The repeats: every run measures every case; what is printed, and judged, is the median over
//! the runs of each figure.

use serde::Serialize;

use super::{CaseResult, Mode, Row, MODES, NMODES};

/// One mode's figures in one case, ns (counts per tick where named so).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub(super) struct Figures {
    pub(super) plant_cpu_p50: f64,
    pub(super) plant_cpu_p99: f64,
    pub(super) latency_p50: f64,
    pub(super) latency_p99: f64,
    pub(super) latency_max: f64,
    /// Per reader and tick.
    pub(super) reader_cpu: f64,
    /// Polling modes: the share of ticks that fell back to blocking, and polls per tick.
    pub(super) fallback_share: f64,
    pub(super) polls_per_tick: f64,
    pub(super) waits_per_tick: f64,
}

impl Figures {
    fn of(row: &Row) -> Self {
        Self {
            plant_cpu_p50: row.publisher_cpu.p50_ns as f64,
            plant_cpu_p99: row.publisher_cpu.p99_ns as f64,
            latency_p50: row.latency.p50_ns as f64,
            latency_p99: row.latency.p99_ns as f64,
            latency_max: row.latency.max_ns as f64,
            reader_cpu: row.reader_cpu_per_tick_ns,
            fallback_share: row.fallback_share,
            polls_per_tick: row.polls_per_tick,
            waits_per_tick: row.waits_per_tick,
        }
    }

    /// Each figure's median over `runs` (none if empty).
    pub(super) fn median_of(runs: &[Figures]) -> Option<Self> {
        if runs.is_empty() {
            return None;
        }
        let m = |f: fn(&Figures) -> f64| median(runs.iter().map(f).collect());
        Some(Self {
            plant_cpu_p50: m(|f| f.plant_cpu_p50),
            plant_cpu_p99: m(|f| f.plant_cpu_p99),
            latency_p50: m(|f| f.latency_p50),
            latency_p99: m(|f| f.latency_p99),
            latency_max: m(|f| f.latency_max),
            reader_cpu: m(|f| f.reader_cpu),
            fallback_share: m(|f| f.fallback_share),
            polls_per_tick: m(|f| f.polls_per_tick),
            waits_per_tick: m(|f| f.waits_per_tick),
        })
    }
}

/// The median (the mean of the middle two for an even count; NaN for none).
pub(super) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    if v.len() % 2 == 1 {
        v[mid]
    } else {
        (v[mid - 1] + v[mid]) / 2.0
    }
}

/// The notes of a case over its runs: medians of the publish split, sums of the counts.
#[derive(Debug, Default, Serialize)]
pub(super) struct Notes {
    /// [loan + zeroing, fill, send + notify] × [p50, p99], wall ns, medians over the runs:
    /// `StateTx::publish`, and the same steps on the semaphore service type.
    pub(super) split_ipc: [f64; 6],
    pub(super) split_sem: Option<[f64; 6]>,
    pub(super) zeroing_hot_p50: f64,
    pub(super) waitset_setup_ns: f64,
    pub(super) learned_offset_ns: f64,
    pub(super) rusage_per_tick_ns: f64,
    pub(super) load_averages: Vec<f64>,
    /// Summed over the runs.
    pub(super) skipped: u64,
    pub(super) stale: u64,
    pub(super) uds_drops: u64,
    /// (run, reader, tick) of the first samples seen after a gap.
    pub(super) gaps: Vec<(usize, usize, u64)>,
}

/// One case over its runs.
#[derive(Debug, Serialize)]
pub(super) struct CaseMedian {
    pub(super) n: usize,
    pub(super) readers: usize,
    pub(super) load: bool,
    pub(super) runs: usize,
    /// Indexed by [`Mode`]: the medians over the runs that measured the mode.
    pub(super) modes: [Option<Figures>; NMODES],
    pub(super) notes: Notes,
}

impl CaseMedian {
    pub(super) fn mode(&self, m: Mode) -> Option<&Figures> {
        self.modes[m.idx()].as_ref()
    }
}

/// Case by case (every run lists the same cases in the same order), each figure's median.
pub(super) fn merge_runs(runs: &[Vec<CaseResult>]) -> Vec<CaseMedian> {
    let cases = runs.iter().map(Vec::len).min().unwrap_or(0);
    (0..cases)
        .map(|i| {
            let of_case: Vec<&CaseResult> = runs.iter().map(|r| &r[i]).collect();
            let modes = MODES.map(|m| {
                let rows: Vec<Figures> = of_case
                    .iter()
                    .filter_map(|c| c.rows[m.idx()].as_ref().map(Figures::of))
                    .collect();
                Figures::median_of(&rows)
            });
            CaseMedian {
                n: of_case[0].n,
                readers: of_case[0].readers,
                load: of_case[0].load,
                runs: of_case.len(),
                modes,
                notes: notes(&of_case),
            }
        })
        .collect()
}

fn notes(of_case: &[&CaseResult]) -> Notes {
    let m = |f: &dyn Fn(&CaseResult) -> f64| median(of_case.iter().map(|c| f(c)).collect());
    let split = |pick: &dyn Fn(&CaseResult) -> Option<&super::SplitSummary>| {
        let parts = |s: &super::SplitSummary| {
            let [a, b, c] = [&s.loan, &s.fill, &s.send_and_notify];
            [a.p50_ns, a.p99_ns, b.p50_ns, b.p99_ns, c.p50_ns, c.p99_ns]
        };
        let all: Vec<[u64; 6]> = of_case.iter().filter_map(|c| pick(c).map(parts)).collect();
        (!all.is_empty())
            .then(|| std::array::from_fn(|k| median(all.iter().map(|p| p[k] as f64).collect())))
    };
    let sum = |f: fn(&CaseResult) -> u64| of_case.iter().map(|c| f(c)).sum::<u64>();
    Notes {
        split_ipc: split(&|c| Some(&c.split_ipc)).unwrap_or_default(),
        split_sem: split(&|c| c.split_sem.as_ref()),
        zeroing_hot_p50: m(&|c| c.zeroing_hot.p50_ns as f64),
        waitset_setup_ns: m(&|c| c.waitset_setup_ns as f64),
        learned_offset_ns: m(&|c| c.learned_offset_ns as f64),
        rusage_per_tick_ns: m(&|c| c.rusage_per_tick_ns),
        load_averages: of_case.iter().map(|c| c.load_average).collect(),
        skipped: sum(|c| c.skipped),
        stale: sum(|c| c.stale),
        uds_drops: sum(|c| c.uds_drops),
        gaps: of_case
            .iter()
            .enumerate()
            .flat_map(|(run, c)| c.gaps.iter().map(move |&(r, t)| (run, r, t)))
            .take(super::KEPT_GAPS)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::timing::LatencySummary;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(vec![7.0]), 7.0);
        assert!(median(vec![]).is_nan());
    }

    fn row(mode: Mode, plant_p50: u64, lat_p99: u64, cpu: f64) -> Row {
        let summary = |p50: u64, p99: u64| LatencySummary {
            p50_ns: p50,
            p99_ns: p99,
            max_ns: p99 * 2,
            ..Default::default()
        };
        Row {
            mode: mode.label(),
            publisher_cpu: summary(plant_p50, plant_p50 * 2),
            latency: summary(lat_p99 / 4, lat_p99),
            reader_cpu_per_tick_ns: cpu,
            minor_faults_per_tick: 0.0,
            reader_ticks: 100,
            fallback_share: 0.0,
            polls_per_tick: 0.0,
            waits_per_tick: 1.0,
        }
    }

    fn case(rows: Vec<Row>, skipped: u64) -> CaseResult {
        let mut by_mode: [Option<Row>; NMODES] = Default::default();
        for r in rows {
            let m = MODES.iter().find(|m| m.label() == r.mode).unwrap();
            by_mode[m.idx()] = Some(r);
        }
        CaseResult {
            n: 3,
            readers: 3,
            load: false,
            rows: by_mode,
            load_average: 0.5,
            split_ipc: Default::default(),
            split_sem: None,
            zeroing_hot: Default::default(),
            waitset_setup_ns: 0,
            learned_offset_ns: 0,
            skipped,
            gaps: vec![],
            stale: 0,
            uds_drops: 0,
            rusage_per_tick_ns: 0.0,
        }
    }

    #[test]
    fn merges_each_figure_by_its_own_median_and_sums_counts() {
        // Three runs; an outlier run (the second) must not move any median.
        let runs = vec![
            vec![case(
                vec![
                    row(Mode::Wait, 90, 400, 70.0),
                    row(Mode::Uds, 50, 700, 30.0),
                ],
                0,
            )],
            vec![case(
                vec![
                    row(Mode::Wait, 900, 9000, 10.0),
                    row(Mode::Uds, 60, 800, 35.0),
                ],
                2,
            )],
            vec![case(
                vec![
                    row(Mode::Wait, 100, 500, 60.0),
                    row(Mode::Uds, 55, 750, 32.0),
                ],
                1,
            )],
        ];
        let merged = merge_runs(&runs);
        assert_eq!(merged.len(), 1);
        let c = &merged[0];
        assert_eq!(c.runs, 3);
        let w = c.mode(Mode::Wait).unwrap();
        assert_eq!(w.plant_cpu_p50, 100.0);
        assert_eq!(w.latency_p99, 500.0);
        // Per figure, not the run of the median plant CPU: that run's CPU is 60.
        assert_eq!(w.reader_cpu, 60.0);
        assert_eq!(c.mode(Mode::Uds).unwrap().plant_cpu_p50, 55.0);
        assert!(c.mode(Mode::Sem).is_none());
        assert_eq!(c.notes.skipped, 3);
    }
}
