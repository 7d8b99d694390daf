//! `encircle plant`: simulates the vehicles and publishes their states.

use std::process::ExitCode;

use encircle_plant::{
    plant::{PlantEnd, PlantError},
    PlantOptions,
};
use encircle_runtime::service::TransportError;

use encircle_tools::join::RunArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// State subscribers (agents and recorder) to wait for before tick 0 (default: N).
    #[arg(long)]
    pub expect_subscribers: Option<usize>,
    /// Write the plant's own report (ticks, failsafe entries, response times) as JSON.
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
    /// Realtime: restart a crashed plant. It continues the run's tick clock and does not wait
    /// for subscribers; the vehicles start again from the scenario's initial state.
    #[arg(long)]
    pub resume: bool,
}

pub fn main(args: Args) -> ExitCode {
    let (scenario, domain) = match args.run.open() {
        Ok(v) => v,
        Err(code) => return code,
    };
    let opts = PlantOptions {
        expect_subscribers: args.expect_subscribers.unwrap_or(scenario.swarm.n),
        resume: args.resume,
    };
    let result = match &scenario.plant.fmu {
        None => encircle_plant::run(&scenario, &domain, &opts),
        // The vehicles are the FMU's: opened, checked and instantiated before any port exists.
        Some(_) => match encircle_fmu::FmuVehicles::new(&scenario) {
            Ok(model) => encircle_plant::run_with(&scenario, &domain, &opts, model),
            Err(e) => {
                eprintln!("error: plant: {e}");
                return ExitCode::from(2);
            }
        },
    };
    match result {
        Ok(r) => {
            if let Some(path) = &args.report {
                let json = serde_json::json!({
                    "ticks": r.ticks,
                    "completed": r.end == PlantEnd::Completed,
                    "failsafe_entries": r.failsafe_entries,
                    "rejected_setpoints": r.rejected_setpoints,
                    "dropped_setpoints": r.dropped_setpoints,
                    "delayed_setpoints": r.delayed_setpoints,
                    "removals": r.removals,
                    "rejoins": r.rejoins,
                    "landings": r.landings,
                    "first_tick": r.first_tick,
                    "lockstep_timeouts": r.lockstep_timeouts,
                    "overruns": r.overruns,
                    "response": r.response,
                });
                if let Err(e) = std::fs::write(path, json.to_string()) {
                    eprintln!("error: plant: {}: {e}", path.display());
                }
            }
            tracing::info!(
                ticks = r.ticks,
                failsafe_entries = r.failsafe_entries,
                rejected_setpoints = r.rejected_setpoints,
                lockstep_timeouts = r.lockstep_timeouts,
                overruns = r.overruns,
                "plant done"
            );
            if r.end == PlantEnd::Completed {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(130)
            }
        }
        Err(e) => {
            eprintln!("error: plant: {e}");
            // Another live plant of the run (a bench's, say) is bad input: nothing was started.
            match e {
                PlantError::Transport(TransportError::Taken { .. }) => ExitCode::from(2),
                _ => ExitCode::FAILURE,
            }
        }
    }
}
