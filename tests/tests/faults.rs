//! Fault injection through real processes (docs/ARCHITECTURE.md §5): every `scenarios/faults-*.toml` and live
//! `encircle inject` into a running swarm. Every test here takes one lock: the realtime ones need
//! the machine's two cores to themselves, and the lockstep ones would otherwise load them.

use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    faults_of, gaps_settle, json_summary, processes_with, read_messages, read_record, run_against,
    run_encircle, setpoints_of, shm_files, sigkill_after, start_run, states_of, text,
    unique_run_id, wait_for_processes, wait_for_run, window_errors, workspace, FaultEvent, Message,
    RecordData, Scratch, SetpointMsg, TestRun, UavRef,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const R_D: f64 = 1.5;
const PHI_D: f64 = 0.15;
/// Ticks per second at the default 100 Hz.
const HZ: usize = 100;

/// The fault scenarios, each run by a test below.
const COVERED: &[&str] = &[
    "faults-agent-crash.toml",
    "faults-agent-stall.toml",
    "faults-garbage.toml",
    "faults-gust.toml",
    "faults-plant-crash.toml",
    "faults-sensor.toml",
    "faults-setpoint-drop.toml",
];

fn scenario(name: &str) -> String {
    workspace()
        .join("scenarios")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs a shipped scenario to its end; returns the launcher's output and the record.
fn fly(name: &str, tag: &str) -> (std::process::Output, RecordData, Vec<(String, Message)>) {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let id = unique_run_id(tag);
    let out = run_encircle(
        &id,
        &[
            "run",
            &scenario(name),
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    let data = read_record(&record);
    let (msgs, whole) = read_messages(&record);
    assert!(whole, "the record is complete: {}", text(&out));
    (out, data, msgs)
}

/// `/fault` messages of `kind` (and `uav`, when given).
fn fault_events<'a>(
    msgs: &'a [(String, Message)],
    kind: &str,
    uav: Option<u32>,
) -> Vec<&'a FaultEvent> {
    faults_of(msgs)
        .filter(|e| e.kind == kind && uav.is_none_or(|u| e.uav == UavRef::One(u)))
        .collect()
}

/// All messages of `/uav/<i>/setpoint`.
fn setpoints(msgs: &[(String, Message)], i: usize) -> Vec<&SetpointMsg> {
    setpoints_of(msgs, i).collect()
}

/// A state flag (`msg::flags`) of the record's states (`StateRow::flags`, `StateMsg::flags`).
const FAILSAFE: u64 = 1 << 1;
const REMOVED: u64 = 1 << 5;
const NEAR_MISS: u64 = 1 << 6;
const LANDING: u64 = 1 << 7;
const LANDED: u64 = 1 << 8;
const INVALID_SETPOINT: u64 = 1 << 3;
/// A setpoint flag (`SetpointMsg::flags`).
const HOLD: u32 = 1;
const DELAYED_STATE: u32 = 4;
const DROPPED_STATE: u32 = 8;

#[test]
fn every_fault_scenario_is_covered_by_a_test() {
    for f in std::fs::read_dir(workspace().join("scenarios"))
        .unwrap()
        .flatten()
    {
        let name = f.file_name().to_string_lossy().into_owned();
        if name.starts_with("faults-") {
            assert!(COVERED.contains(&name.as_str()), "{name} has no test");
        }
    }
}

#[test]
fn an_agent_sigkilled_at_20_s_is_removed_the_survivors_respace_and_its_restart_rejoins() {
    let _guard = lock();
    let (out, data, msgs) = fly("faults-agent-crash.toml", "crash");
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("agent 1") && log.contains("signal 9"), "{log}");

    // The record is complete across the crash: every UAV has every tick.
    for (i, s) in data.states.iter().enumerate() {
        assert_eq!(s.len(), 75 * HZ + 1, "UAV {i}");
        assert!(s.windows(2).all(|w| w[1].tick == w[0].tick + 1), "UAV {i}");
    }
    // Failsafe within 0.2 s of the crash (its last setpoint), then removal.
    let sp1 = setpoints(&msgs, 1);
    let last_before = sp1
        .iter()
        .map(|v| v.tick)
        .filter(|&t| t < 21 * HZ as u64)
        .max()
        .expect("setpoints before the crash");
    assert!(
        (20 * HZ as u64 - 2..=20 * HZ as u64 + 1).contains(&last_before),
        "the agent died at 20 s: last setpoint tick {last_before}"
    );
    let s1 = &data.states[1];
    let failsafe_at = s1
        .iter()
        .find(|s| s.tick > last_before && s.flags & FAILSAFE != 0)
        .expect("failsafe")
        .tick;
    assert!(
        failsafe_at - last_before <= 20,
        "failsafe {} ticks after the last setpoint",
        failsafe_at - last_before
    );
    let removed_at = s1
        .iter()
        .find(|s| s.tick > last_before && s.flags & REMOVED != 0)
        .expect("removed")
        .tick;
    let rejoined_at = s1
        .iter()
        .find(|s| s.tick > removed_at && s.flags & REMOVED == 0)
        .expect("rejoined after the restart")
        .tick;
    eprintln!(
        "agent 1: last setpoint tick {last_before}, failsafe at {failsafe_at}, removed at \
         {removed_at}, rejoined at {rejoined_at}"
    );
    // The survivors' gaps settle to 2π/3 within 30 s of the crash, and stay until the rejoin.
    let survivors = [0, 2, 3];
    let settled = gaps_settle(
        &data,
        &survivors,
        removed_at as usize,
        rejoined_at as usize,
        0.05,
    )
    .expect("the survivors' gaps settle before the restart");
    let took = (settled as f64 - 20.0 * HZ as f64) / HZ as f64;
    eprintln!(
        "survivors' gaps within 0.05 rad of 2π/3 from {:.2} s ({took:.2} s after the crash)",
        settled as f64 / HZ as f64
    );
    assert!(took <= 30.0, "{took} s");
    // After the rejoin the four re-space to π/2.
    let all = [0, 1, 2, 3];
    let end = data.states[0].len();
    let settled4 = gaps_settle(&data, &all, rejoined_at as usize, end, 0.05)
        .expect("the four re-space to π/2");
    eprintln!(
        "four UAVs within 0.05 rad of π/2 from {:.2} s ({:.2} s after the rejoin)",
        settled4 as f64 / HZ as f64,
        (settled4 - rejoined_at as usize) as f64 / HZ as f64
    );
    let (er, _, eg) = window_errors(&data, &all, end - 2 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && eg < 0.05, "end: |r−R_D| {er}, gap {eg}");
    // Everything is in /fault.
    for (kind, uav) in [
        ("agent_crash", Some(1)),
        ("process_exit", Some(1)),
        ("process_restart", Some(1)),
        ("failsafe_entered", Some(1)),
        ("removed", Some(1)),
        ("rejoined", Some(1)),
    ] {
        assert!(
            !fault_events(&msgs, kind, uav).is_empty(),
            "{kind} in /fault"
        );
    }
    // The summary reports the crash's two re-form figures: with the three survivors, and after
    // the rejoin with all four (or says "not re-formed"); the table prints both.
    let summary = data.summary.as_ref().expect("a summary");
    let crash = summary
        .faults
        .iter()
        .find(|f| f.kind == "agent_crash")
        .expect("the crash in the summary");
    let r = &crash.recovery;
    eprintln!("realtime crash recovery: {r:?}");
    assert_eq!(r.reform_live_n, 3, "{r:?}");
    assert!(r.rejoin_s.is_some(), "the restart rejoins: {r:?}");
    assert_eq!(r.reform_rejoin_n, 4, "{r:?}");
    assert!(r.reform_rejoin_s.is_some(), "the four re-form: {r:?}");
    assert!(log.contains("re-form s (live)"), "{log}");

    // The landing, and the take-off of the restarted agent's vehicle.
    for kind in ["landing", "landed", "took_off"] {
        assert!(
            !fault_events(&msgs, kind, Some(1)).is_empty(),
            "{kind} in /fault"
        );
    }

    // The consensus of eq. 33 (`respacing = "consensus"`): in lockstep, a recovery γ
    // re-spaces the three survivors sooner than γ alone. Without separation and hovering, as
    // in earlier versions: with d_min each survivor would detour around the vehicle on every
    // pass (tests/tests/separation.rs); re-spacing is what is compared here.
    let scratch = Scratch::new("crash-gamma");
    let reform = |set: &[&str]| {
        let record = scratch.path(&format!("run-{}.mcap", set.len()));
        let mut args = vec![
            "run".to_string(),
            scenario("faults-agent-crash.toml"),
            "--json".into(),
            "--record".into(),
            record.to_string_lossy().into_owned(),
        ];
        let legacy = [
            "timing.mode=lockstep",
            "controller.d_min=0",
            "plant.failsafe=hover",
            "swarm.respacing=consensus",
        ];
        for s in legacy.iter().chain(set) {
            args.extend(["--set".into(), s.to_string()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = run_encircle(
            &unique_run_id("crash-gamma"),
            &args,
            Duration::from_secs(600),
        );
        assert!(out.status.success(), "{}", text(&out));
        let s = json_summary(&out);
        let r = s
            .faults
            .iter()
            .find(|f| f.kind == "agent_crash")
            .unwrap()
            .recovery;
        assert_eq!(r.reform_live_n, 3, "{r:?}");
        r.reform_live_s
            .unwrap_or_else(|| panic!("the survivors re-form with {set:?}: {r:?}"))
    };
    let plain = reform(&[]);
    let fast = reform(&["swarm.gamma_recovery=0.6"]);
    eprintln!("lockstep: survivors re-formed {plain:.2} s after the crash, {fast:.2} s with gamma_recovery 0.6");
    assert!(
        fast < plain,
        "{fast} s with gamma_recovery = 0.6, {plain} s without"
    );
}

/// `faults-agent-crash.toml` in lockstep with `sets` on top, for `seconds`: the launcher's
/// output, the record and its messages, and the summary.
fn fly_crash(
    tag: &str,
    seconds: &str,
    sets: &[&str],
) -> (RecordData, Vec<(String, Message)>, encircle_tests::Summary) {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let file = scenario("faults-agent-crash.toml");
    let mut args = vec![
        "run",
        &file,
        "--mode",
        "lockstep",
        "--duration",
        seconds,
        "--json",
        "--record",
        record.to_str().unwrap(),
    ];
    for set in sets {
        args.extend(["--set", set]);
    }
    let out = run_encircle(&unique_run_id(tag), &args, Duration::from_secs(300));
    assert!(out.status.success(), "{}", text(&out));
    let (msgs, whole) = read_messages(&record);
    assert!(whole, "the record is complete");
    (read_record(&record), msgs, json_summary(&out))
}

/// The first tick at or after `from` whose flags have `flag`.
fn first_with(states: &[encircle_tests::StateRow], from: u64, flag: u64) -> Option<u64> {
    states
        .iter()
        .find(|s| s.tick >= from && s.flags & flag != 0)
        .map(|s| s.tick)
}

/// docs/ARCHITECTURE.md §5: the crashed vehicle holds, lands 1 s after its removal and is out of
/// the airspace; the three survivors re-form within 1.5× the shortest re-spacing time (§5.2),
/// keeping d_min and their radius; with a restart, the vehicle takes off and rejoins.
#[test]
fn in_lockstep_a_crashed_vehicle_lands_the_survivors_re_form_near_the_bound_and_it_rejoins() {
    let _guard = lock();
    let no_restart = ["supervisor.restart=false", "timing.lockstep_timeout=0.5"];
    let (data, msgs, s) = fly_crash("crash-land", "30", &no_restart);
    let s1 = &data.states[1];
    let failsafe = first_with(s1, 1900, FAILSAFE).expect("failsafe");
    let removed = first_with(s1, 1900, REMOVED).expect("removed");
    let landing = first_with(s1, 1900, LANDING).expect("landing");
    let landed = first_with(s1, 1900, LANDED).expect("landed");
    eprintln!("UAV 1: failsafe {failsafe}, removed {removed}, landing {landing}, landed {landed}");
    // Its last setpoint answered tick 2000: failsafe 0.2 s, removal and landing 1 s, down 2 s.
    assert_eq!(
        (failsafe, removed, landing, landed),
        (2019, 2099, 2099, 2199)
    );
    let down: Vec<_> = s1.iter().filter(|r| r.tick >= landed).collect();
    assert!(down
        .iter()
        .all(|r| r.flags & LANDED != 0 && r.flags & LANDING == 0));
    assert!(down
        .iter()
        .all(|r| (r.x, r.y, r.vx, r.vy) == (down[0].x, down[0].y, 0.0, 0.0)));
    for kind in ["failsafe_entered", "removed", "landing", "landed"] {
        assert_eq!(
            fault_events(&msgs, kind, Some(1)).len(),
            1,
            "{kind} in /fault"
        );
    }
    // Out of the airspace: no separation is kept from it, and none is missed.
    assert_eq!(s.separation.near_misses, 0, "{:?}", s.separation);
    assert_eq!(s.separation.below_d_min_ticks, 0, "{:?}", s.separation);
    let survivors = [0, 2, 3];
    assert!(survivors
        .iter()
        .all(|&i| data.states[i].iter().all(|r| r.flags & NEAR_MISS == 0)));
    // The survivors' radius after the crash.
    let worst_r = survivors
        .iter()
        .flat_map(|&i| data.states[i].iter().filter(|r| r.tick >= 2000))
        .map(|r| (r.x.hypot(r.y) - R_D).abs())
        .fold(0.0, f64::max);
    eprintln!("survivors' largest |r − R_D| after the crash: {worst_r:.4} m");
    assert!(worst_r <= 0.3, "{worst_r} m");
    // Re-formed, measured from the removal (when the survivors learn of it), against the bound.
    let sc = encircle_runtime::scenario::ScenarioSource::from_file(std::path::Path::new(
        &scenario("faults-agent-crash.toml"),
    ))
    .and_then(|src| src.load())
    .expect("the scenario loads");
    let limits = encircle_agents::respace::Limits::of(&sc);
    let bound = encircle_agents::respace::bound(4, &limits).expect("N = 4");
    let crash = s
        .faults
        .iter()
        .find(|f| f.kind == "agent_crash")
        .expect("the crash");
    let r = &crash.recovery;
    assert_eq!(r.reform_live_n, 3, "{r:?}");
    let reform = r.reform_live_s.expect("the survivors re-form");
    let from_removal = reform - (removed as f64 / HZ as f64 - crash.at);
    eprintln!(
        "re-formed {reform:.2} s after the crash, {from_removal:.2} s after the removal;          bound {bound:.3} s, ratio {:.2}",
        from_removal / bound
    );
    assert!(
        from_removal <= 1.5 * bound,
        "{from_removal} s > 1.5 × {bound} s"
    );

    // With a restart: the restarted agent's first fresh setpoint rejoins the vehicle, which
    // takes off once nobody is above it, and the four re-form. The restart comes 1.5 s of wall
    // time after the crash, which is 35 to 150 s of sim time (lockstep runs at 25–100× real
    // time on this VM, depending on load): a 600 s run leaves room for either.
    let restart = [
        "supervisor.restart_delay=1.5",
        "timing.lockstep_timeout=0.5",
    ];
    let (data, msgs, s) = fly_crash("crash-rejoin", "600", &restart);
    let took_off = fault_events(&msgs, "took_off", Some(1));
    let rejoined = fault_events(&msgs, "rejoined", Some(1));
    assert!(!rejoined.is_empty(), "the restart rejoins");
    if !fault_events(&msgs, "landed", Some(1)).is_empty() {
        assert_eq!(took_off.len(), 1, "landed, so it took off");
    }
    let r = &s
        .faults
        .iter()
        .find(|f| f.kind == "agent_crash")
        .unwrap()
        .recovery;
    eprintln!("with a restart: {r:?}");
    assert!(r.rejoin_s.is_some() && r.reform_rejoin_n == 4, "{r:?}");
    assert!(
        r.reform_rejoin_s.is_some(),
        "the four re-form after the rejoin: {r:?}"
    );
    assert_eq!(s.separation.near_misses, 0, "{:?}", s.separation);
    let end = data.states[0].len();
    let (er, _, eg) = window_errors(&data, &[0, 1, 2, 3], end - 2 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && eg < 0.05, "end: |r−R_D| {er}, gap {eg}");
}

/// `plant.failsafe = "hover"` keeps the earlier behaviour: the crashed vehicle holds its hover
/// point to the end and never lands, and the survivors keep d_min from it as they pass it,
/// outside, on every lap (docs/ARCHITECTURE.md §4.4.1). (The record is byte-identical to an
/// earlier build's; this checks what it shows.)
#[test]
fn under_hover_a_crashed_vehicle_holds_its_point_to_the_end_and_is_kept_clear_of() {
    let _guard = lock();
    let sets = [
        "plant.failsafe=hover",
        "supervisor.restart=false",
        "timing.lockstep_timeout=0.5",
    ];
    let (data, msgs, s) = fly_crash("crash-hover", "40", &sets);
    let s1 = &data.states[1];
    let failsafe = first_with(s1, 1900, FAILSAFE).expect("failsafe");
    assert!(
        s1.iter().all(|r| r.flags & (LANDING | LANDED) == 0),
        "never lands"
    );
    assert!(fault_events(&msgs, "landed", None).is_empty());
    let settled: Vec<_> = s1.iter().filter(|r| r.tick >= failsafe + 300).collect();
    let (x0, y0) = (settled[0].x, settled[0].y);
    let drift = settled
        .iter()
        .map(|r| (r.x - x0).hypot(r.y - y0))
        .fold(0.0, f64::max);
    assert!(drift < 0.02, "holds its hover point: {drift} m");
    let closest = [0, 2, 3]
        .iter()
        .flat_map(|&i| data.states[i].iter().zip(s1))
        .filter(|(a, _)| a.tick >= failsafe)
        .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y))
        .fold(f64::INFINITY, f64::min);
    eprintln!("under hover: the survivors' closest to the hovering vehicle {closest:.3} m");
    assert!(
        (0.8..0.9).contains(&closest),
        "{closest} m: kept clear, passing close"
    );
    assert_eq!(s.separation.near_misses, 0, "{:?}", s.separation);
    let r = &s
        .faults
        .iter()
        .find(|f| f.kind == "agent_crash")
        .unwrap()
        .recovery;
    assert_eq!(
        r.reform_live_s, None,
        "detouring on every lap, never within tolerance: {r:?}"
    );
}

#[test]
fn a_stalled_agent_resumes_on_fresh_state_and_never_acts_on_pre_stall_data() {
    let _guard = lock();
    // The timeline stalls agent 1 at 5 s (it sleeps); here agent 2 also gets a real SIGSTOP for
    // 0.5 s from `encircle inject`, once the run is past 7 s.
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "stall",
        "realtime",
        "12",
        &[&scenario("faults-agent-stall.toml"), "--quiet"],
    );
    assert_eq!(wait_for_run(&id).len(), 5);
    std::thread::sleep(Duration::from_secs(7));
    let inj = run_against(
        &id,
        &[
            "inject",
            "--domain",
            &id,
            "agent_stall",
            "--uav",
            "2",
            "--for",
            "0.5",
        ],
        Duration::from_secs(30),
    );
    assert!(inj.status.success(), "{}", text(&inj));
    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    let data = read_record(&record);
    let (msgs, whole) = read_messages(&record);
    assert!(whole);
    for uav in [1usize, 2] {
        let states = states_of(&msgs, uav).collect::<Vec<_>>();
        assert!(
            states.iter().any(|s| u64::from(s.flags) & FAILSAFE != 0),
            "UAV {uav} went to failsafe while its agent stalled"
        );
        // The plant never flies on a setpoint older than the timeout: when not in failsafe,
        // the held setpoint is fresh.
        for s in &states {
            let (k, f) = (s.tick, u64::from(s.flags));
            if f & FAILSAFE == 0 && k > 50 {
                let sp = s
                    .setpoint_tick
                    .unwrap_or_else(|| panic!("setpoint_tick in {s:?}"));
                assert!(
                    k - sp < 20,
                    "UAV {uav} at tick {k} flies on the setpoint of {sp}"
                );
            }
        }
        // The agent's first setpoint after the stall comes from a release on fresh state.
        let sps = setpoints(&msgs, uav);
        let mut resumed = 0;
        for w in sps.windows(2) {
            let (a, b) = (w[0].tick, w[1].tick);
            if b > a + 20 {
                resumed += 1;
                assert_eq!(w[1].kind, "mpc", "after the stall: {:?}", w[1]);
                assert_eq!(w[1].mpc_tick, b, "released on the fresh state: {:?}", w[1]);
            }
        }
        assert!(resumed >= 1, "UAV {uav}: no stall in its setpoints");
    }
    let summary = data.summary.expect("summary");
    let agents = &summary.timing.agents;
    for uav in [1usize, 2] {
        assert!(agents[uav].mpc.misses >= 3, "{:?}", agents[uav]);
    }
    // UAV 0's agent ran throughout: none of its misses is its own (a host stall can cut a window
    // short, which the monitor counts as plant-late).
    let own = agents[0].mpc.misses - agents[0].mpc.plant_late;
    assert_eq!(own, 0, "{:?}", agents[0]);
    assert!(!fault_events(&msgs, "agent_stall", Some(2)).is_empty());
}

#[test]
fn a_live_stall_of_a_uav_in_an_agent_host_stops_that_host_and_only_it() {
    let _guard = lock();
    // Four UAVs on two agent hosts (0..2 and 2..4), realtime.
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "hoststall",
        "realtime",
        "8",
        &[
            &scenario("four-uavs.toml"),
            "--set",
            "swarm.agents_per_process=2",
            "--quiet",
        ],
    );
    assert_eq!(
        wait_for_processes(&id, 4).len(),
        4,
        "plant, recorder, two hosts"
    );
    std::thread::sleep(Duration::from_secs(3));
    let inj = run_against(
        &id,
        &[
            "inject",
            "--domain",
            &id,
            "agent_stall",
            "--uav",
            "3",
            "--for",
            "0.5",
        ],
        Duration::from_secs(30),
    );
    let said = text(&inj);
    assert!(inj.status.success(), "{said}");
    assert!(
        said.contains("agent host of UAVs 2..4"),
        "it says the whole host stops: {said}"
    );
    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    let (msgs, whole) = read_messages(&record);
    assert!(whole);
    let failsafe = |uav: usize| states_of(&msgs, uav).any(|s| u64::from(s.flags) & FAILSAFE != 0);
    for uav in [2, 3] {
        assert!(
            failsafe(uav),
            "UAV {uav}, on the stopped host, went to failsafe"
        );
    }
    for uav in [0, 1] {
        assert!(!failsafe(uav), "UAV {uav}, on the other host, flew on");
    }
    assert!(!fault_events(&msgs, "agent_stall", Some(3)).is_empty());
}

#[test]
fn garbage_state_never_reaches_a_solver_or_the_plant() {
    let _guard = lock();
    let (out, data, msgs) = fly("faults-garbage.toml", "garbage");
    assert!(out.status.success(), "{}", text(&out));
    // (uav, from, to) in ticks, as in the scenario.
    let windows = [
        (2u32, 40 * HZ, 50 * HZ),
        (0, 70 * HZ, 75 * HZ),
        (1, 95 * HZ, 100 * HZ),
    ];
    for i in 0..3 {
        for v in setpoints(&msgs, i) {
            // A non-finite value is written as null and reads back as NaN.
            assert!(v.cmd.iter().all(|x| x.is_finite()), "UAV {i}: {v:?}");
            if v.kind != "skip" {
                assert!(
                    v.input.iter().all(|x| x.is_finite()),
                    "UAV {i}: solver input {v:?}"
                );
            }
        }
    }
    for &(bad, from, to) in &windows {
        let mut seen = 0;
        for i in (0..3).filter(|&i| i != bad as usize) {
            for v in setpoints(&msgs, i) {
                let k = v.tick as usize;
                if v.kind == "mpc" && k > from && k < to {
                    seen += 1;
                    assert!(v.absent >= 1, "{v:?}");
                    assert_ne!(v.lead, Some(bad), "{v:?}");
                    assert_ne!(v.lag, Some(bad), "{v:?}");
                }
            }
        }
        assert!(
            seen > 50,
            "releases of the others during UAV {bad}'s garbage: {seen}"
        );
        // Its own agent holds its last good setpoint, flagged.
        for v in setpoints(&msgs, bad as usize) {
            let k = v.tick as usize;
            if k > from && k < to {
                assert_ne!(v.flags & HOLD, 0, "{v:?}");
            }
        }
    }
    // Nothing invalid reached the plant.
    for (i, s) in data.states.iter().enumerate() {
        assert!(s.iter().all(|r| r.flags & INVALID_SETPOINT == 0), "UAV {i}");
    }
    // And the formation comes back.
    let end = data.states[0].len();
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 5 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && ew < 0.01 && eg < 0.05, "{er} {ew} {eg}");
    assert!(!fault_events(&msgs, "state_invalid", Some(2)).is_empty());
}

#[test]
fn a_wind_gust_is_recovered_from_and_its_recovery_time_reported() {
    let _guard = lock();
    let (out, data, msgs) = fly("faults-gust.toml", "gust");
    assert!(out.status.success(), "{}", text(&out));
    let (er, _, _) = window_errors(&data, &[0], 60 * HZ..64 * HZ, R_D, PHI_D);
    assert!(er > 0.05, "the gust pushed UAV 0 off its circle: {er}");
    let summary = data.summary.clone().expect("summary");
    let gust = summary
        .faults
        .iter()
        .find(|f| f.kind == "wind_gust")
        .unwrap_or_else(|| panic!("the gust in {:?}", summary.faults));
    let recovery = gust.recovery.recovery_s.expect("a recovery time");
    eprintln!("wind gust: largest |r − R_D| {er:.3} m, recovery {recovery:.2} s");
    assert!(recovery > 0.0 && recovery < 60.0, "{gust:?}");
    let end = data.states[0].len();
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 5 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && ew < 0.01 && eg < 0.05, "{er} {ew} {eg}");
    assert!(!fault_events(&msgs, "wind_gust", Some(0)).is_empty());
}

#[test]
fn dropping_20_percent_of_setpoints_holds_the_formation_and_every_drop_is_a_miss() {
    let _guard = lock();
    let (out, data, _msgs) = fly("faults-setpoint-drop.toml", "drop");
    // Misses break the contract's zero-miss default only under --check; this run is unchecked.
    assert!(out.status.success(), "{}", text(&out));
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], 60 * HZ..75 * HZ, R_D, PHI_D);
    eprintln!("20 % setpoint drops: |r−R_D| ≤ {er:.2e}, |φ̇−φ_D| ≤ {ew:.2e}, gap ≤ {eg:.2e}");
    assert!(
        er < 0.1 && ew < 0.02 && eg < 0.1,
        "within twice the tolerances"
    );
    let summary = data.summary.expect("summary");
    let mut total = 0;
    for (i, a) in summary.timing.agents.iter().enumerate() {
        let dropped = a.dropped_setpoints;
        let misses = a.inner.misses;
        eprintln!("UAV {i}: {dropped} setpoints dropped, {misses} inner-loop misses");
        // Lockstep: one setpoint per tick, and each dropped one is exactly one inner miss.
        assert_eq!(misses, dropped, "{a:?}");
        assert!(
            (100..=320).contains(&dropped),
            "about 20 % of 1000: {dropped}"
        );
        assert_eq!(a.mpc.misses, 0, "{a:?}");
        total += dropped;
    }
    assert_eq!(summary.timing.dropped_setpoints, total);
}

#[test]
fn sensor_and_data_faults_degrade_the_formation_gracefully() {
    let _guard = lock();
    let (out, data, msgs) = fly("faults-sensor.toml", "sensor");
    assert!(out.status.success(), "{}", text(&out));
    // Under noise (30–50 s), within twice the tolerances.
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], 35 * HZ..50 * HZ, R_D, PHI_D);
    eprintln!("sensor noise: |r−R_D| ≤ {er:.2e}, |φ̇−φ_D| ≤ {ew:.2e}, gap ≤ {eg:.2e} (measured)");
    assert!(er < 0.1 && eg < 0.1, "{er} {ew} {eg}");
    // A stuck sensor (UAV 2, 100–103 s) is detected by its frozen stamp: the others leave it out.
    let frozen = states_of(&msgs, 2)
        .filter(|s| {
            s.stamp_tick
                .unwrap_or_else(|| panic!("stamp_tick in {s:?}"))
                != s.tick
        })
        .count();
    assert!((290..=300).contains(&frozen), "frozen samples: {frozen}");
    let absent = setpoints(&msgs, 0)
        .into_iter()
        .filter(|v| (10_001..10_300).contains(&v.tick) && v.kind == "mpc")
        .all(|v| v.absent == 1);
    assert!(absent, "UAV 0 treats the stuck UAV 2 as absent");
    // A delayed state (UAV 0, 120–130 s): its setpoints are computed from older ticks.
    let delayed: Vec<_> = setpoints(&msgs, 0)
        .into_iter()
        .filter(|v| v.flags & DELAYED_STATE != 0)
        .collect();
    assert!(delayed.len() > 900, "{}", delayed.len());
    assert!(delayed
        .iter()
        .filter(|v| v.kind != "skip")
        .all(|v| v.tick + 3 <= v.reply_tick));
    // Dropped states (UAV 1, 140–150 s) are answered with a skip.
    let skips = setpoints(&msgs, 1)
        .into_iter()
        .filter(|v| v.kind == "skip" && v.flags & DROPPED_STATE != 0)
        .count();
    assert!((100..=320).contains(&skips), "{skips}");
    let end = data.states[0].len();
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 5 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && ew < 0.01 && eg < 0.05, "end: {er} {ew} {eg}");
}

#[test]
fn a_sigkilled_plant_is_restarted_the_agents_pause_and_resume() {
    let _guard = lock();
    let scratch = Scratch::new("plantkill");
    let record = scratch.path("run.mcap");
    let id = unique_run_id("plantkill");
    let out = run_encircle(
        &id,
        &[
            "run",
            &scenario("faults-plant-crash.toml"),
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("plant") && log.contains("signal 9"), "{log}");
    assert_eq!(shm_files(&id), 0, "{log}");
    let (msgs, whole) = read_messages(&record);
    assert!(whole);
    let states: Vec<_> = states_of(&msgs, 0).collect();
    let gap = states
        .windows(2)
        .find(|w| w[1].tick > w[0].tick + 1)
        .expect("a gap in the ticks while the plant was down");
    let (before, after) = (gap[0].tick, gap[1].tick);
    eprintln!("plant down from tick {before} to {after}");
    assert!((799..=801).contains(&before), "the crash at 8 s: {before}");
    assert!(after >= before + 90, "restarted about 1 s later: {after}");
    // No agent commanded while the plant was gone: every setpoint is based on a published tick,
    // and each agent was silent from its answer to the last state until the restart.
    for i in 0..3 {
        let sps = setpoints(&msgs, i);
        assert!(sps.iter().all(|v| v.tick <= before || v.tick >= after));
        let (pre, post): (Vec<&&SetpointMsg>, Vec<&&SetpointMsg>) =
            sps.iter().partition(|v| v.tick <= before);
        let last_pre = pre.iter().map(|v| v.publish_ns).max().unwrap();
        // The agent's last command before the gap answered the plant's last state within 0.2 s.
        let answer = pre
            .iter()
            .max_by_key(|v| v.publish_ns)
            .and_then(|v| v.response_ns)
            .expect("a response time");
        assert!(answer < 200_000_000, "agent {i}: {answer} ns");
        let first_post = post.iter().map(|v| v.publish_ns).min().expect("resumed");
        let idle = (first_post - last_pre) as f64 * 1e-9;
        assert!(
            idle > 0.9,
            "agent {i} was silent while the plant was down: {idle} s"
        );
        assert!(
            post.len() > 1500,
            "agent {i} resumed: {} setpoints",
            post.len()
        );
    }
    for kind in [
        "plant_crash",
        "process_exit",
        "process_restart",
        "plant_lost",
        "plant_back",
    ] {
        assert!(
            !fault_events(&msgs, kind, None).is_empty(),
            "{kind} in /fault"
        );
    }
    let data = read_record(&record);
    let end = data.states[0].len();
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 2 * HZ..end, R_D, PHI_D);
    assert!(er < 0.05 && ew < 0.01 && eg < 0.05, "end: {er} {ew} {eg}");
}

#[test]
fn the_record_survives_a_sigkill_of_the_monitor() {
    let _guard = lock();
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run("monkill", "realtime", "10", &["--quiet"]);
    sigkill_after(&id, "monitor", Duration::from_secs(6));
    let out = run.finish(Duration::from_secs(60));
    let log = text(&out);
    assert!(log.contains("monitor") && log.contains("signal 9"), "{log}");
    assert!(
        processes_with(&format!("--domain {id}")).is_empty(),
        "{log}"
    );
    // Every chunk written before the kill reads back, from tick 0 on, without a gap.
    let (msgs, _) = read_messages(&record);
    let ticks: Vec<u64> = states_of(&msgs, 0).map(|v| v.tick).collect();
    eprintln!(
        "after the monitor's SIGKILL at ~6 s: {} states of UAV 0 readable",
        ticks.len()
    );
    assert!(ticks.len() >= 300, "{} states", ticks.len());
    assert!(ticks.iter().enumerate().all(|(j, t)| *t == j as u64));
}

#[test]
fn live_injection_into_a_running_four_uav_swarm() {
    let _guard = lock();
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "live",
        "realtime",
        "12",
        &[&scenario("four-uavs.toml"), "--quiet"],
    );
    assert_eq!(
        wait_for_processes(&id, 6).len(),
        6,
        "plant, four agents, monitor"
    );
    // Bad input: a UAV that does not exist, a probability out of range.
    for bad in [
        vec![
            "inject",
            "--domain",
            &id,
            "setpoint_drop",
            "--uav",
            "9",
            "--for",
            "1",
        ],
        vec![
            "inject",
            "--domain",
            &id,
            "setpoint_drop",
            "--probability",
            "2",
            "--for",
            "1",
        ],
    ] {
        let o = run_against(&id, &bad, Duration::from_secs(30));
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    }
    std::thread::sleep(Duration::from_secs(3));
    let inj = run_against(
        &id,
        &[
            "inject",
            "--domain",
            &id,
            "setpoint_drop",
            "--uav",
            "0",
            "--for",
            "3",
            "--probability",
            "0.5",
        ],
        Duration::from_secs(30),
    );
    assert!(inj.status.success(), "{}", text(&inj));
    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    let (msgs, _) = read_messages(&record);
    let last = |i: usize| {
        states_of(&msgs, i)
            .last()
            .map(|v| v.dropped_setpoints)
            .unwrap()
    };
    let dropped = last(0);
    eprintln!("live setpoint_drop p = 0.5 for 3 s on UAV 0: {dropped} dropped");
    assert!((100..=200).contains(&dropped), "{dropped}");
    assert_eq!(last(1), 0);
    let events = fault_events(&msgs, "setpoint_drop", Some(0));
    assert!(events.iter().any(|e| e.source == "inject"), "{events:?}");
}
