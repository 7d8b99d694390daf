//! Crash hygiene through real processes: a SIGKILLed launcher's files are removed by the next
//! process start of any run, and `encircle clean` removes dead runs' files but never a live run's.

use std::time::{Duration, Instant};

use encircle_runtime::paths::RunDir;
use encircle_tests::{
    processes_with, run_against, shm_files, start_run, text, wait_for_processes, wait_for_run,
    workspace, TestRun,
};

/// One test at a time: every process start sweeps the files of dead runs, and `clean` removes
/// them, so one test's dead run is another's to sweep: run in parallel, a test could find the
/// files it left gone before its own `clean`.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// SIGKILLs the launcher of `run` and waits (at most 30 s) until its children have died with it.
fn kill_launcher(run: &TestRun) {
    // SAFETY: kill(2) of our own child.
    unsafe {
        libc::kill(run.run.pid() as i32, libc::SIGKILL);
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    while !processes_with(&format!("--domain {}", run.id)).is_empty() {
        assert!(
            Instant::now() < deadline,
            "the children of {} outlived it",
            run.id
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_launcher_sigkilled_at_n_1000_leaves_nothing_once_another_run_starts() {
    let _one = lock();
    let scenario = workspace().join("scenarios/scale-1000.toml");
    let first = start_run(
        "hyg1000",
        "lockstep",
        "60",
        &[scenario.to_str().unwrap(), "--quiet"],
    );
    // The plant, four agent hosts and the monitor.
    let up = wait_for_processes(&first.id, 6);
    assert!(up.len() >= 6, "the run did not come up: {up:?}");
    kill_launcher(&first);
    // Its services (state, one setpoint service per agent host, the events, fault, lifecycle),
    // their data segments and the dead nodes' ports: 13 files with four hosts (thousands when
    // every UAV had a setpoint service of its own).
    let leaked = shm_files(&first.id);
    assert!(leaked > 10, "a killed run leaves its files: {leaked}");
    assert!(RunDir::new(&first.id).exists());

    let next = start_run("hygnext", "lockstep", "0.5", &["--quiet"]);
    let out = next.run.finish(Duration::from_secs(120));
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(shm_files(&first.id), 0, "files of {} left", first.id);
    assert!(!RunDir::new(&first.id).exists(), "{} left", first.id);
}

#[test]
fn encircle_clean_refuses_a_live_run_and_leaves_its_files() {
    let _one = lock();
    let live = start_run("hyglive", "realtime", "60", &["--quiet"]);
    wait_for_run(&live.id);
    let before = shm_files(&live.id);
    assert!(before > 0);

    let out = run_against(
        &live.id,
        &["clean", "--run-id", &live.id],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&live.id) && err.contains("is live"), "{err}");

    let out = run_against(&live.id, &["clean"], Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains(&live.id),
        "{}",
        text(&out)
    );
    assert!(
        shm_files(&live.id) >= before,
        "a live run's files were removed"
    );
    assert!(RunDir::new(&live.id).exists());
    let mut run = live.run;
    assert!(!run.has_ended(), "the live run was disturbed");
}

#[test]
fn a_dry_run_removes_nothing_and_clean_removes_a_dead_run() {
    let _one = lock();
    let dead = start_run("hygdead", "realtime", "60", &["--quiet"]);
    wait_for_run(&dead.id);
    kill_launcher(&dead);
    let leaked = shm_files(&dead.id);
    assert!(leaked > 0);

    let out = run_against(&dead.id, &["clean", "--dry-run"], Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out));
    let listed = String::from_utf8_lossy(&out.stdout);
    assert!(
        listed.contains(&dead.id) && listed.contains("dry run"),
        "{listed}"
    );
    assert_eq!(shm_files(&dead.id), leaked, "a dry run removed files");
    assert!(RunDir::new(&dead.id).exists());

    let out = run_against(
        &dead.id,
        &["clean", "--run-id", &dead.id],
        Duration::from_secs(30),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("removed"));
    assert_eq!(shm_files(&dead.id), 0);
    assert!(!RunDir::new(&dead.id).exists());

    let again = run_against(
        &dead.id,
        &["clean", "--run-id", &dead.id],
        Duration::from_secs(30),
    );
    assert!(again.status.success(), "{}", text(&again));
    assert!(String::from_utf8_lossy(&again.stdout).contains("nothing to clean for run"));
}
