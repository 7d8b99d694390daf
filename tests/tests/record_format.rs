//! The record as other tools read it (docs/ARCHITECTURE.md §6), checked with the standard Python
//! `mcap` reader and `jsonschema` (tests/python/check_record.py): a record whose recorder was
//! SIGKILLed mid-run opens in every reader, and every message of the fault scenarios' records
//! validates against its channel's schema, the Foxglove channels against Foxglove's official
//! ones.
//!
//! The interpreter is `ENCIRCLE_PYTHON`, else the workspace's `.venv` (the README's set-up
//! command makes it), else `python3`. Without the modules these tests fail, naming the command
//! that installs them: a test that did not run is never reported as passed.

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    read_messages, run_encircle, sigkill_after, start_run, states_of, text, unique_run_id,
    workspace, Scratch, TestRun,
};

/// The runs here load the machine's two cores: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The Python interpreter with `mcap` and `jsonschema` (the test fails without them).
fn python() -> String {
    encircle_tests::python_with("mcap, jsonschema", "mcap jsonschema", "the record's format")
}

/// Runs check_record.py with `args`; panics with its output unless it succeeds. Returns its
/// stdout (one JSON line per record).
fn check(py: &str, args: &[&str]) -> Vec<serde_json::Value> {
    let script = workspace().join("tests/python/check_record.py");
    let out = Command::new(py)
        .arg(&script)
        .args(args)
        .output()
        .expect("run check_record.py");
    assert!(
        out.status.success(),
        "check_record.py {args:?}: {}",
        text(&out)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

#[test]
fn a_record_whose_recorder_was_sigkilled_opens_in_python_and_in_report() {
    let py = python();
    let _guard = lock();
    let TestRun {
        scratch,
        record,
        id,
        run,
    } = start_run("reckill", "realtime", "10", &["--quiet"]);
    sigkill_after(&id, "monitor", Duration::from_secs(5));
    let out = run.finish(Duration::from_secs(60));
    assert!(text(&out).contains("signal 9"), "{}", text(&out));

    let rec = record.to_str().unwrap();
    let got = check(&py, &["killed", rec]);
    let (msgs, whole) = read_messages(&record);
    eprintln!(
        "after the recorder's SIGKILL at ~5 s: Python read {}; encircle-record read {} messages",
        got[0],
        msgs.len()
    );
    assert!(whole, "encircle-record reads the killed record to its end");
    assert_eq!(got[0]["messages"].as_u64(), Some(msgs.len() as u64));
    assert!(got[0]["chunks"].as_u64().unwrap() >= 3, "{}", got[0]);
    assert!(states_of(&msgs, 0).count() >= 300);

    // The index restored, the same messages read through it.
    let fixed = scratch.path("fixed.mcap");
    let restored = check(&py, &["restore", rec, fixed.to_str().unwrap()]);
    assert_eq!(restored[0]["messages"], got[0]["messages"]);
    assert!(restored[0]["chunk_indexes"].as_u64().unwrap() >= 1);

    let report = Command::new(encircle_tests::encircle_bin())
        .args(["report", rec])
        .output()
        .expect("encircle report");
    assert!(report.status.success(), "{}", text(&report));
}

/// Every shipped fault scenario (`scenarios/faults-*.toml`), so that a new one is checked too,
/// and the paper's experiment, whose record holds waiting setpoints and the tactic's marks.
fn fault_scenarios() -> Vec<String> {
    let dir = workspace().join("scenarios");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .expect("scenarios/")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("faults-") && n.ends_with(".toml"))
        .collect();
    names.sort();
    assert!(
        names.len() >= 7,
        "fault scenarios in {}: {names:?}",
        dir.display()
    );
    names.push("paper-experiment.toml".into());
    names
}

#[test]
fn every_message_of_the_fault_scenarios_records_validates_against_its_schema() {
    let py = python();
    let _guard = lock();
    let scratch = Scratch::new("recschema");
    let foxglove = workspace().join("record/schemas/foxglove");
    for name in &fault_scenarios() {
        let record = scratch.path(&name.replace(".toml", ".mcap"));
        let scenario = workspace().join("scenarios").join(name);
        let id = unique_run_id("recschema");
        let out = run_encircle(
            &id,
            &[
                "run",
                scenario.to_str().unwrap(),
                "--quiet",
                "--record",
                record.to_str().unwrap(),
            ],
            Duration::from_secs(900),
        );
        assert!(Path::new(&record).exists(), "{name}: {}", text(&out));
        let got = check(
            &py,
            &[
                "validate",
                foxglove.to_str().unwrap(),
                record.to_str().unwrap(),
            ],
        );
        eprintln!("{name}: {}", got[0]);
        assert_eq!(got[0]["invalid"], 0);
        assert!(got[0]["by_channel"]["swarm"].as_u64().unwrap() > 0);
        std::fs::remove_file(&record).ok();
    }
}
