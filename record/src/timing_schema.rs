//! The JSON schemas of the `/summary`'s timing figures. Their types live in
//! `encircle_runtime::timing`, which does not derive schemas (the real-time crates stay free of
//! schemars): these structs mirror them field for field, for the schema only, and a test checks
//! that they list exactly the fields the real types write.

use schemars::JsonSchema;

/// `encircle_runtime::timing::LatencySummary`: the figures of a latency histogram, ns.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub(crate) struct LatencySummary {
    count: u64,
    min_ns: u64,
    p50_ns: u64,
    p99_ns: u64,
    p999_ns: u64,
    max_ns: u64,
    /// values over the histogram's range (counted at its maximum)
    overflows: u64,
}

/// `encircle_runtime::timing::LoopSummary`.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub(crate) struct LoopSummary {
    releases: u64,
    responses: u64,
    misses: u64,
    /// of `misses`, those whose window the plant cut short
    plant_late: u64,
    response: LatencySummary,
    /// release ticks of the first misses
    first_misses: Vec<u64>,
}

/// `encircle_runtime::timing::AgentTimingSummary`.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub(crate) struct AgentTimingSummary {
    uav: usize,
    mpc: LoopSummary,
    inner: LoopSummary,
    solve: LatencySummary,
    /// state publish → the monitor's receipt of the setpoint, on the plant host's clock
    round_trip: LatencySummary,
    /// the round trip less the agent's own time
    transport: LatencySummary,
    /// the agent ran on the far side of a link
    far: bool,
    dropped_setpoints: u64,
    removed_ticks: u64,
    skips: u64,
}

/// `encircle_runtime::timing::PlantTimingSummary`.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub(crate) struct PlantTimingSummary {
    ticks: u64,
    /// wake time minus ideal tick time (realtime mode)
    lateness: LatencySummary,
    overruns: u64,
    unseen_ticks: u64,
    /// the first gaps of unseen ticks, [first, last] each (left out when none)
    #[serde(default)]
    first_unseen: Vec<[u64; 2]>,
}

/// `encircle_runtime::timing::TimingSummary`.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub(crate) struct TimingSummary {
    agents: Vec<AgentTimingSummary>,
    plant: PlantTimingSummary,
    mpc_releases: u64,
    mpc_misses: u64,
    inner_releases: u64,
    inner_misses: u64,
    dropped_setpoints: u64,
    /// releases due in ticks the monitor never saw: undecided
    unseen_mpc_releases: u64,
    unseen_inner_releases: u64,
}
