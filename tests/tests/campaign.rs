//! `encircle campaign` (docs/ARCHITECTURE.md §6.2), black box: the shipped campaign of mixed
//! faults on four UAVs, a campaign with a rule planted to fail (its shrunk reproducers still
//! fail when run), and bad campaign files. Campaigns run many runs on two jobs: one at a time.

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{text, unique_run_id, workspace, Scratch};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// `encircle campaign FILE --jobs 2 --out OUT EXTRA…`, to the end.
fn campaign(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    campaign_with_pid(file, out, extra).0
}

/// [`campaign`], and the campaign's pid (its runs' ids are `cmp<pid>-<seed>`).
fn campaign_with_pid(file: &Path, out: &Path, extra: &[&str]) -> (std::process::Output, u32) {
    let mut args = vec![
        "campaign",
        file.to_str().unwrap(),
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let launched = encircle_tests::start_against(&unique_run_id("cmp"), &args);
    let pid = launched.pid();
    (launched.finish(Duration::from_secs(1200)), pid)
}

fn json(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("campaign.json")).expect("campaign.json");
    serde_json::from_str(&text).expect("campaign.json parses")
}

/// `encircle campaign scenarios/campaign-mixed.toml --seeds 20`: every seed runs, every kind
/// drawn has its row, and every crash is judged (no later fault cuts its window:
/// `quiet_after_crash`), at least 90 % of them re-form, with their times in the table.
#[test]
fn the_shipped_campaign_runs_every_seed_tabulates_every_kind_and_judges_every_crash() {
    let _guard = lock();
    let scratch = Scratch::new("cmpmix");
    let out = scratch.path("out");
    let file = workspace().join("scenarios/campaign-mixed.toml");
    let o = campaign(&file, &out, &["--seeds", "20"]);
    let log = text(&o);
    let code = o.status.code();
    assert!(matches!(code, Some(0) | Some(4)), "{log}");
    let j = json(&out);
    let runs = j["runs"].as_array().unwrap();
    let mut seeds: Vec<u64> = runs.iter().map(|r| r["seed"].as_u64().unwrap()).collect();
    seeds.sort_unstable();
    assert_eq!(seeds, (1..=20).collect::<Vec<_>>(), "one entry per seed");
    let csv = std::fs::read_to_string(out.join("campaign.csv")).unwrap();
    assert_eq!(csv.lines().count(), 21, "{csv}");
    let crashes: Vec<&serde_json::Value> = runs
        .iter()
        .flat_map(|r| r["faults"].as_array().unwrap())
        .filter(|f| f["kind"] == "agent_crash")
        .collect();
    assert!(
        crashes.len() >= 5,
        "the draws crash an agent in many runs: {}",
        crashes.len()
    );
    assert!(
        crashes.iter().all(|f| f["cut"] == false),
        "every crash judged: {crashes:?}"
    );
    let row = j["kinds"]
        .as_array()
        .unwrap()
        .iter()
        .find(|k| k["kind"] == "agent_crash")
        .expect("a row for the crashes");
    let (faults, recovered) = (
        row["faults"].as_u64().unwrap(),
        row["recovered"].as_u64().unwrap(),
    );
    assert_eq!(
        (row["not_judged"].as_u64(), faults),
        (Some(0), crashes.len() as u64),
        "{row}"
    );
    assert!(
        10 * recovered >= 9 * faults,
        "{recovered} of {faults} crashes re-formed: {log}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("agent_crash"))
        .expect("its line");
    let p95 = row["recovery_p95_s"].as_f64().expect("a p95");
    eprintln!("{line}");
    assert!(
        line.contains(&format!("{recovered}/{faults}")) && line.contains(&format!("{p95:.2}")),
        "{line}"
    );
    // Four UAVs, mixed kinds; each kind drawn has its row in the table.
    assert!(log.contains("(4 UAVs, 15 s each, lockstep)"), "{log}");
    let mut kinds: Vec<&str> = runs
        .iter()
        .flat_map(|r| r["faults"].as_array().unwrap())
        .map(|f| f["kind"].as_str().unwrap())
        .collect();
    kinds.sort_unstable();
    kinds.dedup();
    assert!(kinds.len() >= 5, "{kinds:?}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    for k in kinds.iter().chain(&["all"]) {
        assert!(
            stdout
                .lines()
                .any(|l| l.split_whitespace().next() == Some(k)),
            "a row for {k}: {stdout}"
        );
    }
    // Every run ran its whole duration; the figures are the runs' own.
    for r in runs {
        assert_eq!(r["sim_time_s"].as_f64(), Some(15.0), "{r}");
        assert!(r["min_target_distance_m"].as_f64().unwrap() > 0.5, "{r}");
    }
    let recovered = runs
        .iter()
        .flat_map(|r| r["faults"].as_array().unwrap())
        .filter(|f| f["recovery_s"].is_f64())
        .count();
    assert!(recovered > 0, "some fault recovered: {log}");
    // Any failure has its reproducer; success means none failed.
    let failed: Vec<&serde_json::Value> = runs.iter().filter(|r| r["passed"] == false).collect();
    assert_eq!(code == Some(0), failed.is_empty(), "{log}");
    for r in failed {
        let repro = r["reproducer"].as_str().expect("a reproducer");
        assert!(out.join(repro).exists(), "{repro}");
    }
    assert!(out.join("recovery-histogram.png").exists());
    assert!(j["plots"].as_array().unwrap().len() > 2, "{j}");
    assert!(j["sim_per_wall"].as_f64().unwrap() > 0.0);
}

/// A campaign whose every run draws a crash and whose rule after it cannot hold.
fn planted(four_uavs: &Path) -> String {
    format!(
        "name = \"planted\"\nscenario = \"{}\"\nseeds = 3\nfirst_seed = 100\n\
         [set]\ntiming.duration = 10.0\ntiming.lockstep_timeout = 1.0\n\
         plant.initial = [[1.5, 0.0], [0.0, 1.5], [-1.5, 0.0], [0.0, -1.5]]\n\
         [check]\nmax_misses = 1000\nmax_inner_miss_rate = 1.0\nmax_plant_overrun_rate = 0.05\n\
         [[draw]]\nkind = \"agent_crash\"\nat = [2.0, 4.0]\n\
         [[draw]]\nkind = [\"setpoint_drop\", \"state_delay\"]\nat = [1.0, 8.0]\n\
         duration = [0.5, 1.5]\nprobability = [0.2, 0.5]\ndelay = [0.01, 0.05]\ncount = [1, 2]\n\
         [[expect]]\nname = \"too-fast\"\nafter = \"agent_crash\"\nexpect = \"failsafe_entered\"\n\
         within = 0.001\n",
        four_uavs.display()
    )
}

#[test]
fn a_planted_failing_rule_yields_shrunk_reproducers_that_still_fail() {
    let _guard = lock();
    let scratch = Scratch::new("cmpbad");
    let file = scratch.path("planted.toml");
    std::fs::write(
        &file,
        planted(&workspace().join("scenarios/four-uavs.toml")),
    )
    .unwrap();
    let out = scratch.path("out");
    let o = campaign(&file, &out, &["--no-plots"]);
    let log = text(&o);
    assert_eq!(o.status.code(), Some(4), "{log}");
    let j = json(&out);
    let runs = j["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    for r in runs {
        assert_eq!(r["verdict"], "check failed", "{r}");
        assert_eq!(r["broken_rules"][0], "too-fast", "{r}");
        let faults = r["faults"].as_array().unwrap().len() as u64;
        let (kept, n) = (
            r["reproducer_faults"].as_u64().unwrap(),
            r["reproducer_uavs"].as_u64(),
        );
        let duration = r["reproducer_duration_s"].as_f64().unwrap();
        assert!(kept < faults && duration < 10.0, "shrunk: {r}");
        assert!(n.unwrap() < 4, "fewer UAVs: {r}");
        let repro = out.join(r["reproducer"].as_str().unwrap());
        // It stands alone: plain `encircle run FILE --check` fails and names the rule.
        let record = scratch.path("repro.mcap");
        let args = [
            "run",
            repro.to_str().unwrap(),
            "--check",
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ];
        let id = unique_run_id("cmprep");
        let rerun = encircle_tests::run_encircle(&id, &args, Duration::from_secs(300));
        let shown = text(&rerun);
        assert_eq!(rerun.status.code(), Some(4), "{shown}");
        assert!(
            shown.contains("expect too-fast: after agent_crash"),
            "{shown}"
        );
    }
    assert!(log.contains("FAILED seed 100"), "{log}");
}

#[test]
fn bad_campaign_files_exit_2_naming_key_and_line() {
    let _guard = lock();
    let scratch = Scratch::new("cmpin");
    let good = planted(&workspace().join("scenarios/four-uavs.toml"));
    let cases = [
        ("at = [2.0, 4.0]", "at = [2.0, 40.0]", ":15: draw[0].at:"),
        (
            "seeds = 3",
            "seeds = 3\nrepeat = 2",
            ":4: unknown field `repeat`",
        ),
        (
            "timing.duration = 10.0",
            "timing.duratio = 10.0",
            ":6: set.timing.duratio:",
        ),
        ("within = 0.001", "within = -1.0", "expect[0].within:"),
        (
            "probability = [0.2, 0.5]",
            "",
            "draw[1].probability: is missing",
        ),
    ];
    for (i, (from, to, needle)) in cases.iter().enumerate() {
        assert!(good.contains(from), "{from}");
        let file = scratch.path(&format!("bad-{i}.toml"));
        std::fs::write(&file, good.replace(from, to)).unwrap();
        let out = scratch.path(&format!("out-{i}"));
        let o = campaign(&file, &out, &["--no-plots"]);
        let shown = text(&o);
        assert_eq!(o.status.code(), Some(2), "{shown}");
        assert!(shown.contains(needle), "{needle}: {shown}");
        assert!(!out.join("campaign.json").exists(), "nothing ran");
    }
    let missing = campaign(&scratch.path("none.toml"), &scratch.path("o"), &[]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(text(&missing).contains("cannot read the campaign file"));
}

/// Waits (at most 20 s) until no process mentions `needle`; returns what is left.
fn wait_until_gone(needle: &str) -> Vec<(u32, String)> {
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let left = encircle_tests::processes_with(needle);
        if left.is_empty() || std::time::Instant::now() > deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_run_past_the_timeout_is_killed_and_counted_as_failed() {
    let _guard = lock();
    let scratch = Scratch::new("cmpto");
    let file = scratch.path("slow.toml");
    let text_of = planted(&workspace().join("scenarios/four-uavs.toml"))
        .replace("seeds = 3", "seeds = 2\ntimeout = 0.3");
    std::fs::write(&file, text_of).unwrap();
    let out = scratch.path("out");
    let (o, pid) = campaign_with_pid(&file, &out, &["--no-plots", "--no-shrink"]);
    let log = text(&o);
    assert_eq!(o.status.code(), Some(4), "{log}");
    let runs = json(&out)["runs"].as_array().unwrap().clone();
    assert_eq!(runs.len(), 2);
    for r in &runs {
        assert_eq!(r["verdict"], "timed out", "{r}");
        assert!(out.join(r["reproducer"].as_str().unwrap()).exists());
    }
    // The killed runs' processes and shared-memory files are gone.
    let tag = format!("--run-id cmp{pid}-");
    assert!(wait_until_gone(&tag).is_empty(), "{tag}");
    for seed in [100, 101] {
        let id = format!("cmp{pid}-{seed}");
        assert_eq!(encircle_tests::shm_files(&id), 0, "{id}");
    }
}

#[test]
fn ctrl_c_ends_every_run_and_the_campaign() {
    let _guard = lock();
    let scratch = Scratch::new("cmpint");
    let out = scratch.path("out");
    let file = workspace().join("scenarios/campaign-mixed.toml");
    let args = [
        "campaign",
        file.to_str().unwrap(),
        "--jobs",
        "2",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ];
    let launched = encircle_tests::start_against(&unique_run_id("cmpint"), &args);
    let pid = launched.pid();
    let tag = format!("--run-id cmp{pid}-");
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while encircle_tests::processes_with(&tag).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        !encircle_tests::processes_with(&tag).is_empty(),
        "a run started"
    );
    // SAFETY: kill(2) of the campaign this test started.
    unsafe { libc::kill(launched.pid() as i32, libc::SIGINT) };
    let o = launched.finish(Duration::from_secs(120));
    let log = text(&o);
    assert_eq!(o.status.code(), Some(1), "{log}");
    assert!(log.contains("interrupted"), "{log}");
    assert!(wait_until_gone(&tag).is_empty(), "every run ended: {tag}");
    // What finished is written; fewer runs than seeds.
    let runs = json(&out)["runs"].as_array().unwrap().len();
    assert!(runs < 50, "{runs}");
    for seed in 1..=50 {
        let id = format!("cmp{pid}-{seed}");
        assert_eq!(encircle_tests::shm_files(&id), 0, "{id}");
    }
}
