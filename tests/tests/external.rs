//! A bench's own plant (`encircle run --external-plant`, docs/PROTOCOL.md): the launcher starts
//! every other process, waits for the foreign state publisher, supervises it through the node
//! list, and ends with it. The "bench" here is a real process the launcher did not start: an
//! `encircle plant` started by hand, so that a lockstep run must come out exactly as with the
//! launcher's own plant. (The Python reference plant is tested in hil_python.rs.)

use std::time::Duration;

use encircle_runtime::paths::RunDir;
use encircle_tests::{
    processes_with, read_record, report_csv, run_against, shm_files, start_against, start_run,
    text, unique_run_id, wait_for_file, TestRun,
};

const LIMIT: Duration = Duration::from_secs(120);

/// Starts the bench's plant for run `id`, with the scenario and the subscriber count that the
/// launcher left in the run's directory.
fn bench_plant(id: &str) -> encircle_tests::Launched {
    let dir = RunDir::new(id);
    let expect = wait_for_file(&dir.expected_subscribers());
    let scenario = dir.scenario().to_string_lossy().into_owned();
    let args = [
        "plant",
        "--domain",
        id,
        "--scenario",
        &scenario,
        "--expect-subscribers",
        expect.trim(),
    ];
    start_against(id, &args)
}

fn assert_all_ended(id: &str) {
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "processes left"
    );
    assert_eq!(shm_files(id), 0, "shared-memory files left");
}

#[test]
fn an_external_plant_flies_the_agents_exactly_as_the_launchers_own() {
    let ours = start_run("ext-own", "lockstep", "5", &[]);
    let out = ours.run.finish(LIMIT);
    assert!(out.status.success(), "{}", text(&out));

    let TestRun {
        scratch,
        record,
        id,
        run,
    } = start_run("ext-bench", "lockstep", "5", &["--external-plant"]);
    let plant = bench_plant(&id);
    let out = run.finish(LIMIT);
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("waiting for an external plant"), "{log}");
    assert!(log.contains("external plant connected"), "{log}");
    assert!(plant.finish(LIMIT).status.success());
    let summary = read_record(&record).summary.expect("a summary");
    assert!(summary.complete, "{log}");
    assert_eq!(summary.ticks, 500);
    assert_eq!(
        report_csv(&record),
        report_csv(&ours.record),
        "the CSVs differ"
    );
    assert_all_ended(&id);
    drop(scratch);
}

#[test]
fn no_external_plant_within_the_startup_timeout_is_a_clear_failure() {
    let t = start_run(
        "ext-none",
        "lockstep",
        "5",
        &["--external-plant", "--set", "timing.startup_timeout=1"],
    );
    let out = t.run.finish(LIMIT);
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    let service = format!("encircle/{}/state", t.id);
    assert!(
        log.contains(&format!(
            "no external plant published on {service} within 1 s"
        )),
        "{log}"
    );
    assert_all_ended(&t.id);
}

#[test]
fn an_external_plant_that_dies_ends_the_run_and_a_second_plant_is_refused() {
    let t = start_run("ext-crash", "realtime", "60", &["--external-plant"]);
    let plant = bench_plant(&t.id);
    let dir = RunDir::new(&t.id);
    // Until the plant has published its first sample, it has no epoch.
    wait_for_file(&dir.plant_epoch());
    std::thread::sleep(Duration::from_secs(2));

    // A second plant of the same run: bad input, nothing started, and the run goes on.
    let scenario = dir.scenario().to_string_lossy().into_owned();
    let second = start_against(
        &t.id,
        &["plant", "--domain", &t.id, "--scenario", &scenario],
    );
    let out = second.finish(LIMIT);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("already has a live publisher"),
        "{}",
        text(&out)
    );

    // SAFETY: kill(2) only sends a signal, to the bench's plant this test started.
    unsafe {
        libc::kill(plant.pid() as i32, libc::SIGKILL);
    }
    let out = t.run.finish(LIMIT);
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("died without ending the run"), "{log}");
    let summary = read_record(&t.record).summary.expect("a summary");
    assert!(!summary.complete, "a run cut short is incomplete: {log}");
    assert!(summary.ticks > 100, "{log}");
    drop(plant);
    assert_all_ended(&t.id);
}

/// With agent hosts, a process must control exactly one setpoint service's UAVs: an agent for
/// one UAV of a host's is bad input, named with the command that fits, and touches nothing.
#[test]
fn an_agent_for_part_of_a_hosts_uavs_is_refused_with_the_command_that_fits() {
    let id = unique_run_id("ext-group");
    let out = run_against(
        &id,
        &[
            "agent",
            "--domain",
            &id,
            "--set",
            "swarm.n=5",
            "--set",
            "swarm.agents_per_process=2",
            "--set",
            "plant.initial=[]",
            "--uav",
            "3",
        ],
        LIMIT,
    );
    let log = text(&out);
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(
        log.contains("puts UAV 3 with UAVs 2..4 on setpoint/1")
            && log.contains("`encircle agent --uavs 2..4`"),
        "{log}"
    );
    assert_eq!(shm_files(&id), 0, "nothing of the run was created");
}
