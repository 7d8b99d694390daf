//! The deadline monitor, through real processes in realtime mode. Timing tests share the two
//! cores, so they run one at a time (a lock); none asserts a run time.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use encircle_runtime::timing::{Loop, LoopSummary};
use encircle_tests::{encircle_bin, json_summary, pid_of, start_run, text, Summary, TestRun};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The monitor's `--json` report: a serialised [`Summary`].
fn report(path: &std::path::Path) -> Summary {
    serde_json::from_str::<Summary>(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .expect("JSON report")
}

/// Loop `lp` of agent `uav` in the summary's timing section.
fn timing_of(r: &Summary, uav: usize, lp: Loop) -> &LoopSummary {
    let a = &r.timing.agents[uav];
    match lp {
        Loop::Mpc => &a.mpc,
        Loop::Inner => &a.inner,
    }
}

/// The misses of one loop the agent had time to avoid: all of them, less those whose window the
/// plant cut short (a host stall makes the plant publish the ticks it owes back to back).
fn misses(r: &Summary, uav: usize, lp: Loop) -> u64 {
    let l = timing_of(r, uav, lp);
    let (all, plant_late) = (l.misses, l.plant_late);
    if plant_late > 0 {
        eprintln!(
            "agent {uav} {}: {plant_late} of {all} misses plant-late",
            lp.as_str()
        );
    }
    all - plant_late
}

fn releases(r: &Summary, uav: usize, lp: Loop) -> u64 {
    timing_of(r, uav, lp).releases
}

#[test]
fn a_20_s_realtime_run_meets_its_deadlines() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        run: out,
        ..
    } = start_run("dl", "realtime", "20", &["--check", "--json"]);
    let out = out.finish(Duration::from_secs(120));
    let all = text(&out);
    eprintln!("{all}");
    assert!(out.status.success(), "exit 0 when the contract held: {all}");
    let summary = json_summary(&out);
    let t = &summary.timing;
    assert_eq!(t.mpc_releases, 600);
    for uav in 0..3 {
        assert_eq!(misses(&summary, uav, Loop::Mpc), 0, "agent {uav}: {t:?}");
        let (m, r) = (
            misses(&summary, uav, Loop::Inner),
            releases(&summary, uav, Loop::Inner),
        );
        assert_eq!(r, 2000);
        assert!(
            m * 1000 <= r,
            "agent {uav}: {m} of {r} inner releases missed"
        );
        eprintln!(
            "agent {uav}: inner p99 {} ns, mpc p99 {} ns",
            t.agents[uav].inner.response.p99_ns, t.agents[uav].mpc.response.p99_ns
        );
    }
    eprintln!(
        "plant lateness: {:?}, overruns {}",
        t.plant.lateness, t.plant.overruns
    );
    assert!(t.plant.lateness.count >= 2000);
}

#[test]
fn a_stalled_agent_is_caught_and_only_that_agent() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        id,
        run,
        ..
    } = start_run("stall", "realtime", "10", &["--check", "--json"]);
    let agent = pid_of(&id, "encircle agent --uav 1");
    std::thread::sleep(Duration::from_secs(2));
    // SAFETY: plain kill(2) on a process of this test's run.
    unsafe { libc::kill(agent as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: as above.
    unsafe { libc::kill(agent as i32, libc::SIGCONT) };
    let out = run.finish(Duration::from_secs(60));
    let all = text(&out);
    assert_eq!(out.status.code(), Some(4), "--check fails: {all}");
    assert!(
        all.contains("agent 1:") && all.contains("MPC releases missed"),
        "the offender is named: {all}"
    );
    let summary = json_summary(&out);
    let (mpc, inner) = (
        misses(&summary, 1, Loop::Mpc),
        misses(&summary, 1, Loop::Inner),
    );
    eprintln!("agent 1: {mpc} MPC and {inner} inner-loop misses");
    assert!((4..=6).contains(&mpc), "MPC misses in a 0.5 s stall: {mpc}");
    assert!(
        (47..=53).contains(&inner),
        "inner-loop misses in a 0.5 s stall: {inner}"
    );
    for uav in [0, 2] {
        assert_eq!(misses(&summary, uav, Loop::Mpc), 0, "agent {uav}");
        // The other agents' inner loops stay within the contract's allowance for honest misses
        // of a 10 ms deadline on a shared, non-realtime kernel (1 in 1000; seen: 0, once 1).
        let (m, r) = (
            misses(&summary, uav, Loop::Inner),
            releases(&summary, uav, Loop::Inner),
        );
        assert!(
            m * 1000 <= r,
            "agent {uav}: {m} of {r} inner-loop releases missed"
        );
    }
}

#[test]
fn a_slow_solver_is_caught() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let TestRun {
        scratch: _scratch,
        run: out,
        ..
    } = start_run(
        "slow",
        "realtime",
        "4",
        &[
            "--check",
            "--json",
            "--set",
            "debug.solve_delay=0.15",
            "--set",
            "debug.solve_delay_uav=2",
        ],
    );
    let out = out.finish(Duration::from_secs(60));
    let all = text(&out);
    assert_eq!(out.status.code(), Some(4), "{all}");
    let summary = json_summary(&out);
    let (m, r) = (
        misses(&summary, 2, Loop::Mpc),
        releases(&summary, 2, Loop::Mpc),
    );
    assert!(
        r >= 35 && m * 10 >= r * 9,
        "a 150 ms solve misses its 100 ms deadline: {m} of {r}"
    );
    for uav in [0, 1] {
        assert_eq!(misses(&summary, uav, Loop::Mpc), 0, "agent {uav}");
    }
    // Why (docs/ARCHITECTURE.md §3.8): the solve, for nearly every MPC miss, and all of them are
    // explained.
    let of = |cause: &str| {
        let rows = summary.miss_causes.iter();
        rows.filter(|c| c.loop_ == "mpc" && c.cause == cause)
            .map(|c| c.misses)
            .sum::<u64>()
    };
    let explained: u64 = (summary.miss_causes.iter())
        .filter(|c| c.loop_ == "mpc")
        .map(|c| c.misses)
        .sum();
    assert_eq!(
        explained, summary.timing.mpc_misses,
        "{:?}",
        summary.miss_causes
    );
    assert!(
        of("solve") * 10 >= m * 9,
        "{m} MPC misses, by cause {:?}",
        summary.miss_causes
    );
}

#[test]
fn a_monitor_attaches_to_a_running_swarm_and_detaches_without_disturbing_it() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // The contract itself is a_20_s_realtime_run_meets_its_deadlines's to judge; this run judges
    // what an attach and a detach do to the loops. An attach or a detach that held a loop up would
    // show as a run of misses: the MPC loop may miss none, the inner loop no more than
    // INNER_NOISE of its 1000 releases. On two shared cores the attached monitor's start-up (a new
    // process loading and mapping the run's services) has cost agent 0 two inner releases beside
    // one plant-late one in CI: the machine's load, which a 50 ms hold-up (5 releases) exceeds.
    const INNER_NOISE: u64 = 4;
    let TestRun {
        scratch,
        record: _,
        id,
        run,
    } = start_run("attach", "realtime", "10", &["--json"]);
    let report_path = scratch.path("attached.json");
    pid_of(&id, "encircle plant");
    std::thread::sleep(Duration::from_millis(500));
    let mut attached = std::process::Command::new(encircle_bin())
        .args([
            "monitor",
            "--domain",
            &id,
            "--plain",
            "--json",
            report_path.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("monitor");
    std::thread::sleep(Duration::from_millis(2500));
    // Detach: Ctrl-C.
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(attached.id() as i32, libc::SIGINT) };
    let deadline = Instant::now() + Duration::from_secs(10);
    while attached.try_wait().ok().flatten().is_none() {
        if Instant::now() > deadline {
            let _ = attached.kill();
            panic!("the attached monitor did not end on SIGINT");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mout = attached.wait_with_output().expect("output");
    let mtext = text(&mout);
    assert!(mout.status.success(), "{mtext}");
    assert!(
        mtext.contains("plant ticks") && mtext.contains(" inner "),
        "it showed the table: {mtext}"
    );
    let attached_report = report(&report_path);
    assert!(
        attached_report.timing.plant.ticks > 100,
        "{attached_report:?}"
    );
    for uav in 0..3 {
        assert_eq!(misses(&attached_report, uav, Loop::Mpc), 0, "agent {uav}");
    }

    let out = run.finish(Duration::from_secs(60));
    assert!(
        out.status.success(),
        "the run was not disturbed: {}",
        text(&out)
    );
    let summary = json_summary(&out);
    for uav in 0..3 {
        assert_eq!(misses(&summary, uav, Loop::Mpc), 0, "agent {uav}");
        let (m, r) = (
            misses(&summary, uav, Loop::Inner),
            releases(&summary, uav, Loop::Inner),
        );
        assert_eq!(r, 1000, "agent {uav}");
        assert!(
            m <= INNER_NOISE,
            "agent {uav}: {m} of {r} inner releases missed, by cause {:?}",
            summary.miss_causes
        );
    }
    assert_eq!(summary.lost_state_samples, 0);
    assert!(summary.complete);
}

#[test]
fn refused_realtime_options_fall_back_with_one_warning() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // CPU 1023 does not exist: the affinity is refused, the run goes on; the other two options
    // are granted to root.
    let TestRun {
        scratch: _scratch,
        run,
        ..
    } = start_run(
        "rtopt",
        "realtime",
        "2",
        &[
            "--set",
            "timing.realtime.cpu=[1023]",
            "--set",
            "timing.realtime.fifo_priority=10",
            "--set",
            "timing.realtime.lock_memory=true",
        ],
    );
    let out = run.finish(Duration::from_secs(60));
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    // One warning per process (the plant and three agents), each naming what was refused.
    let warnings: Vec<&str> = all
        .lines()
        .filter(|l| l.contains("realtime options not granted"))
        .collect();
    assert_eq!(warnings.len(), 4, "{all}");
    assert!(
        warnings.iter().all(|w| w.contains("cpu [1023]")),
        "{warnings:?}"
    );
}
