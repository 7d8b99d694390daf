//! The run's record (docs/ARCHITECTURE.md §6): one MCAP file of JSON messages, one JSON schema
//! per channel, the swarm's states and setpoints as one message per tick each
//! ([`SwarmStateMsg`], [`SwarmSetpointMsg`]), written in compressed chunks so that a crash of the writer still leaves a
//! complete MCAP file, readable by any reader up to its last chunk. Messages are in log-time
//! order; both their times are sim time. Only the recorder process writes it, never a plant or
//! agent loop.
//!
//! Every channel's schema is derived from the struct that writes its messages ([`schema`]), so
//! schema and messages cannot drift (the Foxglove channels carry Foxglove's official schemas,
//! record/schemas/foxglove/); the [`reader`] reads the messages back through the same
//! types. [`metrics`] holds the control metrics of the summary, [`table`] the timing table that
//! `run` and `report` print from it.

use std::path::PathBuf;

use encircle_runtime::timing::Loop;

pub mod expect;
pub mod metrics;
mod msg;
pub mod reader;
mod sink;
mod swarm;
pub mod table;
mod writer;

pub use msg::{
    schema, EventClass, EventKind, EventSource, FaultEvent, FaultReport, HostFault, HostReport,
    JitterMsg, MissCauseCount, MissMsg, PoseMsg, PosesMsg, Reaction, RunInfo, SetpointMsg,
    StateMsg, Summary, TargetMsg, TimingMsg, UavRef, POSES_SCHEMA, POSE_SCHEMA, SUMMARY_REACTIONS,
};
pub use reader::{read_messages, read_summary, Message, Parser, ReadError, Record};
pub use swarm::{HeldColumns, KindName, SwarmSetpointMsg, SwarmStateMsg};
pub use writer::{LogClock, Recorder, CHUNK_SIZE, FLUSH_EVERY_NS};

/// [`SwarmStateMsg`], every plant tick: every UAV.
pub const SWARM_STATE_TOPIC: &str = "/swarm/state";
/// [`SwarmSetpointMsg`]: the setpoints received since the previous state tick, written before
/// the next one (or a flush, or the end).
pub const SWARM_SETPOINT_TOPIC: &str = "/swarm/setpoint";
/// `/uav/<i>/state`: [`StateMsg`] of UAV `i`, every plant tick, on the live Foxglove server
/// only (the record holds [`SWARM_STATE_TOPIC`]).
pub fn state_topic(i: usize) -> String {
    format!("/uav/{i}/state")
}
/// `/uav/<i>/setpoint`: [`SetpointMsg`], every setpoint of agent `i`, on the live Foxglove
/// server only (the record holds [`SWARM_SETPOINT_TOPIC`]).
pub fn setpoint_topic(i: usize) -> String {
    format!("/uav/{i}/setpoint")
}
/// `/timing/<loop>/<i>`: [`TimingMsg`], once per simulated second.
pub fn timing_topic(lp: Loop, i: usize) -> String {
    format!("/timing/{}/{i}", lp.as_str())
}
/// [`JitterMsg`], every plant tick of a realtime run.
pub const JITTER_TOPIC: &str = "/plant/jitter";
/// [`MissMsg`]: each deadline miss with its causal breakdown (docs/ARCHITECTURE.md §3.8).
pub const MISS_TOPIC: &str = "/miss";
/// [`TargetMsg`], every plant tick.
pub const TARGET_TOPIC: &str = "/target";
/// [`RunInfo`], the first message.
pub const RUN_TOPIC: &str = "/run";
/// Foxglove's 3D panel shows `foxglove.PosesInFrame` without set-up.
pub const POSES_TOPIC: &str = "/swarm/poses";
pub const TARGET_POSE_TOPIC: &str = "/target/pose";
/// [`Summary`], the last message.
pub const SUMMARY_TOPIC: &str = "/summary";
/// [`FaultEvent`]: injections, process events and reactions (docs/ARCHITECTURE.md §5, §6).
pub const FAULT_TOPIC: &str = "/fault";

/// Why the record could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The MCAP writer or reader failed (for a reader: not an MCAP file, or damaged).
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
}
