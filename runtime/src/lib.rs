//! # encircle-runtime
//!
//! The transport contract of an Encircle run (docs/ARCHITECTURE.md §2), its clocks (§3), timing
//! bookkeeping and the scenario file (§7). The plant, the agents and the tools build on this crate; it depends on
//! none of them.
//!
//! - [`accept`]: the checks every reader applies to what arrives (hostile input).
//! - [`msg`]: the `#[repr(C)]` shared-memory payloads, with versioned type names.
//! - [`contract`]: the payloads' layouts, the constants and every service's creation parameters,
//!   as data (`encircle contract`, `include/encircle.h`); [`service`] builds from it.
//! - [`service`]: the run's domain, its services and ports, and the WaitSet-based [`service::react`] loop.
//! - [`clock`]: the [`clock::Clock`] trait, a monotonic realtime clock and a lockstep clock.
//! - [`timing`]: latency histograms.
//! - [`scenario`]: the typed, validated scenario; [`deploy`] its hosts.
//! - [`fault`]: the faults in force in a process, with seeded random streams.
//! - [`paths`]: the user's runtime root and the files of a run's directory ([`paths::RunDir`]).
//! - [`private`]: private directories, checked before use, and removal that follows no link.
//! - [`sweep`]: crash hygiene: finds and removes the files of runs whose every process died.
//! - [`wake`]: when the next state sample is due, and whether a reader sleeps and polls for it.

pub mod accept;
pub mod clock;
pub mod contract;
pub mod deploy;
mod diagnose;
pub mod expect;
pub mod fault;
pub mod fmu;
pub mod grid;
pub mod msg;
pub mod paths;
pub mod private;
pub mod rt;
pub mod scenario;
pub mod service;
pub mod sweep;
pub mod timing;
pub mod wake;

pub use iceoryx2::prelude::ZeroCopySend;
