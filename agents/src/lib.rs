//! # encircle-agents
//!
//! The controllers of an Encircle run, kept apart from the transport: [`geometry`] (polar state,
//! angle-sorted neighbours, the adaptive law), [`lmpc`] (feedback linearisation and the condensed
//! LMPC), [`nmpc`] (Gauss-Newton SQP on the unicycle), and the thin task in [`agent`] that wires a
//! plain [`agent::Controller`] to the services, and [`host`], which runs many controllers in one
//! process on a thread pool.

pub mod agent;
pub mod geometry;
pub mod host;
pub mod lmpc;
pub mod nmpc;
#[cfg(test)]
mod test_support;
