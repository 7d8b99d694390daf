//! Hostile input at the transport (docs/ARCHITECTURE.md §5.1), through real processes: the run's
//! monitor and agents started by hand against `encircle-bench hostile`, a plant that is not ours
//! (state kinds) or the agent of one UAV (setpoint kinds, with the real plant). Each test checks
//! the `input_rejected` reaction and its count in `/fault`, that the bad values reached no solver
//! or vehicle, and that every process ended.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use encircle_runtime::service::Domain;
use encircle_tests::{
    encircle_bin, faults_of, read_messages, setpoints_of, states_of, unique_run_id, Scratch,
};

fn bench_bin() -> PathBuf {
    encircle_bin().with_file_name("encircle-bench")
}

/// Processes of one run, killed and cleaned up on drop.
struct Procs {
    id: String,
    children: Vec<Child>,
}

impl Procs {
    fn start(&mut self, bin: &PathBuf, args: &[&str]) {
        let child = Command::new(bin)
            .args(args)
            .args(["--domain", &self.id, "--set", "timing.mode=realtime"])
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start a process");
        self.children.push(child);
    }

    /// Waits for every process to end, at most `limit`; panics (and kills them) past that.
    fn all_end(&mut self, limit: Duration) {
        let until = Instant::now() + limit;
        while self
            .children
            .iter_mut()
            .any(|c| matches!(c.try_wait(), Ok(None)))
        {
            assert!(
                Instant::now() < until,
                "a process did not end within {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        Domain::remove_files(&self.id);
    }
}

/// Runs monitor + agents (all but `skip`) + the hostile peer of `kind` (+ the real plant for
/// setpoint kinds); returns the record's messages.
fn run(tag: &str, kind: &str, plant: bool) -> Vec<(String, encircle_tests::Message)> {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let mut p = Procs {
        id: unique_run_id(tag),
        children: Vec::new(),
    };
    let (enc, bench) = (encircle_bin(), bench_bin());
    let rec = record.to_str().unwrap().to_string();
    p.start(&enc, &["monitor", "--record", &rec, "--quiet"]);
    let agents = if plant { 0..2 } else { 0..3 };
    for i in agents {
        p.start(&enc, &["agent", "--uav", &i.to_string()]);
    }
    if plant {
        p.start(&bench, &["hostile", "--kind", kind, "--uav", "2"]);
        p.start(
            &enc,
            &[
                "plant",
                "--expect-subscribers",
                "4",
                "--set",
                "timing.duration=3",
            ],
        );
    } else {
        p.start(
            &bench,
            &["hostile", "--kind", kind, "--expect-subscribers", "4"],
        );
    }
    p.all_end(Duration::from_secs(120));
    read_messages(&record).0
}

fn rejected(msgs: &[(String, encircle_tests::Message)], reason: &str) -> u64 {
    faults_of(msgs)
        .filter(|e| e.kind == "input_rejected" && e.reason.as_deref() == Some(reason))
        .filter_map(|e| e.count)
        .max()
        .unwrap_or(0)
}

#[test]
fn hostile_states_are_rejected_counted_and_never_reach_a_solver() {
    for (kind, reason) in [
        ("backwards-tick", "backwards_tick"),
        ("big-n", "too_many_uavs"),
        ("short-sample", "short_sample"),
        ("long-sample", "long_sample"),
        ("time-jump", "time_jump"),
    ] {
        let msgs = run("hs", kind, false);
        assert_eq!(rejected(&msgs, reason), 30, "{kind}");
        // The hostile samples put UAV 0 at x = 1000: neither recorded nor solved on.
        assert!(states_of(&msgs, 0).all(|s| s.x.abs() < 10.0), "{kind}");
        assert!(states_of(&msgs, 0).count() > 250, "{kind}");
        let sps: Vec<_> = setpoints_of(&msgs, 0).collect();
        assert!(!sps.is_empty(), "{kind}");
        assert!(sps.iter().all(|s| s.input[0] < 10.0), "{kind}");
    }
}

#[test]
fn hostile_setpoints_are_rejected_counted_and_never_flown() {
    for (kind, reason) in [
        ("foreign-setpoint", "foreign_uav"),
        ("future-setpoint", "from_future"),
        ("flood", "flood"),
    ] {
        let msgs = run("hp", kind, true);
        assert!(rejected(&msgs, reason) > 100, "{kind}");
        // UAV 3's neighbour 0 flies its own agent's commands: never the hostile (9, −9).
        assert!(
            setpoints_of(&msgs, 0).all(|s| s.cmd != [9.0, -9.0]),
            "{kind}"
        );
        assert!(states_of(&msgs, 0).all(|s| s.x.is_finite()), "{kind}");
    }
}
