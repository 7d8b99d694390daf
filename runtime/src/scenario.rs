//! The scenario file (docs/ARCHITECTURE.md §7): typed, loaded and validated once.
//!
//! A scenario is TOML. Every key has a default, and the defaults are the paper's three-UAV LMPC
//! case, which is also shipped as `scenarios/paper-lmpc.toml`. Unknown keys, wrong types and
//! out-of-range values are errors that name the key, the line and the allowed range; nothing starts
//! on a bad scenario.

use std::fmt;
use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};
use toml_edit::{DocumentMut, Item, Value};

use crate::deploy::Invalid;
pub use crate::expect::Expect;
use crate::msg::MAX_UAVS;

/// The built-in default scenario: the paper's LMPC case (Sec. VIII), N = 3, 240 s.
pub const PAPER_LMPC_TOML: &str = include_str!("../../scenarios/paper-lmpc.toml");

/// A whole run's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default = "Scenario::unresolved")]
pub struct Scenario {
    /// A short name, printed in summaries.
    pub name: String,
    pub swarm: Swarm,
    pub plant: Plant,
    pub controller: Controller,
    pub timing: Timing,
    pub target: Target,
    pub record: Record,
    /// `[supervisor]`: what the launcher does when a child process dies.
    pub supervisor: Supervisor,
    /// `[[fault]]`: the fault timeline (docs/ARCHITECTURE.md §5), in sim time.
    pub fault: Vec<Fault>,
    /// `[[expect]]`: the temporal rules the run is held to (docs/ARCHITECTURE.md §7.1).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub expect: Vec<Expect>,
    /// `[deploy]`: the hosts of a run over a Zenoh link (docs/ARCHITECTURE.md §8).
    pub deploy: Deploy,
    pub debug: Debug,
}

pub use crate::deploy::{Deploy, Host, Tls};

/// `[supervisor]`: how `encircle run` treats a child that dies before the end of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervisor {
    /// Restart a crashed agent or plant with the same id. Off by default: a crash then stays a
    /// crash, as on a bench where the process is gone.
    pub restart: bool,
    /// Wall time between a crash and its restart, s.
    pub restart_delay: f64,
    /// Most restarts per process in one run.
    pub max_restarts: u32,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self {
            restart: false,
            restart_delay: 1.0,
            max_restarts: 3,
        }
    }
}

/// A fault kind of the timeline (`[[fault]] kind`), after PX4's failure injection and the ROS 2
/// fault-injection tools: the one enum of the contract, with its wire values.
pub use crate::msg::FaultKind;

/// What `garbage` writes into the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GarbageValue {
    #[default]
    Nan,
    Inf,
    OutOfRange,
}

/// The time profile of a `wind_gust`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GustProfile {
    /// Full force over [at, at + duration).
    #[default]
    Step,
    /// The "1 − cos" gust: F·(1 − cos(2π t/duration))/2, peaking mid-way.
    OneMinusCos,
}

/// Which UAVs a fault hits: one index, or `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum UavSelect {
    One(usize),
    All(AllUavs),
}

/// The word `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AllUavs {
    All,
}

impl UavSelect {
    /// The contract's `uav` field: the index, or [`crate::msg::NO_UAV`] for all.
    pub fn code(self) -> u32 {
        match self {
            Self::One(i) => i as u32,
            Self::All(_) => crate::msg::NO_UAV,
        }
    }
}

/// One `[[fault]]` entry. Parameters a kind does not use are ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Sim time of the start, s.
    pub at: f64,
    /// How long it lasts, s (0 for a crash: it lasts until a restart).
    #[serde(default)]
    pub duration: f64,
    /// The UAV, or `"all"`. Not used by `plant_crash`.
    #[serde(default = "all_uavs")]
    pub uav: UavSelect,
    pub kind: FaultKind,
    /// Drops: probability of each drop, 0..=1.
    #[serde(default)]
    pub probability: f64,
    /// Delays: fixed delay, s.
    #[serde(default)]
    pub delay: f64,
    /// Delays: extra uniform delay in [0, jitter], s.
    #[serde(default)]
    pub jitter: f64,
    /// Noise: σ of the position, m.
    #[serde(default)]
    pub sigma: f64,
    /// Noise: σ of the velocity, m/s.
    #[serde(default)]
    pub sigma_v: f64,
    /// Bias of the position, m.
    #[serde(default)]
    pub bias: [f64; 2],
    /// Garbage: what the state becomes.
    #[serde(default)]
    pub value: GarbageValue,
    /// Gust: force, N.
    #[serde(default)]
    pub force: [f64; 2],
    #[serde(default)]
    pub profile: GustProfile,
    /// Seed of the fault's random draws.
    #[serde(default = "one")]
    pub seed: u64,
}

fn all_uavs() -> UavSelect {
    UavSelect::All(AllUavs::All)
}

fn one() -> u64 {
    1
}

/// The longest injected delay + jitter, s: the delay lines hold this much.
pub const MAX_FAULT_DELAY: f64 = 0.25;

impl Fault {
    /// The fault as the `fault` service carries it.
    pub fn command(&self) -> crate::msg::FaultCommand {
        let params = match self.kind {
            FaultKind::SetpointDrop | FaultKind::StateDrop => [self.probability, 0.0, 0.0, 0.0],
            FaultKind::SetpointDelay | FaultKind::StateDelay => [self.delay, self.jitter, 0.0, 0.0],
            FaultKind::SensorNoise => [self.sigma, self.sigma_v, 0.0, 0.0],
            FaultKind::SensorBias => [self.bias[0], self.bias[1], 0.0, 0.0],
            FaultKind::Garbage => [
                match self.value {
                    GarbageValue::Nan => 0.0,
                    GarbageValue::Inf => 1.0,
                    GarbageValue::OutOfRange => 2.0,
                },
                0.0,
                0.0,
                0.0,
            ],
            FaultKind::WindGust => [
                self.force[0],
                self.force[1],
                match self.profile {
                    GustProfile::Step => 0.0,
                    GustProfile::OneMinusCos => 1.0,
                },
                0.0,
            ],
            _ => [0.0; 4],
        };
        crate::msg::FaultCommand {
            kind: self.kind.code(),
            uav: if self.kind == FaultKind::PlantCrash {
                crate::msg::PLANT
            } else {
                self.uav.code()
            },
            at_ns: (self.at * 1e9).round() as u64,
            duration_ns: (self.duration * 1e9).round() as u64,
            seed: self.seed,
            params,
            source: crate::msg::fault_source::TIMELINE,
            _reserved: 0,
            sent_ns: 0,
        }
    }
}

/// `[debug]`: test-only knobs, off by default. They make a run misbehave on purpose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Debug {
    /// Extra time spent in every MPC solve, s (a slow agent, for the deadline monitor's tests).
    pub solve_delay: f64,
    /// The UAV whose solve is delayed; −1 for every UAV.
    pub solve_delay_uav: i64,
}

impl Default for Debug {
    fn default() -> Self {
        Self {
            solve_delay: 0.0,
            solve_delay_uav: -1,
        }
    }
}

/// `[timing.realtime]`: scheduling for the plant and the agents in realtime mode. Where the system
/// refuses an option, the run goes on without it, with one warning naming what was not granted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeOptions {
    /// SCHED_FIFO priority 1..=99 of the plant, the agents and the link's tunnels; 0 keeps the
    /// default scheduler.
    pub fifo_priority: u32,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loops.
    pub lock_memory: bool,
    /// CPUs the plant, the agents and the tunnels may run on; empty for all.
    pub cpu: Vec<usize>,
    /// How an agent waits for the next state sample (`crate::wake`).
    pub wake: Wake,
    /// `wake = "poll"`: start polling this long before the sample is due, µs.
    pub wake_lead_us: u64,
    /// `wake = "poll"`: poll at most this long after the sample was due, then block, µs.
    pub wake_poll_us: u64,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        Self {
            fifo_priority: 0,
            lock_memory: false,
            cpu: Vec::new(),
            wake: Wake::Event,
            wake_lead_us: 30,
            wake_poll_us: 1_000,
        }
    }
}

/// `timing.realtime.wake`: how a reader of the state waits for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wake {
    /// Block on the state event until the plant's notify wakes it.
    Event,
    /// Sleep to just before the sample is due (the plant's schedule, learned from the samples),
    /// poll for it a bounded while, then block on the event as `event` does.
    Poll,
}

/// `[swarm]`: the formation objectives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Swarm {
    /// Number of UAVs N.
    pub n: usize,
    /// Desired radius R_D, m.
    pub r_d: f64,
    /// Desired angular speed φ_D, rad/s.
    pub phi_d: f64,
    /// Gain γ ∈ [0, 1] of the adaptive law φ_Di = φ_D + (γ/3)(Δlead − Δlag) (eq. 33).
    pub gamma: f64,
    /// How the live UAVs re-space after a crash or a rejoin (docs/ARCHITECTURE.md §5.2). Unset:
    /// `slots` when the vehicles land in failsafe (`plant.failsafe = "land"`), `consensus` when
    /// they hover (the crashed vehicle stays on the circle, as in earlier versions); filled in
    /// when the scenario is loaded.
    pub respacing: Option<Respacing>,
    /// `respacing = "consensus"`: γ ∈ [0, 1] while an agent's live count differs from that of
    /// the last formation it saw settled (N at the start). Unset: `gamma`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_recovery: Option<f64>,
    /// UAVs per agent process: `encircle run` starts ⌈N/K⌉ agent hosts (`agent --uavs A..B`).
    /// 1 (the default) runs one process per UAV.
    pub agents_per_process: usize,
    /// Worker threads of each agent host.
    pub agent_threads: usize,
    /// UAVs whose agent is the bench's own (docs/PROTOCOL.md): `encircle run` starts no agent
    /// for them and the plant waits for the bench's, as for any agent.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub external_agents: Vec<usize>,
}

impl Swarm {
    /// γ during re-spacing (`gamma_recovery`, or `gamma` when unset).
    pub fn recovery_gamma(&self) -> f64 {
        self.gamma_recovery.unwrap_or(self.gamma)
    }

    /// The re-spacing law (resolved when the scenario is loaded; `slots` before).
    pub fn respacing(&self) -> Respacing {
        self.respacing.unwrap_or(Respacing::Slots)
    }
}

/// `swarm.respacing`: the law the live UAVs re-space by after a crash or a rejoin
/// (docs/ARCHITECTURE.md §5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Respacing {
    /// Each UAV flies straight to its place in the evenly spaced ring of the live count, near
    /// the limit of its angular speed, and the formation waits for a vehicle that holds where it
    /// is (in failsafe, or landing). Re-spacing takes about 1.2× the shortest time the bounds
    /// allow; afterwards eq. 33 with `gamma` keeps the spacing.
    Slots,
    /// Eq. 33 alone, with `gamma_recovery` while the live count differs from that of the last
    /// formation an agent saw settled. Its slowest mode decays as e^(−γλt/3): tens of seconds
    /// at the paper's γ.
    Consensus,
}

/// Which vehicle model the plant simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Vehicle {
    /// The Qball-X4 identified model with its autopilot in the loop (eq. 36).
    Qball,
    /// The unicycle of Sec. III-B: state [x, y, θ, V], input [ω, a] (for the NMPC).
    Unicycle,
}

impl Vehicle {
    /// The separation kept when `controller.d_min` is unset, m: a Qball-X4 is about 0.7 m
    /// across its rotor guards, so two of them touch below 0.7 m between centres; 0.1 m more
    /// covers the tracking error between releases and the other's wash. The unicycle stands
    /// for the same airframe (Sec. III-B), so it keeps the same distance.
    pub fn default_d_min(self) -> f64 {
        match self {
            Vehicle::Qball | Vehicle::Unicycle => 0.8,
        }
    }
}

/// `[plant.unicycle]`: the unicycle's bounds, which the plant enforces too, and its start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnicycleConstants {
    /// Speed bounds V ∈ [v_min, v_max], m/s.
    pub v_min: f64,
    pub v_max: f64,
    /// |a| ≤ a_max, m/s².
    pub a_max: f64,
    /// |ω| ≤ w_max, rad/s.
    pub w_max: f64,
    /// Initial speed of every UAV, m/s.
    pub initial_speed: f64,
    /// Initial heading of every UAV, rad.
    pub initial_heading: f64,
}

impl Default for UnicycleConstants {
    /// The paper's Sec. VI values.
    fn default() -> Self {
        Self {
            v_min: 0.1,
            v_max: 0.5,
            a_max: 0.5,
            w_max: 0.5,
            initial_speed: 0.2,
            initial_heading: 0.0,
        }
    }
}

/// Second-order axis models x″ = −kx x − cx x′ + bx Xd and y″ = −ky y − cy y′ + by Yd.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QballConstants {
    pub kx: f64,
    pub cx: f64,
    pub bx: f64,
    pub ky: f64,
    pub cy: f64,
    pub by: f64,
}

impl Default for QballConstants {
    /// The paper's identified constants (eq. 36), with the consistent input gains 1.75 and 0.50.
    fn default() -> Self {
        Self {
            kx: 2.6,
            cx: 1.7,
            bx: 1.75,
            ky: 1.4,
            cy: 0.5,
            by: 0.50,
        }
    }
}

/// `[plant]`: the simulated vehicles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    pub vehicle: Vehicle,
    /// Plant rate 1/T, Hz.
    pub rate_hz: f64,
    /// The Qball-X4 model the plant simulates (`vehicle = "qball"`).
    pub qball: QballConstants,
    /// The unicycle's bounds and start (`vehicle = "unicycle"`).
    pub unicycle: UnicycleConstants,
    /// Initial positions `[x, y]`, one per UAV; the vehicles start hovering.
    pub initial: Vec<[f64; 2]>,
    /// The plant rejects a setpoint whose command exceeds this magnitude (or is not finite).
    pub max_command: f64,
    /// Vehicle mass, kg: turns the forces of a `wind_gust` into accelerations.
    pub mass: f64,
    /// With `initial = []`: draw the initial positions from a seed instead.
    pub scatter: Scatter,
    /// The rotors' downwash of each vehicle on its neighbours (off unless `strength > 0`).
    pub wash: Wash,
    /// What a vehicle does once its newest setpoint is `timing.setpoint_timeout` old.
    pub failsafe: FailsafePolicy,
    /// How a vehicle in failsafe lands (`failsafe = "land"`).
    pub landing: Landing,
    /// The plant is the bench's own (a bridge to real vehicles or its simulator,
    /// docs/PROTOCOL.md): `encircle run` starts every other process and waits for it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub external: bool,
    /// The vehicles are an FMU's (FMI 2.0 or 3.0 co-simulation), one instance per UAV, stepped by
    /// T at every tick under this plant's rules (docs/ARCHITECTURE.md §4.1.2): the `.fmu`'s
    /// path, relative to the scenario file (made absolute when the scenario is loaded). Unset:
    /// the built-in vehicles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fmu: Option<std::path::PathBuf>,
    /// `[plant.fmu_map]`: the FMU's variables for the command, the acceleration, the
    /// measurements, the initial pose and the constants ([`crate::fmu::FmuMap`]).
    #[serde(skip_serializing_if = "crate::fmu::FmuMap::is_unset")]
    pub fmu_map: crate::fmu::FmuMap,
    /// `[plant.fmu_parameters]`: the FMU's own parameters, `name = number`.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub fmu_parameters: crate::fmu::FmuParameters,
}

/// `[plant.wash]`: the disturbance the rotors of each vehicle put on the others (the noise of
/// the paper's Figs. 11–13). Off when `strength = 0` (the default). The model and its
/// parameters are in docs/ARCHITECTURE.md §4.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Wash {
    /// Acceleration a neighbour's wash gives at zero distance, m/s².
    pub strength: f64,
    /// Distance over which it falls off by e, m.
    pub length: f64,
    /// Relative size of the turbulent part (0 = a steady push only).
    pub turbulence: f64,
    /// Correlation time of the turbulence, s.
    pub tau: f64,
    pub seed: u64,
}

impl Default for Wash {
    fn default() -> Self {
        Self {
            strength: 0.0,
            length: 0.5,
            turbulence: 1.0,
            tau: 0.5,
            seed: 1,
        }
    }
}

/// `plant.failsafe`: what the plant does with a vehicle whose setpoints have stopped
/// (docs/ARCHITECTURE.md §5). Either way it holds where it is from `timing.setpoint_timeout`
/// (the Qball-X4 hovers, the unicycle loiters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailsafePolicy {
    /// Hold for the rest of the run, in the airspace: every UAV keeps its distance from it.
    Hover,
    /// Hold, then land ([`Landing`]), as PX4's offboard-loss action `land` does: once down the
    /// vehicle is out of the airspace, and a fresh setpoint takes it off again.
    #[default]
    Land,
}

/// `[plant.landing]`: the landing of `plant.failsafe = "land"`. The vehicle models have no
/// vertical channel, so the descent is a time to the ground; the vehicle holds where it is
/// meanwhile, still in the airspace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Landing {
    /// The age of the newest setpoint at which the landing starts, s: the vehicle holds from
    /// `timing.setpoint_timeout` until then. Unset: `timing.removal_timeout` (filled in when the
    /// scenario is loaded). Allowed: ≥ `timing.setpoint_timeout`, ≤ 86400.
    pub after: Option<f64>,
    /// From the start of the landing to the ground, s. Default 1 s: about 0.7 m of height at
    /// PX4's default landing speed (`MPC_LAND_SPEED` 0.7 m/s), a lab flight's height. Allowed
    /// 0..=600.
    pub descent: f64,
}

impl Default for Landing {
    fn default() -> Self {
        Self {
            after: None,
            descent: 1.0,
        }
    }
}

impl Landing {
    /// The longest descent, s.
    pub const DESCENT_MAX: f64 = 600.0;

    /// `after` (filled in) and `descent` against the run's timing.
    fn validate(&self, t: &Timing) -> Result<(), Invalid> {
        let after = self.after.unwrap_or(t.removal_timeout);
        check(
            after.is_finite() && after >= t.setpoint_timeout && after <= 86_400.0,
            "plant.landing.after",
            || {
                format!(
                    "= {after} is out of range: allowed timing.setpoint_timeout = {} ≤ after ≤ \
                     86400 s (the vehicle lands from failsafe)",
                    t.setpoint_timeout
                )
            },
        )?;
        check(
            (0.0..=Self::DESCENT_MAX).contains(&self.descent),
            "plant.landing.descent",
            || {
                format!(
                    "= {} is out of range: allowed 0..={} s",
                    self.descent,
                    Self::DESCENT_MAX
                )
            },
        )
    }
}

/// `[plant.scatter]`: initial positions drawn uniformly in the annulus r_min ≤ r ≤ r_max about
/// the target's start, from `seed`, when `plant.initial` is empty. The draw happens once, when the
/// scenario is loaded, so that every process of a run sees the same positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scatter {
    pub seed: u64,
    pub r_min: f64,
    pub r_max: f64,
}

impl Default for Scatter {
    fn default() -> Self {
        Self {
            seed: 1,
            r_min: 1.0,
            r_max: 2.5,
        }
    }
}

/// Which controller the agents run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Linear MPC on the feedback-linearised Qball-X4 (Sec. VII–VIII).
    Lmpc,
    /// Nonlinear MPC on the unicycle (Sec. V–VI), by Gauss-Newton SQP.
    Nmpc,
}

/// How the NMPC iterates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NmpcMode {
    /// The real-time iteration: one QP per release.
    Rti,
    /// Full SQP, under `controller.nmpc.budget`.
    Sqp,
}

/// `[controller.nmpc]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcSettings {
    pub mode: NmpcMode,
    /// Full SQP: most iterations per release.
    pub max_iterations: u32,
    /// Full SQP: wall-time budget per release, s. Running out is a status, not an error.
    pub budget: f64,
}

impl Default for NmpcSettings {
    fn default() -> Self {
        Self {
            mode: NmpcMode::Rti,
            max_iterations: 10,
            budget: 0.002,
        }
    }
}

/// `[controller]`: the MPC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Controller {
    pub kind: ControllerKind,
    /// Horizon M, steps.
    pub horizon: usize,
    /// Step δ of the MPC model, which is also the control period Tc, s.
    pub dt: f64,
    pub alpha: f64,
    pub beta: f64,
    pub mu: f64,
    /// Bound on v1 = r̈, m/s².
    pub v1_max: f64,
    /// Bound on v2 = φ̈, rad/s².
    pub v2_max: f64,
    /// Bound on |φ̇| over the horizon, rad/s (the paper's ω bound).
    pub phidot_max: f64,
    /// Safety distance: every controller keeps r ≥ r_safe as a constraint (it also guards the
    /// feedback linearisation's singularity at r = 0), m.
    pub r_safe: f64,
    /// Separation: no two UAVs closer than this, m. Every controller keeps it as a constraint
    /// against its ring neighbours, the scatter never draws closer pairs, and the plant flags a
    /// pair that comes closer (`near_miss`). Unset: [`Vehicle::default_d_min`] of the plant's
    /// vehicle, filled in when the scenario is loaded; 0 turns separation off.
    pub d_min: Option<f64>,
    /// Bound on the radial speed |ṙ| over the LMPC's horizon, m/s (docs/ARCHITECTURE.md §4.3).
    /// Unset: none. A swarm scattered far from R_D otherwise closes radially faster than its
    /// UAVs can brake within the horizon.
    pub rdot_max: Option<f64>,
    /// The model the agents linearise (by default the same as the plant's).
    pub model: QballConstants,
    /// The NMPC's iteration scheme.
    pub nmpc: NmpcSettings,
}

/// `[timing]`: the timing contract (docs/ARCHITECTURE.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    pub mode: Mode,
    /// Simulated duration of the run, s.
    pub duration: f64,
    /// MPC deadline D, s (a multiple of the plant period).
    pub mpc_deadline: f64,
    /// A UAV whose newest setpoint is older than this is put in failsafe, s.
    pub setpoint_timeout: f64,
    /// A UAV whose newest setpoint is older than this is declared dead and removed from the
    /// formation; the survivors re-space to 2π/(N−1). A fresh setpoint makes it rejoin, s.
    pub removal_timeout: f64,
    /// Lockstep only: how long (wall clock) the plant waits for an agent's answer before it treats
    /// the agent as not answering, s.
    pub lockstep_timeout: f64,
    /// How long (wall clock) the plant waits for the agents to connect before tick 0, s.
    pub startup_timeout: f64,
    /// When the tactic starts: until then the agents hover where the vehicles are.
    pub start: Start,
    /// Scheduling options of the realtime mode.
    pub realtime: RealtimeOptions,
    /// On which ticks each UAV's MPC is released ([`crate::timing::ReleaseGrid`]).
    pub releases: Releases,
    /// STOP and START on the plant's own schedule (`[{ at = 1.0, command = "stop" }, …]`, sim
    /// s, rising): the sample of tick k carries the phase after every command with
    /// `at` ≤ k·T, as if the command had come on `control` just before it. Unlike `encircle
    /// stop`, a lockstep run reproduces them. Default: none.
    pub commands: Vec<Scheduled>,
}

/// One entry of `timing.commands`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scheduled {
    /// Sim time, s (0 ≤ at ≤ timing.duration).
    pub at: f64,
    pub command: TacticCommand,
}

/// A command of `timing.commands`: the `control` event it stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TacticCommand {
    Start,
    Stop,
}

impl TacticCommand {
    /// The `control` event id ([`crate::msg::control`]).
    pub fn control_id(self) -> usize {
        match self {
            Self::Start => crate::msg::control::START,
            Self::Stop => crate::msg::control::STOP,
        }
    }
}

impl Scheduled {
    /// The command's sim time, ns.
    pub fn at_ns(&self) -> u64 {
        (self.at * 1e9).round() as u64
    }
}

/// `timing.releases`: the phase of each UAV's MPC releases within the control period
/// (docs/ARCHITECTURE.md §3.1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Releases {
    /// Every UAV on the ticks k with k mod Tc/T = 0, as in the paper.
    #[default]
    Aligned,
    /// UAV i on the ticks k with k mod Tc/T = i mod Tc/T: a swarm's solves fall evenly on the
    /// ticks of a period (one UAV in Tc/T per tick) instead of all on one.
    Spread,
}

/// `timing.start`: when the encirclement starts. Before it (and after a STOP) the plant
/// publishes [`crate::msg::run_flags::WAITING`] and the agents hover where the vehicles are.
/// Written `"immediately"` (the default), `"at 20.0"` (sim seconds) or `"on_command"`
/// (`encircle start`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Start {
    Immediately,
    /// At this sim time, s.
    At(f64),
    /// On the `control` event START.
    OnCommand,
}

impl Start {
    /// The sim time of the start, ns, if the scenario fixes it.
    pub fn at_ns(self) -> Option<u64> {
        match self {
            Start::Immediately => Some(0),
            Start::At(t) => Some((t * 1e9).round() as u64),
            Start::OnCommand => None,
        }
    }
}

impl TryFrom<String> for Start {
    type Error = String;
    fn try_from(s: String) -> Result<Start, String> {
        let t = s.trim();
        match t {
            "immediately" => return Ok(Start::Immediately),
            "on_command" => return Ok(Start::OnCommand),
            _ => {}
        }
        let bad = || format!("\"{s}\": allowed \"immediately\", \"at SECONDS\" or \"on_command\"");
        let secs = t.strip_prefix("at ").ok_or_else(bad)?;
        let v: f64 = secs.trim().parse().map_err(|_| bad())?;
        if v.is_finite() && v >= 0.0 {
            Ok(Start::At(v))
        } else {
            Err(format!(
                "\"{s}\": the start time must be a finite number ≥ 0 s"
            ))
        }
    }
}

impl From<Start> for String {
    fn from(s: Start) -> String {
        match s {
            Start::Immediately => "immediately".into(),
            Start::At(t) => format!("at {t:?}"),
            Start::OnCommand => "on_command".into(),
        }
    }
}

/// The plant's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Absolute-deadline sleeps on CLOCK_MONOTONIC: the mode the deadline contract is about.
    Realtime,
    /// The plant advances when every live agent has answered; deterministic and fast.
    Lockstep,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// `[target]`: what the swarm encircles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Target {
    pub motion: TargetMotion,
    /// Initial position (the centre, for a circle), m.
    pub x: f64,
    pub y: f64,
    /// Circle: radius, m, and angular speed, rad/s.
    pub radius: f64,
    pub omega: f64,
    /// Line: velocity, m/s.
    pub vx: f64,
    pub vy: f64,
    /// Random walk: standard deviation of the acceleration noise, m/s², its correlation time, s,
    /// and the seed that makes the walk reproducible.
    pub sigma: f64,
    pub tau: f64,
    pub seed: u64,
}

/// How the target moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetMotion {
    Stationary,
    /// On a circle of `radius` about (x, y), at `omega`.
    Circle,
    /// On a straight line from (x, y) at (vx, vy).
    Line,
    /// A seeded random walk: the velocity is an Ornstein–Uhlenbeck process.
    #[serde(rename = "random_walk")]
    RandomWalk,
}

/// `[record]`: the run's MCAP record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
#[derive(Default)]
pub struct Record {
    /// Output path; empty means `runs/<run-id>.mcap`.
    pub path: String,
}

impl Default for Scenario {
    /// The built-in scenario as it loads: the defaults that depend on other keys resolved
    /// ([`Scenario::resolve_defaults`]).
    fn default() -> Self {
        let mut s = Self::unresolved();
        s.resolve_defaults();
        s
    }
}

impl Scenario {
    /// Every key at its default, those that depend on other keys still unset: what a file's
    /// missing keys are taken from, before [`Scenario::resolve_defaults`].
    fn unresolved() -> Self {
        Self {
            name: "paper-lmpc".into(),
            swarm: Swarm::default(),
            plant: Plant::default(),
            controller: Controller::default(),
            timing: Timing::default(),
            target: Target::default(),
            record: Record::default(),
            supervisor: Supervisor::default(),
            fault: Vec::new(),
            expect: Vec::new(),
            deploy: Deploy::default(),
            debug: Debug::default(),
        }
    }

    /// Fills in the defaults that depend on other keys, as loading does: `controller.d_min`
    /// from the vehicle, `plant.landing.after` from `timing.removal_timeout`, and
    /// `swarm.respacing` from `plant.failsafe`.
    fn resolve_defaults(&mut self) {
        if self.controller.d_min.is_none() {
            self.controller.d_min = Some(self.plant.vehicle.default_d_min());
        }
        let landing = &mut self.plant.landing;
        landing.after = landing.after.or(Some(self.timing.removal_timeout));
        self.swarm.respacing = self.swarm.respacing.or(Some(match self.plant.failsafe {
            FailsafePolicy::Land => Respacing::Slots,
            FailsafePolicy::Hover => Respacing::Consensus,
        }));
        if self.plant.fmu.is_some() {
            self.plant.fmu_map.resolve(self.plant.vehicle);
        }
    }
}

impl Default for Swarm {
    fn default() -> Self {
        Self {
            n: 3,
            r_d: 1.5,
            phi_d: 0.15,
            gamma: 0.1,
            respacing: None,
            gamma_recovery: None,
            agents_per_process: 1,
            agent_threads: 2,
            external_agents: Vec::new(),
        }
    }
}

impl Default for Plant {
    fn default() -> Self {
        Self {
            vehicle: Vehicle::Qball,
            rate_hz: 100.0,
            qball: QballConstants::default(),
            unicycle: UnicycleConstants::default(),
            initial: vec![[1.8, 0.18], [-1.4, 2.1], [-0.93, -1.613]],
            max_command: 50.0,
            mass: 1.4,
            scatter: Scatter::default(),
            wash: Wash::default(),
            failsafe: FailsafePolicy::Land,
            landing: Landing::default(),
            external: false,
            fmu: None,
            fmu_map: crate::fmu::FmuMap::default(),
            fmu_parameters: crate::fmu::FmuParameters::new(),
        }
    }
}

impl Default for Controller {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Lmpc,
            horizon: 5,
            dt: 0.1,
            alpha: 2.0,
            beta: 1.0,
            mu: 0.01,
            v1_max: 1.0,
            v2_max: 1.0,
            phidot_max: 0.5,
            r_safe: 0.3,
            d_min: None,
            rdot_max: None,
            model: QballConstants::default(),
            nmpc: NmpcSettings::default(),
        }
    }
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            mode: Mode::Lockstep,
            duration: 240.0,
            mpc_deadline: 0.1,
            setpoint_timeout: 0.2,
            removal_timeout: 1.0,
            lockstep_timeout: 2.0,
            startup_timeout: 10.0,
            start: Start::Immediately,
            realtime: RealtimeOptions::default(),
            releases: Releases::Aligned,
            commands: Vec::new(),
        }
    }
}

impl Default for Target {
    fn default() -> Self {
        Self {
            motion: TargetMotion::Stationary,
            x: 0.0,
            y: 0.0,
            radius: 1.0,
            omega: 0.02,
            vx: 0.0,
            vy: 0.0,
            sigma: 0.01,
            tau: 10.0,
            seed: 1,
        }
    }
}

/// Derived quantities every process needs, computed once from a validated scenario.
impl Scenario {
    /// The separation every controller keeps, m (0: off). Resolved when the scenario is loaded.
    pub fn d_min(&self) -> f64 {
        self.controller
            .d_min
            .unwrap_or_else(|| self.plant.vehicle.default_d_min())
    }

    /// Plant period T, ns.
    pub fn tick_ns(&self) -> u64 {
        (1e9 / self.plant.rate_hz).round() as u64
    }
    /// Plant period T, s.
    pub fn tick_s(&self) -> f64 {
        1.0 / self.plant.rate_hz
    }
    /// Control period Tc in plant ticks.
    pub fn ticks_per_control(&self) -> u64 {
        (self.controller.dt * self.plant.rate_hz).round() as u64
    }
    /// The ticks on which each UAV's MPC is released.
    pub fn release_grid(&self) -> crate::timing::ReleaseGrid {
        let per = self.ticks_per_control();
        match self.timing.releases {
            Releases::Aligned => crate::timing::ReleaseGrid::aligned(per),
            Releases::Spread => crate::timing::ReleaseGrid::spread(per),
        }
    }
    /// MPC deadline D in plant ticks.
    pub fn mpc_deadline_ticks(&self) -> u64 {
        (self.timing.mpc_deadline * self.plant.rate_hz).round() as u64
    }
    /// Setpoint timeout in plant ticks.
    pub fn setpoint_timeout_ticks(&self) -> u64 {
        (self.timing.setpoint_timeout * self.plant.rate_hz).round() as u64
    }
    /// Removal timeout in plant ticks.
    pub fn removal_timeout_ticks(&self) -> u64 {
        (self.timing.removal_timeout * self.plant.rate_hz).round() as u64
    }
    /// `plant.failsafe = "land"`: the setpoint age at which a vehicle in failsafe starts to
    /// land, and its descent, in plant ticks; `None` for `hover`.
    pub fn landing_ticks(&self) -> Option<(u64, u64)> {
        let l = &self.plant.landing;
        let after = l.after.unwrap_or(self.timing.removal_timeout);
        let ticks = |s: f64| (s * self.plant.rate_hz).round() as u64;
        (self.plant.failsafe == FailsafePolicy::Land).then(|| (ticks(after), ticks(l.descent)))
    }
    /// Number of plant ticks in the run.
    pub fn total_ticks(&self) -> u64 {
        (self.timing.duration * self.plant.rate_hz).round() as u64
    }
}

/// What was wrong with a scenario. Nothing starts on any of these.
#[derive(Debug, Clone, PartialEq)]
pub enum ScenarioErrorKind {
    /// The file could not be read.
    Io,
    /// The text is not TOML.
    Syntax,
    /// A key is not part of the scenario format.
    UnknownKey,
    /// A value has the wrong type, or an enum value is not one of the allowed names.
    Type,
    /// A value is outside its allowed range, or inconsistent with another.
    Range,
    /// A `--set` override is not of the form `section.key=value`.
    BadOverride,
}

/// A scenario error: the key, where it came from, and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    pub kind: ScenarioErrorKind,
    /// The file, or `<built-in>`.
    pub origin: String,
    /// The dotted key, when known (`swarm.n`).
    pub key: Option<String>,
    /// The 1-based line in the file, when the key is in the file.
    pub line: Option<usize>,
    /// The `--set` override that set the value, when it came from the command line.
    pub via_set: Option<String>,
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.origin)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(set) = &self.via_set {
            write!(f, " (--set {set})")?;
        }
        write!(f, ": ")?;
        if let Some(key) = &self.key {
            write!(f, "{key}: ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

/// Loads scenarios: the source text, the overrides, and where each value came from.
pub struct ScenarioSource {
    origin: String,
    doc: DocumentMut,
    /// Spans of the original text, for line numbers.
    original: String,
    /// The keys set with `--set`, and the override text.
    overrides: Vec<(String, String)>,
    /// The scenario file's folder: a relative `plant.fmu` in the file is relative to it.
    base: Option<std::path::PathBuf>,
}

impl ScenarioSource {
    /// The built-in default (the paper's LMPC case).
    pub fn builtin() -> Self {
        Self::from_str("<built-in paper-lmpc>", PAPER_LMPC_TOML)
            .expect("the built-in scenario is valid TOML")
    }

    /// Reads a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            kind: ScenarioErrorKind::Io,
            origin: origin.clone(),
            key: None,
            line: None,
            via_set: None,
            message: format!("cannot read the scenario file: {e}"),
        })?;
        let mut source = Self::from_str(&origin, &text)?;
        source.base = Some(match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => Path::new(".").to_path_buf(),
        });
        Ok(source)
    }

    /// Parses scenario text; `origin` names it in errors.
    pub fn from_str(origin: &str, text: &str) -> Result<Self, ScenarioError> {
        let doc: DocumentMut = text
            .parse()
            .map_err(|e: toml_edit::TomlError| ScenarioError {
                kind: ScenarioErrorKind::Syntax,
                origin: origin.into(),
                key: None,
                line: e.span().map(|s| line_of(text, s.start)),
                via_set: None,
                message: format!("not valid TOML: {}", first_line(e.message())),
            })?;
        Ok(Self {
            origin: origin.into(),
            doc,
            original: text.into(),
            overrides: Vec::new(),
            base: None,
        })
    }

    /// Applies one `section.key=value` override. The value is read as TOML (`3`, `0.5`, `true`,
    /// `[1, 2]`) and otherwise as a string (`realtime`). An unknown key is an error.
    pub fn set(&mut self, assignment: &str) -> Result<(), ScenarioError> {
        let err = |kind, key: Option<&str>, message: String| ScenarioError {
            kind,
            origin: "command line".into(),
            key: key.map(Into::into),
            line: None,
            via_set: Some(assignment.into()),
            message,
        };
        let malformed = |key| {
            err(
                ScenarioErrorKind::BadOverride,
                key,
                "expected section.key=value".into(),
            )
        };
        let (key, raw) = assignment.split_once('=').ok_or_else(|| malformed(None))?;
        let key = key.trim();
        let path: Vec<&str> = key.split('.').collect();
        if path.iter().any(|p| p.is_empty()) {
            return Err(malformed(Some(key)));
        }
        if let Some(message) = unknown_key(key) {
            return Err(err(ScenarioErrorKind::UnknownKey, Some(key), message));
        }
        let value = parse_value(raw.trim());
        insert_at(self.doc.as_table_mut(), &path, value).map_err(|part| {
            err(
                ScenarioErrorKind::Type,
                Some(key),
                format!("{part} is not a table in the scenario"),
            )
        })?;
        self.overrides.push((key.into(), assignment.into()));
        Ok(())
    }

    /// Deserialises and validates. This is the only way to get a [`Scenario`].
    pub fn load(&self) -> Result<Scenario, ScenarioError> {
        let text = self.doc.to_string();
        let scenario: Scenario = toml_edit::de::from_str(&text).map_err(|e| {
            let msg = first_line(e.message()).to_string();
            let kind = if msg.contains("unknown field") {
                ScenarioErrorKind::UnknownKey
            } else {
                ScenarioErrorKind::Type
            };
            let key = self.key_at(&text, e.span());
            let mut err = self.error(kind, key, msg);
            if err.line.is_none() && err.via_set.is_none() {
                // An unknown key has no value span of a known key: name the line of the error.
                err.line = e.span().map(|s| line_of(&text, s.start));
            }
            err
        })?;
        let mut scenario = scenario;
        scenario
            .deploy
            .validate_two_sides(deploy_context(&scenario))
            .map_err(|(key, msg)| self.error(ScenarioErrorKind::Range, Some(key), msg))?;
        scenario.deploy.normalize();
        scenario.resolve_defaults();
        // A `--set plant.fmu=…` is relative to the working directory, the file's to its folder.
        let fmu_set = self.overrides.iter().any(|(k, _)| k == "plant.fmu");
        let base = self.base.as_deref().filter(|_| !fmu_set);
        crate::fmu::resolve_path(&mut scenario.plant.fmu, base);
        scatter_initial(&mut scenario)
            .map_err(|(key, msg)| self.error(ScenarioErrorKind::Range, Some(key), msg))?;
        validate(&scenario)
            .map_err(|(key, msg)| self.error(ScenarioErrorKind::Range, Some(key), msg))?;
        Ok(scenario)
    }

    /// The `[[expect]]` rules of this text alone (a file of nothing else), validated against
    /// `scenario`'s fault timeline: extra rules for a run already recorded.
    pub fn load_expect(&self, scenario: &Scenario) -> Result<Vec<Expect>, ScenarioError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Rules {
            #[serde(default)]
            expect: Vec<Expect>,
        }
        let text = self.doc.to_string();
        let rules: Rules = toml_edit::de::from_str(&text).map_err(|e| {
            let msg = first_line(e.message()).to_string();
            let kind = if msg.contains("unknown field") {
                ScenarioErrorKind::UnknownKey
            } else {
                ScenarioErrorKind::Type
            };
            let mut err = self.error(kind, self.key_at(&text, e.span()), msg);
            if err.line.is_none() {
                err.line = e.span().map(|s| line_of(&text, s.start));
            }
            err
        })?;
        validate_expect(scenario, &rules.expect)
            .map_err(|(key, msg)| self.error(ScenarioErrorKind::Range, Some(key), msg))?;
        Ok(rules.expect)
    }

    /// The fully resolved scenario (after `--set`), as TOML.
    pub fn resolved_toml(scenario: &Scenario) -> String {
        toml_edit::ser::to_string_pretty(scenario).unwrap_or_default()
    }

    fn error(
        &self,
        kind: ScenarioErrorKind,
        key: Option<String>,
        message: String,
    ) -> ScenarioError {
        let via_set = key.as_ref().and_then(|k| {
            self.overrides
                .iter()
                .rev()
                .find(|(s, _)| s == k)
                .map(|(_, a)| a.clone())
        });
        let line = match (&key, &via_set) {
            (Some(k), None) => {
                span_of_key(&self.original, k).map(|s| line_of(&self.original, s.start))
            }
            _ => None,
        };
        ScenarioError {
            kind,
            origin: if via_set.is_some() {
                "command line".into()
            } else {
                self.origin.clone()
            },
            key,
            line,
            via_set,
            message,
        }
    }

    /// The dotted key whose value covers `span` of `text` (the serialised, overridden document).
    fn key_at(&self, text: &str, span: Option<Range<usize>>) -> Option<String> {
        key_covering(text, &span?)
    }
}

/// Why `key` cannot be overridden, naming the keys its section has (or the sections, for an
/// unknown section); `None` when it is a key of the format.
fn unknown_key(key: &str) -> Option<String> {
    let known = known_keys();
    if known.iter().any(|k| k == key) {
        return None;
    }
    if key.strip_prefix("plant.fmu_parameters.").is_some_and(|n| !n.contains('.')) {
        // The FMU's own parameter names: the importer checks them against the FMU.
        return None;
    }
    let section = key.split('.').next().unwrap_or(key);
    let hint: Vec<&str> = known
        .iter()
        .filter(|k| k.split('.').next() == Some(section))
        .map(String::as_str)
        .collect();
    Some(if hint.is_empty() {
        format!(
            "unknown key; the sections are {}",
            "name, swarm, plant, controller, timing, target, record, supervisor, deploy, debug"
        )
    } else {
        format!("unknown key; [{section}] has {}", hint.join(", "))
    })
}

/// Writes `value` at the dotted `path` under `table`, creating the tables on the way (an inline
/// table is turned into a regular one, so that the key can be added to it). Fails with the part
/// of the path that names something other than a table.
fn insert_at<'p>(
    mut table: &mut toml_edit::Table,
    path: &[&'p str],
    value: Value,
) -> Result<(), &'p str> {
    let (last, parents) = path
        .split_last()
        .expect("a dotted key has at least one part");
    for part in parents {
        let entry = table
            .entry(part)
            .or_insert(Item::Table(toml_edit::Table::new()));
        if let Some(t) = entry.as_inline_table_mut() {
            let owned = t.clone().into_table();
            *entry = Item::Table(owned);
        }
        table = entry.as_table_mut().ok_or(*part)?;
    }
    table.insert(last, Item::Value(value));
    Ok(())
}

/// Keys whose default is unset or off (so the serialised defaults leave them out).
const UNSET_BY_DEFAULT: &[&str] = &[
    "swarm.gamma_recovery",
    "controller.d_min",
    "controller.rdot_max",
    "plant.external",
    "swarm.external_agents",
    "plant.fmu",
    "plant.fmu_map.command",
    "plant.fmu_map.acceleration",
    "plant.fmu_map.position",
    "plant.fmu_map.velocity",
    "plant.fmu_map.heading",
    "plant.fmu_map.initial",
    "plant.fmu_map.constants",
];

/// Every dotted key of the format, from the serialised defaults and [`UNSET_BY_DEFAULT`].
pub fn known_keys() -> Vec<String> {
    let doc = toml_edit::ser::to_document(&Scenario::default()).unwrap_or_default();
    let mut keys = Vec::new();
    fn walk(table: &toml_edit::Table, prefix: &str, keys: &mut Vec<String>) {
        for (k, item) in table.iter() {
            let key = if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            };
            match item {
                Item::Table(t) => walk(t, &key, keys),
                Item::Value(Value::InlineTable(t)) => {
                    walk(&t.clone().into_table(), &key, keys);
                    keys.push(key);
                }
                _ => keys.push(key),
            }
        }
    }
    walk(doc.as_table(), "", &mut keys);
    keys.extend(UNSET_BY_DEFAULT.iter().map(|k| k.to_string()));
    keys
}

fn visit(table: &toml_edit::Table, prefix: String, f: &mut dyn FnMut(&str, Range<usize>)) {
    for (k, item) in table.iter() {
        let key = if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        };
        match item {
            Item::Table(t) => visit(t, key, f),
            Item::ArrayOfTables(a) => {
                for (j, t) in a.iter().enumerate() {
                    visit(t, format!("{key}[{j}]"), f);
                }
            }
            Item::Value(v) => {
                if let Some(s) = v.span() {
                    f(&key, s);
                }
                if let Value::InlineTable(t) = v {
                    for (ik, iv) in t.iter() {
                        if let Some(s) = iv.span() {
                            f(&format!("{key}.{ik}"), s);
                        }
                    }
                }
            }
            _ => {}
        }
    }
}

/// The 1-based line of the dotted `key` (`draw[2].at`) in the TOML `text`: its value's line,
/// or its section's. For TOML files that name their keys as a scenario does (a campaign's).
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    span_of_key(text, key).map(|s| line_of(text, s.start))
}

/// The dotted key whose value covers `span` of the TOML `text` (a deserialiser's error span),
/// and the 1-based line of the span.
pub fn key_and_line_at(text: &str, span: Range<usize>) -> (Option<String>, usize) {
    (key_covering(text, &span), line_of(text, span.start))
}

/// The innermost dotted key whose value covers `span` of the TOML `text`.
fn key_covering(text: &str, span: &Range<usize>) -> Option<String> {
    let doc = toml_edit::Document::parse(text.to_string()).ok()?;
    let mut best: Option<(String, usize)> = None;
    visit(doc.as_table(), String::new(), &mut |key, s| {
        if s.start <= span.start && span.end <= s.end.max(s.start + 1) {
            let len = s.end - s.start;
            if best.as_ref().is_none_or(|(_, l)| len <= *l) {
                best = Some((key.to_string(), len));
            }
        }
    });
    best.map(|(k, _)| k)
}

/// The span of `key`'s value in `text`, if the key is written there.
fn span_of_key(text: &str, key: &str) -> Option<Range<usize>> {
    let doc = toml_edit::Document::parse(text.to_string()).ok()?;
    let mut found = None;
    visit(doc.as_table(), String::new(), &mut |k, s| {
        if k == key {
            found = Some(s);
        }
    });
    if found.is_none() {
        // The key's section, so that at least the line of its table is named.
        let section = key.split('.').next()?;
        match section.split_once('[') {
            Some((name, index)) => {
                let j: usize = index.trim_end_matches(']').parse().ok()?;
                if let Some(Item::ArrayOfTables(a)) = doc.as_table().get(name) {
                    found = a.get(j).and_then(|t| t.span());
                }
            }
            None => {
                if let Some(Item::Table(t)) = doc.as_table().get(section) {
                    found = t.span();
                }
            }
        }
    }
    found
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())]
        .bytes()
        .filter(|b| *b == b'\n')
        .count()
        + 1
}

fn first_line(s: &str) -> &str {
    s.trim().lines().next().unwrap_or("")
}

fn parse_value(raw: &str) -> Value {
    match format!("v = {raw}").parse::<DocumentMut>() {
        Ok(doc) => match doc.get("v") {
            Some(Item::Value(v)) => {
                let mut v = v.clone();
                v.decor_mut().clear();
                v
            }
            _ => Value::from(raw),
        },
        Err(_) => Value::from(raw),
    }
}

/// Candidates the scatter draws per UAV before it gives up on placing it `controller.d_min` from
/// the others.
const SCATTER_ATTEMPTS: usize = 10_000;

/// Fills an empty `plant.initial` from `[plant.scatter]`: uniform in the annulus, redrawing a
/// position closer than `controller.d_min` to one already placed (at most
/// [`SCATTER_ATTEMPTS`] draws per UAV, checked on a grid of d_min cells, so O(1) per draw).
fn scatter_initial(s: &mut Scenario) -> Result<(), Invalid> {
    if !s.plant.initial.is_empty() {
        return Ok(());
    }
    let sc = &s.plant.scatter;
    check(
        sc.r_min.is_finite() && sc.r_min > 0.0 && sc.r_max.is_finite() && sc.r_max >= sc.r_min,
        "plant.scatter.r_max",
        || {
            format!(
                "r_min = {}, r_max = {}: allowed 0 < r_min ≤ r_max",
                sc.r_min, sc.r_max
            )
        },
    )?;
    let (tx, ty) = target_start(&s.target);
    let mut rng = crate::fault::Rng::new(sc.seed);
    let n = s.swarm.n.min(MAX_UAVS);
    let d = s.d_min();
    let mut grid = SpacingGrid::new(d);
    let mut initial = Vec::with_capacity(n);
    for i in 0..n {
        let mut placed = false;
        for _ in 0..SCATTER_ATTEMPTS {
            // Uniform in the annulus: r² uniform.
            let u = rng.uniform();
            let r = (sc.r_min * sc.r_min + u * (sc.r_max * sc.r_max - sc.r_min * sc.r_min)).sqrt();
            let a = std::f64::consts::TAU * rng.uniform();
            let q = [tx + r * a.cos(), ty + r * a.sin()];
            if grid.clear_of(q, &initial) {
                grid.insert(q, initial.len());
                initial.push(q);
                placed = true;
                break;
            }
        }
        check(placed, "plant.scatter", || {
            format!(
                "cannot hold swarm.n = {n} UAVs at least controller.d_min = {d} m apart in the \
                 annulus r_min = {} .. r_max = {} m: UAV {i} found no place in \
                 {SCATTER_ATTEMPTS} draws; widen the annulus or lower controller.d_min",
                sc.r_min, sc.r_max
            )
        })?;
    }
    s.plant.initial = initial;
    Ok(())
}

/// Positions hashed into square cells of side d, so that the points within d of a point are
/// found among its 3 × 3 cells.
struct SpacingGrid {
    d: f64,
    cells: std::collections::HashMap<(i64, i64), Vec<usize>>,
}

impl SpacingGrid {
    fn new(d: f64) -> Self {
        Self {
            d,
            cells: std::collections::HashMap::new(),
        }
    }

    fn cell(&self, q: [f64; 2]) -> (i64, i64) {
        (
            (q[0] / self.d).floor() as i64,
            (q[1] / self.d).floor() as i64,
        )
    }

    /// Whether `q` is at least d from every point of `points` in the grid (always, for d = 0).
    fn clear_of(&self, q: [f64; 2], points: &[[f64; 2]]) -> bool {
        if self.d <= 0.0 {
            return true;
        }
        let (cx, cy) = self.cell(q);
        (-1..=1).all(|i| {
            (-1..=1).all(|j| {
                self.cells.get(&(cx + i, cy + j)).is_none_or(|ids| {
                    ids.iter()
                        .all(|&k| (points[k][0] - q[0]).hypot(points[k][1] - q[1]) >= self.d)
                })
            })
        })
    }

    fn insert(&mut self, q: [f64; 2], id: usize) {
        if self.d > 0.0 {
            let c = self.cell(q);
            self.cells.entry(c).or_default().push(id);
        }
    }
}

/// `Ok` when `ok`, else the error `(key, msg())` of a setting (also deploy.rs's).
pub(crate) fn check(ok: bool, key: &str, msg: impl FnOnce() -> String) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err((key.into(), msg()))
    }
}

/// A setting that must be finite and > 0.
pub(crate) fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    check(v.is_finite() && v > 0.0, key, || {
        format!("= {v} is out of range: allowed > 0")
    })
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    check(v.is_finite() && v >= 0.0, key, || {
        format!("= {v} is out of range: allowed ≥ 0")
    })
}

fn finite(key: &str, v: f64) -> Result<(), Invalid> {
    check(v.is_finite(), key, || {
        format!("= {v} is out of range: allowed a finite number")
    })
}

/// Range and consistency checks, done once. The checks run in a fixed order and the first that
/// fails is the error, so a scenario with several mistakes always names the same one.
fn validate(s: &Scenario) -> Result<(), Invalid> {
    validate_swarm(&s.swarm)?;
    validate_plant(s)?;
    validate_controller(&s.controller, s.plant.rate_hz)?;
    validate_unicycle(&s.plant.unicycle)?;
    validate_pairing(s)?;
    validate_timing(&s.timing, s.plant.rate_hz)?;
    s.plant.landing.validate(&s.timing)?;
    validate_debug(&s.debug, s.swarm.n)?;
    validate_target(&s.target)?;
    positive("plant.mass", s.plant.mass)?;
    validate_supervisor(&s.supervisor)?;
    for (i, f) in s.fault.iter().enumerate() {
        validate_fault(s, i, f)?;
    }
    s.deploy.validate(deploy_context(s))?;
    validate_external(s)?;
    crate::fmu::validate(s)?;
    validate_expect(s, &s.expect)
}

/// `[[expect]]`: each rule against the run's fault timeline.
fn validate_expect(s: &Scenario, rules: &[Expect]) -> Result<(), Invalid> {
    let kinds: Vec<FaultKind> = s.fault.iter().map(|f| f.kind).collect();
    for (i, e) in rules.iter().enumerate() {
        crate::expect::validate(i, e, &kinds)?;
    }
    Ok(())
}

/// `[plant] external` and `[swarm] external_agents`: UAVs that exist, once each; one process
/// per UAV (a host's range cannot leave one out); no link (its far side would need the bench's
/// processes too); no fault that kills a process the launcher did not start.
fn validate_external(s: &Scenario) -> Result<(), Invalid> {
    let ext = &s.swarm.external_agents;
    let key = "swarm.external_agents";
    for (i, &u) in ext.iter().enumerate() {
        check(u < s.swarm.n, key, || {
            format!(
                "[{i}] = {u} names a UAV that does not exist: allowed 0..{}",
                s.swarm.n
            )
        })?;
        check(!ext[..i].contains(&u), key, || {
            format!("[{i}] = {u} is listed twice")
        })?;
    }
    let external = s.plant.external || !ext.is_empty();
    let key = if s.plant.external {
        "plant.external"
    } else {
        key
    };
    check(
        !external || s.swarm.agents_per_process == 1 || ext.is_empty(),
        key,
        || "needs swarm.agents_per_process = 1".into(),
    )?;
    check(!external || !s.deploy.is_split(), key, || {
        "cannot be combined with a run over hosts (deploy)".into()
    })?;
    for (i, f) in s.fault.iter().enumerate() {
        let kills_external = match (f.kind, f.uav) {
            (FaultKind::PlantCrash, _) => s.plant.external,
            (FaultKind::AgentCrash | FaultKind::AgentStall, UavSelect::One(u)) => ext.contains(&u),
            _ => false,
        };
        check(!kills_external, &format!("fault[{i}].kind"), || {
            format!(
                "{:?} hits a process of the bench's own, which the launcher did not start",
                f.kind
            )
            .to_lowercase()
        })?;
    }
    Ok(())
}

/// `[swarm]`: N within the message arrays, the formation's objectives, the process layout.
fn validate_swarm(w: &Swarm) -> Result<(), Invalid> {
    check((1..=MAX_UAVS).contains(&w.n), "swarm.n", || {
        format!("= {} is out of range: allowed 1..={MAX_UAVS}", w.n)
    })?;
    positive("swarm.r_d", w.r_d)?;
    finite("swarm.phi_d", w.phi_d)?;
    check((0.0..=1.0).contains(&w.gamma), "swarm.gamma", || {
        format!("= {} is out of range: allowed 0..=1", w.gamma)
    })?;
    let g = w.recovery_gamma();
    check((0.0..=1.0).contains(&g), "swarm.gamma_recovery", || {
        format!("= {g} is out of range: allowed 0..=1")
    })?;
    check(
        w.gamma_recovery.is_none() || w.respacing() == Respacing::Consensus,
        "swarm.gamma_recovery",
        || {
            "is eq. 33's γ of swarm.respacing = \"consensus\"; with \"slots\" it has no use: \
             remove it, or set swarm.respacing = \"consensus\""
                .into()
        },
    )?;
    check(
        (1..=MAX_UAVS).contains(&w.agents_per_process),
        "swarm.agents_per_process",
        || {
            format!(
                "= {} is out of range: allowed 1..={MAX_UAVS}",
                w.agents_per_process
            )
        },
    )?;
    check(
        (1..=64).contains(&w.agent_threads),
        "swarm.agent_threads",
        || format!("= {} is out of range: allowed 1..=64", w.agent_threads),
    )
}

/// `[plant]`: its rate and command limit, the axis models (the plant's and the one the
/// controller believes), and the initial positions.
fn validate_plant(s: &Scenario) -> Result<(), Invalid> {
    let p = &s.plant;
    check(
        p.rate_hz.is_finite() && (1.0..=10_000.0).contains(&p.rate_hz),
        "plant.rate_hz",
        || format!("= {} is out of range: allowed 1..=10000", p.rate_hz),
    )?;
    positive("plant.max_command", p.max_command)?;
    let w = &p.wash;
    non_negative("plant.wash.strength", w.strength)?;
    positive("plant.wash.length", w.length)?;
    non_negative("plant.wash.turbulence", w.turbulence)?;
    positive("plant.wash.tau", w.tau)?;
    validate_model("plant.qball", &p.qball)?;
    validate_model("controller.model", &s.controller.model)?;
    validate_initial(s)
}

/// One second-order axis model, its keys under `prefix`: damping and stiffness ≥ 0, input gains
/// > 0 (the feedback linearisation divides by them).
fn validate_model(prefix: &str, m: &QballConstants) -> Result<(), Invalid> {
    non_negative(&format!("{prefix}.kx"), m.kx)?;
    non_negative(&format!("{prefix}.cx"), m.cx)?;
    positive(&format!("{prefix}.bx"), m.bx)?;
    non_negative(&format!("{prefix}.ky"), m.ky)?;
    non_negative(&format!("{prefix}.cy"), m.cy)?;
    positive(&format!("{prefix}.by"), m.by)
}

/// `plant.initial`: one finite position per UAV, each outside the safety distance of the
/// target's starting point, so that no controller starts with its constraint violated.
fn validate_initial(s: &Scenario) -> Result<(), Invalid> {
    let p = &s.plant;
    check(p.initial.len() == s.swarm.n, "plant.initial", || {
        format!(
            "has {} positions but swarm.n = {}: give exactly one [x, y] per UAV",
            p.initial.len(),
            s.swarm.n
        )
    })?;
    let (tx, ty) = target_start(&s.target);
    for (i, q) in p.initial.iter().enumerate() {
        check(q.iter().all(|v| v.is_finite()), "plant.initial", || {
            format!("position {i} = {q:?} is not finite")
        })?;
        let r = ((q[0] - tx).powi(2) + (q[1] - ty).powi(2)).sqrt();
        check(r > s.controller.r_safe, "plant.initial", || {
            format!(
                "position {i} = {q:?} is {r:.3} m from the target: allowed > controller.r_safe = {}",
                s.controller.r_safe
            )
        })?;
    }
    validate_spacing(s)
}

/// No two initial positions closer than `controller.d_min` (checked on a grid: O(N)).
fn validate_spacing(s: &Scenario) -> Result<(), Invalid> {
    let d = s.d_min();
    let points = &s.plant.initial;
    let mut grid = SpacingGrid::new(d);
    for (i, &q) in points.iter().enumerate() {
        if !grid.clear_of(q, &points[..i]) {
            let (j, dist) = (0..i)
                .map(|j| (j, (points[j][0] - q[0]).hypot(points[j][1] - q[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((0, 0.0));
            return Err((
                "plant.initial".into(),
                format!(
                    "UAVs {j} at {:?} and {i} at {q:?} are {dist:.3} m apart: allowed ≥ \
                     controller.d_min = {d} m",
                    points[j]
                ),
            ));
        }
        grid.insert(q, i);
    }
    Ok(())
}

/// The target's starting point: a circle starts at its centre + radius.
fn target_start(t: &Target) -> (f64, f64) {
    match t.motion {
        TargetMotion::Circle => (t.x + t.radius, t.y),
        _ => (t.x, t.y),
    }
}

/// `[controller]`: the horizon, a control period of whole plant ticks, the weights and bounds,
/// and the NMPC's iteration limits (its budget fits in one control period).
fn validate_controller(c: &Controller, rate_hz: f64) -> Result<(), Invalid> {
    check((1..=50).contains(&c.horizon), "controller.horizon", || {
        format!("= {} is out of range: allowed 1..=50", c.horizon)
    })?;
    positive("controller.dt", c.dt)?;
    let tpc = c.dt * rate_hz;
    check(
        (tpc - tpc.round()).abs() < 1e-6 && tpc.round() >= 1.0,
        "controller.dt",
        || {
            format!(
                "= {} must be a whole number (≥ 1) of plant periods 1/plant.rate_hz = {} s",
                c.dt,
                1.0 / rate_hz
            )
        },
    )?;
    non_negative("controller.alpha", c.alpha)?;
    non_negative("controller.beta", c.beta)?;
    non_negative("controller.mu", c.mu)?;
    positive("controller.v1_max", c.v1_max)?;
    positive("controller.v2_max", c.v2_max)?;
    positive("controller.phidot_max", c.phidot_max)?;
    non_negative("controller.r_safe", c.r_safe)?;
    if let Some(d) = c.d_min {
        non_negative("controller.d_min", d)?;
    }
    if let Some(v) = c.rdot_max {
        positive("controller.rdot_max", v)?;
    }
    check(
        c.nmpc.max_iterations >= 1 && c.nmpc.max_iterations <= 1000,
        "controller.nmpc.max_iterations",
        || {
            format!(
                "= {} is out of range: allowed 1..=1000",
                c.nmpc.max_iterations
            )
        },
    )?;
    positive("controller.nmpc.budget", c.nmpc.budget)?;
    check(c.nmpc.budget <= c.dt, "controller.nmpc.budget", || {
        format!(
            "= {} s is out of range: allowed ≤ controller.dt = {} s",
            c.nmpc.budget, c.dt
        )
    })
}

/// `[plant.unicycle]`: a speed range above zero that holds the initial speed, and bounds on
/// the inputs.
fn validate_unicycle(u: &UnicycleConstants) -> Result<(), Invalid> {
    positive("plant.unicycle.v_min", u.v_min)?;
    check(
        u.v_max.is_finite() && u.v_max > u.v_min,
        "plant.unicycle.v_max",
        || {
            format!(
                "= {} is out of range: allowed > plant.unicycle.v_min = {}",
                u.v_max, u.v_min
            )
        },
    )?;
    positive("plant.unicycle.a_max", u.a_max)?;
    positive("plant.unicycle.w_max", u.w_max)?;
    check(
        (u.v_min..=u.v_max).contains(&u.initial_speed),
        "plant.unicycle.initial_speed",
        || {
            format!(
                "= {} is out of range: allowed {}..={}",
                u.initial_speed, u.v_min, u.v_max
            )
        },
    )?;
    finite("plant.unicycle.initial_heading", u.initial_heading)
}

/// Consistency across sections: the controller flies the plant's vehicle, and the orbit
/// (R_D, φ_D) lies inside the controller's constraints.
fn validate_pairing(s: &Scenario) -> Result<(), Invalid> {
    let (w, p, c) = (&s.swarm, &s.plant, &s.controller);
    let pairs_ok = matches!(
        (p.vehicle, c.kind),
        (Vehicle::Qball, ControllerKind::Lmpc) | (Vehicle::Unicycle, ControllerKind::Nmpc)
    );
    check(pairs_ok, "controller.kind", || {
        format!(
            "= {:?} does not fly plant.vehicle = {:?}: the LMPC flies the qball, the NMPC the unicycle",
            c.kind, p.vehicle
        )
        .to_lowercase()
    })?;
    check(c.r_safe < w.r_d, "controller.r_safe", || {
        format!(
            "= {} is out of range: allowed < swarm.r_d = {}",
            c.r_safe, w.r_d
        )
    })?;
    check(w.phi_d.abs() < c.phidot_max, "swarm.phi_d", || {
        format!(
            "= {} is out of range: allowed |φ_D| < controller.phidot_max = {}",
            w.phi_d, c.phidot_max
        )
    })?;
    // Neighbours on the formation are 2 R_D sin(π/N) apart: it must hold d_min.
    let spacing = 2.0 * w.r_d * (std::f64::consts::PI / w.n as f64).sin();
    let d = s.d_min();
    check(w.n < 2 || spacing >= d, "controller.d_min", || {
        format!(
            "= {d} m is out of range: the formation of swarm.n = {} on swarm.r_d = {} m spaces \
             neighbours {spacing:.3} m apart (2 R_D sin(π/N)); allowed ≤ {spacing:.3}, or a larger \
             swarm.r_d",
            w.n, w.r_d
        )
    })
}

/// `[timing]`: a bounded run, a deadline of whole plant ticks within it, timeouts ordered
/// failsafe < removal, then `[timing.realtime]`.
fn validate_timing(t: &Timing, rate_hz: f64) -> Result<(), Invalid> {
    positive("timing.duration", t.duration)?;
    check(t.duration <= 86_400.0, "timing.duration", || {
        format!(
            "= {} is out of range: allowed 0 < duration ≤ 86400 s",
            t.duration
        )
    })?;
    positive("timing.mpc_deadline", t.mpc_deadline)?;
    check(t.mpc_deadline <= t.duration, "timing.mpc_deadline", || {
        format!(
            "= {} s is longer than the run (timing.duration = {} s)",
            t.mpc_deadline, t.duration
        )
    })?;
    let dt = t.mpc_deadline * rate_hz;
    check(
        (dt - dt.round()).abs() < 1e-6 && dt.round() >= 1.0,
        "timing.mpc_deadline",
        || {
            format!(
                "= {} must be a whole number (≥ 1) of plant periods",
                t.mpc_deadline
            )
        },
    )?;
    validate_timeouts(t, rate_hz)?;
    validate_realtime(&t.realtime)
}

/// The failsafe and removal timeouts (removal strictly later), and the wall-clock waits.
fn validate_timeouts(t: &Timing, rate_hz: f64) -> Result<(), Invalid> {
    positive("timing.setpoint_timeout", t.setpoint_timeout)?;
    check(
        t.setpoint_timeout * rate_hz >= 1.0,
        "timing.setpoint_timeout",
        || {
            format!(
                "= {} is out of range: allowed ≥ one plant period",
                t.setpoint_timeout
            )
        },
    )?;
    check(
        t.removal_timeout.is_finite() && t.removal_timeout > t.setpoint_timeout,
        "timing.removal_timeout",
        || {
            format!(
                "= {} is out of range: allowed > timing.setpoint_timeout = {}",
                t.removal_timeout, t.setpoint_timeout
            )
        },
    )?;
    positive("timing.lockstep_timeout", t.lockstep_timeout)?;
    positive("timing.startup_timeout", t.startup_timeout)?;
    validate_commands(t)
}

/// `timing.commands`: sim times within the run, rising.
fn validate_commands(t: &Timing) -> Result<(), Invalid> {
    let mut last = -1.0f64;
    for (j, c) in t.commands.iter().enumerate() {
        check(
            c.at.is_finite() && c.at >= 0.0 && c.at <= t.duration && c.at > last,
            "timing.commands",
            || {
                format!(
                    "[{j}].at = {} is out of range: allowed 0 ≤ at ≤ timing.duration = {} s, \
                     each later than the one before",
                    c.at, t.duration
                )
            },
        )?;
        last = c.at;
    }
    Ok(())
}

/// `[timing.realtime]`: a SCHED_FIFO priority the kernel accepts and CPU numbers a CPU set holds.
fn validate_realtime(rt: &RealtimeOptions) -> Result<(), Invalid> {
    check(
        rt.fifo_priority <= 99,
        "timing.realtime.fifo_priority",
        || {
            format!(
                "= {} is out of range: allowed 0 (off) or 1..=99",
                rt.fifo_priority
            )
        },
    )?;
    check(
        rt.cpu.iter().all(|c| *c < 1024),
        "timing.realtime.cpu",
        || {
            format!(
                "= {:?} is out of range: allowed CPU numbers 0..1024",
                rt.cpu
            )
        },
    )?;
    // Polling is bounded so that a waiting reader never keeps a core busy for long.
    for (key, v) in [
        ("timing.realtime.wake_lead_us", rt.wake_lead_us),
        ("timing.realtime.wake_poll_us", rt.wake_poll_us),
    ] {
        check(v <= MAX_WAKE_POLL_US, key, || {
            format!("= {v} is out of range: allowed 0..={MAX_WAKE_POLL_US} µs")
        })?;
    }
    Ok(())
}

/// The longest `timing.realtime.wake_lead_us` and `wake_poll_us`: a fifth of the 100 Hz period.
const MAX_WAKE_POLL_US: u64 = 2_000;

/// `[debug]`: a delay ≥ 0, for every UAV or one that exists.
fn validate_debug(d: &Debug, n: usize) -> Result<(), Invalid> {
    non_negative("debug.solve_delay", d.solve_delay)?;
    check(
        d.solve_delay_uav >= -1 && d.solve_delay_uav < n as i64,
        "debug.solve_delay_uav",
        || {
            format!(
                "= {} is out of range: allowed -1 (all) or 0..{}",
                d.solve_delay_uav, n
            )
        },
    )
}

/// `[target]`: a finite start and motion, and the random walk's σ and τ.
fn validate_target(tg: &Target) -> Result<(), Invalid> {
    for (k, v) in [
        ("target.x", tg.x),
        ("target.y", tg.y),
        ("target.vx", tg.vx),
        ("target.vy", tg.vy),
        ("target.omega", tg.omega),
    ] {
        finite(k, v)?;
    }
    positive("target.radius", tg.radius)?;
    non_negative("target.sigma", tg.sigma)?;
    positive("target.tau", tg.tau)
}

/// `[supervisor]`: a restart delay ≥ 0 and a bounded number of restarts.
fn validate_supervisor(sv: &Supervisor) -> Result<(), Invalid> {
    non_negative("supervisor.restart_delay", sv.restart_delay)?;
    check(sv.max_restarts <= 100, "supervisor.max_restarts", || {
        format!("= {} is out of range: allowed 0..=100", sv.max_restarts)
    })
}

/// What `[deploy]`'s checks need of the rest of the scenario.
fn deploy_context(s: &Scenario) -> crate::deploy::Context<'_> {
    crate::deploy::Context {
        n: s.swarm.n,
        batch: s.swarm.agents_per_process,
        mode: s.timing.mode,
        external: &s.swarm.external_agents,
    }
}

/// One `[[fault]]` entry; keys are named `fault[i].key`.
fn validate_fault(s: &Scenario, i: usize, f: &Fault) -> Result<(), Invalid> {
    let key = |k: &str| format!("fault[{i}].{k}");
    validate_fault_window(s, f, &key)?;
    validate_fault_kind(s, f, &key)?;
    validate_fault_params(f, &key)
}

/// When and whom a fault hits: a start within the run, a duration ≥ 0, a UAV that exists.
fn validate_fault_window(
    s: &Scenario,
    f: &Fault,
    key: &impl Fn(&str) -> String,
) -> Result<(), Invalid> {
    check(
        f.at.is_finite() && f.at >= 0.0 && f.at < s.timing.duration,
        &key("at"),
        || {
            format!(
                "= {} is out of range: allowed 0 ≤ at < timing.duration = {} s",
                f.at, s.timing.duration
            )
        },
    )?;
    non_negative(&key("duration"), f.duration)?;
    if let UavSelect::One(u) = f.uav {
        check(u < s.swarm.n, &key("uav"), || {
            format!(
                "= {u} names a UAV that does not exist: allowed 0..{} or \"all\"",
                s.swarm.n
            )
        })?;
    }
    Ok(())
}

/// What the kind needs from the run: state faults a single-UAV agent to apply them, process
/// faults one UAV, a link cut a link, a plant crash a realtime clock to resume on; every kind
/// but the crashes a duration > 0.
fn validate_fault_kind(
    s: &Scenario,
    f: &Fault,
    key: &impl Fn(&str) -> String,
) -> Result<(), Invalid> {
    if s.swarm.agents_per_process > 1 {
        check(
            !matches!(f.kind, FaultKind::StateDrop | FaultKind::StateDelay),
            &key("kind"),
            || {
                format!(
                    "{:?} is applied by a single-UAV agent: it needs swarm.agents_per_process = 1",
                    f.kind
                )
                .to_lowercase()
            },
        )?;
    }
    match f.kind {
        FaultKind::AgentCrash | FaultKind::AgentStall => {
            check(matches!(f.uav, UavSelect::One(_)), &key("uav"), || {
                format!("{:?} needs one UAV: allowed 0..{}", f.kind, s.swarm.n).to_lowercase()
            })?;
        }
        FaultKind::LinkCut => {
            s.deploy.check_cut(s.timing.mode, &key("kind"))?;
            if let UavSelect::One(u) = f.uav {
                check(s.deploy.is_far(u), &key("uav"), || {
                    format!(
                        "= {u}: its agent runs on the plant's host, which has no link of its own \
                         to cut; name a UAV of another host, or \"all\""
                    )
                })?;
            }
        }
        FaultKind::HostCrash => {
            let far = matches!(f.uav, UavSelect::One(u) if s.deploy.is_far(u));
            check(far, &key("uav"), || {
                "= \"host_crash\" names a UAV whose agent runs on a host other than the \
                 plant's (deploy.host): that host crashes"
                    .into()
            })?;
        }
        FaultKind::PlantCrash => {
            check(s.timing.mode == Mode::Realtime, &key("kind"), || {
                "= \"plant_crash\" needs timing.mode = \"realtime\": a lockstep run has no clock \
                 to resume on"
                    .into()
            })?;
        }
        _ => {}
    }
    let needs_duration = !matches!(
        f.kind,
        FaultKind::AgentCrash | FaultKind::PlantCrash | FaultKind::HostCrash
    );
    check(
        !needs_duration || f.duration > 0.0,
        &key("duration"),
        || {
            format!(
                "= {} is out of range: this kind needs a duration > 0 s",
                f.duration
            )
        },
    )
}

/// The kind's parameters: a probability, delays the delay lines can hold, finite noise, bias
/// and force.
fn validate_fault_params(f: &Fault, key: &impl Fn(&str) -> String) -> Result<(), Invalid> {
    check(
        (0.0..=1.0).contains(&f.probability),
        &key("probability"),
        || format!("= {} is out of range: allowed 0..=1", f.probability),
    )?;
    non_negative(&key("delay"), f.delay)?;
    non_negative(&key("jitter"), f.jitter)?;
    check(f.delay + f.jitter <= MAX_FAULT_DELAY, &key("delay"), || {
        format!(
            "+ jitter = {} s is out of range: allowed ≤ {MAX_FAULT_DELAY} s",
            f.delay + f.jitter
        )
    })?;
    non_negative(&key("sigma"), f.sigma)?;
    non_negative(&key("sigma_v"), f.sigma_v)?;
    for v in f.bias {
        finite(&key("bias"), v)?;
    }
    for v in f.force {
        finite(&key("force"), v)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_is_the_default() {
        assert_eq!(
            ScenarioSource::builtin().load().unwrap(),
            Scenario::default()
        );
    }

    #[test]
    fn the_start_rule_parses_and_bad_ones_name_the_key() {
        let load = |v: &str| {
            ScenarioSource::from_str("f.toml", &format!("[timing]\nstart = {v}\n"))
                .unwrap()
                .load()
        };
        assert_eq!(Scenario::default().timing.start, Start::Immediately);
        assert_eq!(
            load("\"immediately\"").unwrap().timing.start,
            Start::Immediately
        );
        assert_eq!(
            load("\"on_command\"").unwrap().timing.start,
            Start::OnCommand
        );
        assert_eq!(load("\"at 20.0\"").unwrap().timing.start, Start::At(20.0));
        assert_eq!(load("\" at  2.5 \"").unwrap().timing.start, Start::At(2.5));
        assert_eq!(Start::At(20.0).at_ns(), Some(20_000_000_000));
        assert_eq!(Start::Immediately.at_ns(), Some(0));
        assert_eq!(Start::OnCommand.at_ns(), None);
        // It survives the resolved scenario that every process of a run reads.
        let mut s = Scenario::default();
        s.timing.start = Start::At(20.0);
        let text = ScenarioSource::resolved_toml(&s);
        assert!(text.contains("start = \"at 20.0\""), "{text}");
        let back = ScenarioSource::from_str("x", &text)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(back.timing.start, Start::At(20.0));
        for bad in [
            "\"later\"",
            "\"at\"",
            "\"at x\"",
            "\"at -1\"",
            "\"at inf\"",
            "20.0",
        ] {
            let e = load(bad).unwrap_err();
            assert_eq!(e.line, Some(2), "{bad}: {e}");
            assert!(e.to_string().contains("start"), "{bad}: {e}");
        }
        let e = load("\"later\"").unwrap_err().to_string();
        assert!(e.contains("on_command") && e.contains("at SECONDS"), "{e}");
        let e = load("\"at -1\"").unwrap_err().to_string();
        assert!(e.contains("≥ 0"), "{e}");
        // --set takes it as a string.
        let mut src = ScenarioSource::builtin();
        src.set("timing.start=on_command").unwrap();
        assert_eq!(src.load().unwrap().timing.start, Start::OnCommand);
    }

    #[test]
    fn resolved_toml_round_trips() {
        let s = Scenario::default();
        let text = ScenarioSource::resolved_toml(&s);
        let back = ScenarioSource::from_str("x", &text)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn range_error_names_key_line_and_range() {
        let src = ScenarioSource::from_str("f.toml", "[swarm]\nr_d = 1.5\nn = 0\n").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::Range);
        assert_eq!(e.key.as_deref(), Some("swarm.n"));
        assert_eq!(e.line, Some(3));
        assert!(e.to_string().contains("1..=4096"), "{e}");
    }

    #[test]
    fn a_reader_may_poll_only_a_bounded_while_and_wakes_by_a_known_name() {
        let mut src = ScenarioSource::builtin();
        src.set("timing.realtime.wake_poll_us=5000").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::Range);
        assert_eq!(e.key.as_deref(), Some("timing.realtime.wake_poll_us"));
        assert!(e.to_string().contains("0..=2000"), "{e}");
        let mut src = ScenarioSource::builtin();
        src.set("timing.realtime.wake=spin").unwrap();
        let e = src.load().unwrap_err();
        assert!(e.to_string().contains("timing.realtime.wake"), "{e}");
        let mut src = ScenarioSource::builtin();
        src.set("timing.realtime.wake=poll").unwrap();
        assert_eq!(src.load().unwrap().timing.realtime.wake, Wake::Poll);
    }

    #[test]
    fn unknown_key_in_file_names_its_line() {
        let src = ScenarioSource::from_str("f.toml", "[swarm]\nn = 3\nradius = 2\n").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::UnknownKey);
        assert_eq!(e.line, Some(3), "{e}");
        assert!(e.to_string().contains("radius"), "{e}");
    }

    #[test]
    fn wrong_type_is_an_error() {
        let src = ScenarioSource::from_str("f.toml", "[swarm]\nn = \"three\"\n").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::Type);
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[test]
    fn syntax_error_names_line() {
        let e = ScenarioSource::from_str("f.toml", "[swarm]\nn = = 3\n")
            .err()
            .unwrap();
        assert_eq!(e.kind, ScenarioErrorKind::Syntax);
        assert_eq!(e.line, Some(2));
    }

    #[test]
    fn overrides_apply_and_unknown_ones_fail() {
        let mut src = ScenarioSource::builtin();
        src.set("controller.mu=1").unwrap();
        src.set("timing.mode=realtime").unwrap();
        src.set("plant.qball.kx=2.5").unwrap();
        let s = src.load().unwrap();
        assert_eq!(s.controller.mu, 1.0);
        assert_eq!(s.timing.mode, Mode::Realtime);
        assert_eq!(s.plant.qball.kx, 2.5);
        let e = src.set("controller.nu=1").unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::UnknownKey);
        assert!(e.to_string().contains("controller.nu"), "{e}");
        assert_eq!(
            src.set("swarm").unwrap_err().kind,
            ScenarioErrorKind::BadOverride
        );
    }

    #[test]
    fn override_errors_say_what_is_wrong() {
        let mut src = ScenarioSource::builtin();
        let e = src.set("swarm..n=3").unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::BadOverride);
        assert_eq!(e.key.as_deref(), Some("swarm..n"));
        assert_eq!(e.message, "expected section.key=value");
        let e = src.set("nosuch.key=1").unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::UnknownKey);
        assert!(
            e.message
                .starts_with("unknown key; the sections are name, swarm"),
            "{e}"
        );
        let e = src.set("supervisor.restrat=true").unwrap_err();
        assert!(
            e.message
                .starts_with("unknown key; [supervisor] has supervisor."),
            "{e}"
        );
        // A key under a value that is not a table.
        let mut src = ScenarioSource::from_str("t.toml", "plant = 3\n").unwrap();
        let e = src.set("plant.rate_hz=50").unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::Type);
        assert_eq!(e.message, "plant is not a table in the scenario");
        // An inline table takes a new key.
        let mut src = ScenarioSource::from_str("t.toml", "plant = { rate_hz = 50.0 }\n").unwrap();
        src.set("plant.mass=2").unwrap();
        let s = src.load().unwrap();
        assert_eq!((s.plant.rate_hz, s.plant.mass), (50.0, 2.0));
    }

    #[test]
    fn the_first_broken_check_is_the_error() {
        // One bad value per group of checks, in the order they run: with the values from `k` on
        // all bad, the error names the `k`-th.
        let bad = [
            ("swarm.gamma", "2"),
            ("swarm.gamma_recovery", "-0.5"),
            ("plant.rate_hz", "0"),
            ("plant.qball.bx", "0"),
            ("controller.model.kx", "-1"),
            ("controller.horizon", "0"),
            ("plant.unicycle.v_min", "0"),
            ("controller.kind", "nmpc"),
            ("timing.duration", "0"),
            ("timing.setpoint_timeout", "0"),
            ("timing.realtime.fifo_priority", "100"),
            ("debug.solve_delay", "-1"),
            ("target.tau", "0"),
            ("plant.mass", "0"),
            ("supervisor.max_restarts", "101"),
        ];
        for k in 0..bad.len() {
            let mut src = ScenarioSource::builtin();
            for (key, value) in &bad[k..] {
                src.set(&format!("{key}={value}")).unwrap();
            }
            let e = src.load().unwrap_err();
            assert_eq!(e.kind, ScenarioErrorKind::Range, "{e}");
            assert_eq!(e.key.as_deref(), Some(bad[k].0), "{e}");
        }
    }

    #[test]
    fn d_min_defaults_to_the_vehicles_and_can_be_set_or_turned_off() {
        assert_eq!(ScenarioSource::builtin().load().unwrap().d_min(), 0.8);
        for (value, want) in [("0", 0.0), ("1.1", 1.1)] {
            let mut src = ScenarioSource::builtin();
            src.set(&format!("controller.d_min={value}")).unwrap();
            assert_eq!(src.load().unwrap().d_min(), want);
        }
        let mut src = ScenarioSource::builtin();
        src.set("controller.d_min=-1").unwrap();
        assert_eq!(
            src.load().unwrap_err().key.as_deref(),
            Some("controller.d_min")
        );
    }

    #[test]
    fn the_wash_is_off_by_default_and_its_keys_are_checked() {
        assert_eq!(Scenario::default().plant.wash.strength, 0.0);
        for (key, value) in [
            ("plant.wash.strength", "-0.1"),
            ("plant.wash.length", "0"),
            ("plant.wash.turbulence", "-1"),
            ("plant.wash.tau", "0"),
        ] {
            let mut src = ScenarioSource::builtin();
            src.set(&format!("{key}={value}")).unwrap();
            let e = src.load().unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{e}");
        }
    }

    #[test]
    fn gamma_recovery_defaults_to_gamma_and_belongs_to_the_consensus() {
        let text = "[swarm]\ngamma = 0.3\nrespacing = \"consensus\"\n";
        let src = || ScenarioSource::from_str("g.toml", text).unwrap();
        assert_eq!(src().load().unwrap().swarm.recovery_gamma(), 0.3);
        let mut src = src();
        src.set("swarm.gamma_recovery=0.8").unwrap();
        let s = src.load().unwrap();
        assert_eq!((s.swarm.gamma, s.swarm.recovery_gamma()), (0.3, 0.8));
        let load = |t: &str| ScenarioSource::from_str("g.toml", t).unwrap().load();
        let e = load("[swarm]\nrespacing = \"consensus\"\ngamma_recovery = 1.5\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("swarm.gamma_recovery"), "{e}");
        // With the slot law (the default when vehicles land) it has no use, and says so.
        let e = load("[swarm]\ngamma_recovery = 0.6\n").unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("swarm.gamma_recovery"), Some(2))
        );
        assert!(e.message.contains("respacing = \"consensus\""), "{e}");
    }

    #[test]
    fn the_failsafe_lands_by_default_and_its_keys_are_checked() {
        let s = Scenario::default();
        assert_eq!(s.plant.failsafe, FailsafePolicy::Land);
        // Landing starts at the removal timeout unless set, 1 s to the ground; slots re-space.
        assert_eq!(s.plant.landing.after, Some(s.timing.removal_timeout));
        assert_eq!(s.landing_ticks(), Some((100, 100)));
        assert_eq!(s.swarm.respacing, Some(Respacing::Slots));
        let load = |t: &str| ScenarioSource::from_str("f.toml", t).unwrap().load();
        let hover = load("[plant]\nfailsafe = \"hover\"\n").unwrap();
        assert_eq!(hover.landing_ticks(), None);
        assert_eq!(
            hover.swarm.respacing,
            Some(Respacing::Consensus),
            "as before"
        );
        let set =
            load("[plant]\nfailsafe = \"land\"\n[plant.landing]\nafter = 0.5\ndescent = 2.0\n");
        assert_eq!(set.unwrap().landing_ticks(), Some((50, 200)));
        // Each bad value names its key and line, and the range.
        for (text, key, line, says) in [
            (
                "[plant]\nfailsafe = \"drop\"\n",
                "plant.failsafe",
                2,
                "unknown variant",
            ),
            (
                "[plant.landing]\nafter = 0.1\n",
                "plant.landing.after",
                2,
                "setpoint_timeout",
            ),
            (
                "[plant.landing]\nafter = inf\n",
                "plant.landing.after",
                2,
                "86400",
            ),
            (
                "[plant.landing]\ndescent = -1.0\n",
                "plant.landing.descent",
                2,
                "0..=600",
            ),
            (
                "[swarm]\nrespacing = \"fast\"\n",
                "swarm.respacing",
                2,
                "unknown variant",
            ),
        ] {
            let e = load(text).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{text}: {e}");
            assert_eq!(e.line, Some(line), "{text}: {e}");
            assert!(e.to_string().contains(says), "{text}: {e}");
        }
        let e = load("[plant.landing]\nheight = 1.0\n").unwrap_err();
        assert_eq!(
            (&e.kind, e.line),
            (&ScenarioErrorKind::UnknownKey, Some(2)),
            "{e}"
        );
        assert!(e.to_string().contains("height"), "{e}");
        // A removal timeout set in the file moves the landing with it.
        let later = load("[timing]\nremoval_timeout = 2.0\n").unwrap();
        assert_eq!(later.landing_ticks(), Some((200, 100)));
    }

    #[test]
    fn override_out_of_range_names_the_override() {
        let mut src = ScenarioSource::builtin();
        src.set("swarm.r_d=0").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.key.as_deref(), Some("swarm.r_d"));
        assert!(e.to_string().contains("--set swarm.r_d=0"), "{e}");
    }

    #[test]
    fn fault_timeline_parses_and_bad_entries_name_their_line() {
        let text =
            "[swarm]\nn = 3\n\n[[fault]]\nat = 5.0\nduration = 2.0\nkind = \"setpoint_drop\"\n\
                    probability = 0.2\n\n[[fault]]\nat = 20.0\nuav = 1\nkind = \"agent_crash\"\n";
        let s = ScenarioSource::from_str("f.toml", text)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(s.fault.len(), 2);
        assert_eq!(s.fault[0].uav, UavSelect::All(AllUavs::All));
        assert_eq!(s.fault[1].uav, UavSelect::One(1));
        let c = s.fault[0].command();
        assert_eq!(c.kind, FaultKind::SetpointDrop as u32);
        assert_eq!(c.at_ns, 5_000_000_000);
        assert_eq!(c.params[0], 0.2);
        // Round trip through the resolved TOML.
        let back = ScenarioSource::from_str("x", &ScenarioSource::resolved_toml(&s))
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(back, s);

        let bad = "[[fault]]\nat = 1.0\nkind = \"agent_crash\"\nuav = 7\n";
        let e = ScenarioSource::from_str("f.toml", bad)
            .unwrap()
            .load()
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fault[0].uav"), "{e}");
        assert_eq!(e.line, Some(4), "{e}");
        assert!(e.to_string().contains("does not exist"), "{e}");

        let bad = "[[fault]]\nat = 1.0\nkind = \"melt\"\n";
        let e = ScenarioSource::from_str("f.toml", bad)
            .unwrap()
            .load()
            .unwrap_err();
        assert_eq!(e.kind, ScenarioErrorKind::Type, "{e}");
        assert_eq!(e.line, Some(3), "{e}");

        let bad =
            "[[fault]]\nat = 1.0\nduration = 1.0\nkind = \"setpoint_drop\"\nprobability = 2\n";
        let e = ScenarioSource::from_str("f.toml", bad)
            .unwrap()
            .load()
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fault[0].probability"), "{e}");
        assert_eq!(e.line, Some(5), "{e}");

        let bad = "[[fault]]\nat = 1.0\nkind = \"plant_crash\"\n";
        let e = ScenarioSource::from_str("f.toml", bad)
            .unwrap()
            .load()
            .unwrap_err();
        assert!(e.to_string().contains("realtime"), "{e}");
    }

    #[test]
    fn expect_rules_load_and_bad_ones_name_key_and_line() {
        let text = "[[fault]]\nat = 1.0\nuav = 1\nkind = \"agent_crash\"\n\n[[expect]]\n\
                    name = \"crash\"\nafter = \"agent_crash\"\nexpect = \"failsafe_entered\"\n\
                    within = 0.3\n\n[[expect]]\nalways = \"r_min\"\nat_least = 0.5\n";
        let s = ScenarioSource::from_str("e.toml", text)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(s.expect.len(), 2);
        assert_eq!(s.expect[0].label(0), "crash");
        assert_eq!(s.expect[1].label(1), "expect[1]");
        let back = ScenarioSource::from_str("x", &ScenarioSource::resolved_toml(&s))
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(back, s);

        let bad = |text: &str| {
            ScenarioSource::from_str("e.toml", text)
                .unwrap()
                .load()
                .unwrap_err()
        };
        let e = bad("[[expect]]\nafter = \"removed\"\nexpect = \"rejoined\"\nwithin = -1.0\n");
        assert_eq!(e.key.as_deref(), Some("expect[0].within"), "{e}");
        assert_eq!(e.line, Some(4), "{e}");
        let e = bad("[[expect]]\nafter = \"removed\"\nexpect = \"rejoin\"\nwithin = 1.0\n");
        assert_eq!(e.key.as_deref(), Some("expect[0].expect"), "{e}");
        assert_eq!(e.line, Some(3), "{e}");
        let e = bad("[[expect]]\nafter = \"link_cut\"\nexpect = \"formation\"\nwithin = 30.0\n");
        assert_eq!(e.key.as_deref(), Some("expect[0].after"), "{e}");
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.to_string().contains("no [[fault]]"), "{e}");
        let e = bad("[[expect]]\nnever = \"mpc_miss\"\nwithin = 1.0\n");
        assert_eq!(e.key.as_deref(), Some("expect[0].within"), "{e}");
        let e = bad("[[expect]]\nnever = \"mpc_miss\"\nsoon = 1.0\n");
        assert_eq!(e.kind, ScenarioErrorKind::UnknownKey, "{e}");
        assert_eq!(e.line, Some(3), "{e}");

        // Extra rules for a recorded run, against its timeline.
        let extra = ScenarioSource::from_str("x.toml", "[[expect]]\nnever = \"near_miss\"\n")
            .unwrap()
            .load_expect(&s)
            .unwrap();
        assert_eq!(extra.len(), 1);
        let e = ScenarioSource::from_str("x.toml", "[[expect]]\nnever = \"near\"\n")
            .unwrap()
            .load_expect(&s)
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("expect[0].never"), "{e}");
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.to_string().starts_with("x.toml:2"), "{e}");
    }

    #[test]
    fn an_external_plant_and_agents_are_validated_and_name_what_is_wrong() {
        let crash = "[timing]\nmode = \"realtime\"\n[[fault]]\nat = 1.0\nkind = \"plant_crash\"\n";
        let load_text = |text: &str, sets: &[&str]| {
            let mut src = ScenarioSource::from_str("e.toml", text).unwrap();
            for s in sets {
                src.set(s).unwrap();
            }
            src.load()
        };
        let load = |sets: &[&str]| load_text("", sets);
        let s = load(&["plant.external=true", "swarm.external_agents=[2, 0]"]).unwrap();
        assert!(s.plant.external);
        assert_eq!(s.swarm.external_agents, [2, 0]);
        // Unset, they are not written into a resolved scenario.
        let plain = ScenarioSource::resolved_toml(&load(&[]).unwrap());
        assert!(!plain.contains("external"), "{plain}");
        for (sets, key, says) in [
            (
                &["swarm.external_agents=[3]"][..],
                "swarm.external_agents",
                "does not exist",
            ),
            (
                &["swarm.external_agents=[1, 1]"],
                "swarm.external_agents",
                "twice",
            ),
            (
                &["swarm.external_agents=[1]", "swarm.agents_per_process=2"],
                "swarm.external_agents",
                "agents_per_process = 1",
            ),
        ] {
            let e = load(sets).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{sets:?}: {e}");
            assert!(e.to_string().contains(says), "{sets:?}: {e}");
        }
        let e = load_text(crash, &["plant.external=true"]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fault[0].kind"), "{e}");
        assert!(e.to_string().contains("did not start"), "{e}");
    }

    #[test]
    fn deploy_is_validated_and_names_what_is_wrong() {
        let load = |sets: &[&str]| {
            let mut src = ScenarioSource::from_str(
                "d.toml",
                "[timing]\nmode = \"realtime\"\n[deploy]\nfar_agents = [1, 2]\n",
            )
            .unwrap();
            for s in sets {
                src.set(s).unwrap();
            }
            src.load()
        };
        let s = load(&[]).unwrap();
        assert!(s.deploy.is_split() && s.deploy.is_far(2) && !s.deploy.is_far(0));
        assert_eq!(s.deploy.connect_endpoint(1), "tcp/127.0.0.1:7447");
        // Normalized: the resolved scenario has the two hosts, and loads to the same.
        let again = ScenarioSource::from_str("r.toml", &ScenarioSource::resolved_toml(&s))
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(again, s);
        // Lockstep runs over hosts too.
        assert!(load(&["timing.mode=\"lockstep\""]).is_ok());
        for (set, key, says) in [
            (
                "deploy.far_agents=[3]",
                "deploy.far_agents",
                "does not exist",
            ),
            ("deploy.far_agents=[1, 1]", "deploy.far_agents", "twice"),
            (
                "deploy.listen=\"127.0.0.1\"",
                "deploy.listen",
                "Zenoh endpoint",
            ),
            (
                "deploy.connect=\"tcp/\"",
                "deploy.connect",
                "Zenoh endpoint",
            ),
            ("deploy.netns=\"a b\"", "deploy.netns", "namespace"),
            ("deploy.connect_timeout=0", "deploy.connect_timeout", "> 0"),
        ] {
            let e = load(&[set]).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{set}: {e}");
            assert!(e.to_string().contains(says), "{set}: {e}");
        }
        // A link cut needs a link.
        let bad = "[[fault]]\nat = 1.0\nduration = 1.0\nkind = \"link_cut\"\n";
        let e = ScenarioSource::from_str("f.toml", bad)
            .unwrap()
            .load()
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fault[0].kind"), "{e}");
        assert!(e.to_string().contains("needs a link"), "{e}");
        // A cut of one host names a UAV of that host; a lockstep run cannot be cut.
        let cut = |uav: &str, mode: &str| {
            let text = format!(
                "[timing]\nmode = \"{mode}\"\n[deploy]\nfar_agents = [1, 2]\n\
                 [[fault]]\nat = 1.0\nduration = 1.0\nuav = {uav}\nkind = \"link_cut\"\n"
            );
            ScenarioSource::from_str("c.toml", &text).unwrap().load()
        };
        assert!(cut("1", "realtime").is_ok());
        let e = cut("0", "realtime").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fault[0].uav"), "{e}");
        let e = cut("\"all\"", "lockstep").unwrap_err();
        assert!(e.to_string().contains("stall"), "{e}");
    }

    #[test]
    fn hosts_load_from_their_tables_with_the_line_of_a_mistake() {
        let text = "[timing]\nmode = \"lockstep\"\n\
                    [[deploy.host]]\nname = \"sim\"\nplant = true\nendpoint = \"tcp/127.0.0.1:0\"\n\
                    [[deploy.host]]\nname = \"u1\"\nagents = [1]\n\
                    [[deploy.host]]\nname = \"u2\"\nagents = [2, 7]\n";
        let e = ScenarioSource::from_str("h.toml", text)
            .unwrap()
            .load()
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("deploy.host[2].agents"), "{e}");
        assert_eq!(e.line, Some(12), "{e}");
        let ok = text.replace("[2, 7]", "[2]");
        let s = ScenarioSource::from_str("h.toml", &ok)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(s.deploy.far_uavs(3), [1, 2]);
        assert_eq!(s.deploy.host_of(0), 0);
    }

    #[test]
    fn inconsistent_initial_positions() {
        let mut src = ScenarioSource::builtin();
        src.set("swarm.n=4").unwrap();
        let e = src.load().unwrap_err();
        assert_eq!(e.key.as_deref(), Some("plant.initial"));
    }
}
