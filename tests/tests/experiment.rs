//! The paper's flight experiment (Sec. IX, `scenarios/paper-experiment.toml`) and the tactic's
//! start and stop (docs/ARCHITECTURE.md §3.7), through real processes: the lockstep experiment
//! hovers for 20 s and then converges; `encircle start` and `encircle stop` fail clearly without
//! a run; and in realtime a real `encircle start` process starts an `on_command` run and
//! `encircle stop` holds it again.

use std::time::Duration;

use encircle_runtime::msg::setpoint_flags;
use encircle_runtime::timing::Loop;
use encircle_tests::{
    convergence_after, faults_of, json_summary, read_messages, read_record, run_against,
    setpoints_of, start_run, states_of, text, unique_run_id, wait_for_run, workspace, Message,
    StateMsg, TestRun,
};

const R_D: f64 = 1.5;
const PHI_D: f64 = 0.15;
/// The experiment's starts (Sec. IX).
const STARTS: [[f64; 2]; 3] = [[1.5, 0.0], [-0.75, 1.299], [-0.75, -1.299]];

fn experiment() -> String {
    workspace()
        .join("scenarios/paper-experiment.toml")
        .to_string_lossy()
        .into_owned()
}

fn moved(s: &StateMsg, from: [f64; 2]) -> f64 {
    (s.x - from[0]).hypot(s.y - from[1])
}

/// The sim times of the `/fault` marks of `kind` (`tactic_started`, `tactic_stopped`).
fn marks(msgs: &[(String, Message)], kind: &str) -> Vec<f64> {
    faults_of(msgs)
        .filter(|e| e.kind == kind)
        .map(|e| e.t)
        .collect()
}

#[test]
fn the_paper_experiment_hovers_for_20_s_then_encircles() {
    let TestRun {
        scratch: _s,
        record,
        run,
        ..
    } = start_run(
        "exp",
        "lockstep",
        "140",
        &[&experiment(), "--json", "--quiet"],
    );
    let out = run.finish(Duration::from_secs(600));
    assert!(out.status.success(), "{}", text(&out));
    let summary = json_summary(&out);
    assert_eq!(summary.tactic_started_s, Some(20.0), "{summary:?}");
    let (msgs, whole) = read_messages(&record);
    assert!(whole, "a complete record");
    assert_eq!(marks(&msgs, "tactic_started"), vec![20.0]);
    assert!(marks(&msgs, "tactic_stopped").is_empty());

    for (i, start) in STARTS.iter().enumerate() {
        // The first 20 s: hovering within 2 cm of the start.
        let worst = states_of(&msgs, i)
            .filter(|s| s.t < 20.0)
            .map(|s| moved(s, *start))
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "UAV {i} moved {worst} m while waiting");
        // Every setpoint answering a tick before 20 s is the waiting hover, none after is.
        let mut waited = 0;
        for sp in setpoints_of(&msgs, i) {
            let waiting = sp.flags & setpoint_flags::WAITING != 0;
            assert_eq!(waiting, sp.tick < 2000, "UAV {i}: {sp:?}");
            if waiting {
                waited += 1;
                assert_eq!(sp.kind, "inner", "no MPC while waiting: {sp:?}");
                assert_eq!(sp.flags, setpoint_flags::WAITING, "not a fault: {sp:?}");
            }
        }
        assert_eq!(waited, 2000, "UAV {i}: one waiting answer per tick");
        // The first setpoint of the tactic is an MPC release on the start's own sample.
        let first = setpoints_of(&msgs, i).find(|sp| sp.tick == 2000).unwrap();
        assert_eq!((first.kind.as_ref(), first.mpc_tick), ("mpc", 2000));
    }
    // No MPC release is counted before the start: the deadline monitor's cumulative counts.
    for (_, m) in &msgs {
        if let Message::Timing(Loop::Mpc, i, t) = m {
            if t.t < 20.0 {
                assert_eq!(t.releases, 0, "UAV {i} at {} s: {t:?}", t.t);
            }
        }
    }
    for a in &summary.timing.agents {
        // 120 s of tactic at 10 releases per second, every one met.
        assert_eq!(a.mpc.releases, 1200, "UAV {}: {a:?}", a.uav);
        assert_eq!(a.mpc.misses, 0, "UAV {}", a.uav);
        assert_eq!(a.inner.misses, 0, "UAV {}", a.uav);
    }

    // After the start the formation converges: radius, angular speed and separation settle,
    // and the settle times are measured from the start.
    let data = read_record(&record);
    let c = convergence_after(&data, R_D, PHI_D, 80.0);
    eprintln!(
        "paper experiment: settle from the start r {:?} φ̇ {:?} gaps {:?} formation {:?} s; \
         after 80 s |r − R_D| ≤ {:.3} m, |gap − 2π/3| ≤ {:.3} rad",
        summary
            .uavs
            .iter()
            .map(|u| u.settle_radius_s)
            .collect::<Vec<_>>(),
        summary
            .uavs
            .iter()
            .map(|u| u.settle_phidot_s)
            .collect::<Vec<_>>(),
        summary.gaps_settle_s,
        summary.formation_settle_s,
        c.late_r_err,
        c.late_gap_err
    );
    assert!(c.late_r_err < 0.05 && c.late_gap_err < 0.05, "{c:?}");
    let from_start = |t: Option<f64>| t.map(|t| (t - 20.0).max(0.0));
    for (i, u) in summary.uavs.iter().enumerate() {
        let sr = u.settle_radius_s.expect("the radius settles");
        let sw = u.settle_phidot_s.expect("the angular speed settles");
        let sg = u.settle_gap_s.expect("the separation settles");
        assert!(
            sw > 0.0 && sw < 30.0,
            "UAV {i} φ̇ settles {sw} s after the start"
        );
        assert!(sr < 30.0 && sg < 30.0, "UAV {i}: {u:?}");
        // The recorder's settle times are the record's own, counted from 20 s.
        let (ir, iw) = (from_start(c.settle_r[i]), from_start(c.settle_phidot[i]));
        assert!((ir.unwrap() - sr).abs() < 0.011, "UAV {i}: {ir:?} vs {sr}");
        assert!((iw.unwrap() - sw).abs() < 0.011, "UAV {i}: {iw:?} vs {sw}");
    }
    assert!(summary.formation_settle_s.is_some_and(|t| t < 30.0));

    // The report draws Figs. 11–13 from the start on, and says when the tactic started.
    let rep = run_against(
        "",
        &["report", record.to_str().unwrap()],
        Duration::from_secs(120),
    );
    assert!(rep.status.success(), "{}", text(&rep));
    let stdout = String::from_utf8_lossy(&rep.stdout);
    assert!(stdout.contains("tactic started at 20.00 s"), "{stdout}");
    for f in [
        "experiment-radius.png",
        "experiment-phidot.png",
        "experiment-separation.png",
    ] {
        let mut p = record.clone().into_os_string();
        p.push("-plots/");
        p.push(f);
        let p = std::path::PathBuf::from(p);
        assert!(stdout.contains(&p.display().to_string()), "{f}: {stdout}");
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let info = decoder.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (1024, 768), "{f}");
    }
}

#[test]
fn start_and_stop_without_a_live_run_fail_clearly() {
    let id = unique_run_id("nostart");
    for cmd in ["start", "stop"] {
        let out = run_against("", &[cmd, "--domain", &id], Duration::from_secs(30));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{}", text(&out));
        assert!(
            err.contains(&format!("no run {id} on this host")) && err.contains("nothing sent"),
            "{err}"
        );
    }
    // A bad run id is bad input.
    let out = run_against(
        "",
        &["start", "--domain", "no/such"],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    // A directory without the scenario its launcher leaves: said, nothing guessed.
    let dir = encircle_runtime::paths::RunDir::new(&id);
    std::fs::create_dir_all(dir.root()).unwrap();
    let out = run_against("", &["start", "--domain", &id], Duration::from_secs(30));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(
        err.contains("left no scenario") && err.contains("--scenario"),
        "{err}"
    );
    // A domain whose processes are gone (only its directory and scenario are left): no live
    // plant.
    std::fs::copy(
        workspace().join("scenarios/paper-lmpc.toml"),
        dir.scenario(),
    )
    .unwrap();
    let out = run_against("", &["start", "--domain", &id], Duration::from_secs(30));
    let _ = std::fs::remove_dir_all(dir.root());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(err.contains("has no live plant"), "{err}");
}

/// The first tick whose setpoints (of every UAV) no longer carry WAITING, after `from`; and the
/// first tick from which they all do again, after that.
fn transitions(msgs: &[(String, Message)]) -> (u64, u64) {
    let first = |want: bool, after: u64| {
        (0..3)
            .map(|i| {
                setpoints_of(msgs, i)
                    .filter(|sp| sp.tick > after)
                    .find(|sp| (sp.flags & setpoint_flags::WAITING != 0) == want)
                    .map(|sp| sp.tick)
                    .unwrap_or_else(|| panic!("UAV {i}: no WAITING = {want} after {after}"))
            })
            .max()
            .unwrap()
    };
    let started = first(false, 0);
    (started, first(true, started))
}

#[test]
fn realtime_on_command_hovers_until_encircle_start_and_encircle_stop_holds_it() {
    let TestRun {
        scratch: _s,
        record,
        id,
        run,
    } = start_run(
        "rtstart",
        "realtime",
        "30",
        &[&experiment(), "--set", "timing.start=on_command", "--quiet"],
    );
    assert_eq!(wait_for_run(&id).len(), 5, "the run is up");
    std::thread::sleep(Duration::from_secs(4));
    let send = |cmd: &str| {
        let out = run_against(&id, &[cmd, "--domain", &id], Duration::from_secs(30));
        assert!(out.status.success(), "{cmd}: {}", text(&out));
        assert!(String::from_utf8_lossy(&out.stdout).contains("sent"));
    };
    send("start");
    std::thread::sleep(Duration::from_secs(12));
    send("stop");
    let out = run.finish(Duration::from_secs(90));
    assert!(out.status.success(), "{}", text(&out));
    let (msgs, whole) = read_messages(&record);
    assert!(whole, "a complete record");
    let (started, stopped) = transitions(&msgs);
    let (t_start, t_stop) = (started as f64 * 0.01, stopped as f64 * 0.01);
    eprintln!("realtime: the tactic ran over [{t_start}, {t_stop}) s of sim time");
    assert!(
        t_start > 1.0 && t_stop > t_start + 8.0 && t_stop < 24.0,
        "{t_start} {t_stop}"
    );
    // The record marks both where the setpoints change.
    let near = |v: Vec<f64>, t: f64| v.len() == 1 && (v[0] - t).abs() < 0.05;
    assert!(near(marks(&msgs, "tactic_started"), t_start), "{t_start}");
    assert!(near(marks(&msgs, "tactic_stopped"), t_stop), "{t_stop}");
    for (i, start) in STARTS.iter().enumerate() {
        let states: Vec<&StateMsg> = states_of(&msgs, i).collect();
        // Hovering at the start until the START.
        let before = states.iter().filter(|s| s.tick < started);
        let worst = before.map(|s| moved(s, *start)).fold(0.0, f64::max);
        assert!(worst < 0.02, "UAV {i} moved {worst} m before the start");
        // Encircling: it travels around the target (φ̇ → 0.15 rad/s).
        let at = |tick: u64| states.iter().find(|s| s.tick >= tick).unwrap();
        let (a, b) = (at(started), at(stopped));
        let turned = (b.phi - a.phi).rem_euclid(std::f64::consts::TAU);
        assert!(turned > 0.5 && turned < 3.0, "UAV {i} turned {turned} rad");
        assert!(b.phidot > 0.1, "UAV {i} at the stop: {b:?}");
        // After the STOP it holds the hover latched where it was: it swings back (the Qball's
        // y axis is lightly damped) and comes to rest there.
        let after = states.iter().filter(|s| s.tick >= stopped);
        let swing = after.map(|s| moved(s, [b.x, b.y])).fold(0.0, f64::max);
        assert!(swing < 0.3, "UAV {i} swung {swing} m from where it stopped");
        let end = states.last().unwrap();
        assert!(moved(end, [b.x, b.y]) < 0.05, "UAV {i}: {end:?} vs {b:?}");
        assert!(end.vx.hypot(end.vy) < 0.05, "UAV {i} at rest: {end:?}");
    }
}
