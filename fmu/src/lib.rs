//! # encircle-fmu
//!
//! The plant's vehicles from an FMU (docs/ARCHITECTURE.md §4.1.2): FMI 2.0 and 3.0
//! co-simulation through the `fmi` crate (rust-fmi). [`Fmu::open`] extracts and checks an
//! archive (version, co-simulation, a binary for this platform); [`Binding::new`] resolves a
//! scenario's `[plant.fmu_map]` and `[plant.fmu_parameters]` to value references once;
//! [`FmuVehicles`] is a [`encircle_plant::VehicleModel`] of one [`Instance`] per UAV, so every
//! rule of the plant (accept rules, failsafe, removal, landing, faults, record, lockstep and
//! realtime) applies unchanged. [`simulate()`] steps one instance alone (`encircle fmu
//! simulate`), for the check against a third-party tool.

pub mod archive;
pub mod binding;
pub mod error;
pub mod instance;
pub mod simulate;
pub mod vehicles;

pub use archive::{Causality, Description, FmiVersion, Fmu, ValueType, Variability, Variable};
pub use binding::Binding;
pub use error::{InstanceError, MapError, OpenError, StepFailure};
pub use instance::Instance;
pub use simulate::{simulate, SimulateError, Simulation};
pub use vehicles::{FmuVehicles, LoadError};

/// `encircle fmu info`'s text: version, model, interfaces, platforms, and every variable.
pub fn info(fmu: &Fmu) -> String {
    use std::fmt::Write;
    let d = fmu.description();
    let mut s = String::new();
    let id = (d.co_simulation.as_ref())
        .or(d.model_exchange.as_ref())
        .or(d.scheduled_execution.as_ref());
    let _ = writeln!(s, "file:        {}", fmu.path().display());
    let _ = writeln!(s, "FMI version: {}", d.version);
    let _ = writeln!(s, "model:       {}", d.model_name);
    let _ = writeln!(s, "identifier:  {}", id.map_or("-", |s| s.as_str()));
    let _ = writeln!(s, "interfaces:  {}", d.interfaces().join(", "));
    let _ = writeln!(
        s,
        "platforms:   {} (this machine: {})",
        if d.platforms.is_empty() {
            "none".to_string()
        } else {
            d.platforms.join(", ")
        },
        archive::platform_folder(d.version).unwrap_or("none")
    );
    let _ = writeln!(s, "variables:   {}", d.variables.len());
    let w = (d.variables.iter())
        .map(|v| v.name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let _ = writeln!(
        s,
        "  {:<w$}  {:>5}  {:<19}  {:<11}  {:<11}  start",
        "name", "vr", "causality", "variability", "type"
    );
    for v in &d.variables {
        let _ = writeln!(
            s,
            "  {:<w$}  {:>5}  {:<19}  {:<11}  {:<11}  {}",
            v.name,
            v.value_reference,
            v.causality.name(),
            v.variability.name(),
            v.value_type.name(),
            v.start.as_deref().unwrap_or("-")
        );
    }
    s
}

#[cfg(test)]
mod tests;
