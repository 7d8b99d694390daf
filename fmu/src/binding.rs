//! The scenario's `[plant.fmu_map]` and `[plant.fmu_parameters]` resolved against an FMU, once:
//! value references for the step's inputs and outputs, the initial pose and the parameters, with
//! each name checked for its causality and type.

use std::path::PathBuf;

use encircle_runtime::scenario::{Plant, Vehicle};

use crate::archive::{Causality, Description, Fmu, ValueType, Variability, Variable};
use crate::error::MapError;

/// Value references of the variables the plant uses, in the order it uses them.
#[derive(Debug, Clone, PartialEq)]
pub struct Binding {
    /// `cmd[0]`, `cmd[1]`, then `a_x`, `a_y` when the FMU takes the acceleration.
    pub inputs: Vec<u32>,
    /// x, y, vx, vy, then θ, V when the map has a heading.
    pub outputs: Vec<u32>,
    /// The initial pose's parameters: x, y (and θ, V).
    pub initial: Vec<u32>,
    /// Every other parameter set on an instance before its initialisation: the constants, then
    /// `[plant.fmu_parameters]`, with their values.
    pub parameter_refs: Vec<u32>,
    pub parameter_values: Vec<f64>,
}

/// What a use of a variable needs of it.
#[derive(Clone, Copy)]
enum Use {
    Input,
    Output,
    Parameter,
}

impl Use {
    fn causality(self) -> Causality {
        match self {
            Use::Input => Causality::Input,
            Use::Output => Causality::Output,
            Use::Parameter => Causality::Parameter,
        }
    }
}

struct Resolver<'a> {
    path: PathBuf,
    d: &'a Description,
}

impl Resolver<'_> {
    /// The value reference of `name` for `key`, if it has the causality of `u` and is a 64-bit
    /// real (and, for a parameter, can be set).
    fn resolve(&self, key: &str, name: &str, u: Use) -> Result<u32, MapError> {
        let wanted = u.causality();
        let v: &Variable = self.d.variable(name).ok_or_else(|| MapError::Missing {
            path: self.path.clone(),
            key: key.to_string(),
            name: name.to_string(),
            causality: wanted.name(),
            known: self
                .d
                .names_of(wanted)
                .into_iter()
                .map(String::from)
                .collect(),
        })?;
        if v.causality != wanted {
            return Err(MapError::Causality {
                path: self.path.clone(),
                key: key.to_string(),
                name: name.to_string(),
                found: v.causality.name(),
                wanted: wanted.name(),
            });
        }
        if v.value_type != ValueType::Float64 {
            return Err(MapError::Type {
                path: self.path.clone(),
                key: key.to_string(),
                name: name.to_string(),
                found: v.value_type.name(),
            });
        }
        if matches!(u, Use::Parameter) && v.variability == Variability::Constant {
            return Err(MapError::Constant {
                path: self.path.clone(),
                key: key.to_string(),
                name: name.to_string(),
            });
        }
        Ok(v.value_reference)
    }

    fn all(&self, key: &str, names: &[String], u: Use) -> Result<Vec<u32>, MapError> {
        let key = format!("plant.fmu_map.{key}");
        names.iter().map(|n| self.resolve(&key, n, u)).collect()
    }
}

/// The value of the vehicle constant `name` (a field of `[plant.qball]` or `[plant.unicycle]`;
/// the scenario's check allows no other name).
fn constant(plant: &Plant, name: &str) -> f64 {
    let (q, u) = (&plant.qball, &plant.unicycle);
    match (plant.vehicle, name) {
        (Vehicle::Qball, "kx") => q.kx,
        (Vehicle::Qball, "cx") => q.cx,
        (Vehicle::Qball, "bx") => q.bx,
        (Vehicle::Qball, "ky") => q.ky,
        (Vehicle::Qball, "cy") => q.cy,
        (Vehicle::Qball, "by") => q.by,
        (Vehicle::Unicycle, "v_min") => u.v_min,
        (Vehicle::Unicycle, "v_max") => u.v_max,
        (Vehicle::Unicycle, "a_max") => u.a_max,
        (Vehicle::Unicycle, "w_max") => u.w_max,
        _ => f64::NAN,
    }
}

impl Binding {
    /// Resolves `plant`'s map (filled in by the scenario's loading) and parameters against
    /// `fmu`. The first name that is missing, of the wrong causality or type is the error,
    /// naming its key.
    pub fn new(fmu: &Fmu, plant: &Plant) -> Result<Self, MapError> {
        let r = Resolver {
            path: fmu.path().to_path_buf(),
            d: fmu.description(),
        };
        let m = &plant.fmu_map;
        let v = |k: &Option<Vec<String>>| k.clone().unwrap_or_default();
        let mut inputs = r.all("command", &v(&m.command), Use::Input)?;
        inputs.extend(r.all("acceleration", &v(&m.acceleration), Use::Input)?);
        let mut outputs = r.all("position", &v(&m.position), Use::Output)?;
        outputs.extend(r.all("velocity", &v(&m.velocity), Use::Output)?);
        outputs.extend(r.all("heading", &v(&m.heading), Use::Output)?);
        let initial = r.all("initial", &v(&m.initial), Use::Parameter)?;
        let constants = v(&m.constants);
        let mut parameter_refs = r.all("constants", &constants, Use::Parameter)?;
        let mut parameter_values: Vec<f64> =
            constants.iter().map(|c| constant(plant, c)).collect();
        for (name, value) in &plant.fmu_parameters {
            let key = format!("plant.fmu_parameters.{name}");
            parameter_refs.push(r.resolve(&key, name, Use::Parameter)?);
            parameter_values.push(*value);
        }
        Ok(Self {
            inputs,
            outputs,
            initial,
            parameter_refs,
            parameter_values,
        })
    }

    /// Whether the FMU takes the external acceleration.
    pub fn takes_acceleration(&self) -> bool {
        self.inputs.len() == 4
    }

    /// Whether the FMU gives θ and V.
    pub fn has_heading(&self) -> bool {
        self.outputs.len() == 6
    }
}
