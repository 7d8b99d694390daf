//! The fault that `encircle inject`'s arguments describe, checked like a scenario's `[[fault]]`
//! (docs/ARCHITECTURE.md §5), with messages that name the flag and the allowed range.

use encircle_runtime::scenario::MAX_FAULT_DELAY;
use encircle_runtime::scenario::{AllUavs, Fault, FaultKind, Mode, Scenario, UavSelect};

use super::Args;

use FaultKind as K;

/// The numeric parameters, each checked against its range (0 where not given).
struct Numbers {
    duration: f64,
    probability: f64,
    delay: f64,
    jitter: f64,
    sigma: f64,
    sigma_v: f64,
}

pub(super) fn fault_of(a: &Args, s: &Scenario) -> Result<Fault, String> {
    let name = a.kind.name();
    check_target(a, s, name)?;
    let v = numbers(a)?;
    check_needed(a, name)?;
    Ok(Fault {
        at: 0.0,
        duration: v.duration,
        uav: a.uav.map_or(UavSelect::All(AllUavs::All), UavSelect::One),
        kind: a.kind,
        probability: v.probability,
        delay: v.delay,
        jitter: v.jitter,
        sigma: v.sigma,
        sigma_v: v.sigma_v,
        bias: a.bias.unwrap_or_default(),
        value: a.value.unwrap_or_default(),
        force: a.force.unwrap_or_default(),
        profile: a.profile.unwrap_or_default(),
        seed: a.seed,
    })
}

/// The UAV exists, and the run can take this kind of fault.
fn check_target(a: &Args, s: &Scenario, name: &str) -> Result<(), String> {
    let (kind, n) = (a.kind, s.swarm.n);
    if let Some(u) = a.uav.filter(|u| *u >= n) {
        return Err(format!(
            "--uav {u} names a UAV that does not exist: allowed 0..{n} (the run has N = {n})"
        ));
    }
    if matches!(kind, K::AgentCrash | K::AgentStall | K::HostCrash) && a.uav.is_none() {
        return Err(format!("{name} needs --uav I: allowed 0..{n}"));
    }
    if let (K::LinkCut | K::HostCrash, Some(u)) = (kind, a.uav) {
        if s.deploy.is_split() && !s.deploy.is_far(u) {
            return Err(format!(
                "--uav {u}: its agent runs on the plant's host; {name} of one host names a UAV \
                 of another host"
            ));
        }
    }
    if matches!(kind, K::LinkCut | K::HostCrash) && !s.deploy.is_split() {
        return Err(format!(
            "{} needs a run over hosts: its [deploy] lists none",
            kind.name()
        ));
    }
    if kind == K::PlantCrash && s.timing.mode != Mode::Realtime {
        return Err(
            "plant_crash needs a realtime run: a lockstep plant has no clock to resume on".into(),
        );
    }
    Ok(())
}

fn numbers(a: &Args) -> Result<Numbers, String> {
    let in_range = |flag: &str, v: Option<f64>, ok: fn(f64) -> bool, allowed: &str| match v {
        Some(v) if !ok(v) => Err(format!("--{flag} {v} is out of range: allowed {allowed}")),
        _ => Ok(v.unwrap_or(0.0)),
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
    Ok(Numbers {
        duration,
        probability,
        delay,
        jitter,
        sigma: in_range("sigma", a.sigma, non_negative, "≥ 0 m")?,
        sigma_v: in_range("sigma-v", a.sigma_v, non_negative, "≥ 0 m/s")?,
    })
}

/// Every flag that the kind needs is given.
fn check_needed(a: &Args, name: &str) -> Result<(), String> {
    let needed = |flag: &str, v: Option<f64>, allowed: &str| match v {
        None => Err(format!("{name} needs --{flag}: allowed {allowed}")),
        Some(_) => Ok(()),
    };
    if !matches!(a.kind, K::AgentCrash | K::PlantCrash | K::HostCrash) {
        needed("for SECONDS", a.duration, "> 0 s")?;
    }
    match a.kind {
        K::SetpointDrop | K::StateDrop => needed("probability", a.probability, "0..=1"),
        K::SetpointDelay | K::StateDelay => {
            needed("delay", a.delay, "≥ 0 s, with --jitter ≤ 0.25 s")
        }
        K::SensorNoise => needed("sigma or --sigma-v", a.sigma.or(a.sigma_v), "≥ 0"),
        K::SensorBias => needed("bias X,Y", a.bias.map(|b| b[0]), "finite metres"),
        K::WindGust => needed("force FX,FY", a.force.map(|f| f[0]), "finite newtons"),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::inject::Args;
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
