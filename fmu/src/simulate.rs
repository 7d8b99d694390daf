//! One instance stepped on its own, for `encircle fmu simulate` (checked against a third-party
//! FMI tool, FMPy): parameters and constant inputs set, initialised at t = 0, a row at t = 0 and
//! after every doStep of `h` until `stop`, every output in `modelDescription.xml` order.

use std::io::Write;

use crate::archive::{Causality, Fmu, ValueType};
use crate::error::InstanceError;
use crate::instance::Instance;

/// What to simulate.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Communication step, s.
    pub step: f64,
    /// End time, s: `round(stop / step)` steps.
    pub stop: f64,
    /// Parameters set before initialisation.
    pub parameters: Vec<(String, f64)>,
    /// Inputs set before initialisation and held for the whole run.
    pub inputs: Vec<(String, f64)>,
}

/// Why a simulation could not run or stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// A `--param` or `--input` the FMU does not have with that causality, or not a real.
    #[error("{0}")]
    Variable(String),
    /// The step or stop time is not usable.
    #[error("{0}")]
    Range(String),
    #[error(transparent)]
    Instance(#[from] InstanceError),
    /// A call failed during the run.
    #[error("{call} at t = {t} s returned {status}")]
    Step {
        call: &'static str,
        status: &'static str,
        t: f64,
    },
    #[error("cannot write the output: {0}")]
    Io(#[from] std::io::Error),
}

/// An output's reader: its value reference and type.
#[derive(Clone, Copy)]
enum Column {
    Real(u32),
    Int(u32),
    Bool(u32),
}

/// The value references of `names` with causality `c`, each a real.
fn reals(fmu: &Fmu, set: &[(String, f64)], c: Causality, flag: &str) -> Result<Vec<u32>, String> {
    let d = fmu.description();
    set.iter()
        .map(|(name, _)| match d.variable(name) {
            Some(v) if v.causality == c && v.value_type == ValueType::Float64 => {
                Ok(v.value_reference)
            }
            Some(v) => Err(format!(
                "{}: {flag} {name}: \"{name}\" is a {} {}, not a real {}",
                fmu.path().display(),
                v.causality.name(),
                v.value_type.name(),
                c.name()
            )),
            None => Err(format!(
                "{}: {flag} {name}: the FMU has no variable \"{name}\" (its {} variables: {})",
                fmu.path().display(),
                c.name(),
                d.names_of(c).join(", ")
            )),
        })
        .collect()
}

fn columns(fmu: &Fmu) -> Result<(Vec<&str>, Vec<Column>), SimulateError> {
    let mut names = Vec::new();
    let mut cols = Vec::new();
    for v in &fmu.description().variables {
        if v.causality != Causality::Output {
            continue;
        }
        let c = match v.value_type {
            ValueType::Float64 => Column::Real(v.value_reference),
            ValueType::Int32 => Column::Int(v.value_reference),
            ValueType::Boolean => Column::Bool(v.value_reference),
            other => {
                return Err(SimulateError::Variable(format!(
                    "{}: output \"{}\" is of type {}: only Float64, Int32 and Boolean outputs \
                     are written",
                    fmu.path().display(),
                    v.name,
                    other.name()
                )))
            }
        };
        names.push(v.name.as_str());
        cols.push(c);
    }
    Ok((names, cols))
}

fn row(
    inst: &mut Instance,
    cols: &[Column],
    t: f64,
    out: &mut impl Write,
) -> Result<(), SimulateError> {
    let fail = |status| SimulateError::Step {
        call: "get outputs",
        status,
        t,
    };
    write!(out, "{t}")?;
    for c in cols {
        match *c {
            Column::Real(vr) => {
                let mut v = [0.0];
                inst.get_reals(&[vr], &mut v).map_err(fail)?;
                write!(out, ",{}", v[0])?;
            }
            Column::Int(vr) => {
                let mut v = [0];
                inst.get_ints(&[vr], &mut v).map_err(fail)?;
                write!(out, ",{}", v[0])?;
            }
            Column::Bool(vr) => {
                let mut v = [false];
                inst.get_bools(&[vr], &mut v).map_err(fail)?;
                write!(out, ",{}", u8::from(v[0]))?;
            }
        }
    }
    writeln!(out)?;
    Ok(())
}

/// Runs `sim` on one instance of `fmu`, writing the CSV to `out`.
pub fn simulate(fmu: &Fmu, sim: &Simulation, out: &mut impl Write) -> Result<(), SimulateError> {
    if !(sim.step.is_finite() && sim.step > 0.0) {
        return Err(SimulateError::Range(format!(
            "--step {} is out of range: allowed > 0",
            sim.step
        )));
    }
    if !(sim.stop.is_finite() && sim.stop >= 0.0) {
        return Err(SimulateError::Range(format!(
            "--stop {} is out of range: allowed ≥ 0",
            sim.stop
        )));
    }
    let p_refs = reals(fmu, &sim.parameters, Causality::Parameter, "--param")
        .map_err(SimulateError::Variable)?;
    let i_refs =
        reals(fmu, &sim.inputs, Causality::Input, "--input").map_err(SimulateError::Variable)?;
    let (names, cols) = columns(fmu)?;
    let mut inst = Instance::new(fmu, "simulate")?;
    let setting = |status| SimulateError::Step {
        call: "set values",
        status,
        t: 0.0,
    };
    let values = |set: &[(String, f64)]| set.iter().map(|(_, v)| *v).collect::<Vec<_>>();
    inst.set_reals(&p_refs, &values(&sim.parameters))
        .map_err(setting)?;
    inst.set_reals(&i_refs, &values(&sim.inputs))
        .map_err(setting)?;
    inst.initialise(0.0)?;
    writeln!(out, "time,{}", names.join(","))?;
    row(&mut inst, &cols, 0.0, out)?;
    let steps = (sim.stop / sim.step).round() as u64;
    for k in 0..steps {
        let t = k as f64 * sim.step;
        inst.do_step(t, sim.step)
            .map_err(|status| SimulateError::Step {
                call: "doStep",
                status,
                t,
            })?;
        row(&mut inst, &cols, (k + 1) as f64 * sim.step, out)?;
    }
    Ok(())
}
