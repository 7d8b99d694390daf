//! An FMU archive, opened and described: its FMI version, interfaces, platforms and variables,
//! in one vocabulary for FMI 2.0 and 3.0. Opening extracts it (to a temporary folder that lives
//! as long as the [`Fmu`]) and checks what every use needs: a version we import, co-simulation,
//! and a binary for this platform.

use std::fmt;
use std::path::{Path, PathBuf};

use fmi::fmi2::import::Fmi2Import;
use fmi::fmi3::import::Fmi3Import;
use fmi::schema::fmi2 as s2;
use fmi::schema::fmi3 as s3;
use fmi::schema::fmi3::AbstractVariableTrait;
use fmi::traits::FmiImport;

use crate::error::OpenError;

/// The FMI versions imported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

impl fmt::Display for FmiVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::V2 => "2.0",
            Self::V3 => "3.0",
        })
    }
}

/// What a variable is to the FMU's environment (both standards' names; `dependent` and
/// `structuralParameter` are FMI 3.0's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    StructuralParameter,
    Input,
    Output,
    Local,
    Independent,
    Dependent,
}

impl Causality {
    /// The standard's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Parameter => "parameter",
            Self::CalculatedParameter => "calculatedParameter",
            Self::StructuralParameter => "structuralParameter",
            Self::Input => "input",
            Self::Output => "output",
            Self::Local => "local",
            Self::Independent => "independent",
            Self::Dependent => "dependent",
        }
    }
}

/// When a variable may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

impl Variability {
    /// The standard's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Constant => "constant",
            Self::Fixed => "fixed",
            Self::Tunable => "tunable",
            Self::Discrete => "discrete",
            Self::Continuous => "continuous",
        }
    }
}

/// A variable's type. `Float64` is FMI 2.0's `Real` too; `Int32` its `Integer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueType {
    Float64,
    Float32,
    Int32,
    /// Any other integer width (FMI 3.0).
    OtherInteger,
    Boolean,
    String,
    Enumeration,
    Binary,
    Clock,
}

impl ValueType {
    /// The type's name in FMI 3.0's words (FMI 2.0's `Real` is `Float64`, `Integer` `Int32`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Float64 => "Float64",
            Self::Float32 => "Float32",
            Self::Int32 => "Int32",
            Self::OtherInteger => "Integer",
            Self::Boolean => "Boolean",
            Self::String => "String",
            Self::Enumeration => "Enumeration",
            Self::Binary => "Binary",
            Self::Clock => "Clock",
        }
    }
}

/// One variable of `modelDescription.xml`.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub value_reference: u32,
    pub causality: Causality,
    pub variability: Variability,
    pub value_type: ValueType,
    /// The start value as the file writes it, if it gives one.
    pub start: Option<String>,
}

/// What `modelDescription.xml` and the archive's folders say.
#[derive(Debug, Clone)]
pub struct Description {
    pub version: FmiVersion,
    pub model_name: String,
    /// The co-simulation interface's model identifier (the binary's name).
    pub co_simulation: Option<String>,
    pub model_exchange: Option<String>,
    /// FMI 3.0's scheduled execution.
    pub scheduled_execution: Option<String>,
    /// The folders under `binaries/`.
    pub platforms: Vec<String>,
    pub variables: Vec<Variable>,
}

impl Description {
    /// The interfaces the FMU offers, in the standard's words.
    pub fn interfaces(&self) -> Vec<&'static str> {
        [
            (self.co_simulation.is_some(), "CoSimulation"),
            (self.model_exchange.is_some(), "ModelExchange"),
            (self.scheduled_execution.is_some(), "ScheduledExecution"),
        ]
        .into_iter()
        .filter_map(|(on, name)| on.then_some(name))
        .collect()
    }

    /// The variable called `name`.
    pub fn variable(&self, name: &str) -> Option<&Variable> {
        self.variables.iter().find(|v| v.name == name)
    }

    /// The names of the variables of causality `c`, in file order.
    pub fn names_of(&self, c: Causality) -> Vec<&str> {
        (self.variables.iter())
            .filter(|v| v.causality == c)
            .map(|v| v.name.as_str())
            .collect()
    }
}

/// The import of either version.
pub(crate) enum Import {
    V2(Fmi2Import),
    V3(Fmi3Import),
}

/// An opened FMU: extracted, described, and checked for co-simulation and a binary of this
/// platform. Instances ([`crate::Instance`]) are made from it.
pub struct Fmu {
    path: PathBuf,
    description: Description,
    pub(crate) import: Import,
}

impl fmt::Debug for Fmu {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Fmu")
            .field("path", &self.path)
            .field("description", &self.description)
            .finish()
    }
}

/// The platform folder of FMI `version` for this machine: FMI 2.0's `linux64`, FMI 3.0's
/// `x86_64-linux` (the standards' names; `None` on a platform neither names).
pub fn platform_folder(version: FmiVersion) -> Option<&'static str> {
    use std::env::consts::{ARCH, OS};
    match version {
        FmiVersion::V2 => match (OS, ARCH) {
            ("linux", "x86_64" | "aarch64") => Some("linux64"),
            ("linux", "x86") => Some("linux32"),
            ("windows", "x86_64") => Some("win64"),
            ("windows", "x86") => Some("win32"),
            ("macos", "x86_64") => Some("darwin64"),
            _ => None,
        },
        FmiVersion::V3 => fmi::fmi3::platform_folder(OS, ARCH).ok(),
    }
}

impl Fmu {
    /// Opens the FMU at `path`: reads its version, extracts it, parses its model description,
    /// and checks that it offers co-simulation with a binary for this platform. Refusals name
    /// the file and what is missing.
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let fmu = Self::read(path)?;
        fmu.check_co_simulation()?;
        Ok(fmu)
    }

    /// Reads and describes the FMU at `path` without [`Fmu::open`]'s checks of co-simulation
    /// and the platform's binary (`encircle fmu info` describes any FMU it can read).
    pub fn read(path: &Path) -> Result<Self, OpenError> {
        let unreadable = |why: String| OpenError::Unreadable {
            path: path.to_path_buf(),
            why,
        };
        if !path.is_file() {
            return Err(unreadable("no such file".into()));
        }
        let min = fmi::import::peek_descr_path(path).map_err(|e| unreadable(e.to_string()))?;
        let version = match min.fmi_version.trim() {
            v if v.starts_with("2.") => FmiVersion::V2,
            v if v.starts_with("3.") => FmiVersion::V3,
            other => {
                return Err(OpenError::Version {
                    path: path.to_path_buf(),
                    found: other.to_string(),
                })
            }
        };
        let import = match version {
            FmiVersion::V2 => fmi::import::from_path::<Fmi2Import>(path).map(Import::V2),
            FmiVersion::V3 => fmi::import::from_path::<Fmi3Import>(path).map(Import::V3),
        }
        .map_err(|e| unreadable(format!("modelDescription.xml cannot be read: {e}")))?;
        let description = describe(&import);
        Ok(Self {
            path: path.to_path_buf(),
            description,
            import,
        })
    }

    /// The archive's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn description(&self) -> &Description {
        &self.description
    }

    /// The folder the archive was extracted to.
    fn extracted(&self) -> &Path {
        match &self.import {
            Import::V2(i) => i.archive_path(),
            Import::V3(i) => i.archive_path(),
        }
    }

    /// Co-simulation, and its binary for this platform.
    fn check_co_simulation(&self) -> Result<(), OpenError> {
        let d = &self.description;
        let Some(id) = &d.co_simulation else {
            return Err(OpenError::NotCoSimulation {
                path: self.path.clone(),
                interfaces: d.interfaces().join(", "),
            });
        };
        let folder = platform_folder(d.version);
        let binary = folder.map(|f| {
            Path::new("binaries")
                .join(f)
                .join(format!("{id}{}", std::env::consts::DLL_SUFFIX))
        });
        match binary {
            Some(b) if self.extracted().join(&b).is_file() => Ok(()),
            _ => Err(OpenError::NoBinary {
                path: self.path.clone(),
                looked_for: binary.map_or_else(
                    || {
                        format!(
                            "a platform folder for {}/{}",
                            std::env::consts::OS,
                            std::env::consts::ARCH
                        )
                    },
                    |b| b.display().to_string(),
                ),
                platforms: d.platforms.clone(),
            }),
        }
    }
}

/// The description of either version, with the archive's platform folders.
fn describe(import: &Import) -> Description {
    let dir = match import {
        Import::V2(i) => i.archive_path(),
        Import::V3(i) => i.archive_path(),
    };
    let mut platforms: Vec<String> = std::fs::read_dir(dir.join("binaries"))
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter(|e| e.path().is_dir())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    platforms.sort();
    let mut d = match import {
        Import::V2(i) => describe2(i.model_description()),
        Import::V3(i) => describe3(i.model_description()),
    };
    d.platforms = platforms;
    d
}

fn describe2(md: &s2::Fmi2ModelDescription) -> Description {
    let variables = (md.model_variables.variables.iter())
        .map(|v| {
            let (value_type, start) = match &v.elem {
                s2::ScalarVariableElement::Real(r) => {
                    (ValueType::Float64, r.start.map(|x| x.to_string()))
                }
                s2::ScalarVariableElement::Integer(i) => {
                    (ValueType::Int32, i.start.map(|x| x.to_string()))
                }
                s2::ScalarVariableElement::Boolean(b) => {
                    (ValueType::Boolean, b.start.map(|x| x.to_string()))
                }
                s2::ScalarVariableElement::String => (ValueType::String, None),
                s2::ScalarVariableElement::Enumeration => (ValueType::Enumeration, None),
            };
            Variable {
                name: v.name.clone(),
                value_reference: v.value_reference,
                causality: match v.causality {
                    s2::Causality::Parameter => Causality::Parameter,
                    s2::Causality::CalculatedParameter => Causality::CalculatedParameter,
                    s2::Causality::Input => Causality::Input,
                    s2::Causality::Output => Causality::Output,
                    s2::Causality::Local => Causality::Local,
                    s2::Causality::Independent => Causality::Independent,
                },
                variability: variability2(v.variability.unwrap_or_default()),
                value_type,
                start,
            }
        })
        .collect();
    Description {
        version: FmiVersion::V2,
        model_name: md.model_name.clone(),
        co_simulation: md.co_simulation.as_ref().map(|c| c.model_identifier.clone()),
        model_exchange: md.model_exchange.as_ref().map(|m| m.model_identifier.clone()),
        scheduled_execution: None,
        platforms: Vec::new(),
        variables,
    }
}

fn variability2(v: s2::Variability) -> Variability {
    match v {
        s2::Variability::Constant => Variability::Constant,
        s2::Variability::Fixed => Variability::Fixed,
        s2::Variability::Tunable => Variability::Tunable,
        s2::Variability::Discrete => Variability::Discrete,
        s2::Variability::Continuous => Variability::Continuous,
    }
}

/// A start value list as the file writes it (space-separated for an array).
fn start_text<T: ToString>(start: Option<&[T]>) -> Option<String> {
    start.map(|s| {
        s.iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(" ")
    })
}

fn describe3(md: &s3::Fmi3ModelDescription) -> Description {
    use s3::InitializableVariableTrait as Init;
    use s3::Variable as V;
    let variables = (md.model_variables.variables.iter())
        .map(|v| {
            let (value_type, start, a): (ValueType, Option<String>, &dyn AbstractVariableTrait) =
                match v {
                    V::Float64(x) => (ValueType::Float64, start_text(Init::start(x)), x),
                    V::Float32(x) => (ValueType::Float32, start_text(Init::start(x)), x),
                    V::Int32(x) => (ValueType::Int32, start_text(Init::start(x)), x),
                    V::Int8(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::UInt8(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::Int16(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::UInt16(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::UInt32(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::Int64(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::UInt64(x) => (ValueType::OtherInteger, start_text(Init::start(x)), x),
                    V::Boolean(x) => (ValueType::Boolean, None, x),
                    V::String(x) => (ValueType::String, None, x),
                    V::Binary(x) => (ValueType::Binary, None, x),
                    V::Clock(x) => (ValueType::Clock, None, x),
                };
            Variable {
                name: a.name().to_string(),
                value_reference: a.value_reference(),
                causality: causality3(a.causality()),
                variability: variability3(a.variability()),
                value_type,
                start,
            }
        })
        .collect();
    Description {
        version: FmiVersion::V3,
        model_name: md.model_name.clone(),
        co_simulation: md
            .co_simulation
            .as_ref()
            .map(|c| c.model_identifier.clone()),
        model_exchange: md
            .model_exchange
            .as_ref()
            .map(|m| m.model_identifier.clone()),
        scheduled_execution: md
            .scheduled_execution
            .as_ref()
            .map(|m| m.model_identifier.clone()),
        platforms: Vec::new(),
        variables,
    }
}

fn causality3(c: s3::Causality) -> Causality {
    match c {
        s3::Causality::Parameter => Causality::Parameter,
        s3::Causality::CalculatedParameter => Causality::CalculatedParameter,
        s3::Causality::StructuralParameter => Causality::StructuralParameter,
        s3::Causality::Input => Causality::Input,
        s3::Causality::Output => Causality::Output,
        s3::Causality::Local => Causality::Local,
        s3::Causality::Independent => Causality::Independent,
        s3::Causality::Dependent => Causality::Dependent,
    }
}

fn variability3(v: s3::Variability) -> Variability {
    match v {
        s3::Variability::Constant => Variability::Constant,
        s3::Variability::Fixed => Variability::Fixed,
        s3::Variability::Tunable => Variability::Tunable,
        s3::Variability::Discrete => Variability::Discrete,
        s3::Variability::Continuous => Variability::Continuous,
    }
}
