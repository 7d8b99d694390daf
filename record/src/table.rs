//! The timing table that `monitor`, `run` and `report` print from a [`TimingSummary`], and the
//! table of a run's hosts.

use encircle_runtime::timing::TimingSummary;

use crate::HostReport;

/// One line per host of a run over hosts: its agents' round trip and the transport's share,
/// their misses, their failsafe entries and recoveries, and the recovery after each of its
/// faults. None for a run on one host.
pub fn host_table(hosts: &[HostReport]) -> Vec<String> {
    let mut rows = Vec::new();
    if hosts.is_empty() {
        return rows;
    }
    rows.push(format!(
        "{:<16} {:>5} {:>9} {:>9} {:>9} {:>5} {:>12} {:>10} {:>8}",
        "host",
        "uavs",
        "rt p50 µs",
        "rt p99 µs",
        "transport",
        "share",
        "inner misses",
        "mpc misses",
        "failsafe"
    ));
    for h in hosts {
        let share = match h.round_trip.p50_ns {
            0 => 0.0,
            rt => 100.0 * h.transport.p50_ns as f64 / rt as f64,
        };
        rows.push(format!(
            "{:<16} {:>5} {:>9.1} {:>9.1} {:>9.1} {:>4.0}% {:>12} {:>10} {:>8}",
            format!("{}{}", h.name, if h.plant { " (plant)" } else { "" }),
            h.uavs.len(),
            us(h.round_trip.p50_ns),
            us(h.round_trip.p99_ns),
            us(h.transport.p50_ns),
            share,
            format!("{}/{}", h.inner_misses, h.inner_releases),
            format!("{}/{}", h.mpc_misses, h.mpc_releases),
            format!("{}/{}", h.recoveries, h.failsafe_entries),
        ));
        for f in &h.faults {
            let rec = f.recovery_s.map_or("not recovered".to_string(), |s| {
                format!("recovered in {s:.2} s")
            });
            rows.push(format!("{:<16} {} at {:.2} s: {rec}", "", f.kind, f.at));
        }
    }
    rows.push(
        "(failsafe: recoveries/entries of its UAVs; share: transport p50 of round trip p50)".into(),
    );
    rows
}

/// One line per agent and loop, and the plant's line; at most 80 columns.
/// Each row comes with whether it shows a miss or an overrun (drawn in red in a terminal).
pub fn table(t: &TimingSummary, new_misses: &[[u64; 2]]) -> Vec<(String, bool)> {
    let mut rows = agent_rows(t, new_misses);
    rows.push(plant_row(t));
    link_rows(t, &mut rows);
    note_rows(t, &mut rows);
    rows
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// The header, and per agent its MPC and inner-loop rows.
fn agent_rows(t: &TimingSummary, new_misses: &[[u64; 2]]) -> Vec<(String, bool)> {
    let mut rows = vec![(
        format!(
            "{:>4} {:<5} {:>8} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9}",
            "uav", "loop", "releases", "misses", "new", "p50 µs", "p99 µs", "max µs", "solve p99"
        ),
        false,
    )];
    for (i, a) in t.agents.iter().enumerate() {
        for (k, (name, l)) in [("mpc", &a.mpc), ("inner", &a.inner)]
            .into_iter()
            .enumerate()
        {
            let new = new_misses.get(i).map(|m| m[k]).unwrap_or(0);
            let solve = if k == 0 {
                format!("{:>9.1}", us(a.solve.p99_ns))
            } else {
                String::new()
            };
            rows.push((
                format!(
                    "{:>4} {:<5} {:>8} {:>8} {:>+6} {:>9.1} {:>9.1} {:>9.1} {}",
                    a.uav,
                    name,
                    l.releases,
                    l.misses,
                    new,
                    us(l.response.p50_ns),
                    us(l.response.p99_ns),
                    us(l.response.max_ns),
                    solve
                ),
                l.misses > 0,
            ));
        }
    }
    rows
}

fn plant_row(t: &TimingSummary) -> (String, bool) {
    let p = &t.plant;
    (
        format!(
            "plant ticks {:>8}  late p50 {:>7.1} p99 {:>7.1} max {:>8.1} µs  overruns {}",
            p.ticks,
            us(p.lateness.p50_ns),
            us(p.lateness.p99_ns),
            us(p.lateness.max_ns),
            p.overruns
        ),
        p.overruns > 0,
    )
}

fn link_rows(t: &TimingSummary, rows: &mut Vec<(String, bool)>) {
    // Across a link: each agent's round trip on the plant host's clock, and the transport's
    // share of it (the link and tunnels for a far agent, shared memory for a near one).
    if t.agents.iter().any(|a| a.far) {
        for a in &t.agents {
            let share = if a.round_trip.p50_ns > 0 {
                100.0 * a.transport.p50_ns as f64 / a.round_trip.p50_ns as f64
            } else {
                0.0
            };
            rows.push((
                format!(
                    "{:>4} {:<4} round trip p50 {:>8.1} p99 {:>8.1} µs; transport p50 {:>8.1} p99 {:>8.1} µs ({share:.0} %)",
                    a.uav,
                    if a.far { "far" } else { "near" },
                    us(a.round_trip.p50_ns),
                    us(a.round_trip.p99_ns),
                    us(a.transport.p50_ns),
                    us(a.transport.p99_ns),
                ),
                false,
            ));
        }
    }
}

/// What the misses owe to the plant and to injected setpoint drops.
fn note_rows(t: &TimingSummary, rows: &mut Vec<(String, bool)>) {
    // Misses no agent could have avoided: the plant published the deadline's sample early.
    let (mpc_late, inner_late) = t.agents.iter().fold((0, 0), |(m, i), a| {
        (m + a.mpc.plant_late, i + a.inner.plant_late)
    });
    if mpc_late + inner_late > 0 {
        rows.push((
            format!(
                "of the misses, plant-late (windows the plant cut short): mpc {mpc_late}, inner {inner_late}"
            ),
            false,
        ));
    }
    // Misses against the setpoints the plant dropped on purpose: each drop costs a miss.
    if t.dropped_setpoints > 0 {
        let hit: Vec<_> = t
            .agents
            .iter()
            .filter(|a| a.dropped_setpoints > 0)
            .collect();
        let misses: u64 = hit.iter().map(|a| a.inner.misses).sum();
        rows.push((
            format!(
                "injected setpoint drops {} on {} agent(s); their inner-loop misses {}",
                t.dropped_setpoints,
                hit.len(),
                misses
            ),
            false,
        ));
    }
}
