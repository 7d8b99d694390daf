//! The shared-memory payloads of the transport contract (docs/ARCHITECTURE.md §2).
//!
//! Every type here is `#[repr(C)]`, fixed-size and [`ZeroCopySend`]: no pointers, no heap. Each
//! carries a versioned type name, so that two builds with different layouts refuse to connect
//! (`IncompatibleTypes`) instead of misreading memory. Change a layout, bump its `vN`.

use iceoryx2::prelude::*;

/// The largest swarm a run can hold. A state sample carries the run's N entries, not this many;
/// the bound sizes the event ids (a UAV index) and a reader's reusable copy ([`SwarmState`]).
pub const MAX_UAVS: usize = 4096;

/// [`UavState::setpoint_tick`] before the plant has taken any setpoint of the UAV.
pub const NO_SETPOINT: u64 = u64::MAX;

/// The largest |x|, |y| (m, from the world origin) a valid state may hold. Beyond it, a value is
/// garbage: agents treat the UAV as absent.
pub const MAX_POSITION: f64 = 1.0e4;
/// The largest |vx|, |vy| (m/s) a valid state may hold.
pub const MAX_SPEED: f64 = 1.0e3;

/// "No UAV": a [`Setpoint`] neighbour field without a neighbour, or a [`FaultCommand`] for all.
pub const NO_UAV: u32 = u32::MAX;
/// [`FaultCommand::uav`] of a fault of the plant process ([`LifecycleEvent::uav`] of an event
/// about it).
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
    /// Another vehicle is closer than `controller.d_min` (the plant's check, every tick).
    pub const NEAR_MISS: u32 = 1 << 6;
    /// The vehicle, in failsafe, is landing (`plant.failsafe = "land"`): it holds where it is
    /// on its way down, still in the airspace, and leaves the formation.
    pub const LANDING: u32 = 1 << 7;
    /// The vehicle is on the ground, out of the airspace: no UAV keeps a distance from it, and
    /// it feels and sheds no wash. A fresh setpoint takes it off (clears the flag).
    pub const LANDED: u32 = 1 << 8;
}

/// Run-level flags in [`SwarmState::run_flags`].
pub mod run_flags {
    /// This is the last sample of the run: subscribers finish and exit.
    pub const END: u32 = 1 << 0;
    /// The run is in lockstep mode: the plant waits for every live agent each tick.
    pub const LOCKSTEP: u32 = 1 << 1;
    /// The tactic has not started (`timing.start`), or a STOP holds it: the agents command a
    /// hover where the vehicles are, flagged [`super::setpoint_flags::WAITING`], and the
    /// monitor counts no MPC release. Clear: encircle.
    pub const WAITING: u32 = 1 << 2;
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
    /// removed, landing, landed or flagged invalid, with valid values measured at `tick` (not
    /// stuck).
    pub fn is_live(&self, tick: u64) -> bool {
        self.has(flags::ACTIVE)
            && !self.has(flags::REMOVED | flags::LANDING | flags::LANDED | flags::INVALID_STATE)
            && self.stamp_tick == tick
            && self.is_valid()
    }
}

/// The header of a state sample: the iceoryx2 user header of the `state` service, whose slice
/// payload holds the N [`UavState`] entries (`n` of them, the run's swarm, and no more).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::StateHeader::v1")]
pub struct StateHeader {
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
    /// Number of UAV entries the sample carries: the length of its slice payload.
    pub n: u32,
    /// Bits of [`run_flags`].
    pub run_flags: u32,
    pub target: TargetState,
}

impl StateHeader {
    pub fn is_end(&self) -> bool {
        self.run_flags & run_flags::END != 0
    }
    /// The tactic is not running at this tick ([`run_flags::WAITING`]).
    pub fn is_waiting(&self) -> bool {
        self.run_flags & run_flags::WAITING != 0
    }
}

/// A whole state sample held in memory: a reader's copy of one off the transport (the monitor's),
/// one read back from a record, or a test's. On the transport a sample is a [`StateHeader`] and
/// its `n` entries; a copy reserves room for [`MAX_UAVS`] once and is reused.
#[derive(Debug, Clone)]
pub struct SwarmState {
    pub head: StateHeader,
    /// The entries the sample carried (a default copy holds `MAX_UAVS`), of which the first
    /// `head.n` are the swarm's.
    pub uavs: Vec<UavState>,
}

impl SwarmState {
    /// The UAVs of this sample.
    pub fn active(&self) -> &[UavState] {
        &self.uavs[..(self.head.n as usize).min(self.uavs.len())]
    }

    /// A copy with no room: a placeholder that does not allocate.
    pub fn empty() -> Self {
        Self {
            head: StateHeader::default(),
            uavs: Vec::new(),
        }
    }

    /// Copies a sample off the transport: its header and its entries (at most [`MAX_UAVS`],
    /// which the reserved room holds without allocating).
    pub fn load(&mut self, head: &StateHeader, uavs: &[UavState]) {
        self.head = *head;
        self.uavs.clear();
        self.uavs
            .extend_from_slice(&uavs[..uavs.len().min(MAX_UAVS)]);
    }
}

// A copy is read like the header it carries (`s.tick`, `s.is_end()`), as the sample itself is.
impl core::ops::Deref for SwarmState {
    type Target = StateHeader;
    fn deref(&self) -> &StateHeader {
        &self.head
    }
}

impl core::ops::DerefMut for SwarmState {
    fn deref_mut(&mut self) -> &mut StateHeader {
        &mut self.head
    }
}

impl Default for SwarmState {
    fn default() -> Self {
        Self {
            head: StateHeader::default(),
            uavs: vec![UavState::default(); MAX_UAVS],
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

/// How the command of an MPC release came about: [`Setpoint::status`] as a type.
///
/// One meaning for every controller. The statuses fall in two groups:
/// - **usable** ([`SolveStatus::is_usable`]): the command comes from the solver's solution or
///   iterate for its release (`Solved`, `AlmostSolved`, `MaxIterations`, `MaxTime`);
/// - **fallback** ([`SolveStatus::is_fallback`]): the solver gave nothing usable and the command
///   is the controller's orbit-holding fallback (`Infeasible`, `NumericalError`, `InvalidInput`).
///
/// `MaxIterations` and `MaxTime` are the controller's own limits on an iterative method (the
/// NMPC's SQP iterations and its time budget), which stop at a usable iterate. A single QP that
/// stops at the QP solver's internal iteration or time limit has no usable iterate: that is
/// `NumericalError`. The LMPC, which solves one QP per release with no budget, therefore never
/// reports `MaxIterations` or `MaxTime`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum SolveStatus {
    /// Solved to full accuracy.
    Solved = 0,
    /// Solved to reduced accuracy; the command is the solution.
    AlmostSolved = 1,
    /// The constraints cannot all hold (e.g. flying towards r_min too fast to stop); the
    /// fallback was used.
    Infeasible = 2,
    /// The controller's iteration limit (NMPC full SQP: `max_iterations` QPs) was reached
    /// without converging; the command is the last iterate, which is usable.
    MaxIterations = 3,
    /// The controller's time budget ran out; the command is the last iterate, which is usable.
    MaxTime = 4,
    /// The QP solver failed numerically, made no progress, or stopped at its own iteration or
    /// time limit without a solution; the fallback was used.
    NumericalError = 5,
    /// The input was not finite (or the UAV sat on the target); no solver was called and the
    /// fallback was used.
    InvalidInput = 6,
}

impl SolveStatus {
    /// Whether the command comes from the solver (a solution, or a usable iterate).
    pub fn is_usable(self) -> bool {
        !self.is_fallback()
    }

    /// Whether the command is the controller's fallback: the solver gave nothing usable.
    pub fn is_fallback(self) -> bool {
        matches!(
            self,
            SolveStatus::Infeasible | SolveStatus::NumericalError | SolveStatus::InvalidInput
        )
    }
}

/// A [`Setpoint::status`] that names no [`SolveStatus`] (a record of another build, or garbage).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownStatus(pub u32);

impl core::fmt::Display for UnknownStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "unknown solver status {}", self.0)
    }
}

impl std::error::Error for UnknownStatus {}

impl TryFrom<u32> for SolveStatus {
    type Error = UnknownStatus;

    fn try_from(v: u32) -> Result<Self, UnknownStatus> {
        use SolveStatus::*;
        [
            Solved,
            AlmostSolved,
            Infeasible,
            MaxIterations,
            MaxTime,
            NumericalError,
            InvalidInput,
        ]
        .into_iter()
        .find(|s| *s as u32 == v)
        .ok_or(UnknownStatus(v))
    }
}

/// Agent-side reactions in [`Setpoint::flags`].
pub mod setpoint_flags {
    /// The agent's own state was invalid or stale: this is its last good command, held.
    pub const HOLD: u32 = 1 << 0;
    /// The command is the controller's fallback, not a usable solution of its release: set
    /// exactly when [`super::Setpoint::is_fallback`] holds.
    pub const FALLBACK: u32 = 1 << 1;
    /// The state this setpoint was computed from came late (an injected `state_delay`).
    pub const DELAYED_STATE: u32 = 1 << 2;
    /// The state sample of `reply_tick` was dropped (an injected `state_drop`).
    pub const DROPPED_STATE: u32 = 1 << 3;
    /// The tactic is not running ([`super::run_flags::WAITING`]): the command is the hover
    /// where the vehicle was when the wait began. Not a fault and not a release.
    pub const WAITING: u32 = 1 << 4;
    /// The MPC solution of `mpc_tick` came from the LMPC's closed form (the unconstrained map,
    /// or with a few rows held active and every slack at 0), verified against every constraint
    /// and the KKT conditions: it is the QP's exact optimum, and clarabel was not called
    /// (`iterations` is 0).
    pub const FAST_PATH: u32 = 1 << 5;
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
    /// The solver status of `mpc_tick`: a [`SolveStatus`] as u32 (read it with
    /// [`Setpoint::solve_status`]).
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
    /// The solver status of `mpc_tick`.
    pub fn solve_status(&self) -> Result<SolveStatus, UnknownStatus> {
        SolveStatus::try_from(self.status)
    }
    /// Whether this setpoint's command did not come from a usable solution of its release: its
    /// status is a fallback ([`SolveStatus::is_fallback`]) or unknown. A skip carries no command
    /// and is never a fallback. The agent sets [`setpoint_flags::FALLBACK`] from this.
    pub fn is_fallback(&self) -> bool {
        !self.is_skip()
            && self
                .solve_status()
                .ok()
                .is_none_or(SolveStatus::is_fallback)
    }
}

/// The kind of an injected fault (docs/ARCHITECTURE.md §5): the `[[fault]] kind` of a scenario,
/// the `KIND` of `encircle inject`, and [`FaultCommand::kind`] on the wire (as its `u32` value,
/// decoded with `TryFrom<u32>` where it arrives). The values are the contract's: never renumber.
/// Each kind's parameters, and which of [`FaultCommand::params`] carries each, are those of its
/// [`crate::fault::FaultSpec`] variant ([`crate::fault::FaultSpec::encode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum FaultKind {
    /// The agent of `uav` is SIGKILLed at `at`.
    AgentCrash = 1,
    /// The agent of `uav` stops for `duration`: it reads and sends nothing.
    AgentStall = 2,
    /// The plant discards each setpoint of `uav` with `probability`.
    SetpointDrop = 3,
    /// The agent of `uav` ignores each state sample with `probability`.
    StateDrop = 4,
    /// Setpoints of `uav` reach the plant `delay` + uniform `jitter` (s) late.
    SetpointDelay = 5,
    /// The agent of `uav` reads each state sample `delay` + uniform `jitter` (s) late.
    StateDelay = 6,
    /// Gaussian noise of `sigma` (m) on the position and `sigma_v` (m/s) on the velocity of
    /// the published state.
    SensorNoise = 7,
    /// A constant `bias` (x, y, m) on the published position.
    SensorBias = 8,
    /// The published state of `uav` freezes, stamp and all.
    SensorStuck = 9,
    /// The published state of `uav` becomes NaN, +inf or out of range (`value`).
    Garbage = 10,
    /// A `force` Fx, Fy (N) on `uav`, with a `profile`: a step, or 1 − cos.
    WindGust = 11,
    /// The plant is SIGKILLed at `at`.
    PlantCrash = 12,
    /// A link of a deployment carries nothing for the duration, both ways: every host's
    /// (`uav` = [`NO_UAV`]: the plant host's tunnel stops relaying), or that of the host that
    /// runs the agent of `uav` (its tunnel stops).
    LinkCut = 13,
    /// The host that runs the agent of `uav` crashes at `at`: its launcher SIGKILLs itself, and
    /// every process it started dies with it. With `[supervisor] restart`, the plant's launcher
    /// starts the host again.
    HostCrash = 14,
}

impl FaultKind {
    /// Every kind, by wire value.
    pub const ALL: [FaultKind; 14] = [
        Self::AgentCrash,
        Self::AgentStall,
        Self::SetpointDrop,
        Self::StateDrop,
        Self::SetpointDelay,
        Self::StateDelay,
        Self::SensorNoise,
        Self::SensorBias,
        Self::SensorStuck,
        Self::Garbage,
        Self::WindGust,
        Self::PlantCrash,
        Self::LinkCut,
        Self::HostCrash,
    ];

    /// The wire value ([`FaultCommand::kind`]).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// Whether the plant applies faults of this kind (docs/PROTOCOL.md §3.8): a plant declares
    /// which of these it applies; the others are the agents', the tunnel's or the launchers'.
    pub const fn is_plant_side(self) -> bool {
        match self {
            Self::SetpointDrop
            | Self::SetpointDelay
            | Self::SensorNoise
            | Self::SensorBias
            | Self::SensorStuck
            | Self::Garbage
            | Self::WindGust
            | Self::PlantCrash => true,
            Self::AgentCrash
            | Self::AgentStall
            | Self::StateDrop
            | Self::StateDelay
            | Self::LinkCut
            | Self::HostCrash => false,
        }
    }

    /// The scenario name (`[[fault]] kind`), as the record writes it.
    pub const fn name(self) -> &'static str {
        match self {
            Self::AgentCrash => "agent_crash",
            Self::AgentStall => "agent_stall",
            Self::SetpointDrop => "setpoint_drop",
            Self::StateDrop => "state_drop",
            Self::SetpointDelay => "setpoint_delay",
            Self::StateDelay => "state_delay",
            Self::SensorNoise => "sensor_noise",
            Self::SensorBias => "sensor_bias",
            Self::SensorStuck => "sensor_stuck",
            Self::Garbage => "garbage",
            Self::WindGust => "wind_gust",
            Self::PlantCrash => "plant_crash",
            Self::LinkCut => "link_cut",
            Self::HostCrash => "host_crash",
        }
    }
}

impl From<FaultKind> for u32 {
    fn from(kind: FaultKind) -> u32 {
        kind.code()
    }
}

/// A wire value that names no [`FaultKind`] (or no [`LifecycleKind`]): a peer of another build,
/// or a corrupt sample. The receiver drops the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownKind {
    /// What the message was: `"fault"` or `"lifecycle event"`.
    pub what: &'static str,
    pub value: u32,
}

impl std::fmt::Display for UnknownKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unknown {} kind {} (is every process of the run the same build?)",
            self.what, self.value
        )
    }
}

impl std::error::Error for UnknownKind {}

impl TryFrom<u32> for FaultKind {
    type Error = UnknownKind;
    fn try_from(value: u32) -> Result<Self, UnknownKind> {
        Self::ALL
            .into_iter()
            .find(|k| k.code() == value)
            .ok_or(UnknownKind {
                what: "fault",
                value,
            })
    }
}

/// Where a [`FaultCommand`] came from.
pub mod fault_source {
    /// The scenario's `[[fault]]` timeline (also sent by the launcher, for the record).
    pub const TIMELINE: u32 = 0;
    /// `encircle inject`.
    pub const INJECT: u32 = 1;
}

/// A fault on the `fault` service (injector or launcher → plant, agents, tunnel and monitor).
/// Receivers apply an injection over sim time `[at_ns, at_ns + duration_ns)`.
/// A live injection (`source` = [`fault_source::INJECT`]) starts "now": each receiver re-bases
/// `at_ns` to its own sim time when the command arrives (the injector cannot know it).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::FaultCommand::v2")]
pub struct FaultCommand {
    /// A [`FaultKind`] as u32 ([`FaultCommand::fault_kind`] decodes it).
    pub kind: u32,
    /// Target UAV, [`NO_UAV`] for all, or [`PLANT`].
    pub uav: u32,
    /// Sim time of the start, ns.
    pub at_ns: u64,
    pub duration_ns: u64,
    /// Seed of the fault's random draws (drops, noise, jitter).
    pub seed: u64,
    /// Kind-specific parameters: [`crate::fault::FaultSpec::encode`] writes them and
    /// [`crate::fault::FaultSpec::decode`] reads them.
    pub params: [f64; 4],
    /// A [`fault_source`].
    pub source: u32,
    pub _reserved: u32,
    /// CLOCK_MONOTONIC when sent, ns.
    pub sent_ns: u64,
}

impl FaultCommand {
    /// The command's kind, or the error that names an unknown wire value.
    pub fn fault_kind(&self) -> Result<FaultKind, UnknownKind> {
        FaultKind::try_from(self.kind)
    }
}

/// How a process ended, as its launcher saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessEnd {
    /// Killed by this signal.
    Signal(u32),
    /// Exited with this status.
    Exit(i32),
}

/// An event of a run's life on the `lifecycle` service (docs/ARCHITECTURE.md §5, §8): what the
/// launchers report about their processes and each other, and what the tunnel reports about its
/// link. The monitor records each on `/fault`. On the wire it is a [`LifecycleEvent`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lifecycle {
    /// The launcher saw a process end. `uav` is the UAV of an agent (or the first of a host),
    /// or [`PLANT`].
    ProcessExit { uav: u32, pid: u32, end: ProcessEnd },
    /// The launcher started a process again. `uav` as for an exit, or [`NO_UAV`] for a process
    /// without a UAV (the tunnel).
    ProcessRestart { uav: u32, pid: u32 },
    /// A tunnel stopped carrying (a `link_cut`): from sim time `at_ns` (0 when the plant's
    /// clock is not known: the receiver's now), for `duration_ns`. `uav` names the host whose
    /// link it is (its first UAV), [`NO_UAV`] for every host's (the plant host's tunnel).
    LinkDown {
        uav: u32,
        at_ns: u64,
        duration_ns: u64,
    },
    /// The tunnel carries again, from sim time `at_ns`, after `duration_ns` down.
    LinkUp {
        uav: u32,
        at_ns: u64,
        duration_ns: u64,
    },
    /// A host of a deployment is up: its `far_agents` agents subscribed and its tunnel runs.
    /// `uav` is the first UAV of the host, which names it. Its launcher repeats it until the
    /// first state arrives; the plant's launcher starts the plant once every host said it.
    SideReady { uav: u32, far_agents: u32 },
    /// A tunnel refused a peer that did not show a certificate of the run's CA (or spoke no
    /// TLS): `uav` names the host whose tunnel refused it (its first UAV), [`NO_UAV`] for the
    /// plant's host.
    PeerRefused { uav: u32 },
}

/// The kind of a [`Lifecycle`] event: [`LifecycleEvent::kind`] on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum LifecycleKind {
    ProcessExit = 1,
    ProcessRestart = 2,
    LinkDown = 3,
    LinkUp = 4,
    SideReady = 5,
    PeerRefused = 6,
}

impl LifecycleKind {
    pub const ALL: [LifecycleKind; 6] = [
        Self::ProcessExit,
        Self::ProcessRestart,
        Self::LinkDown,
        Self::LinkUp,
        Self::SideReady,
        Self::PeerRefused,
    ];

    /// The name the record writes (`/fault` `kind`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::ProcessExit => "process_exit",
            Self::ProcessRestart => "process_restart",
            Self::LinkDown => "link_down",
            Self::LinkUp => "link_up",
            Self::SideReady => "side_ready",
            Self::PeerRefused => "peer_refused",
        }
    }
}

impl TryFrom<u32> for LifecycleKind {
    type Error = UnknownKind;
    fn try_from(value: u32) -> Result<Self, UnknownKind> {
        Self::ALL
            .into_iter()
            .find(|k| *k as u32 == value)
            .ok_or(UnknownKind {
                what: "lifecycle event",
                value,
            })
    }
}

impl Lifecycle {
    pub fn kind(&self) -> LifecycleKind {
        match self {
            Self::ProcessExit { .. } => LifecycleKind::ProcessExit,
            Self::ProcessRestart { .. } => LifecycleKind::ProcessRestart,
            Self::LinkDown { .. } => LifecycleKind::LinkDown,
            Self::LinkUp { .. } => LifecycleKind::LinkUp,
            Self::SideReady { .. } => LifecycleKind::SideReady,
            Self::PeerRefused { .. } => LifecycleKind::PeerRefused,
        }
    }

    /// The UAV the event is about: the process's, or the first of the host (link and side
    /// events, a refusal; [`NO_UAV`] for every host, or the plant's).
    pub fn uav(&self) -> u32 {
        match *self {
            Self::ProcessExit { uav, .. }
            | Self::ProcessRestart { uav, .. }
            | Self::LinkDown { uav, .. }
            | Self::LinkUp { uav, .. }
            | Self::SideReady { uav, .. }
            | Self::PeerRefused { uav } => uav,
        }
    }

    /// The event as the `lifecycle` service carries it (`sent_ns` is stamped by the sender).
    pub fn event(&self) -> LifecycleEvent {
        let mut e = LifecycleEvent {
            kind: self.kind() as u32,
            uav: self.uav(),
            ..LifecycleEvent::default()
        };
        match *self {
            Self::ProcessExit { pid, end, .. } => {
                e.pid = pid;
                match end {
                    ProcessEnd::Signal(sig) => e.signal = sig,
                    ProcessEnd::Exit(code) => e.exit_code = code,
                }
            }
            Self::ProcessRestart { pid, .. } => e.pid = pid,
            Self::LinkDown {
                at_ns, duration_ns, ..
            }
            | Self::LinkUp {
                at_ns, duration_ns, ..
            } => {
                (e.at_ns, e.duration_ns) = (at_ns, duration_ns);
            }
            Self::SideReady { far_agents, .. } => e.far_agents = far_agents,
            Self::PeerRefused { .. } => {}
        }
        e
    }
}

/// A [`Lifecycle`] event on the `lifecycle` service (launchers and tunnels → monitor and
/// launchers). Each field has one meaning; those a kind does not use are 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("encircle::msg::LifecycleEvent::v1")]
pub struct LifecycleEvent {
    /// A [`LifecycleKind`] as u32.
    pub kind: u32,
    /// The UAV of the process, [`PLANT`], the first UAV of a host (side ready, peer refused),
    /// or [`NO_UAV`].
    pub uav: u32,
    /// The process's pid (exit: the one that ended; restart: the new one).
    pub pid: u32,
    /// Exit: the signal that ended the process, 0 when it exited with `exit_code`.
    pub signal: u32,
    /// Exit: the process's exit status, when `signal` is 0.
    pub exit_code: i32,
    /// Side ready: the far side's agents.
    pub far_agents: u32,
    /// Link events: sim time of the change, ns (0: not known).
    pub at_ns: u64,
    /// Link events: how long the link is (or was) down, ns.
    pub duration_ns: u64,
    /// CLOCK_MONOTONIC when sent, ns.
    pub sent_ns: u64,
}

impl TryFrom<&LifecycleEvent> for Lifecycle {
    type Error = UnknownKind;
    fn try_from(e: &LifecycleEvent) -> Result<Self, UnknownKind> {
        let (uav, pid) = (e.uav, e.pid);
        Ok(match LifecycleKind::try_from(e.kind)? {
            LifecycleKind::ProcessExit => Self::ProcessExit {
                uav,
                pid,
                end: if e.signal > 0 {
                    ProcessEnd::Signal(e.signal)
                } else {
                    ProcessEnd::Exit(e.exit_code)
                },
            },
            LifecycleKind::ProcessRestart => Self::ProcessRestart { uav, pid },
            LifecycleKind::LinkDown => Self::LinkDown {
                uav,
                at_ns: e.at_ns,
                duration_ns: e.duration_ns,
            },
            LifecycleKind::LinkUp => Self::LinkUp {
                uav,
                at_ns: e.at_ns,
                duration_ns: e.duration_ns,
            },
            LifecycleKind::SideReady => Self::SideReady {
                uav,
                far_agents: e.far_agents,
            },
            LifecycleKind::PeerRefused => Self::PeerRefused { uav },
        })
    }
}

/// Event ids on the `control` event service (launcher and `encircle start`/`stop` → all).
pub mod control {
    /// Start the tactic (`timing.start = "on_command"`, or again after a STOP): the plant
    /// clears [`super::run_flags::WAITING`] from its next tick on.
    pub const START: usize = 1;
    /// Stop the tactic: the plant sets [`super::run_flags::WAITING`] from its next tick on, and
    /// the agents hover where the vehicles are.
    pub const STOP: usize = 2;
    /// End every process of the run cleanly.
    pub const SHUTDOWN: usize = 3;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_round_trips_and_only_fallbacks_flag_a_setpoint() {
        for v in 0..7 {
            let s = SolveStatus::try_from(v).unwrap();
            assert_eq!(s as u32, v);
            assert_eq!(s.is_usable(), !s.is_fallback());
        }
        assert_eq!(SolveStatus::try_from(7), Err(UnknownStatus(7)));
        let fallbacks: Vec<u32> = (0..7)
            .filter(|&v| SolveStatus::try_from(v).unwrap().is_fallback())
            .collect();
        assert_eq!(fallbacks, [2, 5, 6]);
        let sp = |kind: SetpointKind, status: u32| Setpoint {
            kind: kind as u32,
            status,
            ..Default::default()
        };
        assert!(!sp(SetpointKind::Mpc, SolveStatus::MaxTime as u32).is_fallback());
        assert!(sp(SetpointKind::Inner, SolveStatus::Infeasible as u32).is_fallback());
        assert!(
            sp(SetpointKind::Mpc, 99).is_fallback(),
            "unknown: not a usable solution"
        );
        assert!(
            !sp(SetpointKind::Skip, 99).is_fallback(),
            "a skip has no command"
        );
    }
}
