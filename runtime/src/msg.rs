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

/// The largest |x|, |y| (m, from the world origin) a valid state may hold. Beyond it, a value is
/// garbage: agents treat the UAV as absent.
pub const MAX_POSITION: f64 = 1.0e4;
/// The largest |vx|, |vy| (m/s) a valid state may hold.
pub const MAX_SPEED: f64 = 1.0e3;

/// "No UAV": a [`Setpoint`] neighbour field without a neighbour, or a [`FaultCommand`] for all.
pub const NO_UAV: u32 = u32::MAX;
/// [`FaultCommand::uav`] of an event about the plant process.
pub const PLANT: u32 = u32::MAX - 1;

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
#[type_name("encircle::msg::UavState::v2")]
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
    /// The tick at which this UAV's entry was measured. It equals the sample's tick unless the
    /// sensor is stuck: a frozen stamp marks a stale entry.
    pub stamp_tick: u64,
    /// Bits of [`flags`].
    pub flags: u32,
    /// Setpoints of this UAV the plant discarded on purpose (an injected `setpoint_drop`), since
    /// the plant started.
    pub dropped_setpoints: u32,
}

impl UavState {
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }
    /// Whether the measured values are usable: finite, within [`MAX_POSITION`] and [`MAX_SPEED`].
    pub fn is_valid(&self) -> bool {
        let ok = |v: f64, max: f64| v.is_finite() && v.abs() <= max;
        ok(self.x, MAX_POSITION)
            && ok(self.y, MAX_POSITION)
            && ok(self.vx, MAX_SPEED)
            && ok(self.vy, MAX_SPEED)
            && self.theta.is_finite()
            && self.speed.is_finite()
    }
    /// Whether an agent may use this UAV as a neighbour in the sample of `tick`: active, not
    /// removed or flagged invalid, with valid values measured at `tick` (not stuck).
    pub fn is_live(&self, tick: u64) -> bool {
        self.has(flags::ACTIVE)
            && !self.has(flags::REMOVED | flags::INVALID_STATE)
            && self.stamp_tick == tick
            && self.is_valid()
    }
}

/// The swarm state, published by the plant every tick on the `state` service.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::SwarmState::v2")]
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
    /// No new command: the agent answers tick `reply_tick` without one (its state sample was
    /// dropped or is delayed). The plant keeps the held command; in lockstep it counts the answer.
    Skip = 2,
}

/// Agent-side reactions in [`Setpoint::flags`].
pub mod setpoint_flags {
    /// The agent's own state was invalid or stale: this is its last good command, held.
    pub const HOLD: u32 = 1 << 0;
    /// The solver failed or ran out of time: the command holds the orbit (a safe fallback).
    pub const FALLBACK: u32 = 1 << 1;
    /// The state this setpoint was computed from came late (an injected `state_delay`).
    pub const DELAYED_STATE: u32 = 1 << 2;
    /// The state sample of `reply_tick` was dropped (an injected `state_drop`).
    pub const DROPPED_STATE: u32 = 1 << 3;
}

/// A command from agent `uav` to the plant, on the `setpoint/<uav>` service.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::Setpoint::v2")]
pub struct Setpoint {
    pub uav: u32,
    /// [`SetpointKind`] as u32.
    pub kind: u32,
    /// The newest state tick the agent had read when it sent this: the tick it answers. Equal to
    /// `tick` unless the state came late.
    pub reply_tick: u64,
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
    /// What the solver of `mpc_tick` was given: own r, φ, and the gaps Δlead, Δlag (rad). Never
    /// anything but finite: invalid data does not reach a solver.
    pub input: [f64; 4],
    /// The neighbours used at `mpc_tick` ([`NO_UAV`] when alone).
    pub lead: u32,
    pub lag: u32,
    /// UAVs treated as absent at `mpc_tick`: removed, invalid or stale.
    pub absent: u32,
    /// Bits of [`setpoint_flags`].
    pub flags: u32,
}

impl Setpoint {
    pub fn is_mpc(&self) -> bool {
        self.kind == SetpointKind::Mpc as u32
    }
    pub fn is_skip(&self) -> bool {
        self.kind == SetpointKind::Skip as u32
    }
}

/// Fault kinds of [`FaultCommand::kind`] (DESIGN §5). Kinds below 100 are injections; kinds from
/// 100 are events the launcher reports about its processes.
pub mod fault_kind {
    pub const AGENT_CRASH: u32 = 1;
    pub const AGENT_STALL: u32 = 2;
    /// params[0]: probability.
    pub const SETPOINT_DROP: u32 = 3;
    /// params[0]: probability.
    pub const STATE_DROP: u32 = 4;
    /// params[0]: delay (s), params[1]: jitter (s, uniform in [0, jitter]).
    pub const SETPOINT_DELAY: u32 = 5;
    /// params[0]: delay (s), params[1]: jitter (s).
    pub const STATE_DELAY: u32 = 6;
    /// params[0]: σ of position (m), params[1]: σ of velocity (m/s).
    pub const SENSOR_NOISE: u32 = 7;
    /// params[0], params[1]: bias of x, y (m).
    pub const SENSOR_BIAS: u32 = 8;
    pub const SENSOR_STUCK: u32 = 9;
    /// params[0]: 0 = NaN, 1 = +inf, 2 = out of range.
    pub const GARBAGE: u32 = 10;
    /// params[0], params[1]: force Fx, Fy (N); params[2]: profile, 0 = step, 1 = 1 − cos.
    pub const WIND_GUST: u32 = 11;
    pub const PLANT_CRASH: u32 = 12;
    /// The link between two sides of a deployment carries nothing for the duration (the near
    /// side's tunnel stops relaying, both ways).
    pub const LINK_CUT: u32 = 13;
    /// The launcher saw a process end. `uav` is the UAV, or [`super::PLANT`]; params[0] is the
    /// signal (or −exit code); params[1] the pid.
    pub const PROCESS_EXIT: u32 = 100;
    /// The launcher restarted a process. params[1]: the new pid.
    pub const PROCESS_RESTART: u32 = 101;
    /// A tunnel stopped carrying (an injected `link_cut`). `uav` is [`super::NO_UAV`].
    pub const LINK_DOWN: u32 = 102;
    /// A tunnel carries again.
    pub const LINK_UP: u32 = 103;
    /// The far side of a deployment is up: its agents subscribed and its tunnel runs. The far
    /// launcher repeats it until the first state arrives; the near launcher starts the plant on it.
    /// params[0]: the far side's agents.
    pub const SIDE_READY: u32 = 104;

    /// The scenario name of a kind.
    pub fn name(kind: u32) -> &'static str {
        match kind {
            AGENT_CRASH => "agent_crash",
            AGENT_STALL => "agent_stall",
            SETPOINT_DROP => "setpoint_drop",
            STATE_DROP => "state_drop",
            SETPOINT_DELAY => "setpoint_delay",
            STATE_DELAY => "state_delay",
            SENSOR_NOISE => "sensor_noise",
            SENSOR_BIAS => "sensor_bias",
            SENSOR_STUCK => "sensor_stuck",
            GARBAGE => "garbage",
            WIND_GUST => "wind_gust",
            PLANT_CRASH => "plant_crash",
            LINK_CUT => "link_cut",
            PROCESS_EXIT => "process_exit",
            PROCESS_RESTART => "process_restart",
            LINK_DOWN => "link_down",
            LINK_UP => "link_up",
            SIDE_READY => "side_ready",
            _ => "unknown",
        }
    }
}

/// Where a [`FaultCommand`] came from.
pub mod fault_source {
    /// The scenario's `[[fault]]` timeline (also sent by the launcher, for the record).
    pub const TIMELINE: u32 = 0;
    /// `encircle inject`.
    pub const INJECT: u32 = 1;
    /// The launcher, about its processes.
    pub const LAUNCHER: u32 = 2;
    /// A tunnel, about its link.
    pub const LINK: u32 = 3;
}

/// A fault on the `fault` service (injector → plant, agents and monitor), or a process event
/// from the launcher. Receivers apply an injection over sim time `[at_ns, at_ns + duration_ns)`.
/// A live injection (`source` = [`fault_source::INJECT`]) starts "now": each receiver re-bases
/// `at_ns` to its own sim time when the command arrives (the injector cannot know it).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::FaultCommand::v2")]
pub struct FaultCommand {
    /// A [`fault_kind`].
    pub kind: u32,
    /// Target UAV, [`NO_UAV`] for all, or [`PLANT`].
    pub uav: u32,
    /// Sim time of the start, ns.
    pub at_ns: u64,
    pub duration_ns: u64,
    /// Seed of the fault's random draws (drops, noise, jitter).
    pub seed: u64,
    /// Kind-specific parameters, see [`fault_kind`].
    pub params: [f64; 4],
    /// A [`fault_source`].
    pub source: u32,
    pub _reserved: u32,
    /// CLOCK_MONOTONIC when sent, ns.
    pub sent_ns: u64,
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
