//! One co-simulation instance of an FMU, FMI 2.0 or 3.0 behind one set of calls. The calls of a
//! step (set reals, doStep, get reals) take value references and buffers the caller owns: no
//! allocation, no logging (the FMU is instantiated with logging off).

use std::path::PathBuf;

use fmi::fmi2::instance::{CoSimulation as _, Common as _};
use fmi::fmi2::Fmi2Error;
use fmi::fmi3::{CoSimulation as _, Fmi3Error, Fmi3Model as _, GetSet as _};
use fmi::traits::FmiInstance;

use crate::archive::{Fmu, Import};
use crate::error::InstanceError;

enum Inner {
    V2(fmi::fmi2::instance::InstanceCS),
    V3(fmi::fmi3::instance::InstanceCS),
}

/// A co-simulation instance. Its binary stays loaded, and the [`Fmu`]'s extracted folder must
/// outlive it (the owner keeps both, the instances dropped first).
pub struct Instance {
    inner: Inner,
    name: String,
    path: PathBuf,
}

fn status2(e: &Fmi2Error) -> &'static str {
    match e {
        Fmi2Error::Discard => "Discard",
        Fmi2Error::Error => "Error",
        Fmi2Error::Fatal => "Fatal",
        Fmi2Error::TypesPlatformMismatch(_) => "TypesPlatformMismatch",
    }
}

fn status3(e: &Fmi3Error) -> &'static str {
    match e {
        Fmi3Error::Discard => "Discard",
        Fmi3Error::Error => "Error",
        Fmi3Error::Fatal => "Fatal",
    }
}

impl Instance {
    /// Instantiates `fmu` for co-simulation as `name` (not visible, logging off; FMI 3.0: no
    /// event mode, no early return, no intermediate update).
    pub fn new(fmu: &Fmu, name: &str) -> Result<Self, InstanceError> {
        let inner = match &fmu.import {
            Import::V2(i) => i.instantiate_cs(name, false, false).map(Inner::V2),
            Import::V3(i) => i
                .instantiate_cs(name, false, false, false, false, &[])
                .map(Inner::V3),
        }
        .map_err(|e| InstanceError::Instantiate {
            path: fmu.path().to_path_buf(),
            why: e.to_string(),
        })?;
        Ok(Self {
            inner,
            name: name.to_string(),
            path: fmu.path().to_path_buf(),
        })
    }

    /// The instance's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn call_error(&self, call: &'static str, status: &'static str) -> InstanceError {
        InstanceError::Call {
            path: self.path.clone(),
            instance: self.name.clone(),
            call,
            status,
        }
    }

    /// Enters and leaves initialisation mode at `start_time` (no tolerance, no stop time): the
    /// parameters and start values set before it are in force, and the instance is ready to
    /// step (FMI 3.0: Step Mode).
    pub fn initialise(&mut self, start_time: f64) -> Result<(), InstanceError> {
        let enter = match &mut self.inner {
            Inner::V2(i) => FmiInstance::enter_initialization_mode(i, None, start_time, None)
                .map(|_| ())
                .map_err(|e| status2(&e)),
            Inner::V3(i) => FmiInstance::enter_initialization_mode(i, None, start_time, None)
                .map(|_| ())
                .map_err(|e| status3(&e)),
        };
        enter.map_err(|s| self.call_error("enterInitializationMode", s))?;
        let exit = match &mut self.inner {
            Inner::V2(i) => FmiInstance::exit_initialization_mode(i)
                .map(|_| ())
                .map_err(|e| status2(&e)),
            Inner::V3(i) => FmiInstance::exit_initialization_mode(i)
                .map(|_| ())
                .map_err(|e| status3(&e)),
        };
        exit.map_err(|s| self.call_error("exitInitializationMode", s))
    }

    /// Sets the reals `vrs` to `values` (equal lengths). `Err`: the FMI status.
    pub fn set_reals(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), &'static str> {
        debug_assert_eq!(vrs.len(), values.len());
        match &mut self.inner {
            Inner::V2(i) => i.set_real(vrs, values).map(|_| ()).map_err(|e| status2(&e)),
            Inner::V3(i) => i
                .set_float64(vrs, values)
                .map(|_| ())
                .map_err(|e| status3(&e)),
        }
    }

    /// Reads the reals `vrs` into `out` (equal lengths). `Err`: the FMI status.
    pub fn get_reals(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), &'static str> {
        debug_assert_eq!(vrs.len(), out.len());
        match &mut self.inner {
            Inner::V2(i) => i.get_real(vrs, out).map(|_| ()).map_err(|e| status2(&e)),
            Inner::V3(i) => i
                .get_float64(vrs, out)
                .map(|_| ())
                .map_err(|e| status3(&e)),
        }
    }

    /// Reads the 32-bit integers `vrs` into `out` (FMI 2.0 `Integer`, FMI 3.0 `Int32`).
    pub fn get_ints(&mut self, vrs: &[u32], out: &mut [i32]) -> Result<(), &'static str> {
        match &mut self.inner {
            Inner::V2(i) => i.get_integer(vrs, out).map(|_| ()).map_err(|e| status2(&e)),
            Inner::V3(i) => i.get_int32(vrs, out).map(|_| ()).map_err(|e| status3(&e)),
        }
    }

    /// Reads the booleans `vrs` into `out`.
    pub fn get_bools(&mut self, vrs: &[u32], out: &mut [bool]) -> Result<(), &'static str> {
        match &mut self.inner {
            Inner::V2(i) => {
                for (vr, o) in vrs.iter().zip(out.iter_mut()) {
                    let mut v = [0];
                    i.get_boolean(&[*vr], &mut v).map_err(|e| status2(&e))?;
                    *o = v[0] != 0;
                }
                Ok(())
            }
            Inner::V3(i) => i.get_boolean(vrs, out).map(|_| ()).map_err(|e| status3(&e)),
        }
    }

    /// One communication step from `t` of `h` s. `Err`: the FMI status (FMI 2.0 `Pending`, an
    /// asynchronous step, is an error: the plant does not wait), or `terminated` when the FMU
    /// asks to end the simulation.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), &'static str> {
        match &mut self.inner {
            Inner::V2(i) => match i.do_step(t, h, true) {
                Ok(fmi::fmi2::Fmi2Res::Pending) => Err("Pending"),
                Ok(_) => Ok(()),
                Err(e) => Err(status2(&e)),
            },
            Inner::V3(i) => {
                let (mut event, mut terminate, mut early) = (false, false, false);
                let mut last = t;
                i.do_step(
                    t,
                    h,
                    true,
                    &mut event,
                    &mut terminate,
                    &mut early,
                    &mut last,
                )
                .map_err(|e| status3(&e))?;
                if terminate {
                    Err("terminated")
                } else {
                    Ok(())
                }
            }
        }
    }

    /// Back to the state after instantiation (every variable at its start value), for a new
    /// initialisation.
    pub fn reset(&mut self) -> Result<(), &'static str> {
        match &mut self.inner {
            Inner::V2(i) => FmiInstance::reset(i).map(|_| ()).map_err(|e| status2(&e)),
            Inner::V3(i) => FmiInstance::reset(i).map(|_| ()).map_err(|e| status3(&e)),
        }
    }
}
