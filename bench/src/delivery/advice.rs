//! Which wake-up strategy to make the default: the rule, applied to the medians over the runs.
//!
//! A mode *wins* if, in every case (every N, with and without load), it beats the socket in all
//! four figures (plant CPU p50 and p99, latency p50 and p99: strictly lower), at a reader CPU per
//! tick at most [`CPU_BOUND`] × the WaitSet's in the same case. Of several winners, the one with
//! the lowest geometric mean of mode / UDS over every (case, figure) is chosen. If none wins, the
//! rule picks, among the modes within the CPU bound in every case (all modes if none is), the
//! one that beats the socket in the most (case, figure) pairs, ties broken by that geometric mean.

use serde::Serialize;

use super::runs::{CaseMedian, Figures};
use super::{Mode, Schedule};

/// Reader CPU a mode may cost against the WaitSet's (docs/ARCHITECTURE.md §9: the solvers need
/// the cores).
pub(super) const CPU_BOUND: f64 = 1.5;

/// A figure's name and how to read it from [`Figures`].
pub(super) type Compared = (&'static str, fn(&Figures) -> f64);

/// The figures compared with the socket, lower is better.
pub(super) const COMPARED: [Compared; 4] = [
    ("plant CPU p50", |f| f.plant_cpu_p50),
    ("plant CPU p99", |f| f.plant_cpu_p99),
    ("latency p50", |f| f.latency_p50),
    ("latency p99", |f| f.latency_p99),
];

/// One iceoryx2 mode against the socket, over every case.
#[derive(Debug, Serialize)]
pub(super) struct Score {
    pub(super) mode: &'static str,
    /// (case, figure) pairs where it beats the socket, of all compared.
    pub(super) wins: usize,
    pub(super) pairs: usize,
    /// Its reader CPU is within [`CPU_BOUND`] × the WaitSet's in every case.
    pub(super) cpu_ok: bool,
    /// Geometric mean of mode / UDS over every (case, figure).
    pub(super) geo_ratio: f64,
    /// Where it loses, e.g. "N=3 loaded: latency p99 4011 vs 4001 µs".
    pub(super) losses: Vec<String>,
}

/// Which wake-up strategy to make the default, and why.
#[derive(Debug, Serialize)]
pub(super) struct Advice {
    pub(super) default: &'static str,
    /// It beats the socket everywhere (else it is only the best by the rule).
    pub(super) wins_everywhere: bool,
    pub(super) reason: String,
    pub(super) scores: Vec<Score>,
}

fn case_name(c: &CaseMedian) -> String {
    format!("N={}{}", c.n, if c.load { " loaded" } else { "" })
}

/// Mode `m`'s score over `cases`.
fn score(m: Mode, cases: &[CaseMedian]) -> Score {
    let (mut wins, mut pairs, mut log_sum, mut cpu_ok) = (0, 0, 0.0, true);
    let mut losses = Vec::new();
    for c in cases {
        let (Some(f), Some(u)) = (c.mode(m), c.mode(Mode::Uds)) else {
            continue;
        };
        for (name, get) in COMPARED {
            pairs += 1;
            log_sum += (get(f).max(1.0) / get(u).max(1.0)).ln();
            if get(f) < get(u) {
                wins += 1;
            } else {
                losses.push(format!(
                    "{} {name} {:.0} vs {:.0} µs",
                    case_name(c),
                    get(f) / 1e3,
                    get(u) / 1e3
                ));
            }
        }
        if let Some(w) = c.mode(Mode::Wait) {
            if f.reader_cpu > CPU_BOUND * w.reader_cpu {
                cpu_ok = false;
                losses.push(format!(
                    "{} reader CPU {:.1} vs WaitSet {:.1} µs",
                    case_name(c),
                    f.reader_cpu / 1e3,
                    w.reader_cpu / 1e3
                ));
            }
        }
    }
    Score {
        mode: m.label(),
        wins,
        pairs,
        cpu_ok,
        geo_ratio: (log_sum / pairs.max(1) as f64).exp(),
        losses,
    }
}

/// Applies the rule of this module to the medians.
pub(super) fn recommend(cases: &[CaseMedian], sched: Schedule) -> Advice {
    let scores: Vec<Score> = sched
        .modes()
        .iter()
        .filter(|&&m| m != Mode::Uds)
        .map(|&m| score(m, cases))
        .filter(|s| s.pairs > 0)
        .collect();
    let both_loads = cases.iter().any(|c| c.load) && cases.iter().any(|c| !c.load);
    let everywhere = |s: &Score| both_loads && s.cpu_ok && s.wins == s.pairs;
    let by_geo = |a: &&Score, b: &&Score| a.geo_ratio.total_cmp(&b.geo_ratio);
    let winner = scores.iter().filter(|s| everywhere(s)).min_by(by_geo);
    let Some(best) = winner.or_else(|| best_by_rule(&scores)) else {
        return Advice {
            default: Mode::Wait.label(),
            wins_everywhere: false,
            reason: "no iceoryx2 mode was measured against the socket".into(),
            scores,
        };
    };
    let reason = explain(best, winner.is_some(), both_loads, &scores);
    Advice {
        default: best.mode,
        wins_everywhere: winner.is_some(),
        reason,
        scores,
    }
}

/// No mode wins everywhere: the most wins among the modes within the CPU bound, then the
/// geometric mean.
fn best_by_rule(scores: &[Score]) -> Option<&Score> {
    let any_ok = scores.iter().any(|s| s.cpu_ok);
    scores
        .iter()
        .filter(|s| s.cpu_ok || !any_ok)
        .min_by(|a, b| {
            b.wins
                .cmp(&a.wins)
                .then(a.geo_ratio.total_cmp(&b.geo_ratio))
        })
}

fn explain(best: &Score, wins_everywhere: bool, both_loads: bool, scores: &[Score]) -> String {
    let tally = scores
        .iter()
        .map(|s| {
            let cpu = if s.cpu_ok { "" } else { ", CPU over the bound" };
            format!(
                "{} {}/{} (×{:.2}{cpu})",
                s.mode, s.wins, s.pairs, s.geo_ratio
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let why = if wins_everywhere {
        format!(
            "it beats UDS in all four figures in every case, with and without load, at reader \
             CPU ≤ {CPU_BOUND}× the WaitSet's, with the lowest geometric mean mode/UDS of the \
             modes that do"
        )
    } else {
        let load = if both_loads {
            ""
        } else {
            " (not measured both with and without load: run with --load)"
        };
        let losses = match best.losses.is_empty() {
            true => "it beats UDS in every figure measured".to_string(),
            false => format!("it loses in: {}", best.losses.join("; ")),
        };
        format!(
            "no mode beats UDS in all four figures in every case{load}; by the rule (most \
             (case, figure) wins among the modes within {CPU_BOUND}× the WaitSet's reader CPU, \
             ties by the geometric mean mode/UDS) it is the best; {losses}"
        )
    };
    format!("{why}. Wins over UDS of each mode (geometric mean mode/UDS): {tally}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delivery::runs::Notes;
    use crate::delivery::schedule::WakeChoice;
    use crate::delivery::NMODES;

    /// Figures with the four compared ones at `v` (µs) and reader CPU `cpu` (µs).
    fn fig(v: f64, cpu: f64) -> Figures {
        Figures {
            plant_cpu_p50: v * 1e3,
            plant_cpu_p99: v * 2e3,
            latency_p50: v * 1e3,
            latency_p99: v * 4e3,
            reader_cpu: cpu * 1e3,
            ..Default::default()
        }
    }

    fn case(load: bool, modes: &[(Mode, Figures)]) -> CaseMedian {
        let mut by_mode: [Option<Figures>; NMODES] = Default::default();
        for (m, f) in modes {
            by_mode[m.idx()] = Some(*f);
        }
        CaseMedian {
            n: 3,
            readers: 3,
            load,
            runs: 3,
            modes: by_mode,
            notes: Notes::default(),
        }
    }

    fn sched() -> Schedule {
        Schedule::new(&[WakeChoice::Wait, WakeChoice::Learn, WakeChoice::Sem], 10)
    }

    #[test]
    fn a_mode_that_beats_the_socket_everywhere_within_the_cpu_bound_wins() {
        let cases = [false, true].map(|load| {
            case(
                load,
                &[
                    (Mode::Wait, fig(150.0, 50.0)),
                    (Mode::Learn, fig(80.0, 70.0)),
                    (Mode::Sem, fig(90.0, 40.0)),
                    (Mode::Uds, fig(100.0, 30.0)),
                ],
            )
        });
        let a = recommend(&cases, sched());
        assert!(a.wins_everywhere, "{}", a.reason);
        assert_eq!(a.default, Mode::Learn.label(), "the lower geometric mean");
    }

    #[test]
    fn too_much_reader_cpu_disqualifies_however_fast() {
        let cases = [false, true].map(|load| {
            case(
                load,
                &[
                    (Mode::Wait, fig(150.0, 50.0)),
                    (Mode::Learn, fig(10.0, 80.0)),
                    (Mode::Sem, fig(90.0, 40.0)),
                    (Mode::Uds, fig(100.0, 30.0)),
                ],
            )
        });
        let a = recommend(&cases, sched());
        assert_eq!(a.default, Mode::Sem.label(), "{}", a.reason);
        assert!(a.scores.iter().any(|s| !s.cpu_ok));
    }

    #[test]
    fn without_a_winner_the_most_wins_is_chosen_and_its_losses_named() {
        let mut loaded_sem = fig(90.0, 40.0);
        loaded_sem.latency_p99 = 500e3;
        let cases = [
            case(
                false,
                &[
                    (Mode::Wait, fig(150.0, 50.0)),
                    (Mode::Learn, fig(120.0, 50.0)),
                    (Mode::Sem, fig(90.0, 40.0)),
                    (Mode::Uds, fig(100.0, 30.0)),
                ],
            ),
            case(
                true,
                &[
                    (Mode::Wait, fig(150.0, 50.0)),
                    (Mode::Learn, fig(120.0, 50.0)),
                    (Mode::Sem, loaded_sem),
                    (Mode::Uds, fig(100.0, 30.0)),
                ],
            ),
        ];
        let a = recommend(&cases, sched());
        assert!(!a.wins_everywhere);
        assert_eq!(a.default, Mode::Sem.label());
        assert!(a.reason.contains("N=3 loaded latency p99"), "{}", a.reason);
    }

    #[test]
    fn no_winner_without_the_loaded_cases() {
        let cases = [case(
            false,
            &[(Mode::Wait, fig(50.0, 50.0)), (Mode::Uds, fig(100.0, 30.0))],
        )];
        let a = recommend(&cases, sched());
        assert!(!a.wins_everywhere);
        assert_eq!(a.default, Mode::Wait.label());
        assert!(a.reason.contains("--load"), "{}", a.reason);
    }
}
