//! The deadline monitor, through real processes in realtime mode. Timing tests share the two
//! cores, so they run one at a time (a lock); none asserts a run time.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use encircle_tests::{encircle_bin, pid_of, start_run, text, TestRun};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn report(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(
        &std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .expect("JSON report")
}

/// The misses of one loop the agent had time to avoid: all of them, less those whose window the
/// plant cut short (a host stall makes the plant publish the ticks it owes back to back).
fn misses(r: &serde_json::Value, uav: usize, lp: &str) -> u64 {
    let l = &r["timing"]["agents"][uav][lp];
    let (all, plant_late) = (
        l["misses"].as_u64().unwrap(),
        l["plant_late"].as_u64().unwrap(),
    );
    if plant_late > 0 {
        eprintln!("agent {uav} {lp}: {plant_late} of {all} misses plant-late");
    }
    all - plant_late
}

fn releases(r: &serde_json::Value, uav: usize, lp: &str) -> u64 {
    r["timing"]["agents"][uav][lp]["releases"].as_u64().unwrap()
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
    let summary: serde_json::Value =
        serde_json::from_str(&String::from_utf8_lossy(&out.stdout)).expect("--json summary");
    let t = &summary["timing"];
    assert_eq!(t["mpc_releases"], 600);
    for uav in 0..3 {
        assert_eq!(misses(&summary, uav, "mpc"), 0, "agent {uav}: {t}");
        let (m, r) = (
            misses(&summary, uav, "inner"),
            releases(&summary, uav, "inner"),
        );
        assert_eq!(r, 2000);
        assert!(
            m * 1000 <= r,
            "agent {uav}: {m} of {r} inner releases missed"
        );
        eprintln!(
            "agent {uav}: inner p99 {} ns, mpc p99 {} ns",
            t["agents"][uav]["inner"]["response"]["p99_ns"],
            t["agents"][uav]["mpc"]["response"]["p99_ns"]
        );
    }
    eprintln!(
        "plant lateness: {}, overruns {}",
        t["plant"]["lateness"], t["plant"]["overruns"]
    );
    assert!(t["plant"]["lateness"]["count"].as_u64().unwrap() >= 2000);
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
    let summary: serde_json::Value =
        serde_json::from_str(&String::from_utf8_lossy(&out.stdout)).expect("--json summary");
    let (mpc, inner) = (misses(&summary, 1, "mpc"), misses(&summary, 1, "inner"));
    eprintln!("agent 1: {mpc} MPC and {inner} inner-loop misses");
    assert!((4..=6).contains(&mpc), "MPC misses in a 0.5 s stall: {mpc}");
    assert!(
        (47..=53).contains(&inner),
        "inner-loop misses in a 0.5 s stall: {inner}"
    );
    for uav in [0, 2] {
        assert_eq!(misses(&summary, uav, "mpc"), 0, "agent {uav}");
        // The other agents' inner loops stay within the contract's allowance for honest misses
        // of a 10 ms deadline on a shared, non-realtime kernel (1 in 1000; seen: 0, once 1).
        let (m, r) = (
            misses(&summary, uav, "inner"),
            releases(&summary, uav, "inner"),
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
    let summary: serde_json::Value =
        serde_json::from_str(&String::from_utf8_lossy(&out.stdout)).expect("--json summary");
    let (m, r) = (misses(&summary, 2, "mpc"), releases(&summary, 2, "mpc"));
    assert!(
        r >= 35 && m * 10 >= r * 9,
        "a 150 ms solve misses its 100 ms deadline: {m} of {r}"
    );
    for uav in [0, 1] {
        assert_eq!(misses(&summary, uav, "mpc"), 0, "agent {uav}");
    }
}

#[test]
fn a_monitor_attaches_to_a_running_swarm_and_detaches_without_disturbing_it() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // 10 s: long enough that `--check` allows the contract's 1 honest inner-loop miss in 1000 on a
    // shared kernel (a 5 s run allows none; CI once saw one per agent at start-up). An attach or
    // a detach that held the loops up would show as misses beyond that.
    let TestRun {
        scratch,
        record: _,
        id,
        run,
    } = start_run("attach", "realtime", "10", &["--check", "--json"]);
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
        attached_report["timing"]["plant"]["ticks"]
            .as_u64()
            .unwrap()
            > 100,
        "{attached_report}"
    );
    for uav in 0..3 {
        assert_eq!(misses(&attached_report, uav, "mpc"), 0, "agent {uav}");
    }

    let out = run.finish(Duration::from_secs(60));
    assert!(
        out.status.success(),
        "the run was not disturbed: {}",
        text(&out)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&String::from_utf8_lossy(&out.stdout)).expect("--json summary");
    for uav in 0..3 {
        assert_eq!(misses(&summary, uav, "mpc"), 0, "agent {uav}");
    }
    assert_eq!(summary["lost_state_samples"], 0);
    assert_eq!(summary["complete"], true);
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
