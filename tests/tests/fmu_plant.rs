//! The plant over an FMU (`[plant] fmu`): the FMUs of `fmus/` (built here with `make -C fmus`)
//! flown by `encircle run`. Their doStep is the built-in models' step, so a lockstep record
//! (`encircle report --format csv`) equals the built-in plant's byte for byte: the paper's LMPC
//! case (Qball-X4, FMI 2.0), its NMPC case (unicycle, FMI 3.0), and a run with a gust, a
//! failsafe landing and a take-off. A realtime run passes `--check`. An FMU that does not fit is
//! refused before anything starts, naming what is missing.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use encircle_tests::{
    encircle_bin, processes_with, read_record, report_csv, run_encircle, shm_files, text,
    unique_run_id, workspace, Scratch,
};

/// The state flag of a landed vehicle.
const LANDED: u64 = encircle_runtime::msg::flags::LANDED as u64;

/// One test of this file at a time: the realtime one must not share the two cores with a
/// lockstep one.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// `fmus/build/NAME`, after `make -C fmus` (once per test binary; it is incremental). A failed
/// build fails the test with make's output.
fn fmu(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let built = BUILT.get_or_init(|| {
        let o = Command::new("make")
            .arg("-C")
            .arg(workspace().join("fmus"))
            .output()
            .map_err(|e| format!("cannot run make ({e}): apt-get install make gcc python3"))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(format!("make -C fmus failed: {}", text(&o)))
        }
    });
    if let Err(e) = built {
        panic!("{e}");
    }
    let path = workspace().join("fmus/build").join(name);
    assert!(path.is_file(), "make -C fmus did not build {}", path.display());
    path
}

/// `encircle run ARGS --record RECORD` to its end; asserts a clean exit.
fn fly(args: &[&str], record: &Path) -> String {
    let id = unique_run_id("fmu");
    let mut full = vec!["run", "--quiet"];
    full.extend_from_slice(args);
    let rec = record.to_string_lossy().into_owned();
    full.extend_from_slice(&["--record", &rec]);
    let out = run_encircle(&id, &full, Duration::from_secs(600));
    let all = text(&out);
    assert!(out.status.success(), "{args:?}: {all}");
    all
}

/// The two records' CSVs are equal, else the first line that differs.
fn assert_same_csv(ours: &Path, fmu: &Path) {
    let (a, b) = (report_csv(ours), report_csv(fmu));
    assert!(a.lines().count() > 1000, "{a}");
    if a != b {
        let first = (a.lines().zip(b.lines())).position(|(x, y)| x != y);
        let at = first.map(|i| (a.lines().nth(i), b.lines().nth(i)));
        panic!(
            "the FMU plant's record differs from the built-in plant's ({} vs {} lines), first at \
             line {first:?}: {at:?}",
            a.lines().count(),
            b.lines().count()
        );
    }
}

/// `built_in` and `with_fmu` flown for 30 s in lockstep: byte-identical records.
fn fmu_matches_built_in(built_in: &str, with_fmu: &str, fmu_file: &str, tag: &str) {
    fmu(fmu_file);
    let scratch = Scratch::new(tag);
    let (ours, theirs) = (scratch.path("ours.mcap"), scratch.path("fmu.mcap"));
    let args = ["--mode", "lockstep", "--duration", "30"];
    let path = |s: &str| workspace().join(s).to_string_lossy().into_owned();
    let (a, b) = (path(built_in), path(with_fmu));
    fly(&[&[a.as_str()][..], &args].concat(), &ours);
    fly(&[&[b.as_str()][..], &args].concat(), &theirs);
    assert_same_csv(&ours, &theirs);
}

/// scenarios/paper-fmu.toml (the Qball-X4 FMU, FMI 2.0) in lockstep: its record equals
/// scenarios/paper-lmpc.toml's byte for byte.
#[test]
fn the_paper_lmpc_case_through_the_qball_fmu_is_bit_for_bit_the_built_in_plant() {
    let _guard = lock();
    fmu_matches_built_in(
        "scenarios/paper-lmpc.toml",
        "scenarios/paper-fmu.toml",
        "qball-fmi2.fmu",
        "flmpc",
    );
}

/// scenarios/paper-nmpc-fmu.toml (the unicycle FMU, FMI 3.0) in lockstep: its record equals
/// scenarios/paper-nmpc.toml's byte for byte.
#[test]
fn the_paper_nmpc_case_through_the_unicycle_fmu_is_bit_for_bit_the_built_in_plant() {
    let _guard = lock();
    fmu_matches_built_in(
        "scenarios/paper-nmpc.toml",
        "scenarios/paper-nmpc-fmu.toml",
        "unicycle-fmi3.fmu",
        "fnmpc",
    );
}

/// A scenario of `vehicle` with a gust on UAV 0 (the FMU's acceleration inputs), every setpoint
/// of UAV 1 dropped for 5 s (failsafe, landing, and a take-off that re-initialises its
/// instance), and `fmu` as its vehicles if given.
fn faulted(vehicle: &str, fmu: Option<&Path>) -> String {
    let mut s = format!(
        "name = \"fmu-faults\"\n\n[plant]\nvehicle = \"{vehicle}\"\n{}\n\
         [timing]\nmode = \"lockstep\"\nduration = 30.0\nremoval_timeout = 1.0\n\n\
         [[fault]]\nat = 5.0\nduration = 2.0\nuav = 0\nkind = \"wind_gust\"\nforce = [1.5, 0.5]\n\
         profile = \"one_minus_cos\"\n\n\
         [[fault]]\nat = 10.0\nduration = 5.0\nuav = 1\nkind = \"setpoint_drop\"\n\
         probability = 1.0\nseed = 3\n",
        fmu.map_or(String::new(), |p| format!("fmu = \"{}\"\n", p.display()))
    );
    if vehicle == "unicycle" {
        s.push_str("\n[controller]\nkind = \"nmpc\"\n");
    }
    s
}

/// The plant's rules over the FMU: a gust, a failsafe landing and a take-off, in lockstep, give
/// the built-in plant's record byte for byte, for both vehicle kinds.
#[test]
fn a_gust_a_landing_and_a_take_off_through_the_fmu_are_the_built_in_plants() {
    let _guard = lock();
    for (vehicle, file) in [("qball", "qball-fmi3.fmu"), ("unicycle", "unicycle-fmi2.fmu")] {
        let f = fmu(file);
        let scratch = Scratch::new("ffault");
        let (a, b) = (scratch.path("ours.toml"), scratch.path("fmu.toml"));
        std::fs::write(&a, faulted(vehicle, None)).unwrap();
        std::fs::write(&b, faulted(vehicle, Some(&f))).unwrap();
        let (ours, theirs) = (scratch.path("ours.mcap"), scratch.path("fmu.mcap"));
        fly(&[a.to_str().unwrap()], &ours);
        fly(&[b.to_str().unwrap()], &theirs);
        // UAV 1 landed and took off again (its instance re-initialised at the landed pose).
        let s1 = &read_record(&theirs).states[1];
        let landed = s1.iter().position(|r| r.flags & LANDED != 0);
        let again = landed.and_then(|k| s1[k..].iter().position(|r| r.flags & LANDED == 0));
        assert!(landed.is_some() && again.is_some(), "{vehicle}: UAV 1 did not land and take off");
        assert_same_csv(&ours, &theirs);
    }
}

/// 15 s of the paper case in realtime with the Qball-X4 FMU, under `--check`: the timing
/// contract holds (exit status 0, not 4). The FMU's doStep is inside the plant's tick, so it
/// counts in the plant's lateness like the built-in step.
#[test]
fn a_realtime_paper_run_through_the_fmu_passes_check() {
    let _guard = lock();
    fmu("qball-fmi2.fmu");
    let scratch = Scratch::new("frt");
    let scenario = workspace().join("scenarios/paper-fmu.toml");
    let said = fly(
        &[
            scenario.to_str().unwrap(),
            "--mode",
            "realtime",
            "--duration",
            "15",
            "--check",
        ],
        &scratch.path("rt.mcap"),
    );
    assert!(!said.contains("violat"), "{said}");
}

/// `encircle run ARGS` refused: exit status 2, a message with every `expect` string, no record,
/// no process and no shared memory of the run.
fn refused(args: &[&str], expect: &[&str]) {
    let scratch = Scratch::new("fbad");
    let record = scratch.path("never.mcap");
    let id = unique_run_id("fbad");
    let mut full = vec!["run"];
    full.extend_from_slice(args);
    full.extend_from_slice(&["--record", record.to_str().unwrap()]);
    let out = run_encircle(&id, &full, Duration::from_secs(60));
    let all = text(&out);
    assert_eq!(out.status.code(), Some(2), "{all}");
    for e in expect {
        assert!(all.contains(e), "expected {e:?} in the message: {all}");
    }
    assert!(!record.exists(), "nothing is recorded");
    assert_eq!(shm_files(&id), 0, "no shared memory was created");
    assert!(processes_with(&id).is_empty(), "no process was started");
}

/// paper-fmu.toml with `--set` overrides.
fn refused_paper(sets: &[String], expect: &[&str]) {
    let scenario = workspace().join("scenarios/paper-fmu.toml");
    let mut args = vec![scenario.to_str().unwrap().to_string()];
    for s in sets {
        args.push("--set".into());
        args.push(s.clone());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(&args, expect);
}

#[test]
fn a_model_exchange_only_fmu_is_refused_naming_it() {
    let _guard = lock();
    let f = fmu("me-only-fmi2.fmu");
    refused_paper(
        &[format!("plant.fmu={}", f.display())],
        &[
            "me-only-fmi2.fmu",
            "no co-simulation interface",
            "ModelExchange",
        ],
    );
}

#[test]
fn an_fmu_without_a_binary_for_this_platform_is_refused_naming_the_folders() {
    let _guard = lock();
    let f = fmu("no-binary-fmi2.fmu");
    refused_paper(
        &[format!("plant.fmu={}", f.display())],
        &["no-binary-fmi2.fmu", "no binary for this platform", "binaries/linux64/"],
    );
}

#[test]
fn a_missing_variable_of_the_map_is_refused_naming_it() {
    let _guard = lock();
    fmu("qball-fmi2.fmu");
    refused_paper(
        &[r#"plant.fmu_map.command=["X_d", "Z_d"]"#.to_string()],
        &[
            "qball-fmi2.fmu",
            "plant.fmu_map.command",
            "no variable \"Z_d\"",
            "X_d",
        ],
    );
    refused_paper(
        &[r#"plant.fmu_map.velocity=["vx", "kx"]"#.to_string()],
        &["plant.fmu_map.velocity", "\"kx\" is parameter, not output"],
    );
}

#[test]
fn an_unknown_fmu_parameter_is_refused_naming_it() {
    let _guard = lock();
    fmu("qball-fmi2.fmu");
    refused_paper(
        &["plant.fmu_parameters.nosuch=1.0".to_string()],
        &[
            "qball-fmi2.fmu",
            "plant.fmu_parameters.nosuch",
            "no variable \"nosuch\"",
            "kx",
        ],
    );
}

/// The scenario's own checks of the FMU settings: the key and the line.
#[test]
fn fmu_settings_that_do_not_fit_the_scenario_are_refused_with_key_and_line() {
    let _guard = lock();
    let scratch = Scratch::new("fset");
    let f = scratch.path("gust.toml");
    std::fs::write(
        &f,
        "[plant]\nfmu = \"x.fmu\"\n\n[plant.fmu_map]\nacceleration = []\n\n[[fault]]\nat = 1.0\n\
         duration = 1.0\nuav = 0\nkind = \"wind_gust\"\nforce = [1.0, 0.0]\n",
    )
    .unwrap();
    refused(
        &[f.to_str().unwrap()],
        &["gust.toml:", "fault[0].kind", "external acceleration"],
    );
    refused(
        &["--set", "plant.fmu_map.command=[\"X_d\"]"],
        &["plant.fmu_map", "plant.fmu is not"],
    );
}

/// `--print-scenario` shows the FMU's path, made absolute against the scenario's folder, and
/// the map in force.
#[test]
fn print_scenario_shows_the_fmu_settings_resolved() {
    let out = Command::new(encircle_bin())
        .args(["run", "--print-scenario"])
        .arg(workspace().join("scenarios/paper-fmu.toml"))
        .current_dir("/")
        .output()
        .unwrap();
    let said = text(&out);
    assert!(out.status.success(), "{said}");
    let expected = std::path::absolute(workspace().join("scenarios/../fmus/build/qball-fmi2.fmu"))
        .unwrap();
    assert!(
        said.contains(&format!("fmu = \"{}\"", expected.display())),
        "{said}"
    );
    let map = said.split("[plant.fmu_map]").nth(1).expect("a [plant.fmu_map] table");
    let squeezed: String = map.split_whitespace().collect();
    assert!(squeezed.contains(r#"command=["X_d","Y_d",]"#), "{said}");
    assert!(
        squeezed.contains(r#"constants=["kx","cx","bx","ky","cy","by",]"#),
        "{said}"
    );
}
