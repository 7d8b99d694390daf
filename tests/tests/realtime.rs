//! Realtime runs: separate OS processes on real shared memory. These tests share the machine's
//! two cores, so they run one at a time (a lock), and none asserts a run time.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use encircle_tests::{
    processes_with, read_record, run_encircle, shm_files, start_run, text, wait_for_run, TestRun,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[test]
fn default_scenario_in_realtime_runs_as_separate_processes() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        record,
        id,
        run,
    } = start_run("rt", "realtime", "3", &[]);
    // While it runs: the plant, three agents and the recorder are separate processes.
    let seen = wait_for_run(&id);
    let roles: Vec<&str> = [
        "plant",
        "agent --uav 0",
        "agent --uav 1",
        "agent --uav 2",
        "monitor",
    ]
    .into();
    for role in &roles {
        assert!(
            seen.iter()
                .any(|(_, c)| c.contains(&format!("encircle {role}"))),
            "{role} not among {seen:?}"
        );
    }
    let pids: std::collections::BTreeSet<u32> = seen.iter().map(|(p, _)| *p).collect();
    assert_eq!(pids.len(), seen.len());
    assert!(!pids.contains(&run.pid()) && !pids.contains(&std::process::id()));

    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "no process is left"
    );
    assert_eq!(shm_files(&id), 0, "the run's shared memory is removed");

    let data = read_record(&record);
    assert_eq!(data.states.len(), 3);
    for (i, s) in data.states.iter().enumerate() {
        assert!(s.len() >= 290, "UAV {i}: {} states", s.len());
        assert_eq!(s.last().unwrap().tick, 300);
    }
    for (i, sp) in data.setpoints.iter().enumerate() {
        assert!(sp.len() >= 250, "UAV {i}: {} setpoints", sp.len());
        assert!(
            sp.iter().any(|s| s.1 == "mpc" && s.2 > 0),
            "UAV {i} solved its MPC"
        );
    }
    assert_eq!(data.summary.expect("summary").mode, "realtime");
}

#[test]
fn a_run_after_a_sigkilled_one_starts_cleanly() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch,
        id,
        mut run,
        ..
    } = start_run("kill", "realtime", "30", &[]);
    // Wait until the run is flying (its state is being recorded), then SIGKILL the launcher; its
    // children die with it (PR_SET_PDEATHSIG), leaving their shared memory behind.
    assert_eq!(wait_for_run(&id).len(), 5);
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(run.pid() as i32, libc::SIGKILL) };
    let deadline = Instant::now() + Duration::from_secs(10);
    while !processes_with(&format!("--domain {id}")).is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "no orphan survives the launcher"
    );
    // The kernel signals the children on the launcher's exit before the launcher can be reaped,
    // so wait (bounded) for it to be reaped too.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !run.has_ended() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(run.has_ended(), "the SIGKILLed launcher ended");
    assert!(
        shm_files(&id) > 0,
        "a SIGKILLed run leaves its resources behind"
    );

    // The same run id again: dead-node cleanup at start-up lets it start and finish cleanly.
    let second = scratch.path("second.mcap");
    let out = run_encircle(
        &id,
        &[
            "run",
            "--mode",
            "realtime",
            "--duration",
            "2",
            "--record",
            second.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", text(&out));
    let data = read_record(&second);
    assert_eq!(data.states[0].last().unwrap().tick, 200);
    assert_eq!(shm_files(&id), 0);
    drop(run);
}

#[test]
fn ctrl_c_ends_every_process_and_keeps_the_record() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        record,
        id,
        run,
    } = start_run("int", "realtime", "60", &[]);
    assert_eq!(wait_for_run(&id).len(), 5);
    std::thread::sleep(Duration::from_secs(1));
    // A terminal's Ctrl-C sends SIGINT to the launcher (and its process group); the launcher alone
    // must be enough.
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(run.pid() as i32, libc::SIGINT) };
    let out = run.finish(Duration::from_secs(30));
    assert!(
        !out.status.success(),
        "an interrupted run does not report success: {}",
        text(&out)
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("interrupted"),
        "{}",
        text(&out)
    );
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "no orphans"
    );
    assert_eq!(shm_files(&id), 0);
    // The record is intact up to the interruption, and says it is incomplete.
    let data = read_record(&record);
    assert!(data.states[0].len() > 50, "{} states", data.states[0].len());
    assert!(!data.summary.expect("summary").complete);
}

#[test]
fn a_child_that_dies_is_reported_and_the_run_goes_on() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        record,
        id,
        run,
    } = start_run("die", "realtime", "3", &[]);
    let procs = wait_for_run(&id);
    let (agent, _) = procs
        .iter()
        .find(|(_, c)| c.contains("encircle agent --uav 1"))
        .expect("agent 1")
        .clone();
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: plain kill(2) on a process of this test's run.
    unsafe { libc::kill(agent as i32, libc::SIGKILL) };
    let out = run.finish(Duration::from_secs(60));
    let all = text(&out);
    assert!(!out.status.success(), "{all}");
    assert!(
        all.contains(&format!("agent 1 (pid {agent}) died: signal 9")),
        "{all}"
    );
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "no orphans"
    );
    // The plant put the orphaned UAV in failsafe within the setpoint timeout, and the run finished.
    let data = read_record(&record);
    let s1 = &data.states[1];
    assert_eq!(s1.last().unwrap().tick, 300, "the run went on to the end");
    let last_sp = data.setpoints[1]
        .last()
        .expect("setpoints before the crash")
        .0;
    let failsafe_at = s1
        .iter()
        .find(|r| r.tick > last_sp && r.flags & 2 != 0)
        .expect("failsafe")
        .tick;
    // The setpoint timeout is 0.2 s = 20 ticks after the tick of the last setpoint.
    assert_eq!(
        failsafe_at - last_sp,
        20,
        "failsafe {} ticks after the last setpoint",
        failsafe_at - last_sp
    );
    assert!(
        data.states[0].iter().all(|r| r.flags & 2 == 0),
        "the others fly on"
    );
}

/// `timing.realtime.wake = "poll"`: the agents sleep to just before each sample and poll for it;
/// the run flies and records as with the default event wake-ups.
#[test]
fn a_realtime_run_whose_agents_poll_for_their_samples_flies_as_usual() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let extra = ["--set", "timing.realtime.wake=poll"];
    let TestRun {
        scratch: _scratch,
        record,
        id,
        run,
    } = start_run("rtpoll", "realtime", "3", &extra);
    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(shm_files(&id), 0, "the run's shared memory is removed");
    let data = read_record(&record);
    for (i, s) in data.states.iter().enumerate() {
        assert!(s.len() >= 290, "UAV {i}: {} states", s.len());
        assert_eq!(s.last().unwrap().tick, 300);
    }
    for (i, sp) in data.setpoints.iter().enumerate() {
        assert!(sp.len() >= 250, "UAV {i}: {} setpoints", sp.len());
    }
}
