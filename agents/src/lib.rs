//! # encircle-agents
//!
//! The controllers of an Encircle run, kept apart from the transport: [`geometry`] (polar state,
//! angle-sorted neighbours, the adaptive law), [`lmpc`] (feedback linearisation and the condensed
//! LMPC), [`nmpc`] (Gauss-Newton SQP on the unicycle), the plain [`agent::Controller`] of one UAV
//! (state in → setpoint out), and the one [`task`] that wires controllers to the services, for a
//! single agent and for an agent host of many on a thread pool alike.

pub mod agent;
mod delay;
mod fast;
pub use encircle_runtime::geometry;
pub mod liveness;
pub mod lmpc;
pub mod misbehave;
pub mod nmpc;
mod pool;
pub mod respace;
pub mod separation;
pub mod task;
#[cfg(test)]
mod test_support;

pub use task::{run, AgentError, AgentReport, Team};
