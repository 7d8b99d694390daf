//! The misses by cause, from the record's `/miss` messages (docs/ARCHITECTURE.md §3.8): per
//! cause, how many of each loop, their share of all misses, and the median of the part that
//! caused them, most first.

use encircle_record::MissMsg;
use serde::Serialize;

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CauseRow {
    pub cause: String,
    pub mpc: u64,
    pub inner: u64,
    /// Of all misses.
    pub share: f64,
    /// The median of the part named by the cause, ms, where the cause is a part.
    pub median_ms: Option<f64>,
    /// For `fault`: the fault kinds, most first.
    pub faults: Vec<(String, u64)>,
}

/// The part of `m` its cause names, ns.
fn part(m: &MissMsg) -> Option<u64> {
    match m.cause.as_str() {
        "plant_late" => m.release_late_ns,
        "wake_up" => m.wake_ns,
        "queueing" => m.queue_ns,
        "solve" => m.solve_ns,
        "publish" => m.publish_ns,
        "transport" => m.transport_ns,
        _ => None,
    }
}

fn median(mut v: Vec<u64>) -> Option<f64> {
    v.sort_unstable();
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2] as f64),
        _ => Some((v[n / 2 - 1] + v[n / 2]) as f64 / 2.0),
    }
}

/// The rows, most misses first (ties by cause name).
pub fn by_cause(misses: &[MissMsg]) -> Vec<CauseRow> {
    let mut causes: Vec<&str> = misses.iter().map(|m| m.cause.as_str()).collect();
    causes.sort_unstable();
    causes.dedup();
    let total = misses.len().max(1) as f64;
    let mut rows: Vec<CauseRow> = causes
        .into_iter()
        .map(|c| {
            let of: Vec<&MissMsg> = misses.iter().filter(|m| m.cause == c).collect();
            let mpc = of.iter().filter(|m| m.loop_ == "mpc").count() as u64;
            let mut faults: Vec<(String, u64)> = Vec::new();
            for k in of.iter().filter_map(|m| m.fault.as_deref()) {
                match faults.iter_mut().find(|(f, _)| f == k) {
                    Some((_, n)) => *n += 1,
                    None => faults.push((k.to_string(), 1)),
                }
            }
            faults.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            CauseRow {
                cause: c.to_string(),
                mpc,
                inner: of.len() as u64 - mpc,
                share: of.len() as f64 / total,
                median_ms: median(of.iter().filter_map(|m| part(m)).collect()).map(|v| v / 1e6),
                faults,
            }
        })
        .collect();
    rows.sort_by(|a, b| {
        (b.mpc + b.inner)
            .cmp(&(a.mpc + a.inner))
            .then(a.cause.cmp(&b.cause))
    });
    rows
}

/// The table's lines; none when the run missed nothing.
pub fn miss_lines(misses: &[MissMsg]) -> Vec<String> {
    let rows = by_cause(misses);
    if rows.is_empty() {
        return Vec::new();
    }
    let mut out = vec![
        format!("misses by cause ({} in /miss):", misses.len()),
        format!(
            "  {:<11} {:>7} {:>7} {:>6}  {:>10}",
            "cause", "MPC", "inner", "share", "median ms"
        ),
    ];
    for r in rows {
        let median = r.median_ms.map_or("-".into(), |v| format!("{v:.3}"));
        let faults = match r.faults.is_empty() {
            true => String::new(),
            false => {
                let each: Vec<String> = r.faults.iter().map(|(k, n)| format!("{k} {n}")).collect();
                format!("  ({})", each.join(", "))
            }
        };
        out.push(format!(
            "  {:<11} {:>7} {:>7} {:>5.1}%  {:>10}{faults}",
            r.cause,
            r.mpc,
            r.inner,
            100.0 * r.share,
            median
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn miss(lp: &str, cause: &str, solve_ms: u64, fault: Option<&str>) -> MissMsg {
        MissMsg {
            t: 1.0,
            uav: 0,
            loop_: lp.into(),
            tick: 100,
            cause: cause.into(),
            fault: fault.map(String::from),
            release_late_ns: None,
            wake_ns: Some(1_000),
            queue_ns: Some(2_000),
            solve_ns: Some(solve_ms * 1_000_000),
            publish_ns: Some(0),
            transport_ns: Some(0),
            answered_by: Some(100),
            busy_with: None,
        }
    }

    #[test]
    fn causes_are_ranked_with_their_loops_shares_and_the_median_of_their_part() {
        let misses = [
            miss("mpc", "solve", 120, None),
            miss("mpc", "solve", 140, None),
            miss("inner", "solve", 200, None),
            miss("mpc", "fault", 1, Some("setpoint_delay")),
            miss("inner", "fault", 1, Some("agent_stall")),
            miss("inner", "fault", 1, Some("setpoint_delay")),
            miss("inner", "fault", 1, Some("setpoint_delay")),
        ];
        let rows = by_cause(&misses);
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[0].cause.as_str(), rows[0].mpc, rows[0].inner),
            ("fault", 1, 3)
        );
        assert_eq!(rows[0].median_ms, None);
        assert_eq!(
            rows[0].faults,
            [
                ("setpoint_delay".to_string(), 3),
                ("agent_stall".to_string(), 1)
            ]
        );
        assert_eq!((rows[1].mpc, rows[1].inner), (2, 1));
        assert_eq!(rows[1].median_ms, Some(140.0));
        assert!((rows[1].share - 3.0 / 7.0).abs() < 1e-12);
        let lines = miss_lines(&misses);
        assert_eq!(lines[0], "misses by cause (7 in /miss):");
        assert!(
            lines[2].contains("(setpoint_delay 3, agent_stall 1)"),
            "{lines:?}"
        );
        assert!(lines[3].contains("140.000"), "{lines:?}");
        assert!(miss_lines(&[]).is_empty());
    }
}
