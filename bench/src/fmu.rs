//! `encircle-bench fmu`: what the FMU plant costs per tick, at N = 3, 100 and 1000. The same
//! rules ([`encircle_plant::plant::Vehicles`]) fly the same Qball-X4s two ways, alternated in
//! one benchmark run: the built-in model, and one FMU co-simulation instance per UAV
//! ([`FmuVehicles`]: set inputs, doStep, get outputs, per UAV per tick). Per tick: every UAV's
//! setpoint taken, the step, and the N state entries written; no IPC (the transport's cost is
//! the same for both). In a realtime run the FMU's step is inside the plant's tick, between
//! the wake-up and the publish, so the plant's lateness figures already count it.

use std::path::PathBuf;
use std::process::ExitCode;

use encircle_fmu::FmuVehicles;

use crate::encircle::median;
use crate::ffi::per_tick;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shipped scenarios, one per swarm size (Qball-X4s; their initial positions and separation
    /// settings).
    #[arg(long, value_delimiter = ',', default_values_t = ["paper-lmpc.toml".to_string(), "scale-100.toml".into(), "scale-1000.toml".into()])]
    scenarios: Vec<String>,
    /// The Qball-X4 FMU (default: fmus/build/qball-fmi2.fmu of the source tree; `make -C fmus`
    /// builds it).
    #[arg(long)]
    fmu: Option<PathBuf>,
    /// Rounds per size (each: both models, alternated); medians over them.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Vehicle-ticks per round (ticks = this / N, at least 100).
    #[arg(long, default_value_t = 300_000)]
    work: u64,
}

pub fn main(args: Args) -> ExitCode {
    let fmu = args.fmu.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fmus/build/qball-fmi2.fmu")
    });
    if !fmu.is_file() {
        eprintln!(
            "error: {} is missing: build the FMUs with `make -C fmus`, or give --fmu",
            fmu.display()
        );
        return ExitCode::from(2);
    }
    println!(
        "the FMU plant, ns per tick (rules + model + N entries; no IPC), {} rounds, {}",
        args.rounds,
        fmu.display()
    );
    println!(
        "{:>6} {:>7} {:>14} {:>14} {:>12} {:>10}",
        "N", "ticks", "built-in", "FMU", "FMU / UAV", "ratio"
    );
    let set = format!("plant.fmu={}", fmu.display());
    for name in &args.scenarios {
        let Some(path) = encircle_tools::shipped_scenario(name) else {
            eprintln!("error: {name} is not a shipped scenario (scenarios/)");
            return ExitCode::from(2);
        };
        let scenario = match encircle_tools::load_scenario(Some(&path), &[set.clone()]) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: {name}: {e}");
                return ExitCode::from(2);
            }
        };
        let n = scenario.swarm.n;
        let ticks = (args.work / n as u64).max(100);
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for _ in 0..args.rounds {
            ours.push(per_tick(
                &scenario,
                encircle_plant::Builtin::new(&scenario),
                ticks,
            ));
            let model = match FmuVehicles::new(&scenario) {
                Ok(m) => m,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            theirs.push(per_tick(&scenario, model, ticks));
        }
        let (a, b) = (median(&mut ours), median(&mut theirs));
        println!(
            "{n:>6} {ticks:>7} {a:>14.0} {b:>14.0} {:>12.1} {:>10.2}",
            b / n as f64,
            b / a
        );
    }
    ExitCode::SUCCESS
}
