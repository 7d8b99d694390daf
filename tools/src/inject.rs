//! `encircle inject --domain RUN-ID KIND [--uav I] [--for SECONDS] [params]`: one fault, live,
//! into a running swarm (DESIGN §5).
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

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use encircle_runtime::msg::fault_source;
use encircle_runtime::scenario::{Fault, FaultKind, Mode, Scenario, UavSelect, MAX_FAULT_DELAY};
use encircle_runtime::service::{termination_requested, Domain};

use crate::common::{bad_input, load_scenario, RunArgs};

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
    let id = &args.run.domain;
    if let Err(e) = Domain::new(id, 1, false) {
        return bad_input(e);
    }
    let left = PathBuf::from(Domain::root_for(id)).join("scenario.toml");
    if !left.parent().is_some_and(|d| d.is_dir()) {
        eprintln!(
            "error: no run {id} on this host (no {})",
            Domain::root_for(id)
        );
        return ExitCode::FAILURE;
    }
    let path = args.run.scenario.clone().or(left.exists().then_some(left));
    let scenario = match load_scenario(path.as_ref(), &args.run.set) {
        Ok(s) => s,
        Err(e) => return bad_input(e),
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

/// What a signal to the agent process `node` of UAV `uav` stops: its agent, or the agent host
/// that holds it with its whole range (`agents-<a>-<b>`).
fn agent_what(uav: usize, node: &str) -> String {
    match node.strip_prefix("agents-").and_then(|r| r.split_once('-')) {
        Some((a, b)) => {
            format!("agent host of UAVs {a}..{b} (UAV {uav} and every other UAV it controls)")
        }
        None => format!("agent for UAV {uav}"),
    }
}

/// How long the injector keeps its publisher after sending (see [`inject`]).
const LINGER: Duration = Duration::from_millis(500);

fn inject(args: &Args, scenario: &Scenario, fault: &Fault) -> Result<(), String> {
    let id = &args.run.domain;
    let domain = args.run.domain(scenario).map_err(|e| e.to_string())?;
    let node = domain.node("inject").map_err(|e| e.to_string())?;
    let uav = args.uav.unwrap_or(0);
    let pid = match fault.kind {
        FaultKind::AgentCrash | FaultKind::AgentStall => {
            match domain.agent_node(uav).map_err(|e| e.to_string())? {
                Some((pid, name)) => Some((pid, agent_what(uav, &name))),
                None => return Err(format!("no live agent for UAV {uav} in run {id}")),
            }
        }
        FaultKind::PlantCrash => match domain.node_pid("plant").map_err(|e| e.to_string())? {
            Some(pid) => Some((pid, "plant".to_string())),
            None => return Err(format!("no live plant in run {id}")),
        },
        _ => None,
    };
    let tx = domain.fault_tx(&node).map_err(|e| e.to_string())?;
    if tx.readers() == 0 {
        return Err(format!("no process of run {id} reads faults: nothing sent"));
    }
    let mut cmd = fault.command();
    (cmd.source, cmd.at_ns) = (fault_source::INJECT, 0);
    tx.send(&cmd).map_err(|e| e.to_string())?;
    let name = encircle_runtime::msg::fault_kind::name(cmd.kind);
    // iceoryx2 drops the samples of a publisher that is gone before a reader connected to it,
    // and readers connect when they next poll (every plant tick): keep the publisher a while.
    let root = PathBuf::from(Domain::root_for(id));
    let linger = || {
        let start = Instant::now();
        while start.elapsed() < LINGER {
            if !root.is_dir() {
                // The run ended and its launcher removed the domain's files, ours too: nothing
                // is left to clean up, and trying to would only log warnings.
                std::mem::forget(tx);
                std::mem::forget(node);
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    let Some((pid, what)) = pid else {
        println!("injected {name} into run {id}: {}", describe(args, fault));
        linger();
        return Ok(());
    };
    let signal = |sig: i32| {
        // SAFETY: plain kill(2); the pid is a live node of this run.
        if unsafe { libc::kill(pid as i32, sig) } != 0 {
            let e = std::io::Error::last_os_error();
            return Err(format!("cannot signal the {what} (pid {pid}): {e}"));
        }
        Ok(())
    };
    if fault.kind != FaultKind::AgentStall {
        signal(libc::SIGKILL)?;
        println!("injected {name} into run {id}: SIGKILL to the {what} (pid {pid})");
        linger();
        return Ok(());
    }
    signal(libc::SIGSTOP)?;
    println!(
        "injected {name} into run {id}: SIGSTOP to the {what} (pid {pid}), SIGCONT in {} s",
        fault.duration
    );
    let (start, stall) = (Instant::now(), Duration::from_secs_f64(fault.duration));
    while start.elapsed() < stall {
        // (Reading the flag clears it.)
        if termination_requested() {
            let t = start.elapsed().as_secs_f64();
            eprintln!("interrupted: SIGCONT to the {what} (pid {pid}) after {t:.3} s");
            break;
        }
        std::thread::sleep(Duration::from_millis(10).min(stall.saturating_sub(start.elapsed())));
    }
    signal(libc::SIGCONT)?;
    linger();
    Ok(())
}

/// The fault the arguments describe, checked like a scenario's `[[fault]]` (DESIGN §5), with
/// messages that name the flag and the allowed range.
fn fault_of(a: &Args, s: &Scenario) -> Result<Fault, String> {
    use FaultKind as K;
    let (kind, n) = (a.kind, s.swarm.n);
    let name = encircle_runtime::msg::fault_kind::name(kind.code());
    if let Some(u) = a.uav.filter(|u| *u >= n) {
        return Err(format!(
            "--uav {u} names a UAV that does not exist: allowed 0..{n} (the run has N = {n})"
        ));
    }
    if matches!(kind, K::AgentCrash | K::AgentStall) && a.uav.is_none() {
        return Err(format!("{name} needs --uav I: allowed 0..{n}"));
    }
    if kind == K::LinkCut && !s.deploy.is_split() {
        return Err("link_cut needs a run over a link: its deploy.far_agents is empty".into());
    }
    if kind == K::PlantCrash && s.timing.mode != Mode::Realtime {
        return Err(
            "plant_crash needs a realtime run: a lockstep plant has no clock to resume on".into(),
        );
    }
    let in_range = |flag: &str, v: Option<f64>, ok: fn(f64) -> bool, allowed: &str| match v {
        Some(v) if !ok(v) => Err(format!("--{flag} {v} is out of range: allowed {allowed}")),
        _ => Ok(v.unwrap_or(0.0)),
    };
    let needed = |flag: &str, v: Option<f64>, allowed: &str| match v {
        None => Err(format!("{name} needs --{flag}: allowed {allowed}")),
        Some(_) => Ok(()),
    };
    let non_negative = |v: f64| v.is_finite() && v >= 0.0;
    let duration = in_range("for", a.duration, |v| v.is_finite() && v > 0.0, "> 0 s")?;
    let probability = in_range(
        "probability",
        a.probability,
        |v| (0.0..=1.0).contains(&v),
        "0..=1",
    )?;
    let delay = in_range("delay", a.delay, non_negative, "≥ 0 s")?;
    let jitter = in_range("jitter", a.jitter, non_negative, "≥ 0 s")?;
    if delay + jitter > MAX_FAULT_DELAY {
        return Err(format!(
            "--delay + --jitter = {} s is out of range: allowed ≤ {MAX_FAULT_DELAY} s",
            delay + jitter
        ));
    }
    let sigma = in_range("sigma", a.sigma, non_negative, "≥ 0 m")?;
    let sigma_v = in_range("sigma-v", a.sigma_v, non_negative, "≥ 0 m/s")?;
    if !matches!(kind, K::AgentCrash | K::PlantCrash) {
        needed("for SECONDS", a.duration, "> 0 s")?;
    }
    match kind {
        K::SetpointDrop | K::StateDrop => needed("probability", a.probability, "0..=1")?,
        K::SetpointDelay | K::StateDelay => {
            needed("delay", a.delay, "≥ 0 s, with --jitter ≤ 0.25 s")?
        }
        K::SensorNoise => needed("sigma or --sigma-v", a.sigma.or(a.sigma_v), "≥ 0")?,
        K::SensorBias => needed("bias X,Y", a.bias.map(|b| b[0]), "finite metres")?,
        K::WindGust => needed("force FX,FY", a.force.map(|f| f[0]), "finite newtons")?,
        _ => {}
    }
    Ok(Fault {
        at: 0.0,
        duration,
        uav: a.uav.map_or(
            UavSelect::All(encircle_runtime::scenario::AllUavs::All),
            UavSelect::One,
        ),
        kind,
        probability,
        delay,
        jitter,
        sigma,
        sigma_v,
        bias: a.bias.unwrap_or_default(),
        value: a.value.unwrap_or_default(),
        force: a.force.unwrap_or_default(),
        profile: a.profile.unwrap_or_default(),
        seed: a.seed,
    })
}

/// What a data fault does, for the one line the injector prints.
fn describe(a: &Args, f: &Fault) -> String {
    use FaultKind as K;
    let params = match f.kind {
        K::SetpointDrop | K::StateDrop => format!("probability {}", f.probability),
        K::SetpointDelay | K::StateDelay => format!("delay {} s + jitter {} s", f.delay, f.jitter),
        K::SensorNoise => format!("σ {} m, σv {} m/s", f.sigma, f.sigma_v),
        K::SensorBias => format!("bias ({}, {}) m", f.bias[0], f.bias[1]),
        K::Garbage => format!("value {}", name_of(f.value)),
        K::WindGust => format!(
            "force ({}, {}) N, profile {}",
            f.force[0],
            f.force[1],
            name_of(f.profile)
        ),
        _ => String::new(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn check(argv: &str) -> Result<Fault, String> {
        let argv = format!("inject --domain t {argv}");
        let cli = Cli::try_parse_from(argv.split_whitespace()).map_err(|e| e.to_string())?;
        let mut s = Scenario::default();
        (s.swarm.n, s.timing.mode) = (4, Mode::Realtime);
        fault_of(&cli.args, &s)
    }

    #[test]
    fn validates_like_the_scenario() {
        let f = check("setpoint_drop --uav 1 --for 10 --probability 0.2").unwrap();
        let c = f.command();
        assert_eq!(
            (c.uav, c.duration_ns, c.params[0]),
            (1, 10_000_000_000, 0.2)
        );
        assert!(check("agent_crash --uav 4")
            .unwrap_err()
            .contains("--uav 4"));
        assert!(check("agent_stall").unwrap_err().contains("needs --uav"));
        assert!(check("agent_stall --uav 0").unwrap_err().contains("--for"));
        assert!(check("state_drop --for 1 --probability 1.5")
            .unwrap_err()
            .contains("0..=1"));
        assert!(check("state_delay --for 1 --delay 0.2 --jitter 0.1")
            .unwrap_err()
            .contains("≤ 0.25"));
        assert!(check("wind_gust --for 1").unwrap_err().contains("--force"));
        assert!(check("sensor_noise --for 0 --sigma 1")
            .unwrap_err()
            .contains("--for 0"));
        assert!(check("no_such_kind").unwrap_err().contains("agent_crash"));
        let g = check("wind_gust --uav 2 --for 3 --force -2,1.5 --profile one_minus_cos").unwrap();
        assert_eq!(g.command().params[..3], [-2.0, 1.5, 1.0]);
        assert_eq!(
            check("plant_crash").unwrap().command().uav,
            encircle_runtime::msg::PLANT
        );
    }
}
