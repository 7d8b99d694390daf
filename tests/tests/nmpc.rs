//! The NMPC on the unicycle, the safety distance and moving targets, end to end through real
//! processes in lockstep mode, read back from the record.

use std::time::Duration;

use encircle_tests::{
    convergence, convergence_after, read_record, run_encircle, text, unique_run_id, workspace,
    RecordData, Scratch,
};

fn fly(tag: &str, args: &[&str]) -> RecordData {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let id = unique_run_id(tag);
    let mut full = vec!["run", "--quiet", "--record", record.to_str().unwrap()];
    full.extend_from_slice(args);
    let out = run_encircle(&id, &full, Duration::from_secs(600));
    assert!(out.status.success(), "{}", text(&out));
    read_record(&record)
}

fn scenario(name: &str) -> String {
    workspace()
        .join("scenarios")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

/// Every NMPC command is within the unicycle's bounds.
fn commands_in_bounds(data: &RecordData) {
    for (i, cmds) in data.cmds.iter().enumerate() {
        assert!(!cmds.is_empty());
        for c in cmds {
            assert!(
                c[0].abs() <= 0.5 + 1e-12 && c[1].abs() <= 0.5 + 1e-12,
                "UAV {i}: command {c:?} outside |ω| ≤ 0.5, |a| ≤ 0.5"
            );
        }
    }
}

#[test]
fn the_paper_nmpc_case_converges() {
    let data = fly("nmpc", &[&scenario("paper-nmpc.toml")]);
    let c = convergence(&data, 1.5, 0.15);
    eprintln!("{c:?}");
    for i in 0..3 {
        let (sr, sw) = (
            c.settle_r[i].expect("radius settles"),
            c.settle_phidot[i].expect("angular speed settles"),
        );
        assert!(sr <= 25.0, "UAV {i} radius settles at {sr} s");
        assert!(sw <= 30.0, "UAV {i} angular speed settles at {sw} s");
        assert!(
            c.final_r_err[i] <= 1e-3 && c.final_phidot_err[i] <= 1e-3,
            "UAV {i}: {c:?}"
        );
        assert!(c.min_r[i] >= 0.3, "UAV {i} came within {} m", c.min_r[i]);
    }
    let sg = c.settle_gaps.expect("gaps settle");
    assert!(sg <= 45.0, "gaps settle at {sg} s");
    assert!(c.final_gap_err <= 1e-3, "{c:?}");
    commands_in_bounds(&data);
}

#[test]
fn with_the_papers_weights_no_uav_comes_closer_than_r_safe() {
    let data = fly(
        "nmpc-mu1",
        &[&scenario("paper-nmpc.toml"), "--set", "controller.mu=1"],
    );
    let c = convergence(&data, 1.5, 0.15);
    eprintln!("closest approach per UAV: {:?}", c.min_r);
    for i in 0..3 {
        assert!(
            c.min_r[i] >= 0.3,
            "UAV {i} came within {} m of the target",
            c.min_r[i]
        );
    }
    commands_in_bounds(&data);
}

#[test]
fn full_sqp_under_its_budget_flies_too() {
    let data = fly(
        "nmpc-sqp",
        &[
            &scenario("paper-nmpc.toml"),
            "--set",
            "controller.nmpc.mode=sqp",
            "--duration",
            "120",
        ],
    );
    let c = convergence(&data, 1.5, 0.15);
    eprintln!("{c:?}");
    for i in 0..3 {
        assert!(c.final_r_err[i] <= 1e-2, "UAV {i}: {c:?}");
    }
    commands_in_bounds(&data);
}

#[test]
fn a_moving_target_is_encircled_by_the_lmpc() {
    let data = fly("moving-lmpc", &[&scenario("moving-target.toml")]);
    let c = convergence_after(&data, 1.5, 0.15, 60.0);
    eprintln!(
        "LMPC, circle target: after 60 s, |r − R_D| ≤ {:.2e} m, |gap − 2π/3| ≤ {:.2e} rad",
        c.late_r_err, c.late_gap_err
    );
    assert!(c.late_r_err < 0.01, "{c:?}");
    assert!(c.late_gap_err < 0.05, "{c:?}");
}

#[test]
fn a_moving_target_is_encircled_by_the_nmpc() {
    let data = fly(
        "moving-nmpc",
        &[
            &scenario("paper-nmpc.toml"),
            "--set",
            "target.motion=circle",
            "--set",
            "target.x=-1",
            "--set",
            "target.radius=1",
            "--set",
            "target.omega=0.02",
        ],
    );
    let c = convergence_after(&data, 1.5, 0.15, 120.0);
    eprintln!(
        "NMPC, circle target: after 120 s, |r − R_D| ≤ {:.2e} m, |gap − 2π/3| ≤ {:.2e} rad",
        c.late_r_err, c.late_gap_err
    );
    assert!(c.late_r_err < 0.05, "{c:?}");
    assert!(c.late_gap_err < 0.1, "{c:?}");
    commands_in_bounds(&data);
}

#[test]
fn every_shipped_scenario_runs() {
    for f in std::fs::read_dir(workspace().join("scenarios"))
        .unwrap()
        .flatten()
    {
        let path = f.path();
        let name = f.file_name().to_string_lossy().into_owned();
        // Fault scenarios and the realtime four-UAV bench are run by tests/faults.rs, the
        // thousand-UAV case by tests/scale.rs, the runs over a link by tests/link.rs, the
        // campaigns (not scenarios) by tests/campaign.rs, the FMU plant's (which need
        // `make -C fmus`) by tests/fmu_plant.rs.
        if name.starts_with("faults-")
            || name.ends_with("-fmu.toml")
            || name.starts_with("link-")
            || name.starts_with("campaign-")
            || name == "four-uavs.toml"
            || name == "scale-1000.toml"
        {
            continue;
        }
        if path.extension().is_some_and(|x| x == "toml") {
            let data = fly("every", &[path.to_str().unwrap(), "--duration", "5"]);
            assert_eq!(data.states[0].len(), 501, "{}", path.display());
        }
    }
}
