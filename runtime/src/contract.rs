//! The transport contract of this build, as data: what a bench in C, C++ or Python needs to join
//! a run without reading the Rust source (docs/PROTOCOL.md, "Payloads and services").
//!
//! - [`payloads`]: every payload's type name, size, alignment and fields, read off the types
//!   themselves (`offset_of!`, `size_of`, the `ZeroCopySend` type name), so that the table cannot
//!   disagree with the build.
//! - [`constants`], [`flag_groups`], [`enums`]: the values a reader decodes the payloads with.
//! - [`RunShape`]: every service of a run with every creation parameter, as a function of the
//!   swarm size, the mode and the link. [`crate::service`] builds its services from this table
//!   and from nothing else, so what `encircle contract` prints is what a run creates.
//! - [`DomainFiles`]: where a run's iceoryx2 files are (file prefix, root directory).
//!
//! [`c_header`] renders the payloads as C, [`markdown`] as the tables of docs/PROTOCOL.md, and
//! [`Contract`] serialises to the JSON of `encircle contract --json`.

mod c_header;
mod markdown;
mod services;

use core::mem::{align_of, offset_of, size_of};

use serde::ser::{Serialize, SerializeMap, Serializer};

use crate::msg::{
    control, fault_source, flags, run_flags, setpoint_flags, FaultCommand, FaultKind,
    LifecycleEvent, LifecycleKind, Setpoint, SetpointKind, SolveStatus, StateHeader, TargetState,
    UavState, MAX_POSITION, MAX_SPEED, MAX_UAVS, NO_SETPOINT, NO_UAV, PLANT,
};
use crate::paths::RunDir;
use crate::ZeroCopySend;

pub use c_header::c_header;
pub use markdown::markdown;
pub use services::*;

/// The version of this build (the workspace's): the contract is this build's, not a standard.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The C type of a field's elements: a fixed-width scalar or another payload (by its Rust name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CType {
    U8,
    U16,
    U32,
    U64,
    I32,
    I64,
    F64,
    /// A nested payload, e.g. `TargetState` in `StateHeader::target`.
    Payload(&'static str),
}

impl CType {
    /// The name in the JSON and the tables: `u32`, `f64`, … or the payload's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::U8 => "u8",
            Self::U16 => "u16",
            Self::U32 => "u32",
            Self::U64 => "u64",
            Self::I32 => "i32",
            Self::I64 => "i64",
            Self::F64 => "f64",
            Self::Payload(name) => name,
        }
    }

    /// The C spelling (`<stdint.h>` types; a payload is its `Encircle<Name>` struct).
    pub fn c_name(self) -> String {
        match self {
            Self::U8 => "uint8_t".into(),
            Self::U16 => "uint16_t".into(),
            Self::U32 => "uint32_t".into(),
            Self::U64 => "uint64_t".into(),
            Self::I32 => "int32_t".into(),
            Self::I64 => "int64_t".into(),
            Self::F64 => "double".into(),
            Self::Payload(name) => c_struct_name(name),
        }
    }
}

impl Serialize for CType {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// The C struct of payload `name`: `EncircleSetpoint`.
pub fn c_struct_name(name: &str) -> String {
    format!("Encircle{name}")
}

/// A Rust type that is a field of a payload, or the elements of one: its C type, and how many
/// elements it holds. Arrays flatten (`[f64; 2]` is two `f64`).
pub trait CField {
    const TYPE: CType;
    const COUNT: usize;
}

macro_rules! scalar_fields {
    ($($t:ty => $c:ident),* $(,)?) => {
        $(impl CField for $t {
            const TYPE: CType = CType::$c;
            const COUNT: usize = 1;
        })*
    };
}

scalar_fields!(u8 => U8, u16 => U16, u32 => U32, u64 => U64, i32 => I32, i64 => I64, f64 => F64);

impl<T: CField, const N: usize> CField for [T; N] {
    const TYPE: CType = T::TYPE;
    const COUNT: usize = N * T::COUNT;
}

/// One field of a payload as laid out in memory.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    /// Bytes: `count` elements of `type`.
    pub size: usize,
    #[serde(rename = "type")]
    pub ty: CType,
    /// Elements: 1 for a scalar, the length of an array.
    pub count: usize,
}

/// One payload: its names, size, alignment and fields in memory order.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct PayloadLayout {
    /// The Rust (and C, after `Encircle`) name.
    pub name: &'static str,
    /// The iceoryx2 type name a service of this payload carries: a peer must use exactly this.
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<FieldLayout>,
}

/// A payload of the contract: a `#[repr(C)]` [`ZeroCopySend`] type whose fields the table lists.
pub trait Payload: ZeroCopySend + core::fmt::Debug + Sized + 'static {
    /// The Rust name.
    const NAME: &'static str;
    /// The fields, in declaration (= memory) order.
    fn fields() -> Vec<FieldLayout>;

    /// The iceoryx2 type name, as the type declares it (`#[type_name(...)]`).
    fn type_name() -> &'static str {
        // SAFETY: `type_name` is unsafe for its implementors, who must return a name unique to
        // the layout; calling it has no precondition.
        unsafe { <Self as ZeroCopySend>::type_name() }
    }

    fn layout() -> PayloadLayout {
        PayloadLayout {
            name: Self::NAME,
            type_name: <Self as Payload>::type_name(),
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: Self::fields(),
        }
    }
}

/// The layout of field `name` of `S`, typed by the accessor `_field` (never called: it only
/// names the field's type, so that its size and C type come from the compiler).
fn field<S, F: CField>(name: &'static str, offset: usize, _field: fn(&S) -> &F) -> FieldLayout {
    FieldLayout {
        name,
        offset,
        size: size_of::<F>(),
        ty: F::TYPE,
        count: F::COUNT,
    }
}

/// Declares a payload's fields once: their offsets, sizes and types come from the compiler. A
/// field missing here leaves a hole the test `every_payload_is_tiled_by_its_fields` finds.
macro_rules! payload {
    ($t:ident { $($f:ident),* $(,)? }) => {
        impl CField for $t {
            const TYPE: CType = CType::Payload(stringify!($t));
            const COUNT: usize = 1;
        }
        impl Payload for $t {
            const NAME: &'static str = stringify!($t);
            fn fields() -> Vec<FieldLayout> {
                vec![$(field(stringify!($f), offset_of!($t, $f), |s: &$t| &s.$f)),*]
            }
        }
    };
}

payload!(TargetState {
    x,
    y,
    vx,
    vy,
    ax,
    ay
});
payload!(UavState {
    x,
    y,
    vx,
    vy,
    theta,
    speed,
    applied,
    setpoint_tick,
    setpoint_mpc_tick,
    stamp_tick,
    flags,
    dropped_setpoints,
});
payload!(StateHeader {
    tick,
    t_ns,
    wake_ns,
    publish_ns,
    ideal_ns,
    n,
    run_flags,
    target,
});
payload!(Setpoint {
    uav,
    kind,
    reply_tick,
    seq,
    tick,
    mpc_tick,
    state_publish_ns,
    release_ns,
    finish_ns,
    publish_ns,
    solve_ns,
    status,
    iterations,
    cmd,
    v,
    phi_di,
    input,
    lead,
    lag,
    absent,
    flags,
});
payload!(FaultCommand {
    kind,
    uav,
    at_ns,
    duration_ns,
    seed,
    params,
    source,
    _reserved,
    sent_ns,
});
payload!(LifecycleEvent {
    kind,
    uav,
    pid,
    signal,
    exit_code,
    far_agents,
    at_ns,
    duration_ns,
    sent_ns,
});

/// Every payload, nested ones before those that hold them (the order a C header needs).
pub fn payloads() -> Vec<PayloadLayout> {
    vec![
        TargetState::layout(),
        UavState::layout(),
        StateHeader::layout(),
        Setpoint::layout(),
        FaultCommand::layout(),
        LifecycleEvent::layout(),
    ]
}

/// The value of a [`Constant`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Value {
    Int(u64),
    Float(f64),
}

/// A named constant of `msg`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constant {
    pub name: &'static str,
    pub value: Value,
    /// The type a C reader compares it with.
    pub ty: CType,
}

macro_rules! constants {
    ($($name:ident: $ty:ident => $value:expr),* $(,)?) => {
        vec![$(Constant { name: stringify!($name), value: $value, ty: CType::$ty }),*]
    };
}

/// The constants of `msg`: sentinels and the bounds of a valid state.
pub fn constants() -> Vec<Constant> {
    constants![
        MAX_UAVS: U32 => Value::Int(MAX_UAVS as u64),
        NO_SETPOINT: U64 => Value::Int(NO_SETPOINT),
        NO_UAV: U32 => Value::Int(u64::from(NO_UAV)),
        PLANT: U32 => Value::Int(u64::from(PLANT)),
        MAX_POSITION: F64 => Value::Float(MAX_POSITION),
        MAX_SPEED: F64 => Value::Float(MAX_SPEED),
    ]
}

/// A module of named values in `msg`: bits of one field, or the event ids of one service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Group {
    /// The key in the JSON's `flags`: `uav`, `run`, `setpoint`, `control`, `fault_source`.
    pub key: &'static str,
    /// The Rust module (`msg::flags`).
    pub module: &'static str,
    /// What the values are for.
    pub about: &'static str,
    pub values: Vec<(&'static str, u64)>,
}

macro_rules! group {
    ($key:literal, $module:ident, $about:literal: $($name:ident),* $(,)?) => {
        Group {
            key: $key,
            module: concat!("msg::", stringify!($module)),
            about: $about,
            values: vec![$((stringify!($name), $module::$name as u64)),*],
        }
    };
}

/// Every flag module, and the other modules of named values.
pub fn flag_groups() -> Vec<Group> {
    vec![
        group!("uav", flags, "bits of UavState.flags":
            ACTIVE, FAILSAFE, STALE_SETPOINT, INVALID_SETPOINT, INVALID_STATE, REMOVED, NEAR_MISS,
            LANDING, LANDED),
        group!("run", run_flags, "bits of StateHeader.run_flags": END, LOCKSTEP, WAITING),
        group!("setpoint", setpoint_flags, "bits of Setpoint.flags":
            HOLD, FALLBACK, DELAYED_STATE, DROPPED_STATE, WAITING, FAST_PATH),
        group!("control", control, "event ids of the control service": START, STOP, SHUTDOWN),
        group!("fault_source", fault_source, "values of FaultCommand.source": TIMELINE, INJECT),
    ]
}

/// A `#[repr(u32)]` enum of `msg` carried as a `u32` field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnumDef {
    pub name: &'static str,
    /// The field that carries it.
    pub field: &'static str,
    /// Variant names (as Rust spells them) and wire values.
    pub values: Vec<(String, u32)>,
}

/// The enum `E` with every variant in `all`, its wire value given by `value`.
fn enum_def<E: core::fmt::Debug + Copy>(
    field: &'static str,
    all: &[E],
    value: fn(E) -> u32,
) -> EnumDef {
    let path = core::any::type_name::<E>();
    EnumDef {
        name: path.rsplit("::").next().unwrap_or(path),
        field,
        values: all.iter().map(|v| (format!("{v:?}"), value(*v))).collect(),
    }
}

/// Every variant of [`SetpointKind`]. The match fails to compile when a variant is added, as a
/// reminder to list it.
fn setpoint_kinds() -> [SetpointKind; 3] {
    use SetpointKind::*;
    let _every_variant_listed = |k: SetpointKind| match k {
        Inner | Mpc | Skip => (),
    };
    [Inner, Mpc, Skip]
}

/// Every variant of [`SolveStatus`] (see [`setpoint_kinds`]).
fn solve_statuses() -> [SolveStatus; 7] {
    use SolveStatus::*;
    let _every_variant_listed = |s: SolveStatus| match s {
        Solved | AlmostSolved | Infeasible | MaxIterations | MaxTime | NumericalError
        | InvalidInput => (),
    };
    [
        Solved,
        AlmostSolved,
        Infeasible,
        MaxIterations,
        MaxTime,
        NumericalError,
        InvalidInput,
    ]
}

/// Every enum carried on the wire, with its values.
pub fn enums() -> Vec<EnumDef> {
    vec![
        enum_def("Setpoint.kind", &setpoint_kinds(), |k| k as u32),
        enum_def("Setpoint.status", &solve_statuses(), |s| s as u32),
        enum_def("FaultCommand.kind", &FaultKind::ALL, FaultKind::code),
        enum_def("LifecycleEvent.kind", &LifecycleKind::ALL, |k| k as u32),
    ]
}

/// Where a run's iceoryx2 domain keeps its files on this host, for this process's user.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DomainFiles {
    /// The effective uid the domain belongs to: another user's processes cannot join it.
    pub uid: u32,
    /// The user's runtime root ([`crate::paths::RuntimeRoot`]).
    pub runtime_root: String,
    /// The domain id (12 hex digits of the user and the key, [`crate::paths::domain_id`]).
    pub id: String,
    /// iceoryx2's file prefix (`/dev/shm/<prefix>*`, and in socket names).
    pub prefix: String,
    /// iceoryx2's root directory, the run's [`RunDir`] (with a trailing `/`).
    pub root: String,
}

impl DomainFiles {
    /// The files of domain `key` (a run id, or `<run id>.far` for the far side of a link).
    pub fn of(key: &str) -> Self {
        Self::of_id(&crate::paths::domain_id(key))
    }

    /// The files of the domain with this id ([`crate::paths::domain_id`]).
    pub fn of_id(id: &str) -> Self {
        Self {
            uid: crate::private::euid(),
            runtime_root: crate::paths::RuntimeRoot::path().display().to_string(),
            id: id.into(),
            prefix: prefix_of_id(id),
            root: RunDir::of_id(id).iceoryx2_root(),
        }
    }
}

/// The file prefix of a domain's resources in `/dev/shm`: `iox2_e`, the domain id of the key for
/// this user ([`crate::paths::domain_id`]) and `_`. It is short because iceoryx2 puts the prefix
/// into Unix socket paths too, which hold at most 107 bytes.
pub fn file_prefix(key: &str) -> String {
    prefix_of_id(&crate::paths::domain_id(key))
}

/// The file prefix of the domain with this id.
pub fn prefix_of_id(id: &str) -> String {
    format!("iox2_e{id}_")
}

/// A list of named items that serialises as a JSON object, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Named<T>(pub Vec<(String, T)>);

impl<T: Serialize> Serialize for Named<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

/// The whole contract of one run of this build: the JSON of `encircle contract --json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Contract {
    pub version: &'static str,
    /// The run the services are named for; `None`: the names keep `<run>`.
    pub run_id: Option<String>,
    /// The run's files; `None` without a run id.
    pub domain: Option<DomainFiles>,
    /// What the service parameters were computed for.
    pub shape: RunShape,
    pub constants: Named<Value>,
    pub flags: Named<Named<u64>>,
    pub enums: Named<Named<u32>>,
    pub payloads: Vec<PayloadLayout>,
    pub services: Vec<ServiceEntry>,
}

impl Contract {
    /// The contract of a run of `shape`, named for `run_id` when given.
    pub fn new(run_id: Option<&str>, shape: RunShape) -> Self {
        let named =
            |v: Vec<(&str, u64)>| Named(v.into_iter().map(|(k, v)| (k.into(), v)).collect());
        Self {
            version: VERSION,
            run_id: run_id.map(String::from),
            domain: run_id.map(DomainFiles::of),
            shape,
            constants: Named(
                constants()
                    .into_iter()
                    .map(|c| (c.name.into(), c.value))
                    .collect(),
            ),
            flags: Named(
                flag_groups()
                    .into_iter()
                    .map(|g| (g.key.into(), named(g.values)))
                    .collect(),
            ),
            enums: Named(
                enums()
                    .into_iter()
                    .map(|e| (e.name.into(), Named(e.values)))
                    .collect(),
            ),
            payloads: payloads(),
            services: shape.services(run_id.unwrap_or(RUN_PLACEHOLDER)),
        }
    }
}

#[cfg(test)]
mod tests;
