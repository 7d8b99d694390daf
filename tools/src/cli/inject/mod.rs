//! `encircle inject --domain RUN-ID KIND [--uav I] [--for SECONDS] [params]`: one fault, live,
//! into a running swarm (docs/ARCHITECTURE.md §5).
//!
//! Every injection is published on the run's `fault` service (source `INJECT`, starting "now"):
//! the plant and the agents apply the data faults, the monitor records it, and the launcher counts
//! an injected crash as planned. The process faults also send real signals, after publishing:
//! `agent_crash` SIGKILLs the agent of `--uav`, `agent_stall` SIGSTOPs it for `--for` s and then
//! SIGCONTs it (at once on Ctrl-C), and `plant_crash` SIGKILLs the plant. Their pids come from
//! iceoryx2's node list of the domain. A UAV controlled by an agent host (`--uavs A..B`) shares
//! its process: the signal stops the whole host, and the injector says so.
//!
//! The run's scenario is the one `encircle run` left in the domain's directory (or `--scenario`),
//! so that `--uav` is checked against N. Exit status: 0 injected, 1 no such run or no live process
//! to signal (nothing sent), 2 bad input (nothing sent).

mod fault;
mod send;

use std::process::ExitCode;

use encircle_runtime::scenario::{Fault, FaultKind, FaultSpec};

use encircle_tools::join::{bad_input, RunArgs};
use fault::fault_of;
use send::inject;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// agent_crash, agent_stall, setpoint_drop, state_drop, setpoint_delay, state_delay,
    /// sensor_noise, sensor_bias, sensor_stuck, garbage, wind_gust or plant_crash.
    #[arg(value_parser = by_name::<FaultKind>)]
    pub kind: FaultKind,
    /// The UAV (default: all; agent faults need one).
    #[arg(long)]
    pub uav: Option<usize>,
    /// How long the fault lasts, s (every kind but the crashes needs it).
    #[arg(long = "for", value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Drops: probability of each drop, 0..=1.
    #[arg(long)]
    pub probability: Option<f64>,
    /// Delays: fixed delay, s.
    #[arg(long)]
    pub delay: Option<f64>,
    /// Delays: extra uniform delay in [0, jitter], s.
    #[arg(long)]
    pub jitter: Option<f64>,
    /// Noise: σ of the position, m.
    #[arg(long)]
    pub sigma: Option<f64>,
    /// Noise: σ of the velocity, m/s.
    #[arg(long)]
    pub sigma_v: Option<f64>,
    /// Bias of the position, m.
    #[arg(long, value_name = "X,Y", value_parser = pair, allow_hyphen_values = true)]
    pub bias: Option<[f64; 2]>,
    /// Garbage: nan, inf or out_of_range (default nan).
    #[arg(long, value_parser = by_name::<encircle_runtime::scenario::GarbageValue>)]
    pub value: Option<encircle_runtime::scenario::GarbageValue>,
    /// Gust: force, N.
    #[arg(long, value_name = "FX,FY", value_parser = pair, allow_hyphen_values = true)]
    pub force: Option<[f64; 2]>,
    /// Gust: step or one_minus_cos (default step).
    #[arg(long, value_parser = by_name::<encircle_runtime::scenario::GustProfile>)]
    pub profile: Option<encircle_runtime::scenario::GustProfile>,
    /// Seed of the fault's random draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn main(args: Args) -> ExitCode {
    let scenario = match args.run.existing_run("") {
        Ok(s) => s,
        Err(code) => return code,
    };
    let fault = match fault_of(&args, &scenario) {
        Ok(f) => f,
        Err(e) => return bad_input(e),
    };
    match inject(&args, &scenario, &fault) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What a data fault does, for the one line the injector prints.
pub(super) fn describe(a: &Args, f: &Fault) -> String {
    let params = match f.spec {
        FaultSpec::SetpointDrop { probability } | FaultSpec::StateDrop { probability } => {
            format!("probability {probability}")
        }
        FaultSpec::SetpointDelay { delay, jitter } | FaultSpec::StateDelay { delay, jitter } => {
            format!("delay {delay} s + jitter {jitter} s")
        }
        FaultSpec::SensorNoise { sigma, sigma_v } => format!("σ {sigma} m, σv {sigma_v} m/s"),
        FaultSpec::SensorBias { bias: [x, y] } => format!("bias ({x}, {y}) m"),
        FaultSpec::Garbage { value } => format!("value {}", name_of(value)),
        FaultSpec::WindGust {
            force: [fx, fy],
            profile,
        } => format!("force ({fx}, {fy}) N, profile {}", name_of(profile)),
        FaultSpec::AgentCrash
        | FaultSpec::AgentStall
        | FaultSpec::SensorStuck
        | FaultSpec::PlantCrash
        | FaultSpec::LinkCut
        | FaultSpec::HostCrash => String::new(),
    };
    let on = a.uav.map_or("all UAVs".into(), |u| format!("UAV {u}"));
    format!(
        "{on} for {} s, {params}{}seed {}",
        f.duration,
        if params.is_empty() { "" } else { ", " },
        f.seed
    )
}

/// A value by its scenario name (`agent_crash`, `one_minus_cos`, …); the error lists the names.
fn by_name<T: serde::de::DeserializeOwned>(s: &str) -> Result<T, String> {
    serde_json::from_value(serde_json::Value::String(s.into())).map_err(|e| e.to_string())
}

/// The scenario name of a value.
fn name_of(v: impl serde::Serialize) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// `X,Y`: two finite numbers.
fn pair(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e}: expected X,Y"))?;
    match v[..] {
        [x, y] if x.is_finite() && y.is_finite() => Ok([x, y]),
        _ => Err("expected two finite numbers X,Y".into()),
    }
}
