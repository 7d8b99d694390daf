//! `[plant] fmu`, `[plant.fmu_map]` and `[plant.fmu_parameters]`: the vehicles as an FMU's
//! (docs/ARCHITECTURE.md §4.1.2). Each setting's doc, default and check are here; the importer
//! (crate `encircle-fmu`) checks the map against the FMU itself when the run starts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::deploy::Invalid;
use crate::scenario::{check, FaultKind, Scenario, Vehicle};

/// `[plant.fmu_map]`: which of the FMU's variables are what to the plant. Every key left out
/// takes the name of the FMUs shipped in `fmus/` for the scenario's `plant.vehicle` (filled in
/// when the scenario is loaded, so `--print-scenario` shows the map in force).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FmuMap {
    /// The two inputs that take the command the plant holds over the step (`cmd[0]`, `cmd[1]`):
    /// default `["X_d", "Y_d"]` (Qball-X4), `["omega", "accel"]` (unicycle).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
    /// The two inputs that take the external acceleration (a gust's F/m plus the rotor wash,
    /// m/s²) held over the step: default `["a_x", "a_y"]`. `[]`: the FMU takes none, and a
    /// scenario with a `wind_gust` or the wash is refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub acceleration: Option<Vec<String>>,
    /// The outputs x, y (m): default `["x", "y"]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<Vec<String>>,
    /// The outputs vx, vy (m/s): default `["vx", "vy"]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<String>>,
    /// The outputs θ (rad) and V (m/s): default `[]` for a Qball-X4 (heading and speed of its
    /// velocity, as the built-in one measures them), `["theta", "V"]` for a unicycle (required).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heading: Option<Vec<String>>,
    /// The parameters set to each vehicle's initial pose: x, y (m) — and θ, V for a unicycle.
    /// Default `["x0", "y0"]`, `["x0", "y0", "theta0", "V0"]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial: Option<Vec<String>>,
    /// Fields of `[plant.qball]` (or `[plant.unicycle]`'s bounds) set as the FMU's parameters of
    /// the same names, so the FMU flies the scenario's constants: default all six of the
    /// Qball-X4's, or `v_min, v_max, a_max, w_max`. `[]` for an FMU whose constants have other
    /// names (give them in `[plant.fmu_parameters]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constants: Option<Vec<String>>,
}

/// The fields of `[plant.qball]` an FMU may take as parameters.
pub const QBALL_CONSTANTS: [&str; 6] = ["kx", "cx", "bx", "ky", "cy", "by"];
/// The fields of `[plant.unicycle]` an FMU may take as parameters (its bounds; the start is
/// `plant.fmu_map.initial`'s).
pub const UNICYCLE_CONSTANTS: [&str; 4] = ["v_min", "v_max", "a_max", "w_max"];

fn names(v: &[&str]) -> Option<Vec<String>> {
    Some(v.iter().map(|s| s.to_string()).collect())
}

impl FmuMap {
    /// No key set (a scenario without an FMU).
    pub fn is_unset(&self) -> bool {
        *self == Self::default()
    }

    /// Fills every key left out with the shipped FMUs' name for `vehicle`.
    pub fn resolve(&mut self, vehicle: Vehicle) {
        let (cmd, heading, initial, constants): (&[&str], &[&str], &[&str], &[&str]) =
            match vehicle {
                Vehicle::Qball => (&["X_d", "Y_d"], &[], &["x0", "y0"], &QBALL_CONSTANTS),
                Vehicle::Unicycle => (
                    &["omega", "accel"],
                    &["theta", "V"],
                    &["x0", "y0", "theta0", "V0"],
                    &UNICYCLE_CONSTANTS,
                ),
            };
        let fill = |k: &mut Option<Vec<String>>, v: &[&str]| {
            if k.is_none() {
                *k = names(v);
            }
        };
        fill(&mut self.command, cmd);
        fill(&mut self.acceleration, &["a_x", "a_y"]);
        fill(&mut self.position, &["x", "y"]);
        fill(&mut self.velocity, &["vx", "vy"]);
        fill(&mut self.heading, heading);
        fill(&mut self.initial, initial);
        fill(&mut self.constants, constants);
    }

    /// Each key with its value (resolved), in the order of the format.
    pub fn keys(&self) -> [(&'static str, &[String]); 7] {
        fn v(k: &Option<Vec<String>>) -> &[String] {
            k.as_deref().unwrap_or(&[])
        }
        [
            ("command", v(&self.command)),
            ("acceleration", v(&self.acceleration)),
            ("position", v(&self.position)),
            ("velocity", v(&self.velocity)),
            ("heading", v(&self.heading)),
            ("initial", v(&self.initial)),
            ("constants", v(&self.constants)),
        ]
    }

    /// Whether the FMU takes the external acceleration (a gust, the wash).
    pub fn takes_acceleration(&self) -> bool {
        self.acceleration.as_ref().is_some_and(|a| !a.is_empty())
    }
}

/// Makes a relative `plant.fmu` absolute against `base` (the scenario file's folder, or the
/// working directory for a `--set` and the built-in scenario), so that every process of the run
/// opens the same file whatever its working directory.
pub fn resolve_path(fmu: &mut Option<PathBuf>, base: Option<&Path>) {
    if let Some(p) = fmu.as_mut() {
        if p.is_relative() {
            let joined = match base {
                Some(b) => b.join(&*p),
                None => p.clone(),
            };
            *p = std::path::absolute(&joined).unwrap_or(joined);
        }
    }
}

/// The FMU settings against the rest of the scenario: the map's shape for the vehicle kind; no
/// map or parameters without an FMU; no FMU for an external plant; no gust or wash for an FMU
/// that takes no acceleration. (Whether the FMU has these variables is the importer's check.)
pub fn validate(s: &Scenario) -> Result<(), Invalid> {
    let p = &s.plant;
    let Some(_) = &p.fmu else {
        check(p.fmu_map.is_unset(), "plant.fmu_map", || {
            "is set but plant.fmu is not: give the FMU's path in [plant] fmu = \"…\"".into()
        })?;
        return check(p.fmu_parameters.is_empty(), "plant.fmu_parameters", || {
            "is set but plant.fmu is not: give the FMU's path in [plant] fmu = \"…\"".into()
        });
    };
    check(!p.external, "plant.fmu", || {
        "cannot go with plant.external = true: an external plant brings its own vehicles".into()
    })?;
    validate_map(&p.fmu_map, p.vehicle)?;
    let initial = p.fmu_map.initial.as_deref().unwrap_or(&[]);
    for (name, v) in &p.fmu_parameters {
        let key = format!("plant.fmu_parameters.{name}");
        check(v.is_finite(), &key, || {
            format!("= {v} is out of range: allowed a finite number")
        })?;
        check(!initial.contains(name), &key, || {
            format!(
                "sets {name}, which plant.fmu_map.initial sets to each vehicle's initial pose: \
                 give the poses in plant.initial"
            )
        })?;
    }
    if !p.fmu_map.takes_acceleration() {
        check(p.wash.strength == 0.0, "plant.wash.strength", || {
            "> 0 needs an FMU that takes an external acceleration: plant.fmu_map.acceleration \
             is []"
                .into()
        })?;
        for (i, f) in s.fault.iter().enumerate() {
            check(f.kind != FaultKind::WindGust, &format!("fault[{i}].kind"), || {
                "= \"wind_gust\" needs an FMU that takes an external acceleration: \
                 plant.fmu_map.acceleration is []"
                    .into()
            })?;
        }
    }
    Ok(())
}

/// Each key's length for the vehicle kind, no empty name, constants that are fields of the
/// kind's table.
fn validate_map(m: &FmuMap, vehicle: Vehicle) -> Result<(), Invalid> {
    let unicycle = vehicle == Vehicle::Unicycle;
    let lengths: [(&str, &[usize]); 7] = [
        ("command", &[2]),
        ("acceleration", &[0, 2]),
        ("position", &[2]),
        ("velocity", &[2]),
        ("heading", if unicycle { &[2] } else { &[0, 2] }),
        ("initial", if unicycle { &[4] } else { &[2] }),
        ("constants", &[]),
    ];
    for ((key, value), (_, allowed)) in m.keys().into_iter().zip(lengths) {
        let full = format!("plant.fmu_map.{key}");
        check(
            allowed.is_empty() || allowed.contains(&value.len()),
            &full,
            || {
                let n: Vec<String> = allowed.iter().map(|n| n.to_string()).collect();
                format!(
                    "has {} names: allowed {} for vehicle = \"{}\"",
                    value.len(),
                    n.join(" or "),
                    if unicycle { "unicycle" } else { "qball" }
                )
            },
        )?;
        check(value.iter().all(|n| !n.trim().is_empty()), &full, || {
            "has an empty name: give the FMU's variable names".into()
        })?;
    }
    let fields: &[&str] = if unicycle {
        &UNICYCLE_CONSTANTS
    } else {
        &QBALL_CONSTANTS
    };
    for c in m.constants.as_deref().unwrap_or(&[]) {
        check(fields.contains(&c.as_str()), "plant.fmu_map.constants", || {
            format!(
                "\"{c}\" is not a constant of the vehicle: allowed {}",
                fields.join(", ")
            )
        })?;
    }
    Ok(())
}

/// `[plant.fmu_parameters]`: the FMU's own parameters, `name = number`, set on every instance
/// after the constants and the initial pose (so they override them). Each must be a parameter of
/// the FMU (checked when the run starts).
pub type FmuParameters = BTreeMap<String, f64>;

#[cfg(test)]
mod tests {
    use crate::scenario::{ScenarioError, ScenarioSource};

    use super::*;

    fn load(text: &str, sets: &[&str]) -> Result<Scenario, ScenarioError> {
        let mut s = ScenarioSource::from_str("f.toml", text).unwrap();
        for a in sets {
            s.set(a)?;
        }
        s.load()
    }

    #[test]
    fn the_map_defaults_to_the_shipped_fmus_names_for_the_vehicle() {
        let q = load("[plant]\nfmu = \"/a/q.fmu\"\n", &[]).unwrap();
        assert_eq!(q.plant.fmu.as_deref(), Some(Path::new("/a/q.fmu")));
        let m = &q.plant.fmu_map;
        assert_eq!(m.command, names(&["X_d", "Y_d"]));
        assert_eq!(m.acceleration, names(&["a_x", "a_y"]));
        assert_eq!(m.heading, names(&[]));
        assert_eq!(m.initial, names(&["x0", "y0"]));
        assert_eq!(m.constants, names(&QBALL_CONSTANTS));
        let u = load(
            "[plant]\nvehicle = \"unicycle\"\nfmu = \"/a/u.fmu\"\n[controller]\nkind = \"nmpc\"\n",
            &[],
        )
        .unwrap();
        let m = &u.plant.fmu_map;
        assert_eq!(m.command, names(&["omega", "accel"]));
        assert_eq!(m.heading, names(&["theta", "V"]));
        assert_eq!(m.initial, names(&["x0", "y0", "theta0", "V0"]));
        // A key given is kept; the resolved map and the parameters round-trip through the
        // printed scenario.
        let p = load(
            "[plant]\nfmu = \"/a/q.fmu\"\n[plant.fmu_map]\ncommand = [\"u1\", \"u2\"]\n\
             [plant.fmu_parameters]\nmass = 2.0\n",
            &["plant.fmu_parameters.drag=0.1"],
        )
        .unwrap();
        assert_eq!(p.plant.fmu_map.command, names(&["u1", "u2"]));
        assert_eq!(p.plant.fmu_parameters.get("drag"), Some(&0.1));
        let text = ScenarioSource::resolved_toml(&p);
        assert_eq!(load(&text, &[]).unwrap(), p);
        // No FMU: nothing of it is printed.
        let none = ScenarioSource::resolved_toml(&Scenario::default());
        assert!(!none.contains("fmu"), "{none}");
    }

    #[test]
    fn a_relative_path_is_the_scenario_files_and_a_set_one_the_working_directorys() {
        let dir = std::env::temp_dir().join(format!("encircle-fmu-path-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("s.toml");
        std::fs::write(&file, "[plant]\nfmu = \"../fmus/q.fmu\"\n").unwrap();
        let s = ScenarioSource::from_file(&file).unwrap().load().unwrap();
        assert_eq!(s.plant.fmu, Some(dir.join("../fmus/q.fmu")));
        let mut src = ScenarioSource::from_file(&file).unwrap();
        src.set("plant.fmu=w.fmu").unwrap();
        let cwd = std::env::current_dir().unwrap();
        assert_eq!(src.load().unwrap().plant.fmu, Some(cwd.join("w.fmu")));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn settings_that_do_not_fit_name_their_key_and_line() {
        let err = |text: &str, sets: &[&str]| load(text, sets).unwrap_err();
        let e = err("[plant.fmu_map]\ncommand = [\"a\", \"b\"]\n", &[]);
        assert_eq!(e.key.as_deref(), Some("plant.fmu_map"));
        assert!(e.message.contains("plant.fmu is not"), "{e}");
        let e = err("[plant]\nfmu = \"q.fmu\"\n[plant.fmu_map]\ncommand = [\"a\"]\n", &[]);
        assert_eq!(e.key.as_deref(), Some("plant.fmu_map.command"));
        assert_eq!(e.line, Some(4));
        assert!(e.message.contains("allowed 2"), "{e}");
        let e = err(
            "[plant]\nfmu = \"q.fmu\"\n[plant.fmu_map]\nconstants = [\"v_max\"]\n",
            &[],
        );
        assert!(e.message.contains("not a constant of the vehicle"), "{e}");
        let e = err("[plant]\nfmu = \"q.fmu\"\nexternal = true\n", &[]);
        assert_eq!(e.key.as_deref(), Some("plant.fmu"));
        let e = err("[plant]\nfmu = \"q.fmu\"\n", &["plant.fmu_parameters.x0=1"]);
        assert_eq!(e.key.as_deref(), Some("plant.fmu_parameters.x0"));
        let e = err(
            "[plant]\nfmu = \"q.fmu\"\n[plant.fmu_map]\nacceleration = []\n",
            &["plant.wash.strength=0.5"],
        );
        assert_eq!(e.key.as_deref(), Some("plant.wash.strength"));
        let e = err(
            "[plant]\nfmu = \"q.fmu\"\n[plant.fmu_map]\nacceleration = []\n[[fault]]\nat = 1.0\n\
             duration = 1.0\nuav = 0\nkind = \"wind_gust\"\nforce = [1.0, 0.0]\n",
            &[],
        );
        assert_eq!(e.key.as_deref(), Some("fault[0].kind"));
        assert!(e.message.contains("external acceleration"), "{e}");
        // The FMU's own parameter names are the importer's to check; a dotted one is not.
        assert!(load("[plant]\nfmu = \"q.fmu\"\n", &["plant.fmu_parameters.k=1"]).is_ok());
        assert!(load("", &["plant.fmu_parameters.a.b=1"]).is_err());
    }
}
