//! `[[expect]]` rules (docs/ARCHITECTURE.md §7.1), through real runs: each example rule broken on
//! purpose and named, live by the monitor (`--check`: exit 4) and from the record by
//! `encircle report --check`; a run that keeps its rules passes. The link-cut rule is checked on
//! the record of the link run in tests/tests/link.rs. Runs share the two cores: one at a time.

use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    json_summary, run_against, run_encircle, text, unique_run_id, Scratch, Summary,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Three UAVs in lockstep for 6 s; agent 1 is SIGKILLed at 2 s (failsafe 0.2 s later, removal
/// at 1 s); then `rules`.
fn crash_scenario(rules: &str) -> String {
    format!(
        "name = \"expect-crash\"\n\
         [timing]\nmode = \"lockstep\"\nduration = 6.0\nsetpoint_timeout = 0.2\n\
         removal_timeout = 1.0\n\
         [[fault]]\nat = 2.0\nuav = 1\nkind = \"agent_crash\"\n{rules}"
    )
}

const CRASH_FAILSAFE: &str = "[[expect]]\nname = \"crash-failsafe\"\nafter = \"agent_crash\"\n\
                              expect = \"failsafe_entered\"\nwithin = WITHIN\n";
const R_SAFE: &str = "[[expect]]\nname = \"r-safe\"\nalways = \"r_min\"\nat_least = AT_LEAST\n";
const NO_MISS: &str = "[[expect]]\nname = \"no-miss\"\nnever = \"mpc_miss\"\noutside = \"fault\"\n";

/// The contract's own limits set wide, so that the exit status is the rules' alone: a crashed
/// agent misses its releases until it is removed.
const LAX: &[&str] = &[
    "--max-misses",
    "1000",
    "--max-inner-miss-rate",
    "1",
    "--max-plant-overrun-rate",
    "1",
];

/// Runs `scenario` (text) with `--check --json` and `extra`; returns the output, the summary and
/// the record's path.
fn fly(
    scratch: &Scratch,
    tag: &str,
    scenario: &str,
    extra: &[&str],
) -> (std::process::Output, Summary, std::path::PathBuf) {
    let file = scratch.path("scenario.toml");
    std::fs::write(&file, scenario).unwrap();
    let record = scratch.path("run.mcap");
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--quiet",
        "--check",
        "--json",
        "--record",
        record.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = run_encircle(&unique_run_id(tag), &args, Duration::from_secs(300));
    let summary = json_summary(&out);
    (out, summary, record)
}

/// `encircle report RECORD --check --no-plots EXTRA…`.
fn report(record: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["report", record.to_str().unwrap(), "--no-plots", "--check"];
    args.extend_from_slice(extra);
    run_against(&unique_run_id("rep"), &args, Duration::from_secs(120))
}

fn status_of<'a>(s: &'a Summary, name: &str) -> &'a str {
    let r = s.expectations.iter().find(|r| r.name == name);
    r.unwrap_or_else(|| panic!("{name} in {:?}", s.expectations))
        .status
        .as_str()
}

#[test]
fn a_run_that_keeps_its_rules_passes_live_and_from_its_record() {
    let _guard = lock();
    let scratch = Scratch::new("exok");
    let rules = [
        CRASH_FAILSAFE.replace("WITHIN", "0.3"),
        R_SAFE.replace("AT_LEAST", "0.3"),
        NO_MISS.to_string(),
    ]
    .concat();
    let (out, s, record) = fly(&scratch, "exok", &crash_scenario(&rules), LAX);
    let log = text(&out);
    assert!(out.status.success(), "every rule held: {log}");
    for name in ["crash-failsafe", "r-safe", "no-miss"] {
        assert_eq!(status_of(&s, name), "held", "{:?}", s.expectations);
    }
    // The crash made MPC misses, all inside its window: the rule saw them and let them be.
    let no_miss = s.expectations.iter().find(|r| r.name == "no-miss").unwrap();
    assert!(no_miss.checked > 0, "{no_miss:?}");
    assert!(s.timing.mpc_misses > 0);
    let crash = s.expectations.iter().find(|r| r.name == "crash-failsafe");
    assert_eq!(crash.unwrap().checked, 1);

    let rep = report(&record, &[]);
    let shown = text(&rep);
    assert!(rep.status.success(), "{shown}");
    assert!(shown.contains("held      crash-failsafe"), "{shown}");
}

#[test]
fn a_late_failsafe_and_a_breach_of_r_min_are_named_live_and_from_the_record() {
    let _guard = lock();
    let scratch = Scratch::new("exbad");
    // The plant's failsafe comes at the setpoint timeout, 0.2 s: a 0.1 s rule breaks; R_D is
    // 1.5 m, so r ≥ 1.6 m breaks as the UAVs close in.
    let rules = [
        CRASH_FAILSAFE.replace("WITHIN", "0.1"),
        R_SAFE.replace("AT_LEAST", "1.6"),
    ]
    .concat();
    let (out, s, record) = fly(&scratch, "exbad", &crash_scenario(&rules), LAX);
    let log = text(&out);
    assert_eq!(out.status.code(), Some(4), "{log}");
    let late = "expect crash-failsafe: after agent_crash of UAV 1 at t=2.00 s: failsafe_entered \
                not seen within 0.10 s (first at 2.";
    let below = "expect r-safe: r_min ≥ 1.60 m broken at t=";
    for v in [late, below] {
        assert!(log.contains(v), "{v} in: {log}");
        assert!(
            s.violations.iter().any(|x| x.starts_with(v)),
            "{:?}",
            s.violations
        );
    }
    assert_eq!(s.violations.len(), 2, "only the rules: {:?}", s.violations);
    assert_eq!(status_of(&s, "crash-failsafe"), "broken");
    assert_eq!(status_of(&s, "r-safe"), "broken");

    // The record says the same.
    let rep = report(&record, &[]);
    let shown = text(&rep);
    assert_eq!(rep.status.code(), Some(4), "{shown}");
    for v in &s.violations {
        assert!(shown.contains(v.as_str()), "{v} in: {shown}");
    }
    // Extra rules against the record: one that holds, one broken on purpose.
    let extra = scratch.path("extra.toml");
    std::fs::write(
        &extra,
        "[[expect]]\nname = \"removed-in-time\"\nafter = \"agent_crash\"\nexpect = \"removed\"\n\
         within = 1.5\n\n[[expect]]\nname = \"never-removed\"\nnever = \"removed\"\n",
    )
    .unwrap();
    let rep = report(&record, &["--expect", extra.to_str().unwrap()]);
    let shown = text(&rep);
    assert_eq!(rep.status.code(), Some(4), "{shown}");
    assert!(shown.contains("held      removed-in-time"), "{shown}");
    assert!(
        shown.contains("expect never-removed: removed of UAV 1 at t=2.99 s (1 in all)"),
        "{shown}"
    );
}

#[test]
fn an_mpc_miss_outside_any_fault_window_is_named() {
    let _guard = lock();
    let scratch = Scratch::new("exmiss");
    // A solver 0.15 s slow on UAV 2 misses the 0.1 s deadline, and no fault explains it.
    let scenario = format!(
        "name = \"expect-miss\"\n[timing]\nmode = \"realtime\"\nduration = 3.0\n\
         [debug]\nsolve_delay = 0.15\nsolve_delay_uav = 2\n{NO_MISS}"
    );
    let (out, s, record) = fly(&scratch, "exmiss", &scenario, LAX);
    let log = text(&out);
    assert_eq!(out.status.code(), Some(4), "{log}");
    let named = "expect no-miss: mpc_miss of UAV 2 at t=";
    assert!(log.contains(named), "{log}");
    let v: Vec<&String> = s
        .violations
        .iter()
        .filter(|v| v.starts_with(named))
        .collect();
    assert_eq!(v.len(), 1, "{:?}", s.violations);
    assert!(v[0].contains("outside every fault window"), "{}", v[0]);
    assert_eq!(status_of(&s, "no-miss"), "broken");
    let rep = report(&record, &[]);
    let shown = text(&rep);
    assert_eq!(rep.status.code(), Some(4), "{shown}");
    assert!(shown.contains(named), "{shown}");
}

#[test]
fn a_bad_rule_is_refused_naming_key_and_line() {
    let scratch = Scratch::new("exbadin");
    let cases = [
        (
            CRASH_FAILSAFE.replace("WITHIN", "-0.3"),
            "expect[0].within",
            ":15:",
        ),
        (
            CRASH_FAILSAFE
                .replace("WITHIN", "0.3")
                .replace("failsafe_entered", "failsafe"),
            "expect[0].expect",
            ":14:",
        ),
        (
            "[[expect]]\nafter = \"link_cut\"\nedge = \"end\"\nexpect = \"formation\"\nwithin = 30.0\n"
                .to_string(),
            "expect[0].after",
            ":12:",
        ),
    ];
    for (rules, key, line) in cases {
        let file = scratch.path("bad.toml");
        std::fs::write(&file, crash_scenario(&rules)).unwrap();
        let out = run_encircle(
            &unique_run_id("exbadin"),
            &["run", file.to_str().unwrap(), "--quiet"],
            Duration::from_secs(60),
        );
        let log = text(&out);
        assert_eq!(out.status.code(), Some(2), "{log}");
        assert!(
            log.contains(key) && log.contains(line),
            "{key} {line} in: {log}"
        );
    }
}
