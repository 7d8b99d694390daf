//! The faults of a record: their recovery times, recomputed from the record as the monitor
//! computes them, and the faults table with the process events and reactions.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use encircle_runtime::msg::{SwarmState, MAX_UAVS};

use super::{fill, RunData};
use encircle_record::metrics::{FormationMetrics, Recovery, RecoveryBook};
use encircle_record::{EventClass, EventKind, FaultEvent, FaultReport, Summary, UavRef};
use encircle_runtime::msg::LifecycleKind;

/// How long after an injected crash a process exit is its consequence, s (as the monitor).
const CRASH_EXPLAINS_S: f64 = 10.0;

/// The faults of a record with their recovery times, recomputed from its `/fault` injections
/// and state samples alone, as the monitor computes them: the injections, and the process exits
/// that no injected crash of the same process explains.
pub(super) fn recoveries(data: &RunData) -> Vec<FaultReport> {
    let mut tracked: Vec<FaultReport> = Vec::new();
    for e in &data.faults {
        let at = e.at.unwrap_or(e.t);
        if e.is_injection() {
            tracked.push(FaultReport {
                source: e.source.to_string(),
                kind: e.kind.to_string(),
                uav: e.uav,
                at,
                duration: e.duration.unwrap_or(0.0),
                params: e.params.unwrap_or_default(),
                seed: e.seed.unwrap_or(0),
                applied: e.applied != Some(false),
                recovery: Default::default(),
            });
        } else if is_unexplained_exit(e, at, &tracked) {
            tracked.push(FaultReport {
                source: "launcher".into(),
                kind: e.kind.to_string(),
                uav: e.uav,
                at,
                duration: 0.0,
                params: [0.0; 4],
                seed: 0,
                applied: true,
                recovery: Default::default(),
            });
        }
    }
    measure_recoveries(data, &mut tracked);
    tracked
}

/// Whether `e` is a process that failed (a signal or a non-zero exit code) at `at` without an
/// injected crash of the same process shortly before it.
fn is_unexplained_exit(e: &FaultEvent, at: f64, tracked: &[FaultReport]) -> bool {
    let failed = e.signal.is_some_and(|s| s != 0) || e.exit_code.is_some_and(|c| c != 0);
    if e.event != EventClass::Process
        || e.kind != EventKind::Lifecycle(LifecycleKind::ProcessExit)
        || !failed
    {
        return false;
    }
    let crash = if e.uav == UavRef::Plant {
        "plant_crash"
    } else {
        "agent_crash"
    };
    !tracked
        .iter()
        .any(|f| f.kind == crash && f.uav == e.uav && f.at <= at && at - f.at <= CRASH_EXPLAINS_S)
}

/// Replays the record's ticks through a [`RecoveryBook`], opening each fault at its onset, and
/// writes each fault's recovery into it.
fn measure_recoveries(data: &RunData, tracked: &mut [FaultReport]) {
    let info = &data.info;
    let mut m = FormationMetrics::new(info.n, info.r_d, info.phi_d);
    let mut book = RecoveryBook::new();
    let mut order: Vec<usize> = (0..tracked.len()).collect();
    order.sort_by(|&a, &b| tracked[a].at.total_cmp(&tracked[b].at));
    let mut index = vec![None; tracked.len()];
    let mut next = 0;
    let mut state = Box::new(SwarmState::default());
    state.n = info.n.min(MAX_UAVS) as u32;
    for tick in &data.ticks {
        while next < order.len() && tracked[order[next]].at <= tick.t + 1e-9 {
            let f = &tracked[order[next]];
            // A fault the plant did not apply opens no window, as in the monitor.
            index[order[next]] = f.applied.then(|| book.onset(f.at, f.duration)).flatten();
            next += 1;
        }
        fill(&mut state, tick);
        let f = m.observe(&state);
        book.observe(&f);
    }
    for &k in &order[next..] {
        let f = &tracked[k];
        index[k] = f.applied.then(|| book.onset(f.at, f.duration)).flatten();
    }
    let results = book.results();
    for (f, k) in tracked.iter_mut().zip(index) {
        if let Some(r) = k.and_then(|k| results.get(k)) {
            f.recovery = *r;
        }
    }
}

fn secs(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.2}"))
        .unwrap_or_else(|| "never".into())
}

/// A re-form figure with the live count it is against: `15.20 (3)`, or `not re-formed (3)`.
fn reform(v: Option<f64>, n: usize) -> String {
    match v {
        Some(v) => format!("{v:.2} ({n})"),
        None => format!("not re-formed ({n})"),
    }
}

/// The re-form figure after a rejoin, or `-` when no UAV rejoined in the fault's window.
fn reform_after_rejoin(r: &Recovery) -> String {
    match r.rejoin_s {
        Some(_) => reform(r.reform_rejoin_s, r.reform_rejoin_n),
        None => "-".into(),
    }
}

/// The faults table (kind, UAV, onset, duration, recovery, the largest errors until recovery,
/// the re-form time with the live UAVs and the one after a rejoin, each with its live count) and the list of process events and reactions; `counts` adds a count per kind when the list
/// was cut.
pub(super) fn fault_lines(
    faults: &[FaultReport],
    reactions: &[FaultEvent],
    counts: Option<&BTreeMap<String, u64>>,
) -> Vec<String> {
    let mut out = Vec::new();
    if faults.is_empty() && reactions.is_empty() {
        out.push("faults: none recorded".into());
        return out;
    }
    if faults.is_empty() {
        out.push("faults: none injected".into());
    } else {
        out.push(format!("faults ({}):", faults.len()));
        out.push(format!(
            "{:<16} {:>5} {:>8} {:>7} {:>10} {:>10} {:>12} {:>10} {:>4} {:>17} {:>17}",
            "kind",
            "uav",
            "at s",
            "for s",
            "recovery s",
            "max|r−R_D|",
            "max|φ̇−φ_D|",
            "max|gap|",
            "live",
            "re-form s (live)",
            "after rejoin s"
        ));
        for f in faults {
            if !f.applied {
                out.push(format!(
                    "{:<16} {:>5} {:>8.2} {:>7.2}  not applied by the plant: no recovery measured",
                    f.kind,
                    f.uav.to_string(),
                    f.at,
                    f.duration
                ));
                continue;
            }
            let r = &f.recovery;
            out.push(format!(
                "{:<16} {:>5} {:>8.2} {:>7.2} {:>10} {:>10.2e} {:>12.2e} {:>10.2e} {:>4} {:>17} {:>17}",
                f.kind,
                f.uav.to_string(),
                f.at,
                f.duration,
                secs(r.recovery_s),
                r.max_radius_error_m,
                r.max_phidot_error_rad_s,
                r.max_gap_error_rad,
                r.n_live,
                reform(r.reform_live_s, r.reform_live_n),
                reform_after_rejoin(r)
            ));
        }
    }
    let shown = reactions.iter().filter(|e| !e.is_injection());
    let total = counts
        .map(|c| c.values().sum::<u64>() as usize)
        .unwrap_or_else(|| shown.clone().count());
    if total == 0 {
        out.push("reactions: none".into());
        return out;
    }
    out.push(format!("reactions ({total}):"));
    for e in shown.take(MAX_PRINTED_REACTIONS) {
        out.push(format!("  {}", describe(e)));
    }
    if total > MAX_PRINTED_REACTIONS {
        out.push(format!(
            "  … {} more; by kind: {}",
            total - MAX_PRINTED_REACTIONS,
            by_kind(reactions, counts)
        ));
    }
    out
}

/// Reactions printed one per line; the rest are counted.
const MAX_PRINTED_REACTIONS: usize = 40;

fn by_kind(reactions: &[FaultEvent], counts: Option<&BTreeMap<String, u64>>) -> String {
    let mut tally = BTreeMap::new();
    let counts = match counts {
        Some(c) => c,
        None => {
            for e in reactions.iter().filter(|e| !e.is_injection()) {
                *tally.entry(e.kind.to_string()).or_insert(0u64) += 1;
            }
            &tally
        }
    };
    counts
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One line for a process event or a reaction.
fn describe(e: &FaultEvent) -> String {
    let mut line = format!(
        "t = {:>8.2} s  {:<6} {:<18} ({})",
        e.t,
        match e.uav {
            UavRef::One(i) => format!("uav {i}"),
            u => u.to_string(),
        },
        e.kind,
        e.source
    );
    if let Some(r) = &e.reason {
        let _ = write!(line, " {r}");
    }
    if let Some(s) = e.signal {
        let _ = write!(line, " signal {s}");
    }
    if let Some(c) = e.exit_code {
        let _ = write!(line, " exit code {c}");
    }
    if let Some(p) = e.pid {
        let _ = write!(line, " pid {p}");
    }
    if let Some(s) = e.status {
        let _ = write!(line, " status {s}");
    }
    if let Some(l) = e.lasted_s {
        let _ = write!(line, " after {l:.2} s");
    }
    if let Some(g) = e.gap_s {
        let _ = write!(line, " after {g:.2} s without state (wall)");
    }
    if let Some(o) = e.other {
        let _ = write!(line, " with uav {o}");
    }
    if let Some(d) = e.distance_m {
        let _ = write!(line, " at {d:.3} m");
    }
    line
}

/// Prints the faults of a run's summary with their recovery times, and its reactions (what
/// `encircle run` shows after its convergence table).
pub fn print_faults(s: &Summary) {
    for line in fault_lines(&s.faults, &s.reactions, Some(&s.reaction_counts)) {
        println!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_shows_both_re_form_figures_and_says_not_re_formed() {
        let crash = |recovery| FaultReport {
            source: "timeline".into(),
            kind: "agent_crash".into(),
            uav: UavRef::One(1),
            at: 20.0,
            duration: 0.0,
            params: [0.0; 4],
            seed: 0,
            applied: true,
            recovery,
        };
        let back = Recovery {
            reform_live_s: Some(15.25),
            reform_live_n: 3,
            rejoin_s: Some(21.0),
            reform_rejoin_s: None,
            reform_rejoin_n: 4,
            ..Default::default()
        };
        let gone = Recovery {
            reform_live_n: 3,
            ..Default::default()
        };
        let lines = fault_lines(&[crash(back), crash(gone)], &[], None);
        assert!(lines[1].contains("re-form s (live)"), "{lines:?}");
        assert!(
            lines[2].contains("15.25 (3)") && lines[2].contains("not re-formed (4)"),
            "{lines:?}"
        );
        assert!(
            lines[3].contains("not re-formed (3)") && lines[3].trim_end().ends_with('-'),
            "{lines:?}"
        );
    }
}
