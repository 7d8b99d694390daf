//! # encircle-runtime
//!
//! The transport contract of an Encircle run (DESIGN §2), its clocks (§3), timing bookkeeping and
//! the scenario file (§7). The plant, the agents and the tools build on this crate; it depends on
//! none of them.
//!
//! - [`msg`]: the `#[repr(C)]` shared-memory payloads, with versioned type names.
//! - [`service`]: the run's domain, its services and ports, and the WaitSet-based [`service::react`] loop.
//! - [`clock`]: the [`clock::Clock`] trait, a monotonic realtime clock and a lockstep clock.
//! - [`timing`]: latency histograms.
//! - [`scenario`]: the typed, validated scenario.
//! - [`fault`]: the faults in force in a process, with seeded random streams.

pub mod clock;
pub mod fault;
pub mod msg;
pub mod rt;
pub mod scenario;
pub mod service;
pub mod timing;

pub use iceoryx2::prelude::ZeroCopySend;
