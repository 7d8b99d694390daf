//! A bench's own processes under `encircle run`: a Python agent in place of one of ours, and a
//! buggy bench plant that omits `ACTIVE`, which must be told so rather than left in silence
//! (docs/PROTOCOL.md §5). The interpreter is `ENCIRCLE_PYTHON`, as in hil_python.rs.

use std::process::{Child, Stdio};
use std::time::Duration;

use encircle_runtime::paths::RunDir;
use encircle_tests::{
    bench_python, convergence, py_command, read_record, start_run, text, wait_for_file, workspace,
};

const LIMIT: Duration = Duration::from_secs(180);

/// Starts `examples/python/SCRIPT --run-id ID ARGS…` once the launcher has set the run up.
fn bench_process(py: &str, script: &str, id: &str, args: &[&str]) -> Child {
    wait_for_file(&RunDir::new(id).expected_subscribers());
    py_command(py)
        .arg(workspace().join("examples/python").join(script))
        .args(["--run-id", id])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the bench's Python process")
}

/// A deliberately wrong plant of tests/python/mutant_plant.py joining run `id`.
fn mutant_plant(py: &str, mutant: &str, id: &str) -> Child {
    wait_for_file(&RunDir::new(id).expected_subscribers());
    py_command(py)
        .arg(workspace().join("tests/python/mutant_plant.py"))
        .args(["--mutant", mutant, "--run-id", id])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the mutant plant")
}

/// Ends a bench process: waits for it (it ends with the run), kills it past the limit.
fn end(mut child: Child) -> std::process::Output {
    let until = std::time::Instant::now() + Duration::from_secs(30);
    while matches!(child.try_wait(), Ok(None)) && std::time::Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().expect("the bench's output")
}

#[test]
fn a_python_agent_replaces_agent_1_and_the_formation_converges() {
    let py = bench_python();
    let t = start_run(
        "hil-agent",
        "lockstep",
        "60",
        &["--external-agent", "1", "--json"],
    );
    let agent = bench_process(&py, "agent.py", &t.id, &["--uav", "1"]);
    let out = t.run.finish(LIMIT);
    let agent = end(agent);
    assert!(
        out.status.success(),
        "{}\nagent: {}",
        text(&out),
        text(&agent)
    );
    assert!(
        text(&agent).contains("UAV 1: completed"),
        "{}",
        text(&agent)
    );
    let data = read_record(&t.record);
    let summary = data.summary.as_ref().expect("a summary");
    let one = &summary.timing.agents[1];
    // Agent 1 is the bench's: it made every release of the control grid, on time.
    assert_eq!((one.mpc.releases, one.mpc.misses), (600, 0), "{one:?}");
    assert!(summary.warnings.is_empty(), "{:?}", summary.warnings);
    convergence(&data, 1.5, 0.15).assert_bench_converged();
}

#[test]
fn a_bench_plant_that_omits_active_is_told_so() {
    let py = bench_python();
    let t = start_run(
        "hil-inactive",
        "lockstep",
        "3",
        &["--external-plant", "--json"],
    );
    let plant = bench_process(&py, "plant.py", &t.id, &["--omit-active"]);
    let out = t.run.finish(LIMIT);
    let log = text(&out);
    end(plant);
    for i in 0..3 {
        let said = format!("UAV {i} is not live: flag ACTIVE is not set");
        assert_eq!(log.matches(&said).count(), 1, "said once per UAV: {log}");
    }
    assert!(
        log.contains("warning: no agent made an MPC release in 3.0 s of tactic"),
        "{log}"
    );
    let summary = read_record(&t.record).summary.expect("a summary");
    assert_eq!(summary.timing.mpc_releases, 0);
    // The swarm's line, and one per UAV the plant never set ACTIVE on (counted until it is
    // removed, after timing.removal_timeout without a setpoint: 1 s, 100 samples).
    assert_eq!(summary.warnings.len(), 4, "{:?}", summary.warnings);
    for i in 0..3 {
        let said = format!("UAV {i}: not ACTIVE in 100 of the plant's 301 samples");
        assert!(
            summary.warnings.iter().any(|w| w.starts_with(&said)),
            "{:?}",
            summary.warnings
        );
    }
}

#[test]
fn a_bench_plant_that_stamps_the_wrong_tick_is_told_so() {
    let py = bench_python();
    let t = start_run(
        "hil-stamp",
        "lockstep",
        "2",
        &["--external-plant", "--json"],
    );
    let plant = mutant_plant(&py, "stale-stamp", &t.id);
    let out = t.run.finish(LIMIT);
    let log = text(&out);
    end(plant);
    for i in 0..3 {
        let said = format!("UAV {i} is not live: its stamp_tick 0 is not the sample's tick 1");
        assert_eq!(log.matches(&said).count(), 1, "said once per UAV: {log}");
    }
    assert!(out.status.success(), "the run itself goes on: {log}");
}
