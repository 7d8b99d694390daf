//! Our FMUs (fmus/) against FMPy (PyPI `fmpy`), a third-party FMI tool, and against the
//! built-in models; and Encircle's importer (`encircle fmu simulate`) against FMPy on them.
//!
//! - FMPy's validation finds no problem in any of our FMUs, and our FMI ABI headers agree with
//!   the standard's (the official headers FMPy ships, force-included: `make abi-check`).
//! - Each co-simulation FMU (Qball-X4, unicycle, bouncing ball; FMI 2.0 and 3.0) refuses bad
//!   input with a logged message, keeps instances apart, resets and restores an FMU state.
//! - `encircle fmu simulate` and `fmpy.simulate_fmu` give the same trajectory to the last bit
//!   when the step is a power of two. At the plant's 10 ms they agree within round-off only:
//!   FMPy steps from n·H to (n+1)·H, so its step sizes are (n+1)·H − n·H, which differ from
//!   H = 0.01 in the last bits (the bound is in [`PLANT_RATE_TOLERANCE`]).
//! - The Qball-X4 and unicycle FMUs, driven by FMPy, fly exactly the built-in models
//!   (`encircle_plant::Builtin`) to the bit, at 10 ms steps and at a dyadic step.
//! - The bouncing ball's bounces, located inside doStep, fall where the parabola meets the floor;
//!   its model-exchange FMU, integrated by FMPy's CVode (which locates the events through the
//!   FMU's event indicator), stays within the solver's tolerance of the same parabolas.
//!
//! The interpreter is `ENCIRCLE_PYTHON` (see `encircle_tests::python_with`) with `fmpy`; without
//! it these tests fail, naming the pip command that installs it. The FMUs are built first by
//! `make -C fmus` (cc and python3).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use encircle_plant::{Builtin, VehicleModel};
use encircle_runtime::scenario::{Scenario, Vehicle};
use encircle_tests::{encircle_bin, python_with, text, workspace, Scratch};

/// The FMPy the tests pin (python/requirements-test.txt).
const FMPY: &str = "fmpy==0.3.32";

/// A step that is a power of two: every n·H is exact, so FMPy's step (n+1)·H − n·H is H.
const DYADIC_STEP: f64 = 1.0 / 128.0;

/// The plant's tick, 10 ms.
const PLANT_STEP: f64 = 0.01;

/// How far `encircle fmu simulate` (steps of exactly H) and FMPy (steps of (n+1)·H − n·H) may
/// drift apart over 3 s at H = 10 ms. Each of FMPy's steps is off H by a few ulp of n·H (below
/// 1e-17 s here), which moves a state of order 1 by about 1e-16 a step; over 300 steps, and
/// with the bouncing ball's impacts (~4 m/s meeting the shifted step), FMPy against FMPy's own
/// exact steps measured at most 1.5e-14 (qball 4.4e-16, unicycle 1.0e-14, ball 1.5e-14).
const PLANT_RATE_TOLERANCE: f64 = 1e-12;

fn python() -> String {
    python_with("fmpy", FMPY, "our FMUs against FMPy")
}

/// `make -C fmus` once per test binary: a failure is every test's, with make's own output.
fn fmus() -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let dir = workspace().join("fmus");
    let built = BUILT.get_or_init(|| {
        let o = Command::new("make")
            .arg("-C")
            .arg(&dir)
            .output()
            .map_err(|e| format!("make did not start: {e}"))?;
        o.status.success().then_some(()).ok_or_else(|| text(&o))
    });
    if let Err(e) = built {
        panic!("make -C fmus failed:\n{e}");
    }
    dir.join("build")
}

fn fmu(name: &str) -> PathBuf {
    fmus().join(format!("{name}.fmu"))
}

/// tests/python/fmpy_check.py with `args`; its failure fails the test with its output.
fn fmpy_check(py: &str, args: &[&str]) -> Output {
    let o = Command::new(py)
        .arg(workspace().join("tests/python/fmpy_check.py"))
        .args(args)
        .output()
        .expect("run fmpy_check.py");
    assert!(o.status.success(), "fmpy_check.py {args:?}:\n{}", text(&o));
    o
}

/// A trajectory: the header (`time` first) and one row per communication point.
#[derive(Debug, PartialEq)]
struct Table {
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Table {
    fn read(path: &Path) -> Self {
        let body =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = body.lines();
        let names: Vec<String> = lines
            .next()
            .unwrap_or_else(|| panic!("{} is empty", path.display()))
            .split(',')
            .map(str::to_owned)
            .collect();
        let rows = lines
            .map(|l| {
                let row: Vec<f64> = l
                    .split(',')
                    .map(|v| v.parse().unwrap_or_else(|e| panic!("{v:?} in {l:?}: {e}")))
                    .collect();
                assert_eq!(row.len(), names.len(), "{}: {l:?}", path.display());
                row
            })
            .collect();
        Self { names, rows }
    }

    fn column(&self, name: &str) -> usize {
        let at = self.names.iter().position(|n| n == name);
        at.unwrap_or_else(|| panic!("no column {name} in {:?}", self.names))
    }

    /// The largest |a − b| over every value, after checking that the tables have the same
    /// columns and communication points.
    fn max_difference(&self, other: &Table) -> f64 {
        assert_eq!(self.names, other.names, "columns");
        assert_eq!(self.rows.len(), other.rows.len(), "rows");
        let pairs = self.rows.iter().zip(&other.rows);
        let cells = pairs.flat_map(|(a, b)| a.iter().zip(b));
        cells.map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    }
}

/// One of our FMUs with the parameters and (constant) inputs of a run.
struct Case {
    fmu: &'static str,
    params: &'static [(&'static str, f64)],
    inputs: &'static [(&'static str, f64)],
}

const QBALL: &[(&str, f64)] = &[("x0", 1.5), ("y0", -0.5), ("kx", 2.6), ("by", 0.5)];
const QBALL_IN: &[(&str, f64)] = &[("X_d", 0.3), ("Y_d", -0.2), ("a_x", 0.01), ("a_y", -0.02)];
/// ω beyond w_max (the clamp), and a gust (the drift).
const UNICYCLE: &[(&str, f64)] = &[("x0", 1.0), ("y0", 0.5), ("theta0", 0.3), ("V0", 0.2)];
const UNICYCLE_IN: &[(&str, f64)] = &[("omega", 0.8), ("accel", 0.1), ("a_x", 0.05)];
const BALL: &[(&str, f64)] = &[("h0", 1.0), ("e", 0.7)];

const CASES: &[Case] = &[
    Case {
        fmu: "qball-fmi2",
        params: QBALL,
        inputs: QBALL_IN,
    },
    Case {
        fmu: "qball-fmi3",
        params: QBALL,
        inputs: QBALL_IN,
    },
    Case {
        fmu: "unicycle-fmi2",
        params: UNICYCLE,
        inputs: UNICYCLE_IN,
    },
    Case {
        fmu: "unicycle-fmi3",
        params: UNICYCLE,
        inputs: UNICYCLE_IN,
    },
    Case {
        fmu: "bouncing-ball-fmi2",
        params: BALL,
        inputs: &[],
    },
    Case {
        fmu: "bouncing-ball-fmi3",
        params: BALL,
        inputs: &[],
    },
];

fn assignments(pairs: &[(&str, f64)]) -> Vec<String> {
    pairs.iter().map(|(n, v)| format!("{n}={v:?}")).collect()
}

/// FMPy's trajectory: `simulate_fmu` (`how` = "simulate") or its FMU2Slave / FMU3Slave stepping
/// exactly H (`how` = "steps"). Parameters and inputs are FMPy start values.
fn fmpy_run(py: &str, how: &str, case: &Case, h: f64, stop: f64, dir: &Scratch) -> Table {
    let out = dir.path(&format!("fmpy-{how}-{}.csv", case.fmu));
    let (path, h, stop) = (fmu(case.fmu), h.to_string(), stop.to_string());
    let mut args = vec![how, path.to_str().unwrap(), "--step", &h, "--stop", &stop];
    let sets = assignments(case.params)
        .into_iter()
        .chain(assignments(case.inputs));
    let sets: Vec<String> = sets.collect();
    for s in &sets {
        args.extend(["--set", s]);
    }
    let out_arg = out.to_str().unwrap().to_owned();
    args.extend(["--out", &out_arg]);
    fmpy_check(py, &args);
    Table::read(&out)
}

/// `encircle fmu simulate` (the importer's CLI) on the same run.
fn encircle_run(case: &Case, h: f64, stop: f64, dir: &Scratch) -> Table {
    let out = dir.path(&format!("encircle-{}.csv", case.fmu));
    let mut cmd = Command::new(encircle_bin());
    cmd.args(["fmu", "simulate"]).arg(fmu(case.fmu));
    cmd.args(["--step", &h.to_string(), "--stop", &stop.to_string()]);
    for p in assignments(case.params) {
        cmd.args(["--param", &p]);
    }
    for i in assignments(case.inputs) {
        cmd.args(["--input", &i]);
    }
    let o = cmd
        .arg("--out")
        .arg(&out)
        .output()
        .expect("encircle fmu simulate");
    assert!(
        o.status.success(),
        "encircle fmu simulate {}:\n{}",
        case.fmu,
        text(&o)
    );
    Table::read(&out)
}

#[test]
fn fmpy_finds_no_problem_in_any_of_our_fmus() {
    let py = python();
    let names = [
        "qball-fmi2",
        "qball-fmi3",
        "unicycle-fmi2",
        "unicycle-fmi3",
        "bouncing-ball-fmi2",
        "bouncing-ball-fmi3",
        "me-only-fmi2",
        "no-binary-fmi2",
    ];
    let paths: Vec<String> = names.iter().map(|n| fmu(n).display().to_string()).collect();
    let mut args = vec!["validate"];
    args.extend(paths.iter().map(String::as_str));
    let o = fmpy_check(&py, &args);
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(said.matches(": 0 problems").count(), names.len(), "{said}");
}

#[test]
fn our_fmi_headers_are_the_standards() {
    let py = python();
    let o = fmpy_check(&py, &["headers"]);
    let official = String::from_utf8_lossy(&o.stdout).trim().to_owned();
    fmus();
    let o = Command::new("make")
        .arg("-C")
        .arg(workspace().join("fmus"))
        .arg("abi-check")
        .arg(format!("OFFICIAL={official}"))
        .output()
        .expect("make abi-check");
    assert!(o.status.success(), "make abi-check:\n{}", text(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(said.matches("and no other").count(), 3, "{said}");
}

#[test]
fn our_fmus_refuse_bad_input_keep_instances_apart_and_restore_states() {
    let py = python();
    for case in CASES {
        let path = fmu(case.fmu);
        let mut args = vec!["behaviour", path.to_str().unwrap()];
        // Finite parameters out of their ranges, refused when Initialization Mode ends.
        match case.fmu.split("-fmi").next() {
            Some("unicycle") => args.extend(["--bad-parameter", "v_min=0.6"]),
            Some("bouncing-ball") => args.extend(["--bad-parameter", "g=-1"]),
            _ => {}
        }
        let o = fmpy_check(&py, &args);
        let said = String::from_utf8_lossy(&o.stdout);
        assert!(said.contains("not a finite number"), "{said}");
        assert_eq!(
            said.matches("refused (").count(),
            args.len() / 2 - 1,
            "{said}"
        );
    }
}

#[test]
fn the_importer_matches_fmpy_to_the_last_bit_at_a_dyadic_step() {
    let (py, dir) = (python(), Scratch::new("fmu-fmpy-bit"));
    for case in CASES {
        let theirs = fmpy_run(&py, "simulate", case, DYADIC_STEP, 3.0, &dir);
        let ours = encircle_run(case, DYADIC_STEP, 3.0, &dir);
        assert_eq!(
            ours.rows.len(),
            385,
            "{}: 3 s of 1/128 s and t = 0",
            case.fmu
        );
        assert_eq!(
            ours, theirs,
            "{}: encircle fmu simulate against FMPy",
            case.fmu
        );
    }
}

#[test]
fn the_importer_matches_fmpy_within_round_off_at_the_plant_rate() {
    let (py, dir) = (python(), Scratch::new("fmu-fmpy-rate"));
    for case in CASES {
        let theirs = fmpy_run(&py, "simulate", case, PLANT_STEP, 3.0, &dir);
        let ours = encircle_run(case, PLANT_STEP, 3.0, &dir);
        let worst = ours.max_difference(&theirs);
        println!(
            "{}: H = 10 ms, 3 s: max |encircle − FMPy| = {worst:e}",
            case.fmu
        );
        assert!(worst <= PLANT_RATE_TOLERANCE, "{}: {worst:e}", case.fmu);
        // FMPy's steps of exactly H, through its own FMU classes, are the importer's to the bit.
        let exact = fmpy_run(&py, "steps", case, PLANT_STEP, 3.0, &dir);
        assert_eq!(ours.rows.len(), exact.rows.len(), "{}", case.fmu);
        assert_eq!(
            ours.max_difference(&exact),
            0.0,
            "{}: exact steps",
            case.fmu
        );
    }
}

/// The built-in model of `vehicle` with the case's parameters, flown `n` steps of `h` with the
/// case's constant command and acceleration; one row per step as the FMU's outputs.
fn builtin(vehicle: Vehicle, case: &Case, h: f64, n: usize) -> Vec<Vec<f64>> {
    let get = |pairs: &[(&str, f64)], name: &str| {
        let v = pairs.iter().find(|(n, _)| *n == name).map(|(_, v)| *v);
        v.unwrap_or(0.0)
    };
    let mut s = Scenario::default();
    s.plant.vehicle = vehicle;
    s.plant.initial = vec![[get(case.params, "x0"), get(case.params, "y0")]];
    let (cmd_names, theta0, v0) = match vehicle {
        Vehicle::Qball => (["X_d", "Y_d"], 0.0, 0.0),
        Vehicle::Unicycle => (
            ["omega", "accel"],
            get(case.params, "theta0"),
            get(case.params, "V0"),
        ),
    };
    s.plant.unicycle.initial_heading = theta0;
    s.plant.unicycle.initial_speed = v0;
    let mut model = Builtin::new(&s);
    let cmd = [
        get(case.inputs, cmd_names[0]),
        get(case.inputs, cmd_names[1]),
    ];
    let a = [get(case.inputs, "a_x"), get(case.inputs, "a_y")];
    let row = |model: &Builtin, k: usize| {
        let m = model.measure(0, cmd);
        let t = k as f64 * h;
        match vehicle {
            Vehicle::Qball => vec![t, m.x, m.y, m.vx, m.vy],
            Vehicle::Unicycle => vec![t, m.x, m.y, m.theta, m.speed, m.vx, m.vy],
        }
    };
    let mut rows = vec![row(&model, 0)];
    for k in 1..=n {
        model.step(0, cmd, a, h);
        rows.push(row(&model, k));
    }
    rows
}

/// FMPy's run of `case` equals the built-in model's to the bit: at the plant's 10 ms (FMPy's
/// own classes, steps of exactly H) and at a dyadic step (`simulate_fmu`).
fn flies_the_builtin_model(vehicle: Vehicle, case: &Case) {
    let (py, dir) = (python(), Scratch::new("fmu-builtin"));
    for (how, h, n) in [("steps", PLANT_STEP, 500), ("simulate", DYADIC_STEP, 640)] {
        let fmpy = fmpy_run(&py, how, case, h, n as f64 * h, &dir);
        let want = builtin(vehicle, case, h, n);
        assert_eq!(fmpy.rows.len(), want.len(), "{} {how}", case.fmu);
        for (k, (got, want)) in fmpy.rows.iter().zip(&want).enumerate() {
            // to_bits: equal to the last bit (and -0.0 is not 0.0).
            let same = got
                .iter()
                .zip(want)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same,
                "{} {how} step {k}: FMU {got:?}, built-in {want:?}",
                case.fmu
            );
        }
    }
}

#[test]
fn the_qball_fmus_fly_the_builtin_model_to_the_bit() {
    flies_the_builtin_model(Vehicle::Qball, &CASES[0]);
    flies_the_builtin_model(Vehicle::Qball, &CASES[1]);
}

#[test]
fn the_unicycle_fmus_fly_the_builtin_model_to_the_bit() {
    flies_the_builtin_model(Vehicle::Unicycle, &CASES[2]);
    flies_the_builtin_model(Vehicle::Unicycle, &CASES[3]);
}

/// The ball from h0 at rest: the height at time t, from the parabolas between bounces.
fn ball_height(h0: f64, g: f64, e: f64, v_min: f64, t: f64) -> f64 {
    let (mut start, mut h, mut v) = (0.0, h0, 0.0);
    loop {
        let impact = (v + (v * v + 2.0 * g * h).sqrt()) / g;
        if t <= start + impact {
            let s = t - start;
            return h + v * s - 0.5 * g * s * s;
        }
        start += impact;
        (h, v) = (0.0, -e * (v - g * impact));
        if v < v_min {
            return 0.0;
        }
    }
}

#[test]
fn the_bouncing_ball_bounces_where_its_parabola_meets_the_floor() {
    let (py, dir) = (python(), Scratch::new("fmu-ball"));
    for case in &CASES[4..] {
        // 10 ms steps: the bounces fall inside steps, never on a communication point.
        let run = fmpy_run(&py, "steps", case, PLANT_STEP, 3.0, &dir);
        let (t, h) = (run.column("time"), run.column("h"));
        let mut worst = 0.0f64;
        for row in &run.rows {
            assert!(
                row[h] >= 0.0,
                "{}: below the floor at t = {}",
                case.fmu,
                row[t]
            );
            worst = worst.max((row[h] - ball_height(1.0, 9.81, 0.7, 0.1, row[t])).abs());
        }
        let v = run.column("v");
        let bounces = run
            .rows
            .windows(2)
            .filter(|w| w[0][v] < 0.0 && w[1][v] > 0.0);
        assert!(bounces.count() >= 5, "{}: the ball bounces", case.fmu);
        assert!(worst < 1e-9, "{}: {worst:e} m from the parabolas", case.fmu);
    }
}

#[test]
fn fmpys_solver_bounces_the_model_exchange_ball_on_the_same_parabolas() {
    let (py, dir) = (python(), Scratch::new("fmu-ball-me"));
    let (path, out) = (fmu("me-only-fmi2"), dir.path("me.csv"));
    let args = [
        "simulate",
        path.to_str().unwrap(),
        "--model-exchange",
        "--tolerance",
        "1e-8",
        "--step",
        "0.01",
        "--stop",
        "3",
        "--out",
        out.to_str().unwrap(),
    ];
    fmpy_check(&py, &args);
    let run = Table::read(&out);
    let (t, h) = (run.column("time"), run.column("h"));
    let off = |row: &Vec<f64>| (row[h] - ball_height(1.0, 9.81, 0.7, 0.1, row[t])).abs();
    let worst = run.rows.iter().map(off).fold(0.0, f64::max);
    // CVode at a relative tolerance of 1e-8 measured 1.3e-7 m; the bound leaves a margin for
    // another CVode build, and is far below the ~4 cm of a bounce found one 10 ms output
    // interval late (at ~4 m/s).
    assert!(
        run.rows.len() >= 300 && worst < 1e-5,
        "{} rows, {worst:e} m",
        run.rows.len()
    );
}
