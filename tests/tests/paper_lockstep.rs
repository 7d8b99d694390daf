//! End to end, through real processes and real iceoryx2 services: the built-in paper scenario in
//! lockstep mode converges, read back from the record.

use std::time::Duration;

use encircle_runtime::msg::{setpoint_flags, SolveStatus};
use encircle_tests::{
    convergence, read_messages, read_record, run_encircle, setpoints_of, text, unique_run_id,
    Scratch, SetpointMsg,
};

#[test]
fn default_scenario_converges_in_lockstep() {
    let scratch = Scratch::new("paper");
    let record = scratch.path("paper.mcap");
    let id = unique_run_id("paper");
    let out = run_encircle(
        &id,
        &[
            "run",
            "--mode",
            "lockstep",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("MPC solve time"), "{}", text(&out));
    assert!(
        stdout.contains(record.to_str().unwrap()),
        "the record path is printed: {}",
        text(&out)
    );

    let data = read_record(&record);
    assert_eq!(data.states.len(), 3);
    for (i, s) in data.states.iter().enumerate() {
        // 240 s at 100 Hz: ticks 0..=24000, every one recorded, in order.
        assert_eq!(s.len(), 24001, "UAV {i}");
        assert!(
            s.windows(2).all(|w| w[1].tick == w[0].tick + 1),
            "UAV {i}: ticks in order, none lost"
        );
        let failsafe: Vec<u64> = s
            .iter()
            .filter(|r| r.flags & 2 != 0)
            .map(|r| r.tick)
            .collect();
        assert!(
            failsafe.is_empty(),
            "UAV {i}: in failsafe at ticks {:?}…",
            &failsafe[..failsafe.len().min(10)]
        );
    }
    assert_eq!(data.target.len(), 24001);
    let summary = data.summary.as_ref().expect("a /summary message");
    for (i, sp) in data.setpoints.iter().enumerate() {
        let ticks: std::collections::BTreeSet<u64> = sp.iter().map(|s| s.0).collect();
        let missing: Vec<u64> = (0..24000).filter(|k| !ticks.contains(k)).take(10).collect();
        assert_eq!(
            sp.len(),
            24000,
            "UAV {i}: a setpoint for every tick but the last; missing ticks {missing:?}, \
             the monitor counted {} lost; violations {:?}",
            summary.lost_setpoints,
            summary.violations
        );
        assert_eq!(
            sp.iter().filter(|s| s.1 == "mpc").count(),
            2400,
            "UAV {i}: an MPC release every 10 ticks"
        );
    }

    let c = convergence(&data, 1.5, 0.15);
    eprintln!("{c:?}");
    c.assert_paper_case(1e-3, 5e-3);

    // The recorder's own summary agrees with the independent reading.
    assert!(summary.complete);
    assert_eq!(summary.lost_setpoints, 0);
    for i in 0..3 {
        let u = &summary.uavs[i];
        let close = |a: Option<f64>, b: Option<f64>| (a.unwrap() - b.unwrap()).abs() < 0.011;
        assert!(close(u.settle_radius_s, c.settle_r[i]), "{u:?}");
        assert!(close(u.settle_phidot_s, c.settle_phidot[i]), "{u:?}");
    }
    assert!(summary.solve_time.count == 7200);
    assert!(summary.solve_time.p50_ns > 0);

    // The LMPC's fast path solves the releases in closed form, settled or with bounds active
    // (all of them in this case); any it leaves goes through clarabel's iterations.
    let (msgs, _) = read_messages(&record);
    for i in 0..3 {
        let mpc: Vec<&SetpointMsg> = setpoints_of(&msgs, i).filter(|s| s.kind == "mpc").collect();
        let fast: Vec<&&SetpointMsg> = mpc
            .iter()
            .filter(|s| s.flags & setpoint_flags::FAST_PATH != 0)
            .collect();
        eprintln!(
            "UAV {i}: fast path at {} of {} releases",
            fast.len(),
            mpc.len()
        );
        assert!(fast.len() * 10 > mpc.len() * 9, "UAV {i}: {}", fast.len());
        let solved = SolveStatus::Solved as u32;
        assert!(fast.iter().all(|s| s.iterations == 0 && s.status == solved));
        let mut clarabel = mpc
            .iter()
            .filter(|s| s.flags & setpoint_flags::FAST_PATH == 0);
        assert!(clarabel.all(|s| s.iterations > 0));
    }
}
