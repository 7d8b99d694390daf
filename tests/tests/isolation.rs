//! Two runs started at the same time on one host do not disturb each other.

use std::time::Duration;

use encircle_tests::{convergence, read_record, text, unique_run_id, Launched, Scratch};

#[test]
fn two_simultaneous_runs_do_not_disturb_each_other() {
    let scratch = Scratch::new("two");
    let (ra, rb) = (scratch.path("a.mcap"), scratch.path("b.mcap"));
    let (ia, ib) = (unique_run_id("two-a"), unique_run_id("two-b"));
    // Different scenarios, so that crosstalk would show: B flies a larger, faster circle.
    let a = Launched::start(
        &ia,
        &["run", "--duration", "60", "--record", ra.to_str().unwrap()],
    );
    let b = Launched::start(
        &ib,
        &[
            "run",
            "--duration",
            "60",
            "--set",
            "swarm.r_d=2.0",
            "--set",
            "swarm.phi_d=0.2",
            "--record",
            rb.to_str().unwrap(),
        ],
    );
    let (oa, ob) = (
        a.finish(Duration::from_secs(300)),
        b.finish(Duration::from_secs(300)),
    );
    assert!(oa.status.success(), "{}", text(&oa));
    assert!(ob.status.success(), "{}", text(&ob));
    for (rec, r_d, phi_d) in [(&ra, 1.5, 0.15), (&rb, 2.0, 0.2)] {
        let data = read_record(rec);
        assert_eq!(data.states.len(), 3);
        for s in &data.states {
            assert_eq!(s.len(), 6001, "every tick of this run, and only this run's");
        }
        let c = convergence(&data, r_d, phi_d);
        for i in 0..3 {
            assert!(c.final_r_err[i] < 1e-3, "{rec:?} UAV {i}: {c:?}");
            assert!(c.final_phidot_err[i] < 1e-3, "{rec:?} UAV {i}: {c:?}");
        }
        assert!(c.final_gap_err < 5e-3, "{rec:?}: {c:?}");
    }
}

#[test]
fn the_default_run_id_and_the_longest_one_work() {
    // Without --run-id, as in the README's first command.
    let scratch = Scratch::new("ids");
    let record = scratch.path("default.mcap");
    let out = std::process::Command::new(encircle_tests::encircle_bin())
        .args([
            "run",
            "--duration",
            "5",
            "--record",
            record.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .output()
        .expect("encircle run");
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("encircle: run paper-lmpc-"),
        "{}",
        text(&out)
    );
    assert_eq!(read_record(&record).states[0].len(), 501);
    // The longest run id allowed: its socket paths still fit.
    let long: String = format!("{}-", unique_run_id("long"))
        .chars()
        .cycle()
        .take(40)
        .collect();
    let record = scratch.path("long.mcap");
    let out = Launched::start(
        &long,
        &[
            "run",
            "--duration",
            "2",
            "--record",
            record.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    let too_long = format!("{long}x");
    let out =
        Launched::start(&too_long, &["run", "--duration", "2"]).finish(Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("is not valid"), "{}", text(&out));
}
