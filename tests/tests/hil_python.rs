//! A hardware-in-the-loop bench in Python (issue 13): the package in python/ and the reference
//! plant of examples/python/plant.py, against real `encircle` processes and real iceoryx2
//! services.
//!
//! - The Python plant flies the unchanged agents in lockstep to the same record as ours: the
//!   `encircle report --format csv` tables are byte-identical (paper LMPC and NMPC cases).
//! - In realtime it keeps the timing contract (`--check`).
//! - The package's payload layouts and service parameters are the Rust build's.
//!
//! The interpreter is that of `encircle_tests::python_interpreter`, with `iceoryx2==0.10.0`; the
//! package is taken from the working tree (PYTHONPATH). Without iceoryx2 these tests fail, naming
//! the command that installs it.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::Duration;

use encircle_runtime::service::Domain;
use encircle_tests::{
    bench_python, encircle_bin, py_command, read_messages, states_of, text, unique_run_id,
    wait_for_line, workspace, Message, Run, Scratch,
};

/// The runs here load the machine's two cores: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The resolved scenario of `encircle run SCENARIO ARGS --print-scenario`, written to `out`.
fn resolve(scenario: &str, args: &[&str], out: &Path) {
    let o = Command::new(encircle_bin())
        .arg("run")
        .arg(workspace().join(scenario))
        .args(args)
        .arg("--print-scenario")
        .output()
        .expect("encircle run --print-scenario");
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(out, &o.stdout).expect("write the resolved scenario");
}

/// `encircle report RECORD --format csv`.
fn csv(record: &Path) -> String {
    let o = Command::new(encircle_bin())
        .arg("report")
        .arg(record)
        .args(["--format", "csv", "--no-plots"])
        .output()
        .expect("encircle report");
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8(o.stdout).expect("UTF-8 CSV")
}

/// Flies `scenario` (resolved at `file`) with the Python plant under `encircle run
/// --external-plant`, the monitor recording to `record` with `monitor_flags`. Returns every
/// process's output.
fn fly_with_python_plant(
    py: &str,
    tag: &str,
    file: &Path,
    record: &Path,
    monitor_flags: &[&str],
) -> Vec<(String, Output)> {
    fly_external(py, tag, file, record, monitor_flags)
}

/// `encircle run FILE --external-plant`: once it says it waits, the Python plant joins the run
/// by its id alone (the scenario is the one the launcher left in the run's directory).
fn fly_external(
    py: &str,
    tag: &str,
    file: &Path,
    record: &Path,
    flags: &[&str],
) -> Vec<(String, Output)> {
    let mut run = Run::new(tag);
    let mut launcher = Command::new(encircle_bin());
    launcher
        .arg("run")
        .arg(file)
        .args([
            "--external-plant",
            "--quiet",
            "--run-id",
            &run.id,
            "--record",
        ])
        .arg(record)
        .args(flags);
    let stderr = run.spawn_watched("launcher", launcher);
    wait_for_line(&stderr, "waiting for an external plant");
    let mut plant = py_command(py);
    plant
        .arg(workspace().join("examples/python/plant.py"))
        .args(["--run-id", &run.id]);
    run.spawn("python plant", plant);
    let mut outputs = run.finish(Duration::from_secs(600));
    for (role, o) in &mut outputs {
        if role == "launcher" {
            o.stderr = stderr.lock().unwrap().clone().into_bytes();
        }
    }
    outputs
}

fn assert_all_succeeded(outputs: &[(String, Output)]) {
    for (role, o) in outputs {
        assert!(o.status.success(), "{role}: {}", text(o));
    }
}

/// The Python plant read exactly the setpoints the agents sent, all valid (a reader sized by a
/// received slice's byte length would take hundreds per sample, and reject nearly all), and
/// printed no iceoryx2 noise.
fn assert_clean_plant_report(report: &str) {
    assert!(report.contains("rejected setpoints 0,"), "{report}");
    assert!(!report.contains("No config file was loaded"), "{report}");
}

fn python_plant_report(outputs: &[(String, Output)]) -> String {
    let (_, o) = outputs
        .iter()
        .find(|(r, _)| r == "python plant")
        .expect("the plant");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The same scenario, in lockstep for `seconds`, with our plant and with the Python one: the
/// report's per-tick tables must be the same bytes.
fn conformance(scenario: &str, seconds: &str) {
    let (_, report) = conformance_of(scenario, seconds, 3, &[]);
    assert!(report.contains("failsafe entries 0,"), "{report}");
}

/// [`conformance`] for a scenario of `n` UAVs with `sets` (`key=value`) on top; returns the
/// scratch holding our record (`ours.mcap`) and the Python plant's report.
fn conformance_of(scenario: &str, seconds: &str, n: usize, sets: &[&str]) -> (Scratch, String) {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy");
    let file = scratch.path("resolved.toml");
    let mut args = vec!["--mode", "lockstep", "--duration", seconds];
    for set in sets {
        args.extend(["--set", set]);
    }
    resolve(scenario, &args, &file);
    let ours = scratch.path("ours.mcap");
    let id = unique_run_id("hilpy-ours");
    let o = Command::new(encircle_bin())
        .arg("run")
        .arg(&file)
        .args(["--quiet", "--run-id", &id, "--record"])
        .arg(&ours)
        .output()
        .expect("encircle run");
    Domain::remove_files(&id);
    assert!(o.status.success(), "{}", text(&o));

    let theirs = scratch.path("python.mcap");
    let outputs = fly_with_python_plant(&py, "hilpy", &file, &theirs, &[]);
    assert_all_succeeded(&outputs);
    let report = python_plant_report(&outputs);
    assert_clean_plant_report(&report);
    same_states(&ours, &theirs, n);
    let (a, b) = (csv(&ours), csv(&theirs));
    assert!(
        a.lines().count() > 100,
        "a table of every tick: {}",
        &a[..a.len().min(500)]
    );
    if a != b {
        let first = a.lines().zip(b.lines()).position(|(x, y)| x != y);
        panic!(
            "the tables differ (ours {} lines, Python {}), first at line {first:?}:\n{:?}\n{:?}",
            a.lines().count(),
            b.lines().count(),
            first.and_then(|i| a.lines().nth(i)),
            first.and_then(|i| b.lines().nth(i)),
        );
    }
    (scratch, report)
}

/// Every `/uav/<i>/state` message of the two records is the same (flags, setpoint ticks and
/// stamps too, beyond the table's columns).
fn same_states(ours: &Path, theirs: &Path, n: usize) {
    let (a, b) = (read_messages(ours).0, read_messages(theirs).0);
    for i in 0..n {
        let json = |m: &[(String, Message)]| -> Vec<String> {
            states_of(m, i)
                .map(|s| serde_json::to_string(s).expect("JSON"))
                .collect()
        };
        let (x, y) = (json(&a), json(&b));
        assert_eq!(x.len(), y.len(), "UAV {i}: state messages");
        if let Some(k) = (0..x.len()).find(|&k| x[k] != y[k]) {
            panic!("UAV {i}: state {k} differs:\n{}\n{}", x[k], y[k]);
        }
    }
}

#[test]
fn the_python_plant_flies_the_paper_lmpc_case_to_the_same_record_as_ours() {
    conformance("scenarios/paper-lmpc.toml", "30");
}

#[test]
fn the_python_plant_flies_the_paper_nmpc_case_to_the_same_record_as_ours() {
    conformance("scenarios/paper-nmpc.toml", "30");
}

/// An agent crash: failsafe, removal, the landing and the vehicle on the ground, bit for bit
/// (the flags are in the states compared). No restart: the rejoin's tick depends on wall time.
#[test]
fn the_python_plant_lands_a_crashed_vehicle_as_ours() {
    let sets = ["supervisor.restart=false", "timing.lockstep_timeout=0.5"];
    let (scratch, _) = conformance_of("scenarios/faults-agent-crash.toml", "25", 4, &sets);
    let data = encircle_tests::read_record(&scratch.path("ours.mcap"));
    let landed = data.states[1]
        .iter()
        .filter(|s| s.flags & (1 << 8) != 0)
        .count();
    assert!(
        landed > 200,
        "UAV 1 lands 2 s after its crash at 20 s: {landed} ticks down"
    );
}

#[test]
fn the_python_plant_keeps_the_timing_contract_in_realtime() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-rt");
    let file = scratch.path("resolved.toml");
    resolve(
        "scenarios/paper-lmpc.toml",
        &["--mode", "realtime", "--duration", "20"],
        &file,
    );
    let record = scratch.path("rt.mcap");
    let outputs = fly_with_python_plant(&py, "hilpy-rt", &file, &record, &["--check"]);
    assert_all_succeeded(&outputs);
    assert_clean_plant_report(&python_plant_report(&outputs));
    let table = csv(&record);
    assert_eq!(table.lines().count(), 1 + 2001, "a row per tick, 0..=2000");
}

/// A plant made to forget `ACTIVE` (a bench's bug) publishes no UAV as active, and says it ran.
#[test]
fn the_python_plant_can_omit_active_for_the_diagnostic_tests() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-omit");
    let file = scratch.path("resolved.toml");
    resolve(
        "scenarios/paper-lmpc.toml",
        &["--mode", "realtime", "--duration", "1"],
        &file,
    );
    let mut run = Run::new("hilpy-omit");
    let mut plant = py_command(&py);
    plant
        .arg(workspace().join("examples/python/plant.py"))
        .args([
            "--run-id",
            &run.id,
            "--omit-active",
            "--expect-subscribers",
            "1",
            "--scenario",
        ])
        .arg(&file);
    run.spawn("python plant", plant);
    let mut reader = py_command(&py);
    reader
        .arg("-c")
        .arg(OMIT_ACTIVE_READER)
        .arg(&run.id)
        .arg(&file);
    run.spawn("reader", reader);
    let outputs = run.finish(Duration::from_secs(60));
    assert_all_succeeded(&outputs);
    let (_, o) = outputs.iter().find(|(r, _)| r == "reader").unwrap();
    let seen = String::from_utf8_lossy(&o.stdout);
    assert!(seen.contains("samples 101 active 0 end 1"), "{}", text(o));
}

/// Under `encircle run --external-plant`, a Python plant that forgets `ACTIVE` is named for it:
/// the agents say why their UAV is not live.
#[test]
fn an_external_plant_that_omits_active_is_diagnosed() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-diag");
    let file = scratch.path("resolved.toml");
    let args = ["--mode", "realtime", "--duration", "3"];
    resolve("scenarios/paper-lmpc.toml", &args, &file);
    let record = scratch.path("diag.mcap");
    let mut run = Run::new("hilpy-diag");
    let mut launcher = Command::new(encircle_bin());
    launcher.arg("run").arg(&file);
    launcher.args([
        "--external-plant",
        "--quiet",
        "--run-id",
        &run.id,
        "--record",
    ]);
    launcher.arg(&record);
    let stderr = run.spawn_watched("launcher", launcher);
    wait_for_line(&stderr, "waiting for an external plant");
    let mut plant = py_command(&py);
    plant.arg(workspace().join("examples/python/plant.py"));
    plant.args(["--run-id", &run.id, "--omit-active"]);
    run.spawn("python plant", plant);
    run.finish(Duration::from_secs(120));
    let said = stderr.lock().unwrap().clone();
    assert!(said.contains("flag ACTIVE is not set"), "{said}");
}

/// `encircle start` finds a bench's plant by the state's publisher, whatever its node's name.
#[test]
fn encircle_start_reaches_a_bench_plant_whose_node_has_another_name() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-name");
    let file = scratch.path("resolved.toml");
    let args = [
        "--mode",
        "realtime",
        "--duration",
        "3",
        "--set",
        "timing.start=on_command",
    ];
    resolve("scenarios/paper-lmpc.toml", &args, &file);
    let mut run = Run::new("hilpy-name");
    let mut launcher = Command::new(encircle_bin());
    launcher.arg("run").arg(&file);
    launcher.args([
        "--external-plant",
        "--quiet",
        "--run-id",
        &run.id,
        "--record",
    ]);
    launcher.arg(scratch.path("name.mcap"));
    let stderr = run.spawn_watched("launcher", launcher);
    wait_for_line(&stderr, "waiting for an external plant");
    let mut plant = py_command(&py);
    plant.arg(workspace().join("examples/python/plant.py"));
    plant.args(["--run-id", &run.id, "--node-name", "bench-bridge"]);
    run.spawn("python plant", plant);
    wait_for_line(&stderr, "external plant connected: node \"bench-bridge\"");
    let o = Command::new(encircle_bin())
        .args(["start", "--domain", &run.id])
        .output()
        .expect("encircle start");
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("sent START"),
        "{}",
        text(&o)
    );
    let outputs = run.finish(Duration::from_secs(120));
    assert_all_succeeded(&outputs);
}

/// A bench plant whose open of the state service fails (here: one `Setpoint` per sample
/// instead of a slice of `UavState`) joined the run's domain but never publishes: the launcher
/// names it and points at the contract, instead of doubting the run id.
#[test]
fn a_bench_plant_that_joined_but_never_published_is_named() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-join");
    let mut run = Run::new("hilpy-join");
    let mut launcher = Command::new(encircle_bin());
    launcher.args(["run", "--external-plant", "--quiet", "--run-id", &run.id]);
    launcher.args(["--set", "timing.startup_timeout=2", "--record"]);
    launcher.arg(scratch.path("join.mcap"));
    let stderr = run.spawn_watched("launcher", launcher);
    wait_for_line(&stderr, "waiting for an external plant");
    let mut plant = py_command(&py);
    plant.args(["-c", WRONG_OPEN, &run.id]);
    let plant_err = run.spawn_watched("bad plant", plant);
    let outputs = run.finish(Duration::from_secs(60));
    let (_, launcher) = outputs.iter().find(|(r, _)| r == "launcher").unwrap();
    assert_eq!(launcher.status.code(), Some(1));
    let said = stderr.lock().unwrap().clone();
    assert!(
        said.contains("never published the state") && said.contains("node \"bad-plant\" (pid "),
        "{said}"
    );
    assert!(
        said.contains(&format!("`encircle contract --run-id {}`", run.id)),
        "{said}"
    );
    assert!(!said.contains("started with this run id"), "{said}");
    assert!(
        plant_err.lock().unwrap().contains("open failed"),
        "the bench saw its own error"
    );
}

/// Joins run argv[1] as node "bad-plant", opens the state service with the wrong payload,
/// and stays in the domain for 4 s.
const WRONG_OPEN: &str = r#"
import sys, time, iceoryx2 as iox2, encircle
from encircle import domain as d
node = d.create_node(sys.argv[1], "bad-plant")
try:
    d._open_pubsub(node, sys.argv[1], d.ServiceParams(3, True).state().__class__(
        "state", encircle.Setpoint, 1, 9, 11, 64, 2, 0, False))
except Exception as e:
    print("open failed:", e, file=sys.stderr, flush=True)
time.sleep(4)
"#;

/// The Python plant applies no plant-side fault and declares so (`plant_faults`): an injected
/// gust is listed in the summary as not applied, with no recovery figures, and the plant says
/// it ignored it.
#[test]
fn a_gust_the_bench_plant_does_not_apply_gets_no_recovery_figures() {
    let py = bench_python();
    let _guard = lock();
    let scratch = Scratch::new("hilpy-gust");
    let file = scratch.path("resolved.toml");
    let args = ["--mode", "realtime", "--duration", "3"];
    resolve("scenarios/paper-lmpc.toml", &args, &file);
    let record = scratch.path("gust.mcap");
    let mut run = Run::new("hilpy-gust");
    let mut launcher = Command::new(encircle_bin());
    launcher.arg("run").arg(&file);
    launcher.args(["--external-plant", "--run-id", &run.id, "--record"]);
    launcher.arg(&record);
    let stderr = run.spawn_watched("launcher", launcher);
    wait_for_line(&stderr, "waiting for an external plant");
    let mut plant = py_command(&py);
    plant.arg(workspace().join("examples/python/plant.py"));
    plant.args(["--run-id", &run.id]);
    run.spawn("python plant", plant);
    wait_for_line(&stderr, "external plant connected");
    std::thread::sleep(Duration::from_millis(800));
    let o = Command::new(encircle_bin())
        .args(["inject", "--domain", &run.id, "wind_gust", "--uav", "0"])
        .args(["--for", "0.5", "--force", "2.0,0.0"])
        .output()
        .expect("encircle inject");
    assert!(o.status.success(), "{}", text(&o));
    let outputs = run.finish(Duration::from_secs(120));
    assert_all_succeeded(&outputs);
    let (_, launcher) = outputs.iter().find(|(r, _)| r == "launcher").unwrap();
    let shown = String::from_utf8_lossy(&launcher.stdout);
    assert!(
        shown.contains("wind_gust") && shown.contains("not applied by the plant"),
        "{shown}"
    );
    let summary = encircle_tests::read_record(&record)
        .summary
        .expect("a summary");
    let gust = summary
        .faults
        .iter()
        .find(|f| f.kind == "wind_gust")
        .expect("the gust");
    assert!(!gust.applied, "{gust:?}");
    assert_eq!(gust.recovery.recovery_s, None, "{gust:?}");
    assert!(python_plant_report(&outputs).contains("ignored an injected wind_gust"));
}

/// Counts the samples of a run and how many UAV entries carry ACTIVE.
const OMIT_ACTIVE_READER: &str = r#"
import sys, encircle
obs = encircle.Observer(sys.argv[1], encircle.Scenario.load(sys.argv[2]))
count = active = 0
while not obs.ended and obs.wait(10.0):
    for s in obs.states():
        count += 1
        active += sum(u.has(encircle.flags.ACTIVE) for u in s.active())
print(f"samples {count} active {active} end {int(obs.ended)}")
"#;

/// Prints the package's differences from the contract read on stdin, as JSON.
const CHECK_CONTRACT: &str =
    "import sys, json, encircle; print(json.dumps(encircle.check_contract(json.load(sys.stdin))))";

fn run_python(py: &str, code: &str, stdin: &str) -> Output {
    let mut child = py_command(py)
        .args(["-c", code])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .expect("write stdin");
    child.wait_with_output().expect("python output")
}

/// The services as the Rust `Domain` creates them (`create_all`), opened from Python with the
/// package's parameters: every static configuration agrees, in both modes and bridged.
#[test]
fn the_python_service_parameters_are_the_rust_ones() {
    let py = bench_python();
    for (n, lockstep, bridged) in [(3, true, false), (7, false, false), (5, true, true)] {
        let id = unique_run_id("hilpy-svc");
        let mut domain = Domain::new(&id, n, lockstep).expect("domain");
        if bridged {
            domain = domain.bridged(None).expect("bridged");
        }
        let node = domain.node("launcher").expect("node");
        let services = domain.create_all(&node).expect("create every service");
        let code = format!(
            "import encircle; from encircle import domain as d\n\
             node = d.create_node({id:?}, 'check')\n\
             print(d.verify_services(node, {id:?}, d.ServiceParams({n}, {lockstep}, {bridged})))",
            lockstep = if lockstep { "True" } else { "False" },
            bridged = if bridged { "True" } else { "False" },
        );
        let out = run_python(&py, &code, "");
        drop(services);
        drop(node);
        Domain::remove_files(&id);
        assert!(out.status.success(), "n {n}: {}", text(&out));
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            "[]",
            "n {n}, lockstep {lockstep}, bridged {bridged}"
        );
    }
}

/// The package's own unit tests (python/tests): the plant's rules without transport.
#[test]
fn the_python_packages_unit_tests_pass() {
    let py = bench_python();
    let out = py_command(&py)
        .args(["-m", "unittest", "discover", "-s"])
        .arg(workspace().join("python/tests"))
        .output()
        .expect("python -m unittest");
    assert!(out.status.success(), "{}", text(&out));
}

/// The package against the build's own description of the contract, `encircle contract --json`
/// (read off the Rust types: `size_of`, `offset_of!`, the type names): payloads, services,
/// constants, flags and enums all agree.
#[test]
fn the_python_package_agrees_with_encircle_contract() {
    let py = bench_python();
    let o = Command::new(encircle_bin())
        .args(["contract", "--json"])
        .output()
        .expect("encircle contract");
    assert!(o.status.success(), "{}", text(&o));
    let out = run_python(&py, CHECK_CONTRACT, &String::from_utf8_lossy(&o.stdout));
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        "[]",
        "{}",
        text(&out)
    );
}
