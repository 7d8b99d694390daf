//! `encircle-bench hil`: a bench's plant against ours. Realtime runs of the paper case with our
//! plant and with a bench's plant under `encircle run --external-plant` (the reference Python
//! plant `examples/python/plant.py`, or with `--plant-exe` a program run as `PROGRAM RUN_ID`,
//! such as the C example `examples/c/plant` over libencircle) alternate in one benchmark run, and are compared by what the
//! deadline monitor measured: the plant's tick lateness (wake − ideal) and the agents' response
//! times (state publish → setpoint publish), p50 and p99, medians over the rounds.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use encircle_runtime::paths::RunDir;

use crate::encircle::{binary_and_scratch, median};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Realtime seconds per run.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Pairs of runs (ours, the bench's).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// The Python with the `encircle` package and iceoryx2 installed (default: $ENCIRCLE_PYTHON,
    /// else python3).
    #[arg(long)]
    python: Option<PathBuf>,
    /// The bench's plant script.
    #[arg(long, default_value = "examples/python/plant.py")]
    plant: PathBuf,
    /// Instead of the Python plant: a plant program, run as `PROGRAM RUN_ID` (the C example:
    /// `make -C ffi examples`, then `--plant-exe examples/c/plant`).
    #[arg(long, value_name = "PROGRAM")]
    plant_exe: Option<PathBuf>,
}

/// The bench's plant of a run.
#[derive(Debug, Clone, Copy)]
enum Bench<'a> {
    /// `PYTHON SCRIPT --run-id ID`.
    Python(&'a Path, &'a Path),
    /// `PROGRAM ID`.
    Program(&'a Path),
}

impl Bench<'_> {
    fn name(&self) -> &'static str {
        match self {
            Bench::Python(..) => "python",
            Bench::Program(_) => "bench",
        }
    }
}

/// What one run measured, µs: plant lateness, inner-loop and MPC response, each (p50, p99).
#[derive(Debug, Clone, Copy)]
struct Figures {
    lateness: (f64, f64),
    inner: (f64, f64),
    mpc: (f64, f64),
}

pub fn main(args: Args) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("hil") {
        Ok(v) => v,
        Err(code) => return code,
    };
    let python = (args.python.clone())
        .or_else(|| std::env::var_os("ENCIRCLE_PYTHON").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("python3"));
    let bench = match &args.plant_exe {
        Some(p) => Bench::Program(p),
        None => Bench::Python(&python, &args.plant),
    };
    let what = match bench {
        Bench::Python(py, script) => format!("{} {}", py.display(), script.display()),
        Bench::Program(p) => p.display().to_string(),
    };
    println!(
        "HIL plant: paper case, realtime, {} s per run, {} rounds; ours against {what}",
        args.seconds, args.rounds,
    );
    println!(
        "{:<8} {:>5} {:>11} {:>11} {:>11} {:>11} {:>11} {:>11}",
        "plant", "round", "late p50", "late p99", "inner p50", "inner p99", "mpc p50", "mpc p99"
    );
    let mut all: [Vec<Figures>; 2] = [Vec::new(), Vec::new()];
    for round in 0..args.rounds {
        for (k, external) in [false, true].into_iter().enumerate() {
            let run = Run {
                exe: &exe,
                dir: &dir,
                seconds: args.seconds,
                round,
            };
            let name = if external { bench.name() } else { "ours" };
            match run.once(external.then_some(bench)) {
                Ok(f) => {
                    print_row(name, round, &f);
                    all[k].push(f);
                }
                Err(e) => {
                    eprintln!("error: round {round} ({name}): {e}");
                    let _ = std::fs::remove_dir_all(&dir);
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    print_medians(&all, bench.name());
    ExitCode::SUCCESS
}

fn print_row(name: &str, round: usize, f: &Figures) {
    println!(
        "{name:<8} {round:>5} {:>11.1} {:>11.1} {:>11.1} {:>11.1} {:>11.1} {:>11.1}",
        f.lateness.0, f.lateness.1, f.inner.0, f.inner.1, f.mpc.0, f.mpc.1
    );
}

/// Medians of each figure for both plants, and the ratio the bench's / ours.
fn print_medians(all: &[Vec<Figures>; 2], name: &str) {
    type Pick = fn(&Figures) -> f64;
    let figures: [(&str, Pick); 6] = [
        ("plant lateness p50", |f| f.lateness.0),
        ("plant lateness p99", |f| f.lateness.1),
        ("inner response p50", |f| f.inner.0),
        ("inner response p99", |f| f.inner.1),
        ("MPC response p50", |f| f.mpc.0),
        ("MPC response p99", |f| f.mpc.1),
    ];
    println!("medians over the rounds (µs):");
    for (figure, pick) in figures {
        let mut ours: Vec<f64> = all[0].iter().map(pick).collect();
        let mut theirs: Vec<f64> = all[1].iter().map(pick).collect();
        let (a, b) = (median(&mut ours), median(&mut theirs));
        println!(
            "  {figure:<20} ours {a:>9.1}  {name} {b:>9.1}  ratio {name} / ours {:.2}",
            b / a
        );
    }
}

/// One realtime run of the paper case.
struct Run<'a> {
    exe: &'a Path,
    dir: &'a Path,
    seconds: f64,
    round: usize,
}

impl Run<'_> {
    /// Runs it with our plant, or with the bench's (`python`, `script`), and reads the
    /// monitor's figures from the summary it prints.
    fn once(&self, bench: Option<Bench<'_>>) -> Result<Figures, String> {
        let tag = if bench.is_some() { "py" } else { "rs" };
        let id = format!("bench-hil-{}-{}-{tag}", std::process::id(), self.round);
        let mut cmd = Command::new(self.exe);
        cmd.args([
            "run",
            "--mode",
            "realtime",
            "--json",
            "--quiet",
            "--duration",
        ])
        .arg(self.seconds.to_string())
        .args(["--run-id", &id, "--record"])
        .arg(self.dir.join(format!("{id}.mcap")));
        if bench.is_some() {
            cmd.arg("--external-plant");
        }
        let launcher = (cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .env("RUST_LOG", "warn"))
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", self.exe.display()))?;
        let plant = match bench {
            Some(b) => Some(start_bench_plant(b, &id)?),
            None => None,
        };
        let out = launcher.wait_with_output().map_err(|e| e.to_string())?;
        if let Some(mut p) = plant {
            let _ = p.wait();
        }
        if !out.status.success() {
            let e = crate::encircle::child_error("encircle run failed", out.status, &out.stderr);
            return Err(e);
        }
        let summary: serde_json::Value =
            crate::encircle::child_json("encircle run", out.status, &out.stdout, &out.stderr)?;
        Ok(figures(&summary))
    }
}

/// Starts the bench's plant once the launcher has written what it waits for.
fn start_bench_plant(bench: Bench<'_>, id: &str) -> Result<Child, String> {
    let expect = RunDir::new(id).expected_subscribers();
    let until = Instant::now() + Duration::from_secs(30);
    while !expect.exists() {
        if Instant::now() > until {
            return Err(format!("{} never appeared", expect.display()));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut cmd = match bench {
        Bench::Python(python, script) => {
            let mut c = Command::new(python);
            c.arg(script).args(["--run-id", id]);
            c
        }
        Bench::Program(p) => {
            let mut c = Command::new(p);
            c.arg(id);
            c
        }
    };
    (cmd.stdout(Stdio::null()).stderr(Stdio::null()))
        .spawn()
        .map_err(|e| format!("cannot start the bench's plant {cmd:?}: {e}"))
}

fn figures(summary: &serde_json::Value) -> Figures {
    let pair = |v: &serde_json::Value| {
        let us = |k: &str| v[k].as_f64().unwrap_or(f64::NAN) / 1e3;
        (us("p50_ns"), us("p99_ns"))
    };
    Figures {
        lateness: pair(&summary["timing"]["plant"]["lateness"]),
        inner: pair(&summary["response_time_inner"]),
        mpc: pair(&summary["response_time_mpc"]),
    }
}
