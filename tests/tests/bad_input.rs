//! Bad input fails before anything starts, with a message naming the problem.

use std::time::Duration;

use encircle_tests::{processes_with, run_encircle, shm_files, text, unique_run_id, Scratch};

/// Runs `encircle run ARGS` and checks that it refused to start: exit status 2, a message that
/// contains every `expect` string, no record, no process and no shared memory of the run.
fn refused(args: &[&str], expect: &[&str]) {
    let scratch = Scratch::new("bad");
    let record = scratch.path("never.mcap");
    let id = unique_run_id("bad");
    let mut full = vec!["run"];
    full.extend_from_slice(args);
    full.extend_from_slice(&["--record", record.to_str().unwrap()]);
    let out = run_encircle(&id, &full, Duration::from_secs(30));
    let all = text(&out);
    assert_eq!(out.status.code(), Some(2), "{all}");
    for e in expect {
        assert!(all.contains(e), "expected {e:?} in the message: {all}");
    }
    assert!(!record.exists(), "nothing is recorded");
    assert!(
        !record.with_extension("toml").exists(),
        "nothing is written"
    );
    assert_eq!(shm_files(&id), 0, "no shared memory was created");
    assert!(processes_with(&id).is_empty(), "no process was started");
}

#[test]
fn malformed_scenario_file() {
    let scratch = Scratch::new("malformed");
    let f = scratch.path("bad.toml");
    std::fs::write(&f, "[swarm]\nn = 3\nr_d = = 1.5\n").unwrap();
    refused(&[f.to_str().unwrap()], &["bad.toml:3", "not valid TOML"]);
}

#[test]
fn unknown_key_in_the_file() {
    let scratch = Scratch::new("unknown");
    let f = scratch.path("unknown.toml");
    std::fs::write(
        &f,
        "[swarm]\nn = 3\n\n[controller]\nhorizon = 5\nhorizont = 6\n",
    )
    .unwrap();
    refused(
        &[f.to_str().unwrap()],
        &["unknown.toml:6", "unknown field", "horizont"],
    );
}

#[test]
fn zero_uavs() {
    let scratch = Scratch::new("zero");
    let f = scratch.path("zero.toml");
    std::fs::write(&f, "[swarm]\nn = 0\n").unwrap();
    refused(
        &[f.to_str().unwrap()],
        &["zero.toml:2", "swarm.n", "1..=4096"],
    );
}

#[test]
fn non_positive_radius() {
    refused(
        &["--set", "swarm.r_d=0"],
        &["swarm.r_d", "--set swarm.r_d=0", "allowed > 0"],
    );
    refused(&["--set", "swarm.r_d=-1.5"], &["swarm.r_d", "allowed > 0"]);
}

#[test]
fn unknown_set_key() {
    refused(
        &["--set", "controller.nu=1"],
        &["controller.nu", "unknown key", "controller.mu"],
    );
    refused(&["--set", "nosuch.key=1"], &["nosuch.key", "unknown key"]);
}

#[test]
fn wrong_type_in_set() {
    refused(&["--set", "swarm.n=three"], &["swarm.n"]);
    refused(
        &["--set", "timing.releases=sometimes"],
        &["timing.releases", "`sometimes`", "`aligned` or `spread`"],
    );
}

#[test]
fn missing_scenario_file() {
    refused(
        &["/nonexistent/scenario.toml"],
        &["/nonexistent/scenario.toml", "cannot read"],
    );
}

#[test]
fn a_fault_naming_a_uav_that_does_not_exist() {
    let scratch = Scratch::new("faultuav");
    let f = scratch.path("fault.toml");
    std::fs::write(
        &f,
        "[swarm]\nn = 3\n\n[[fault]]\nat = 10.0\nkind = \"agent_crash\"\nuav = 5\n",
    )
    .unwrap();
    refused(
        &[f.to_str().unwrap()],
        &["fault.toml:7", "fault[0].uav", "does not exist", "0..3"],
    );
}

#[test]
fn a_fault_after_the_end_of_the_run_or_of_an_unknown_kind() {
    let scratch = Scratch::new("faultat");
    let f = scratch.path("late.toml");
    std::fs::write(
        &f,
        "[timing]\nduration = 30.0\n\n[[fault]]\nat = 45.0\nduration = 1.0\nkind = \"sensor_stuck\"\n",
    )
    .unwrap();
    refused(
        &[f.to_str().unwrap()],
        &["late.toml:5", "fault[0].at", "timing.duration"],
    );
    let g = scratch.path("kind.toml");
    std::fs::write(&g, "[[fault]]\nat = 5.0\nkind = \"meltdown\"\n").unwrap();
    refused(&[g.to_str().unwrap()], &["kind.toml:3", "meltdown"]);
}

#[test]
fn a_bad_failsafe_landing_or_respacing_names_its_key_and_line() {
    let scratch = Scratch::new("failsafe");
    for (name, text, expect) in [
        (
            "policy.toml",
            "[plant]\nfailsafe = \"parachute\"\n",
            &["policy.toml:2", "parachute", "hover", "land"][..],
        ),
        (
            "after.toml",
            "[timing]\nsetpoint_timeout = 0.5\nremoval_timeout = 1.0\n[plant.landing]\nafter = 0.2\n",
            &["after.toml:5", "plant.landing.after", "timing.setpoint_timeout = 0.5"],
        ),
        (
            "descent.toml",
            "[plant.landing]\ndescent = 900.0\n",
            &["descent.toml:2", "plant.landing.descent", "0..=600"],
        ),
        (
            "gamma.toml",
            "[swarm]\ngamma_recovery = 0.6\n",
            &["gamma.toml:2", "swarm.gamma_recovery", "respacing = \"consensus\""],
        ),
    ] {
        let f = scratch.path(name);
        std::fs::write(&f, text).unwrap();
        refused(&[f.to_str().unwrap()], expect);
    }
    refused(
        &["--set", "swarm.respacing=faster"],
        &[
            "--set swarm.respacing=faster",
            "swarm.respacing",
            "slots",
            "consensus",
        ],
    );
}
