//! Scale: a hundred UAVs in lockstep, flown by two agent hosts (docs/ARCHITECTURE.md §8). The tests take one
//! lock: run side by side, their ten processes on two cores slowed a lockstep run to a crawl once.

use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    gaps_settle, processes_with, read_record, start_run, text, wait_for_processes, window_errors,
    workspace, TestRun,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[test]
fn a_hundred_uavs_in_lockstep_converge_and_their_gaps_settle() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scenario = workspace().join("scenarios/scale-100.toml");
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "n100",
        "lockstep",
        "60",
        &[scenario.to_str().unwrap(), "--quiet"],
    );
    // Plant, monitor and two agent hosts of 50 UAVs each, not a hundred processes.
    let seen = wait_for_processes(&id, 4);
    let hosts: Vec<_> = seen
        .iter()
        .filter(|(_, c)| c.contains("agent --uavs"))
        .collect();
    assert_eq!(hosts.len(), 2, "{hosts:?}");
    let out = run.finish(Duration::from_secs(300));
    assert!(out.status.success(), "{}", text(&out));
    assert!(processes_with(&format!("--domain {id}")).is_empty());

    let data = read_record(&record);
    assert_eq!(data.states.len(), 100);
    assert!(
        data.states.iter().all(|s| s.len() == 6001),
        "every state of every UAV"
    );
    let all: Vec<usize> = (0..100).collect();
    let end = 6001;
    let settled = gaps_settle(&data, &all, 0, end, 0.05).expect("the gaps settle") as f64 / 100.0;
    let (er, ew, eg) = window_errors(&data, &all, end - 500..end, 20.0, 0.05);
    eprintln!(
        "N = 100: gaps within 0.05 rad of 2π/100 from {settled:.2} s; last 5 s: |r−R_D| ≤ \
         {er:.2e} m, |φ̇−φ_D| ≤ {ew:.2e} rad/s, |gap−2π/N| ≤ {eg:.2e} rad"
    );
    assert!(er < 0.05 && ew < 0.01 && eg < 0.05, "{er} {ew} {eg}");
    let summary = data.summary.as_ref().expect("summary");
    assert_eq!(summary.n, 100);
    // The summary's gap settle time is the record's at the summary's own tolerance, a tenth of
    // 2π/100 (docs/ARCHITECTURE.md §4.5), which the gaps of 60 s do not reach: the paper's
    // 0.05 rad, the band checked above, is 80 % of the spacing at N = 100.
    let tol = summary.tolerances.gap_rad;
    assert!((tol - std::f64::consts::TAU / 1e3).abs() < 1e-12, "{tol}");
    let at_tol = gaps_settle(&data, &all, 0, end, tol);
    eprintln!("N = 100: gaps within {tol:.2e} rad from {at_tol:?} (samples)");
    assert_eq!(
        summary.gaps_settle_s.map(|t| (t * 100.0).round() as usize),
        at_tol,
        "the summary's gap settle time against the record's"
    );
}

#[test]
fn a_thousand_uavs_fly_in_lockstep_on_four_agent_hosts() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scenario = workspace().join("scenarios/scale-1000.toml");
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "n1000",
        "lockstep",
        "2",
        &[scenario.to_str().unwrap(), "--quiet"],
    );
    let out = run.finish(Duration::from_secs(300));
    assert!(out.status.success(), "{}", text(&out));
    assert!(processes_with(&format!("--domain {id}")).is_empty());
    let data = read_record(&record);
    assert_eq!(data.states.len(), 1000);
    assert!(
        data.states.iter().all(|s| s.len() == 201),
        "every state of every UAV"
    );
    // Every UAV was commanded on every tick: none went to failsafe.
    const FAILSAFE: u64 = 1 << 1;
    assert!(data
        .states
        .iter()
        .all(|s| s.iter().all(|r| r.flags & FAILSAFE == 0)));
    // …and the record holds every setpoint: one per tick, ticks 0 to 199.
    let short: Vec<String> = data
        .setpoints
        .iter()
        .enumerate()
        .filter(|(_, s)| s.len() < 200)
        .map(|(i, s)| {
            let missing: Vec<u64> = (0..200u64)
                .filter(|k| !s.iter().any(|(t, _, _)| t == k))
                .take(5)
                .collect();
            format!("UAV {i}: {} setpoints, missing ticks {missing:?}", s.len())
        })
        .collect();
    assert!(
        short.is_empty(),
        "{} UAVs: {:?}",
        short.len(),
        &short[..short.len().min(10)]
    );
    // Releases spread over the period (`timing.releases = "spread"`): every UAV solves at
    // once on tick 0, having no plan, and then only on the ticks k ≡ i (mod 10), so each tick
    // after the first carries 100 of the swarm's solves, not all 1000 on one tick in ten.
    let off_grid: Vec<String> = (data.setpoints.iter().enumerate())
        .filter_map(|(i, s)| {
            let mpc: Vec<u64> = (s.iter())
                .filter(|(_, kind, _)| kind == "mpc")
                .map(|(t, _, _)| *t)
                .collect();
            let due: Vec<u64> = (0..200u64)
                .filter(|&k| k == 0 || k % 10 == i as u64 % 10)
                .collect();
            (mpc != due).then(|| format!("UAV {i}: MPC at {mpc:?}"))
        })
        .collect();
    assert!(
        off_grid.is_empty(),
        "{:?}",
        &off_grid[..off_grid.len().min(5)]
    );
    let summary = data.summary.expect("summary");
    assert_eq!(summary.timing.mpc_misses, 0, "{:?}", summary.violations);
    // "Settled" is a tenth of φ_D and of the spacing here (docs/ARCHITECTURE.md §4.5). With the
    // paper's 0.01 rad/s, more than φ_D itself, every UAV starting at rest (φ̇ = 0) counted as
    // settled at t = 0.
    let tol = summary.tolerances;
    assert!(
        (tol.phidot_rad_s - 5e-4).abs() < 1e-12
            && (tol.gap_rad - std::f64::consts::TAU / 1e4).abs() < 1e-12,
        "{tol:?}"
    );
    let at_zero: Vec<usize> = (summary.uavs.iter())
        .filter(|u| u.settle_phidot_s == Some(0.0))
        .map(|u| u.uav)
        .collect();
    assert!(at_zero.is_empty(), "φ̇ settled at t = 0: {at_zero:?}");
}
