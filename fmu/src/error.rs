//! The importer's errors: one enum per operation, each message naming the FMU's file and what is
//! missing or wrong, and what to do.

use std::path::PathBuf;

use thiserror::Error;

/// Why an FMU could not be opened ([`crate::Fmu::open`]).
#[derive(Debug, Error)]
pub enum OpenError {
    /// The file is missing, not a zip archive, or its `modelDescription.xml` cannot be read.
    #[error("{}: cannot open the FMU: {why}", path.display())]
    Unreadable { path: PathBuf, why: String },
    /// The FMI version is not one we import.
    #[error(
        "{}: FMI version \"{found}\" is not imported: allowed 2.0 and 3.0",
        path.display()
    )]
    Version { path: PathBuf, found: String },
    /// The FMU has no co-simulation interface (a model-exchange-only FMU, say): the plant steps
    /// an FMU with `doStep`, so it must integrate itself.
    #[error(
        "{}: the FMU has no co-simulation interface (it offers: {interfaces}); the plant steps \
         each vehicle with doStep: export the model as a co-simulation FMU",
        path.display()
    )]
    NotCoSimulation { path: PathBuf, interfaces: String },
    /// No binary for this platform in the archive.
    #[error(
        "{}: no binary for this platform: looked for {looked_for}; the archive has {}",
        path.display(),
        if platforms.is_empty() { "no binaries/ folder".to_string() } else {
            format!("binaries/ for {}", platforms.join(", "))
        }
    )]
    NoBinary {
        path: PathBuf,
        looked_for: String,
        platforms: Vec<String>,
    },
}

/// Why a scenario's `[plant.fmu_map]` or `[plant.fmu_parameters]` does not fit the FMU
/// ([`crate::Binding::new`]).
#[derive(Debug, Error)]
pub enum MapError {
    /// A mapped variable (or a parameter) is not in the FMU.
    #[error(
        "{}: {key}: the FMU has no variable \"{name}\" (its {causality} variables: {})",
        path.display(),
        if known.is_empty() { "none".to_string() } else { known.join(", ") }
    )]
    Missing {
        path: PathBuf,
        key: String,
        name: String,
        causality: &'static str,
        known: Vec<String>,
    },
    /// A mapped variable has another causality than its use needs.
    #[error(
        "{}: {key}: \"{name}\" is {found}, not {wanted}",
        path.display()
    )]
    Causality {
        path: PathBuf,
        key: String,
        name: String,
        found: &'static str,
        wanted: &'static str,
    },
    /// A mapped variable is not a 64-bit real (FMI 2.0 `Real`, FMI 3.0 `Float64`).
    #[error(
        "{}: {key}: \"{name}\" is of type {found}, not a 64-bit real (Real/Float64)",
        path.display()
    )]
    Type {
        path: PathBuf,
        key: String,
        name: String,
        found: &'static str,
    },
    /// A parameter the scenario sets is fixed by the FMU (`constant`).
    #[error(
        "{}: {key}: \"{name}\" is a constant of the FMU and cannot be set",
        path.display()
    )]
    Constant {
        path: PathBuf,
        key: String,
        name: String,
    },
}

/// Why an instance could not be made or initialised ([`crate::Instance::new`],
/// [`crate::Instance::initialise`]).
#[derive(Debug, Error)]
pub enum InstanceError {
    /// The binary could not be loaded, or its instantiate function returned no instance.
    #[error("{}: cannot instantiate the FMU: {why}", path.display())]
    Instantiate { path: PathBuf, why: String },
    /// A call of the initialisation sequence failed.
    #[error(
        "{}: instance \"{instance}\": {call} failed ({status}){}",
        path.display(),
        if *status == "Warning" { "" } else { ": the FMU rejects its parameters or start values" }
    )]
    Call {
        path: PathBuf,
        instance: String,
        call: &'static str,
        status: &'static str,
    },
}

/// A failed FMI call inside the run (set inputs, doStep, get outputs): data, not an `Err` in the
/// loop. The plant keeps the vehicle's last outputs and stops stepping it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFailure {
    /// The call: `set inputs`, `doStep`, `get outputs`, `reset`, `initialise`.
    pub call: &'static str,
    /// The FMI status: `Discard`, `Error`, `Fatal`, or `Pending` (asynchronous doStep, which
    /// the plant does not wait for).
    pub status: &'static str,
    /// The instance's communication time at the call, s.
    pub t: f64,
}
