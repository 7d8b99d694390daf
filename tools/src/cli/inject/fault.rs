//! The fault that `encircle inject`'s arguments describe, checked by the one check of a
//! scenario's `[[fault]]` ([`Fault::validate`], docs/ARCHITECTURE.md §5), with messages that name
//! the flag.

use serde_json::{Map, Value};

use encircle_runtime::fault::params_of;
use encircle_runtime::scenario::{Fault, Scenario};

use super::Args;

pub(super) fn fault_of(a: &Args, s: &Scenario) -> Result<Fault, String> {
    check_needed(a, s.swarm.n)?;
    let fault = read(a)?;
    fault
        .validate(s, &flag_of)
        .map_err(|(flag, message)| said(&flag, &message))?;
    Ok(fault)
}

/// The flag of a `[[fault]]` key.
fn flag_of(key: &str) -> String {
    match key {
        "duration" => "--for".into(),
        "kind" => "KIND".into(),
        "at" => "the start (now)".into(),
        k => format!("--{}", k.replace('_', "-")),
    }
}

/// A check's message, after the flag it is about: `--uav 4 names a UAV …`.
fn said(flag: &str, message: &str) -> String {
    match message.strip_prefix("= ") {
        Some(rest) => format!("{flag} {rest}"),
        None if message.starts_with('+') => format!("{flag} {message}"),
        None => format!("{flag}: {message}"),
    }
}

/// The parameter flags given, by their `[[fault]]` keys, as values of the scenario's format.
fn params(a: &Args) -> Vec<(&'static str, Value)> {
    let name = |v: Option<Value>| v.unwrap_or(Value::Null);
    let given = [
        ("probability", a.probability.map(Value::from)),
        ("delay", a.delay.map(Value::from)),
        ("jitter", a.jitter.map(Value::from)),
        ("sigma", a.sigma.map(Value::from)),
        ("sigma_v", a.sigma_v.map(Value::from)),
        ("bias", a.bias.map(|b| Value::from(b.to_vec()))),
        ("value", a.value.map(|v| name(serde_json::to_value(v).ok()))),
        ("force", a.force.map(|f| Value::from(f.to_vec()))),
        (
            "profile",
            a.profile.map(|p| name(serde_json::to_value(p).ok())),
        ),
    ];
    given
        .into_iter()
        .filter_map(|(k, v)| Some((k, v?)))
        .collect()
}

/// The fault, read from the flags as a `[[fault]]` table is read: starting now (a receiver
/// re-bases `at`), with only the parameters its kind takes.
fn read(a: &Args) -> Result<Fault, String> {
    let (kind, takes) = (a.kind.name(), params_of(a.kind));
    let numbers = [
        ("duration", a.duration),
        ("probability", a.probability),
        ("delay", a.delay),
        ("jitter", a.jitter),
        ("sigma", a.sigma),
        ("sigma_v", a.sigma_v),
    ];
    if let Some((key, Some(v))) = numbers
        .iter()
        .find(|(_, v)| v.is_some_and(|v| !v.is_finite()))
    {
        return Err(format!(
            "{} {v} is out of range: allowed a finite number",
            flag_of(key)
        ));
    }
    let mut table = Map::new();
    table.insert("at".into(), 0.0.into());
    table.insert("kind".into(), kind.into());
    table.insert("seed".into(), a.seed.into());
    if let Some(d) = a.duration {
        table.insert("duration".into(), d.into());
    }
    if let Some(u) = a.uav {
        table.insert("uav".into(), u.into());
    }
    for (key, v) in params(a) {
        if !takes.contains(&key) {
            let takes: Vec<String> = takes.iter().map(|k| flag_of(k)).collect();
            return Err(format!(
                "{} is not a parameter of {kind}: it takes {}",
                flag_of(key),
                if takes.is_empty() {
                    "none".into()
                } else {
                    takes.join(", ")
                }
            ));
        }
        table.insert(key.into(), v);
    }
    serde_json::from_value(Value::Object(table)).map_err(|e| e.to_string())
}

/// Every flag that the kind needs is given.
fn check_needed(a: &Args, n: usize) -> Result<(), String> {
    use encircle_runtime::scenario::FaultKind as K;
    let name = a.kind.name();
    let needed = |flag: &str, v: Option<f64>, allowed: &str| match v {
        None => Err(format!("{name} needs --{flag}: allowed {allowed}")),
        Some(_) => Ok(()),
    };
    if a.kind.needs_one_uav() && a.uav.is_none() {
        return Err(format!("{name} needs --uav I: allowed 0..{n}"));
    }
    if a.kind.needs_duration() {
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
    use encircle_runtime::scenario::Mode;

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
        // A flag the kind does not take; a kind a run cannot take, in the scenario's words.
        let e = check("sensor_noise --for 1 --sigma 0.1 --probability 0.5").unwrap_err();
        assert!(
            e.contains("--probability") && e.contains("--sigma-v"),
            "{e}"
        );
        let e = check("link_cut --for 1").unwrap_err();
        assert!(e.starts_with("KIND \"link_cut\" needs a link"), "{e}");
        let e = check("agent_crash --uav 4").unwrap_err();
        assert!(
            e.starts_with("--uav 4 names a UAV that does not exist"),
            "{e}"
        );
        let g = check("wind_gust --uav 2 --for 3 --force -2,1.5 --profile one_minus_cos").unwrap();
        assert_eq!(g.command().params[..3], [-2.0, 1.5, 1.0]);
        assert_eq!(
            check("plant_crash").unwrap().command().uav,
            encircle_runtime::msg::PLANT
        );
    }
}
