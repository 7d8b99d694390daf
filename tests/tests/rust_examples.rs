//! The Rust examples (examples/rust/, crate encircle-examples) flown in real lockstep runs of the
//! paper LMPC case: the bench's own plant (its own simulator of the Qball-X4 under our plant's
//! rules) in place of `encircle plant`, and the bench's own controller in place of UAV 1's MPC
//! agent. Each run must meet every deadline and bring the formation to R_D, φ_D and 2π/N.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use encircle_runtime::paths::RunDir;
use encircle_tests::{convergence, encircle_bin, read_record, start_run, text, wait_for_file, Run};

/// One run at a time: two lockstep runs side by side share two cores.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// An example's binary, built next to `encircle` by the workspace's build.
fn example(name: &str) -> PathBuf {
    let exe = encircle_bin().with_file_name(name);
    assert!(
        exe.exists(),
        "{} is missing: build it with `cargo build --release -p encircle-examples` (CI builds \
         the workspace first)",
        exe.display()
    );
    exe
}

/// Flies 60 s of the paper case with `extra` launcher flags and the example `name ARGS` started
/// once the launcher has left the run's scenario; returns the record and what the example said.
fn fly(
    tag: &str,
    extra: &[&str],
    name: &str,
    args: &[&str],
) -> (encircle_tests::RecordData, String) {
    let exe = example(name);
    let t = start_run(tag, "lockstep", "60", extra);
    // The example opens the run from the files the launcher leaves in the run's directory.
    wait_for_file(&RunDir::new(&t.id).expected_subscribers());
    let mut bench = Run::new(&format!("{tag}-bench"));
    let mut cmd = Command::new(exe);
    cmd.arg(&t.id).args(args);
    let said = bench.spawn_watched(name, cmd);
    let out = t.run.finish(Duration::from_secs(300));
    let bench_out = bench.finish(Duration::from_secs(30));
    let said = said.lock().unwrap().clone();
    assert!(out.status.success(), "{}\n{name}: {said}", text(&out));
    assert!(bench_out[0].1.status.success(), "{name}: {said}");
    (read_record(&t.record), said)
}

/// Every UAV settled for good within the run, and ends within the paper's tolerances.
fn assert_converged(data: &encircle_tests::RecordData) {
    let summary = data.summary.as_ref().expect("a summary");
    for u in &summary.uavs {
        assert!(
            u.settle_radius_s.is_some() && u.settle_phidot_s.is_some() && u.settle_gap_s.is_some(),
            "UAV {} did not settle: {u:?}",
            u.uav
        );
    }
    assert!(summary.violations.is_empty(), "{:?}", summary.violations);
    convergence(data, 1.5, 0.15).assert_bench_converged();
}

/// The Rust plant: 6000 ticks, no UAV in failsafe, every release of every agent met.
#[test]
fn the_rust_plant_flies_the_paper_case_and_the_formation_converges() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (data, said) = fly("rsplant", &["--external-plant"], "example-plant", &[]);
    assert!(
        said.contains("plant: 6000 ticks, 0 failsafe entries (Completed)"),
        "{said}"
    );
    let summary = data.summary.as_ref().expect("a summary");
    assert_eq!(summary.failsafe_ticks, 0);
    for (i, a) in summary.timing.agents.iter().enumerate() {
        assert_eq!((a.mpc.releases, a.mpc.misses), (600, 0), "agent {i}: {a:?}");
        assert_eq!(
            (a.inner.releases, a.inner.misses),
            (6000, 0),
            "agent {i}: {a:?}"
        );
    }
    assert_converged(&data);
}

/// The Rust controller in UAV 1's seat: it answers every state, makes every release of its
/// grid with no miss, and the formation converges with the unchanged agents of UAVs 0 and 2.
#[test]
fn the_rust_agent_replaces_agent_1_and_the_formation_converges() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (data, said) = fly(
        "rsagent",
        &["--external-agent", "1"],
        "example-agent",
        &["1"],
    );
    assert!(
        said.contains("agent: UAV 1: 6000 answers; the run ended"),
        "{said}"
    );
    let one = &data.summary.as_ref().expect("a summary").timing.agents[1];
    assert_eq!((one.mpc.releases, one.mpc.misses), (600, 0), "{one:?}");
    assert_eq!((one.inner.releases, one.inner.misses), (6000, 0), "{one:?}");
    assert_converged(&data);
}
