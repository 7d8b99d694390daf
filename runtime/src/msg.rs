//! The shared-memory payloads of the transport contract (DESIGN §2).
//!
//! Every type here is `#[repr(C)]`, fixed-size and [`ZeroCopySend`]: no pointers, no heap. Each
//! carries a versioned type name, so that two builds with different layouts refuse to connect
//! (`IncompatibleTypes`) instead of misreading memory. Change a layout, bump its `vN`.

use iceoryx2::prelude::*;

/// The largest swarm a run can hold. It bounds the state sample, which stays one zero-copy buffer
/// whatever N is.
pub const MAX_UAVS: usize = 1024;

/// [`UavState::setpoint_tick`] before the plant has taken any setpoint of the UAV.
pub const NO_SETPOINT: u64 = u64::MAX;

/// Per-UAV flags in [`UavState::flags`].
pub mod flags {
    /// The slot holds a vehicle of this run (set for `i < n`).
    pub const ACTIVE: u32 = 1 << 0;
    /// The plant has put the UAV in failsafe: it hovers at its current position.
    pub const FAILSAFE: u32 = 1 << 1;
    /// The newest setpoint of this UAV is older than the setpoint timeout.
    pub const STALE_SETPOINT: u32 = 1 << 2;
    /// The plant rejected the newest setpoint (non-finite or out of range).
    pub const INVALID_SETPOINT: u32 = 1 << 3;
    /// The published state is invalid (non-finite); agents treat the UAV as absent.
    pub const INVALID_STATE: u32 = 1 << 4;
    /// The UAV has been removed from the formation (declared dead).
    pub const REMOVED: u32 = 1 << 5;
}

/// Run-level flags in [`SwarmState::run_flags`].
pub mod run_flags {
    /// This is the last sample of the run: subscribers finish and exit.
    pub const END: u32 = 1 << 0;
    /// The run is in lockstep mode: the plant waits for every live agent each tick.
    pub const LOCKSTEP: u32 = 1 << 1;
}

/// Kinematics of the target, in the world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::TargetState::v1")]
pub struct TargetState {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub ax: f64,
    pub ay: f64,
}

/// One vehicle's state, as the plant publishes it.
///
/// The Qball-X4 uses `x, y, vx, vy`; the unicycle also fills `theta` (heading) and `speed`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::UavState::v1")]
pub struct UavState {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub theta: f64,
    pub speed: f64,
    /// The command the plant applied over the last tick (`Xd, Yd`, or `ω, a`).
    pub applied: [f64; 2],
    /// The state tick of the newest setpoint the plant has taken ([`NO_SETPOINT`] before the
    /// first). The setpoint based on tick k met its inner-loop deadline iff the sample of tick
    /// k + 1 shows `setpoint_tick ≥ k`.
    pub setpoint_tick: u64,
    /// The MPC release tick held by that setpoint ([`NO_SETPOINT`] before the first).
    pub setpoint_mpc_tick: u64,
    /// Bits of [`flags`].
    pub flags: u32,
    pub _reserved: u32,
}

impl UavState {
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }
    /// Whether an agent may use this UAV as a neighbour: active, not removed, valid and finite.
    pub fn is_live(&self) -> bool {
        self.has(flags::ACTIVE)
            && !self.has(flags::REMOVED | flags::INVALID_STATE)
            && [self.x, self.y, self.vx, self.vy]
                .iter()
                .all(|v| v.is_finite())
    }
}

/// The swarm state, published by the plant every tick on the `state` service.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::SwarmState::v1")]
pub struct SwarmState {
    /// Tick number k; the sample describes the swarm at sim time k·T.
    pub tick: u64,
    /// Sim time, ns.
    pub t_ns: u64,
    /// CLOCK_MONOTONIC time at which the plant woke for this tick, ns.
    pub wake_ns: u64,
    /// CLOCK_MONOTONIC time just before the sample was sent, ns.
    pub publish_ns: u64,
    /// The plant's ideal time for this tick on CLOCK_MONOTONIC (realtime mode), ns.
    pub ideal_ns: u64,
    /// Number of UAV slots in use (`uavs[..n]`).
    pub n: u32,
    /// Bits of [`run_flags`].
    pub run_flags: u32,
    pub target: TargetState,
    pub uavs: [UavState; MAX_UAVS],
}

impl SwarmState {
    /// The UAVs of this run.
    pub fn active(&self) -> &[UavState] {
        &self.uavs[..(self.n as usize).min(MAX_UAVS)]
    }
    pub fn is_end(&self) -> bool {
        self.run_flags & run_flags::END != 0
    }
}

impl Default for SwarmState {
    fn default() -> Self {
        Self {
            tick: 0,
            t_ns: 0,
            wake_ns: 0,
            publish_ns: 0,
            ideal_ns: 0,
            n: 0,
            run_flags: 0,
            target: TargetState::default(),
            uavs: [UavState::default(); MAX_UAVS],
        }
    }
}

/// Which loop produced a [`Setpoint`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SetpointKind {
    /// An inner-loop setpoint: feedback linearisation with the held MPC input.
    Inner = 0,
    /// The setpoint of an MPC release (tick k with k mod 10 = phase).
    Mpc = 1,
}

/// A command from agent `uav` to the plant, on the `setpoint/<uav>` service.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::Setpoint::v1")]
pub struct Setpoint {
    pub uav: u32,
    /// [`SetpointKind`] as u32.
    pub kind: u32,
    /// Sequence number of this agent's setpoints, from 0.
    pub seq: u64,
    /// The state tick this setpoint was computed from.
    pub tick: u64,
    /// The release tick of the MPC solution the command holds.
    pub mpc_tick: u64,
    /// CLOCK_MONOTONIC: when the plant published the state of `tick`, ns (copied from it, so that
    /// any reader can compute the response time `publish_ns − state_publish_ns`).
    pub state_publish_ns: u64,
    /// CLOCK_MONOTONIC: when the agent woke on the state of `tick`, ns.
    pub release_ns: u64,
    /// CLOCK_MONOTONIC: when the computation finished, ns.
    pub finish_ns: u64,
    /// CLOCK_MONOTONIC: just before send, ns.
    pub publish_ns: u64,
    /// Wall time spent in the MPC solver for `mpc_tick`, ns (0 for an inner-loop setpoint).
    pub solve_ns: u64,
    /// The solver status of `mpc_tick` (the controller's `SolveStatus` as u32).
    pub status: u32,
    /// Solver iterations of `mpc_tick`.
    pub iterations: u32,
    /// The command: `Xd, Yd` for the Qball-X4, `ω, a` for the unicycle.
    pub cmd: [f64; 2],
    /// The held MPC input (`v1 = r̈, v2 = φ̈` for the LMPC).
    pub v: [f64; 2],
    /// The adaptive angular-speed reference φ_Di at the release.
    pub phi_di: f64,
}

impl Setpoint {
    pub fn is_mpc(&self) -> bool {
        self.kind == SetpointKind::Mpc as u32
    }
}

/// A fault command on the `fault` service (injector → plant and agents). Defined here so that the
/// contract is complete; the fault kinds are documented with the injector.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::FaultCommand::v1")]
pub struct FaultCommand {
    pub kind: u32,
    /// Target UAV, or `u32::MAX` for all.
    pub uav: u32,
    pub start_ns: u64,
    pub duration_ns: u64,
    pub params: [f64; 4],
}

/// Event ids on the `control` event service (launcher → all).
pub mod control {
    /// Begin the run (the plant publishes tick 0).
    pub const START: usize = 1;
    /// Stop commanding; the plant holds every UAV in failsafe.
    pub const STOP: usize = 2;
    /// End every process of the run cleanly.
    pub const SHUTDOWN: usize = 3;
}
