//! libencircle from C and C++: the examples compiled with the system's `cc`/`c++` against the
//! built library (target/<profile>/libencircle.so) and flown in real runs. The C plant's
//! lockstep record must be byte-identical to `encircle plant`'s (`encircle report --format
//! csv`), for the paper LMPC and NMPC cases.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use encircle_runtime::service::Domain;
use encircle_tests::{
    encircle_bin, report_csv, text, unique_run_id, wait_for_line, workspace, Run, Scratch,
};

/// One test of this file at a time: the realtime one must not share the two cores with a
/// lockstep one.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The directory of the built `encircle` and `libencircle.so`.
fn build_dir() -> PathBuf {
    let dir = encircle_bin().parent().expect("target dir").to_path_buf();
    let lib = dir.join("libencircle.so");
    assert!(
        lib.exists(),
        "{} is missing: build it with `cargo build --release -p encircle-ffi` (CI builds the \
         workspace first)",
        lib.display()
    );
    dir
}

/// Compiles `source` (C with `cc`, C++ with `c++`) against the header and the built library,
/// with -ffp-contract=off: bit-identity with the Rust plant needs every product rounded on its
/// own (no fused multiply-add).
fn compile(source: &str, compiler: &str, std: &str, out: &Path) -> PathBuf {
    let lib = build_dir();
    let o = Command::new(compiler)
        .args([
            std,
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-ffp-contract=off",
        ])
        .arg(format!("-I{}", workspace().join("include").display()))
        .arg(workspace().join(source))
        .arg(format!("-L{}", lib.display()))
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lencircle", "-lm", "-o"])
        .arg(out)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {compiler} ({e}): install a C/C++ compiler (apt-get install g++)")
        });
    assert!(o.status.success(), "{compiler} {source}: {}", text(&o));
    out.to_path_buf()
}

/// `encircle run SCENARIO ARGS --record RECORD` with our own plant, to its end.
fn fly_ours(scenario: &str, args: &[&str], record: &Path) {
    let id = unique_run_id("cours");
    let o = Command::new(encircle_bin())
        .arg("run")
        .arg(workspace().join(scenario))
        .args(args)
        .args(["--quiet", "--run-id", &id, "--record"])
        .arg(record)
        .env("RUST_LOG", "warn")
        .output()
        .expect("encircle run");
    Domain::remove_files(&id);
    assert!(o.status.success(), "{}", text(&o));
}

/// `encircle run SCENARIO ARGS --external-plant` with `plant RUN_ID` as the plant, to the end;
/// returns the launcher's and the plant's stderr.
fn fly_with_plant(scenario: &str, args: &[&str], plant: &Path, record: &Path) -> [String; 2] {
    let mut run = Run::new("cplant");
    let mut launcher = Command::new(encircle_bin());
    launcher
        .arg("run")
        .arg(workspace().join(scenario))
        .args(args)
        .args([
            "--external-plant",
            "--quiet",
            "--run-id",
            &run.id,
            "--record",
        ])
        .arg(record);
    let said = run.spawn_watched("launcher", launcher);
    wait_for_line(&said, "waiting for an external plant");
    let mut bench = Command::new(plant);
    bench.arg(&run.id);
    let plant_said = run.spawn_watched("plant", bench);
    for (role, o) in run.finish(Duration::from_secs(300)) {
        let all = [
            said.lock().unwrap().clone(),
            plant_said.lock().unwrap().clone(),
        ];
        assert!(
            o.status.success(),
            "{role} failed: {o:?}\n{}\n{}",
            all[0],
            all[1]
        );
    }
    let out = [
        said.lock().unwrap().clone(),
        plant_said.lock().unwrap().clone(),
    ];
    out
}

fn c_plant_matches_ours(scenario: &str, tag: &str) {
    let scratch = Scratch::new(tag);
    let plant = compile(
        "examples/c/plant.c",
        "cc",
        "-std=c11",
        &scratch.path("plant"),
    );
    let args = ["--mode", "lockstep", "--duration", "30"];
    let (ours, theirs) = (scratch.path("ours.mcap"), scratch.path("c.mcap"));
    fly_ours(scenario, &args, &ours);
    let [_, plant_said] = fly_with_plant(scenario, &args, &plant, &theirs);
    assert!(
        plant_said.contains("completed after 3000 ticks")
            && plant_said.contains("rejected setpoints 0"),
        "{plant_said}"
    );
    let (a, b) = (report_csv(&ours), report_csv(&theirs));
    assert!(a.lines().count() > 3000, "{a}");
    if a != b {
        let first = (a.lines().zip(b.lines())).position(|(x, y)| x != y);
        let at = first.map(|i| (a.lines().nth(i), b.lines().nth(i)));
        panic!(
            "the C plant's record differs from encircle plant's, first at line {first:?}: {at:?}"
        );
    }
}

/// The C example plant under `encircle run --external-plant`, lockstep, paper LMPC (Qball-X4):
/// the record is byte-identical to our plant's.
#[test]
fn the_c_plant_flies_the_paper_lmpc_case_bit_for_bit() {
    let _guard = lock();
    c_plant_matches_ours("scenarios/paper-lmpc.toml", "clmpc");
}

/// The same for the paper NMPC case (unicycles).
#[test]
fn the_c_plant_flies_the_paper_nmpc_case_bit_for_bit() {
    let _guard = lock();
    c_plant_matches_ours("scenarios/paper-nmpc.toml", "cnmpc");
}

/// The C++ example agent replaces agent 1 (lockstep, 60 s of the paper LMPC case): it answers
/// every state, makes every release of its control grid with no miss, and the formation
/// converges with the unchanged agents of UAVs 0 and 2.
#[test]
fn the_cpp_agent_replaces_agent_1_and_the_formation_converges() {
    let _guard = lock();
    use encircle_tests::{convergence, read_record, start_run, wait_for_file};
    let scratch = Scratch::new("cppagent-bin");
    let agent = compile(
        "examples/cpp/agent.cpp",
        "c++",
        "-std=c++17",
        &scratch.path("agent"),
    );
    let t = start_run(
        "cppagent",
        "lockstep",
        "60",
        &["--external-agent", "1", "--json"],
    );
    // The seat opens on the scenario the launcher leaves in the run's directory.
    wait_for_file(&encircle_runtime::paths::RunDir::new(&t.id).scenario());
    let mut bench = Run::new("cppagent-seat");
    let mut cmd = Command::new(&agent);
    cmd.args([t.id.as_str(), "1"]);
    let said = bench.spawn_watched("agent", cmd);
    let out = t.run.finish(Duration::from_secs(300));
    let agent_out = bench.finish(Duration::from_secs(30));
    let said = said.lock().unwrap().clone();
    assert!(out.status.success(), "{}\nagent: {said}", text(&out));
    assert!(agent_out[0].1.status.success(), "agent: {said}");
    assert!(
        said.contains("UAV 1: 6000 answers, 600 releases; the run ended"),
        "{said}"
    );
    let data = read_record(&t.record);
    let summary = data.summary.as_ref().expect("a summary");
    let one = &summary.timing.agents[1];
    assert_eq!((one.mpc.releases, one.mpc.misses), (600, 0), "{one:?}");
    assert_eq!((one.inner.releases, one.inner.misses), (6000, 0), "{one:?}");
    assert!(summary.warnings.is_empty(), "{:?}", summary.warnings);
    convergence(&data, 1.5, 0.15).assert_bench_converged();
}

/// `encircle conform plant --unicycle -- <the C example> {run_id}`: every case passes, bit for
/// bit (the paper LMPC, `start = "at T"`, START/STOP, a stale agent, an agent crash with
/// failsafe and removal, a flood, an invalid command, the NMPC unicycles).
#[test]
fn the_c_plant_conforms() {
    let _guard = lock();
    let scratch = Scratch::new("cconform");
    let plant = compile(
        "examples/c/plant.c",
        "cc",
        "-std=c11",
        &scratch.path("plant"),
    );
    let o = Command::new(encircle_bin())
        .args(["conform", "plant", "--unicycle", "--"])
        .arg(&plant)
        .arg("{run_id}")
        .env("RUST_LOG", "warn")
        .output()
        .expect("encircle conform");
    let said = text(&o);
    assert!(o.status.success(), "{said}");
    assert!(said.contains("conform plant: 8 of 8 cases pass"), "{said}");
    assert_eq!(said.matches(": pass (").count(), 8, "{said}");
}

/// `make -C ffi install PREFIX=…` installs the headers, the library and `encircle.pc`; a plant
/// compiled with `pkg-config --cflags --libs encircle` alone links and runs, and a run id with
/// no run is refused with the library's NoRun status and message (exit status 2).
#[test]
fn the_installed_library_is_found_by_pkg_config() {
    let _guard = lock();
    let scratch = Scratch::new("cpkg");
    let prefix = scratch.path("prefix");
    let o = Command::new("make")
        .args(["-s", "-C"])
        .arg(workspace().join("ffi"))
        .arg("install")
        .arg(format!("PREFIX={}", prefix.display()))
        .arg(format!("BUILD={}", build_dir().display()))
        .output()
        .expect("make (apt-get install make)");
    assert!(o.status.success(), "make install: {}", text(&o));
    let pc_dir = prefix.join("lib/pkgconfig");
    let flags = Command::new("pkg-config")
        .args(["--cflags", "--libs", "encircle"])
        .env("PKG_CONFIG_PATH", &pc_dir)
        .output()
        .expect("pkg-config (apt-get install pkg-config)");
    assert!(flags.status.success(), "pkg-config: {}", text(&flags));
    let flags = String::from_utf8(flags.stdout).unwrap();
    let exe = scratch.path("plant");
    let o = Command::new("cc")
        .args(["-std=c11", "-ffp-contract=off"])
        .arg(workspace().join("examples/c/plant.c"))
        .args(flags.split_whitespace())
        .args(["-lm", "-o"])
        .arg(&exe)
        .output()
        .expect("cc");
    assert!(
        o.status.success(),
        "cc with pkg-config's flags {flags}: {}",
        text(&o)
    );
    let id = unique_run_id("cpkg-none");
    let o = Command::new(&exe)
        .arg(&id)
        .env("LD_LIBRARY_PATH", prefix.join("lib"))
        .output()
        .expect("the plant");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(2), "{said}");
    assert!(
        said.contains("plant: open: no run: there is no run"),
        "{said}"
    );
    assert!(said.contains(&id), "{said}");
}

/// The C example plant in realtime, 20 s of the paper LMPC case, under `--check`: the timing
/// contract holds (exit status 0, not 4), with every tick published.
#[test]
fn the_c_plant_passes_check_in_realtime() {
    let _guard = lock();
    let scratch = Scratch::new("crt");
    let plant = compile(
        "examples/c/plant.c",
        "cc",
        "-std=c11",
        &scratch.path("plant"),
    );
    let args = ["--mode", "realtime", "--duration", "20", "--check"];
    let [launcher, plant_said] = fly_with_plant(
        "scenarios/paper-lmpc.toml",
        &args,
        &plant,
        &scratch.path("rt.mcap"),
    );
    assert!(
        plant_said.contains("completed after 2000 ticks"),
        "{plant_said}"
    );
    assert!(!launcher.contains("violat"), "{launcher}");
}

/// `encircle conform agent --uav 1 -- <the C++ example> {run_id} {uav}`: it answers every
/// sample once, releases on the grid and meets the deadlines, in every case.
#[test]
fn the_cpp_agent_conforms() {
    let _guard = lock();
    let scratch = Scratch::new("cppconform");
    let agent = compile(
        "examples/cpp/agent.cpp",
        "c++",
        "-std=c++17",
        &scratch.path("agent"),
    );
    let o = Command::new(encircle_bin())
        .args(["conform", "agent", "--uav", "1", "--"])
        .arg(&agent)
        .args(["{run_id}", "{uav}"])
        .env("RUST_LOG", "warn")
        .output()
        .expect("encircle conform");
    let said = text(&o);
    assert!(o.status.success(), "{said}");
    assert!(said.contains("conform agent: 2 of 2 cases pass"), "{said}");
}

/// The agent side's refusals, each with its status and a message that says what to do: a UAV the
/// run does not have, and a second agent for a seat already taken (the first flies on).
#[test]
fn a_wrong_or_taken_seat_is_refused_with_its_reason() {
    use encircle_tests::{start_run, wait_for_file};
    let _guard = lock();
    let scratch = Scratch::new("cppseat-bin");
    let agent = compile(
        "examples/cpp/agent.cpp",
        "c++",
        "-std=c++17",
        &scratch.path("agent"),
    );
    let t = start_run("cppseat", "lockstep", "120", &["--external-agent", "1"]);
    wait_for_file(&encircle_runtime::paths::RunDir::new(&t.id).scenario());
    let o = Command::new(&agent)
        .args([t.id.as_str(), "7"])
        .output()
        .expect("agent");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(2), "{said}");
    let wrong = "invalid argument: UAV 7 is not one of the run's: it has UAVs 0..3";
    assert!(said.contains(wrong), "{said}");
    let mut seat = Run::new("cppseat-first");
    let mut first = Command::new(&agent);
    first.args([t.id.as_str(), "1"]);
    let first_said = seat.spawn_watched("agent", first);
    // The seat is held once the first agent's node is up and its ports a moment later.
    let domain = Domain::new(&t.id, 3, true).expect("the run's domain");
    let until = Instant::now() + Duration::from_secs(30);
    while domain.agent_node(1).ok().flatten().is_none() {
        assert!(
            Instant::now() < until,
            "the first agent never took its seat"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(100));
    let second = Command::new(&agent)
        .args([t.id.as_str(), "1"])
        .output()
        .expect("agent");
    let said = text(&second);
    assert_eq!(second.status.code(), Some(2), "{said}");
    let taken = "agent: open: taken: encircle/";
    assert!(
        said.contains(taken) && said.contains("already has a live publisher"),
        "{said}"
    );
    let out = t.run.finish(Duration::from_secs(120));
    let _ = seat.finish(Duration::from_secs(30));
    let first_said = first_said.lock().unwrap().clone();
    assert!(out.status.success(), "{}", text(&out));
    let flew = "UAV 1: 12000 answers, 1200 releases; the run ended";
    assert!(first_said.contains(flew), "{first_said}");
}
