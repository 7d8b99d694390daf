//! `encircle conform` (docs/PROTOCOL.md §6): a bench's plant or agent tested against the
//! protocol by real runs. Our plant and the Python reference plant pass every case; a plant with
//! one deliberate change (tests/python/mutant_plant.py) fails, named by tick, UAV and field; our
//! agent and the Python example agent keep the answer rules, and an agent that breaks one is
//! named by the tick it broke it on.
//!
//! The Python interpreter is that of `encircle_tests::python_interpreter` (the test fails without
//! iceoryx2, naming the command that installs it).

use std::process::{Command, Output};
use std::sync::Mutex;

use encircle_tests::{bench_python, encircle_bin, text, workspace};

/// Each conform runs lockstep cases back to back: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// `encircle conform ARGS -- BENCH…`, with the working tree's Python package on the path.
fn conform(args: &[&str], bench: &[&str]) -> Output {
    Command::new(encircle_bin())
        .arg("conform")
        .args(args)
        .arg("--")
        .args(bench)
        .env("PYTHONPATH", workspace().join("python"))
        .env("RUST_LOG", "warn")
        .current_dir(workspace())
        .output()
        .expect("encircle conform")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every plant case passes, and conform says so per case.
fn assert_all_pass(o: &Output, cases: usize) {
    let out = stdout(o);
    assert!(o.status.success(), "{}", text(o));
    assert_eq!(out.matches(": pass (").count(), cases, "{out}");
    assert!(
        out.contains(&format!("{cases} of {cases} cases pass")),
        "{out}"
    );
    assert!(
        out.contains("bit for bit") || out.contains("answered once each"),
        "{out}"
    );
}

#[test]
fn our_plant_passes_every_case_with_the_unicycle() {
    let _g = lock();
    let bin = encircle_bin().to_string_lossy().into_owned();
    let bench = [
        &bin,
        "plant",
        "--domain",
        "{run_id}",
        "--scenario",
        "{scenario}",
        "--expect-subscribers",
        "{subscribers}",
    ];
    let o = conform(&["plant", "--unicycle"], &bench);
    assert_all_pass(&o, 8);
    assert!(stdout(&o).contains("paper-nmpc: pass"), "{}", text(&o));
}

#[test]
fn the_python_reference_plant_passes_every_case_with_the_unicycle() {
    let py = bench_python();
    let _g = lock();
    let bench = [&py, "examples/python/plant.py", "--run-id", "{run_id}"];
    assert_all_pass(&conform(&["plant", "--unicycle"], &bench), 8);
}

/// The reference plant with `mutant` fails `case` at the first place it differs, `expect`.
fn mutant_fails(mutant: &str, case: &str, expect: &str) {
    let py = bench_python();
    let _g = lock();
    let bench = [
        &py,
        "tests/python/mutant_plant.py",
        "--mutant",
        mutant,
        "--run-id",
        "{run_id}",
    ];
    let o = conform(&["plant", "--case", case], &bench);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let out = stdout(&o);
    assert!(
        out.contains(&format!("{case}: FAIL {expect}")),
        "{mutant}: {}",
        text(&o)
    );
    assert!(out.contains("0 of 1 cases pass"), "{out}");
}

#[test]
fn a_reordered_rk4_sum_fails_at_the_first_tick_naming_uav_and_field() {
    // h·(k1 + 2k2 + 2k3 + k4)/6 for h/6·(…): the last bit of vx differs after one step.
    mutant_fails(
        "rk4-order",
        "paper-lmpc",
        "at tick 1 (t = 0.01 s), UAV 0, state, field vx: ours -0.011483243757528756, the \
         bench's -0.011483243757528754",
    );
}

#[test]
fn a_failsafe_one_tick_late_fails_at_the_tick_it_is_due() {
    // UAV 1's last setpoint answers tick 49 (its agent skips from 0.5 s); 20 ticks later, at the
    // setpoint timeout, the sample carries FAILSAFE | STALE_SETPOINT (7), the mutant's not yet.
    mutant_fails(
        "failsafe-late",
        "stale-agent",
        "at tick 69 (t = 0.6900000000000001 s), UAV 1, state, field flags: ours 7, the bench's 1",
    );
}

#[test]
fn a_plant_without_the_flood_limit_or_the_command_check_fails_those_cases() {
    // The 17th to 20th setpoint of a tick command the origin; a plant that takes them flies
    // there from the first tick of the flood on.
    mutant_fails(
        "no-flood-limit",
        "flood",
        "at tick 51 (t = 0.51 s), UAV 1, state, field x",
    );
    mutant_fails(
        "no-command-check",
        "invalid-command",
        "at tick 52 (t = 0.52 s), UAV 0, state, field x",
    );
}

#[test]
fn our_agent_and_the_python_example_agent_keep_the_answer_rules() {
    let py = bench_python();
    let _g = lock();
    let bin = encircle_bin().to_string_lossy().into_owned();
    let ours = [
        &bin,
        "agent",
        "--uav",
        "{uav}",
        "--domain",
        "{run_id}",
        "--scenario",
        "{scenario}",
    ];
    assert_all_pass(&conform(&["agent", "--uav", "1"], &ours), 2);
    let example = [
        &py,
        "examples/python/agent.py",
        "--run-id",
        "{run_id}",
        "--uav",
        "{uav}",
    ];
    assert_all_pass(&conform(&["agent", "--uav", "2"], &example), 2);
}

#[test]
fn an_agent_that_never_releases_its_mpc_is_named_at_its_first_release() {
    let py = bench_python();
    let _g = lock();
    let bench = [
        &py,
        "tests/python/mutant_agent.py",
        "--mutant",
        "never-release",
        "--run-id",
        "{run_id}",
        "--uav",
        "{uav}",
    ];
    let o = conform(&["agent", "--uav", "1", "--case", "paper-lmpc"], &bench);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        stdout(&o).contains(
            "paper-lmpc: FAIL tick 10 is a release of UAV 1 (every 10 ticks, phase 0) but its \
             answer is \"inner\", not \"mpc\""
        ),
        "{}",
        text(&o)
    );
}

#[test]
fn a_bench_command_that_cannot_start_fails_the_case_and_an_unknown_case_is_bad_input() {
    let _g = lock();
    let o = conform(
        &["plant", "--case", "paper-lmpc", "--timeout", "30"],
        &["/nonexistent/bench-plant"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(stdout(&o).contains("paper-lmpc: FAIL"), "{}", text(&o));
    let o = conform(&["plant", "--case", "nope"], &["true"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--case nope: no such case"),
        "{}",
        text(&o)
    );
}
