//! The controller of one UAV: a plain [`Controller`] (state in → setpoint out), with no IPC and
//! no clock other than the solve-time stamps. [`crate::task`] wires it to the transport.
//!
//! The two-rate loop (docs/ARCHITECTURE.md §4.3): at each control release (tick k with
//! k mod Tc/T = 0) the controller sorts the swarm by angle, applies the adaptive law and solves its
//! MPC, and holds the first input. At every plant tick it re-evaluates the exact feedback
//! linearisation (LMPC) from the newest state with the held v, or holds the command (NMPC), and
//! answers with a fresh setpoint.

use core::time::Duration;
use std::f64::consts::TAU;
use std::fmt;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{
    flags, setpoint_flags, Setpoint, SetpointKind, StateHeader, SwarmState, TargetState, UavState,
    NO_SETPOINT, NO_UAV,
};
use encircle_runtime::scenario::{ControllerKind, NmpcMode, Respacing, Scenario};
use encircle_runtime::timing::ReleaseGrid;

use crate::geometry::{
    evenly_spaced, polar, recovering, settled_count, wrap_2pi, Neighbours, Polar, Ring,
    SETTLED_GAP_TOL,
};
use crate::lmpc::{
    feedback_linearise, Lmpc, LmpcError, LmpcInput, LmpcParams, QballModel, SolveStatus,
};
use crate::nmpc::{Nmpc, NmpcError, NmpcInput, NmpcParams, SqpMode, UnicycleBounds};
use crate::respace::{self, Anchor, Limits as RespaceLimits};
use crate::separation::{gather_near, Near};

/// Why a [`Controller`] could not be built.
#[derive(Debug)]
pub enum ControllerError {
    /// `uav` is not a UAV of the scenario (0..n).
    NoSuchUav { uav: usize, n: usize },
    /// The LMPC's parameters are invalid.
    Lmpc(LmpcError),
    /// The NMPC's parameters are invalid.
    Nmpc(NmpcError),
}

impl fmt::Display for ControllerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSuchUav { uav, n } => {
                write!(f, "UAV {uav} is out of range: the scenario has UAVs 0..{n}")
            }
            Self::Lmpc(e) => write!(f, "controller: {e}"),
            Self::Nmpc(e) => write!(f, "controller: {e}"),
        }
    }
}

impl std::error::Error for ControllerError {}

/// The LMPC parameters of a scenario.
pub fn lmpc_params(s: &Scenario) -> LmpcParams {
    let c = &s.controller;
    LmpcParams {
        horizon: c.horizon,
        dt: c.dt,
        alpha: c.alpha,
        beta: c.beta,
        mu: c.mu,
        gamma: s.swarm.gamma,
        r_d: s.swarm.r_d,
        phi_d: s.swarm.phi_d,
        v1_max: c.v1_max,
        v2_max: c.v2_max,
        phidot_max: c.phidot_max,
        r_min: c.r_safe,
        d_min: s.d_min(),
        rdot_max: c.rdot_max.unwrap_or(f64::INFINITY),
    }
}

/// The NMPC parameters of a scenario.
pub fn nmpc_params(s: &Scenario) -> NmpcParams {
    let c = &s.controller;
    let u = &s.plant.unicycle;
    NmpcParams {
        horizon: c.horizon,
        dt: c.dt,
        alpha: c.alpha,
        beta: c.beta,
        mu: c.mu,
        gamma: s.swarm.gamma,
        r_d: s.swarm.r_d,
        phi_d: s.swarm.phi_d,
        r_safe: c.r_safe,
        bounds: UnicycleBounds {
            v_min: u.v_min,
            v_max: u.v_max,
            a_max: u.a_max,
            w_max: u.w_max,
        },
        mode: match c.nmpc.mode {
            NmpcMode::Rti => SqpMode::Rti,
            NmpcMode::Sqp => SqpMode::Full {
                max_iterations: c.nmpc.max_iterations,
            },
        },
        budget_ns: (c.nmpc.budget * 1e9) as u64,
        d_min: s.d_min(),
    }
}

/// What a controller reads of one state sample: the sample in shared memory, or a delayed copy.
#[derive(Debug, Clone, Copy)]
pub struct StateView<'a> {
    pub tick: u64,
    pub publish_ns: u64,
    pub target: TargetState,
    pub uavs: &'a [UavState],
}

impl<'a> StateView<'a> {
    /// The sample of header `head` and entries `uavs` (of which the first `head.n` are read),
    /// in place.
    pub fn of(head: &StateHeader, uavs: &'a [UavState]) -> Self {
        Self {
            tick: head.tick,
            publish_ns: head.publish_ns,
            target: head.target,
            uavs: &uavs[..(head.n as usize).min(uavs.len())],
        }
    }
}

impl<'a> From<&'a SwarmState> for StateView<'a> {
    fn from(s: &'a SwarmState) -> Self {
        Self::of(&s.head, &s.uavs)
    }
}

/// Sorts the live UAVs of `state` by angle about the target into `ring`; returns how many were
/// left out as absent (removed, landing, landed, flagged, invalid or stale), and whether a
/// vehicle holds where it is (a live one in failsafe, or a landing one: see [`respace`]), found
/// in the same pass so that a release without one pays nothing for it. `include` is a UAV
/// kept in even while removed (an agent's own: a fresh setpoint makes it rejoin), if its values
/// are valid. The absent ones whose state is still valid and that are not on the ground (a
/// crashed agent's vehicle, hovering in failsafe or landing) go to `obstacles`: out of the
/// formation, still in the way. A landed vehicle is out of the airspace: in neither.
pub fn rebuild_ring(
    ring: &mut Ring,
    obstacles: &mut Vec<usize>,
    state: &StateView<'_>,
    include: Option<usize>,
) -> (u32, bool) {
    let (k, t) = (state.tick, state.target);
    let mut absent = 0u32;
    let mut holding = false;
    obstacles.clear();
    ring.rebuild(
        state
            .uavs
            .iter()
            .enumerate()
            .filter(|(i, u)| {
                let live = u.is_live(k) || (include == Some(*i) && u.is_valid());
                absent += u32::from(!live);
                let in_the_air = !u.has(flags::LANDED);
                if !live && in_the_air && u.is_valid() && obstacles.len() < obstacles.capacity() {
                    obstacles.push(*i);
                }
                holding |= u.has(if live {
                    flags::FAILSAFE
                } else {
                    flags::LANDING
                });
                live
            })
            .map(|(i, u)| (i, (u.y - t.y).atan2(u.x - t.x))),
    );
    (absent, holding)
}

/// The live UAVs of one state sample sorted by angle: one sort shared by every controller that
/// steps on that sample ([`Controller::step_sorted`]).
pub struct SortedSwarm {
    ring: Ring,
    /// The absent UAVs still in the way (see [`rebuild_ring`]).
    obstacles: Vec<usize>,
    absent: u32,
    /// Whether a vehicle holds where it is (see [`rebuild_ring`]).
    holding: bool,
    tick: Option<u64>,
}

impl SortedSwarm {
    /// An unsorted swarm for UAV ids `0..n`. Allocates all of its memory.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            ring: Ring::with_capacity(n),
            obstacles: Vec::with_capacity(n),
            absent: 0,
            holding: false,
            tick: None,
        }
    }

    /// Sorts the live UAVs of `state` (see [`rebuild_ring`]; no UAV is kept in while removed).
    pub fn sort(&mut self, state: &StateView<'_>) {
        (self.absent, self.holding) =
            rebuild_ring(&mut self.ring, &mut self.obstacles, state, None);
        self.tick = Some(state.tick);
    }

    /// The ring, its obstacles, the absent count and whether a vehicle holds where it is, if
    /// this sort is of the sample of `tick` and holds `uav`.
    fn covering(&self, uav: usize, tick: u64) -> Option<(&Ring, &[usize], u32, bool)> {
        let covers = self.tick == Some(tick) && self.ring.contains(uav);
        covers.then_some((&self.ring, &self.obstacles[..], self.absent, self.holding))
    }
}

/// One UAV's controller. It owns its solver and scratch buffers, all allocated in
/// [`Controller::new`]; [`Controller::step`] does not allocate.
pub struct Controller {
    uav: usize,
    law: Law,
    /// How it re-spaces after a crash or a rejoin (`swarm.respacing`).
    recovery: Recovery,
    /// The live count of the last formation this UAV saw settled; N at the start.
    settled_n: usize,
    /// Its own sort, for a sample no shared sort covers (see [`Controller::step_sorted`]).
    ring: Ring,
    /// Its own sort's obstacles (see [`rebuild_ring`]).
    obstacles: Vec<usize>,
    /// Its UAV's release ticks.
    grid: ReleaseGrid,
    /// The separation kept from near UAVs (m, 0: none), and the horizon M δ (s) it looks over.
    d_min: f64,
    horizon_s: f64,
    /// The held MPC solution.
    held: Option<Held>,
    /// The newest state tick acted on: older or duplicate samples are ignored.
    last_tick: Option<u64>,
    /// The last setpoint computed from a valid own state.
    last_good: Option<Setpoint>,
    seq: u64,
    /// Test-only: extra time spent in every solve (`[debug] solve_delay`).
    solve_delay: Option<Duration>,
    /// While the tactic waits: what the UAV flies instead of the MPC, latched when the wait
    /// began ([`Controller::wait`]).
    waiting: Option<Idle>,
    /// The plant period, s (the unicycle's loiter command is for one tick).
    tick_s: f64,
}

/// A controller's re-spacing (docs/ARCHITECTURE.md §5.2).
enum Recovery {
    /// Eq. 33 with `swarm.gamma` throughout.
    None,
    /// `respacing = "consensus"`: eq. 33 with `swarm.gamma_recovery` while its live count
    /// differs from the last one it saw settled (its own two gaps, [`settled_count`]).
    Consensus(Law),
    /// `respacing = "slots"`: while the live count differs from the last one whose whole ring
    /// it saw evenly spaced, or a vehicle holds where it is, the law of [`respace`] flown by a
    /// solver without eq. 33's spacing term (γ = 0).
    Slots { law: Law, limits: RespaceLimits },
}

/// What a waiting UAV flies: the failsafe's command (docs/ARCHITECTURE.md §4.1), but from the
/// agents' model and flagged [`setpoint_flags::WAITING`].
#[derive(Debug, Clone, Copy)]
enum Idle {
    /// The Qball-X4's hover where it was when the wait began: `Xd = k_x x / b_x`,
    /// `Yd = k_y y / b_y` (an equilibrium of eq. 36).
    Hover([f64; 2]),
    /// The unicycle cannot hover: it loiters at v_min on its tightest circle.
    Loiter(UnicycleBounds),
}

impl Idle {
    /// The command for one tick of `h` s with own state `own` (`None`: unusable).
    fn command(&self, own: Option<&UavState>, h: f64) -> [f64; 2] {
        match self {
            Idle::Hover(c) => *c,
            Idle::Loiter(b) => {
                let v = own.map_or(b.v_min, |u| u.speed);
                [b.w_max, ((b.v_min - v) / h).clamp(-b.a_max, b.a_max)]
            }
        }
    }
}

/// What one solve of the law sees at a release: the UAV, its polar state about the target, the
/// gaps to its leader and lagger, and the re-spacing term (with whether it re-spaces).
#[derive(Clone, Copy)]
struct Situation<'a> {
    own: &'a UavState,
    p: Polar,
    target: &'a TargetState,
    gaps: (f64, f64),
    respace: f64,
    respacing: bool,
}

/// The control law of an agent. Each UAV's is built once and stays where it is (it is never
/// moved or copied in the loop), so the LMPC variant is kept inline rather than boxed: boxing it
/// would only add an indirection to every solve.
#[allow(clippy::large_enum_variant)]
enum Law {
    /// LMPC on the feedback-linearised Qball-X4; the inner loop re-linearises every tick.
    Lmpc { lmpc: Pair<Lmpc>, model: QballModel },
    /// NMPC on the unicycle; its command (ω, a) is held between releases.
    Nmpc(Box<Pair<Nmpc>>),
}

/// A controller's solver with separation rows and, when `d_min > 0`, the same solver built
/// without them. Most releases have no UAV near (the paper case never has one), and empty rows
/// still cost the interior-point method 3–4× the solve (`encircle-bench lmpc`), so those
/// releases take the plain solver. Both are built once; an NMPC switching between them hands
/// its plan over, so that the warm start is the one plan of the UAV.
struct Pair<T> {
    sep: T,
    plain: Option<T>,
    /// Whether the last release used `plain`.
    last_plain: bool,
}

impl<T> Pair<T> {
    fn new(
        build: impl Fn(f64) -> Result<T, ControllerError>,
        d_min: f64,
    ) -> Result<Self, ControllerError> {
        Ok(Pair {
            sep: build(d_min)?,
            plain: if d_min > 0.0 { Some(build(0.0)?) } else { None },
            last_plain: false,
        })
    }

    /// The solver for a release with `near`, and the one used last if it was the other.
    fn pick(&mut self, near: &Near) -> (&mut T, Option<&T>) {
        let use_plain = near.is_empty() && self.plain.is_some();
        let switched = use_plain != self.last_plain;
        self.last_plain = use_plain;
        match (&mut self.plain, use_plain) {
            (Some(plain), true) => (plain, switched.then_some(&self.sep)),
            (plain, _) => (&mut self.sep, plain.as_ref().filter(|_| switched)),
        }
    }

    fn each(&mut self) -> impl Iterator<Item = &mut T> {
        std::iter::once(&mut self.sep).chain(self.plain.as_mut())
    }
}

impl Law {
    /// The scenario's law with `gamma` in eq. 33.
    fn new(scenario: &Scenario, gamma: f64) -> Result<Self, ControllerError> {
        let d_min = scenario.d_min();
        Ok(match scenario.controller.kind {
            ControllerKind::Lmpc => Law::Lmpc {
                lmpc: Pair::new(
                    |d_min| {
                        Lmpc::new(LmpcParams {
                            gamma,
                            d_min,
                            ..lmpc_params(scenario)
                        })
                        .map_err(ControllerError::Lmpc)
                    },
                    d_min,
                )?,
                model: scenario.controller.model,
            },
            ControllerKind::Nmpc => Law::Nmpc(Box::new(Pair::new(
                |d_min| {
                    Nmpc::new(NmpcParams {
                        gamma,
                        d_min,
                        ..nmpc_params(scenario)
                    })
                    .map_err(ControllerError::Nmpc)
                },
                d_min,
            )?)),
        })
    }
}

/// The solution of the last release, held until the next one.
#[derive(Debug, Clone, Copy)]
struct Held {
    /// The release tick.
    tick: u64,
    /// The LMPC's v = (r̈, φ̈), or the NMPC's u = (ω, a).
    v: [f64; 2],
    status: SolveStatus,
    iterations: u32,
    phi_di: f64,
    solve_ns: u64,
    /// Whether the LMPC's fast path solved it ([`setpoint_flags::FAST_PATH`]).
    fast: bool,
    /// What the solver was given: r, φ, Δlead, Δlag.
    input: [f64; 4],
    lead: u32,
    lag: u32,
    absent: u32,
}

/// What one solve returns, whichever the law: the held input, status, iterations, φ_Di, and
/// whether the LMPC's fast path solved it (never for the NMPC).
struct Solved {
    v: [f64; 2],
    status: SolveStatus,
    iterations: u32,
    phi_di: f64,
    fast: bool,
}

/// What a release sees of the swarm: the sample, its ring and obstacles, the UAV's own gaps
/// (if it is on the ring), and how many UAVs are absent.
struct RingView<'a, 's> {
    state: &'a StateView<'s>,
    ring: &'a Ring,
    obstacles: &'a [usize],
    gaps: Option<(f64, f64)>,
    absent: u32,
    /// Whether a vehicle holds where it is (see [`rebuild_ring`]).
    holding: bool,
}

/// Whether UAV `uav`'s release re-spaces under `recovery`, and the rate (rad/s, relative to
/// φ_D) the slot law adds to φ_Di (0 for the consensus). Updates `settled_n`, the live count of
/// the last formation it saw settled: its own two gaps even (consensus, as eq. 33's recovery
/// γ always did), or the whole ring (slots).
fn respacing(
    recovery: &Recovery,
    settled_n: &mut usize,
    uav: usize,
    v: &RingView<'_, '_>,
) -> (bool, f64) {
    let n_live = (v.state.uavs.len() as u32).saturating_sub(v.absent) as usize;
    let Recovery::Slots { limits, .. } = recovery else {
        let (d_lead, d_lag) = v.gaps.unwrap_or((TAU, TAU));
        *settled_n = settled_count(*settled_n, n_live, d_lead, d_lag);
        return (recovering(*settled_n, n_live), 0.0);
    };
    if *settled_n != n_live && evenly_spaced(v.ring, SETTLED_GAP_TOL) {
        *settled_n = n_live;
    }
    // The common case, a settled formation with nobody holding: nothing to scan.
    if v.gaps.is_none() || !(v.holding || recovering(*settled_n, n_live)) {
        return (false, 0.0);
    }
    let t = &v.state.target;
    let uavs = v.state.uavs;
    let anchor = |u: &UavState| {
        let q = polar(u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy);
        Anchor {
            phi: wrap_2pi(q.phi),
            phidot: q.phidot,
        }
    };
    // A ring member in failsafe anchors the ring; a landing vehicle bounds it.
    let pinned = v.ring.iter().enumerate().find_map(|(k, (j, _))| {
        let u = uavs.get(j)?;
        u.has(flags::FAILSAFE).then(|| (k, anchor(u)))
    });
    let landing = |j: &usize| uavs.get(*j).filter(|u| u.has(flags::LANDING));
    let waiting = pinned.is_some() || v.obstacles.iter().any(|j| landing(j).is_some());
    if v.gaps.is_none() || !(recovering(*settled_n, n_live) || waiting) {
        return (false, 0.0);
    }
    let holding = v.obstacles.iter().filter_map(landing).map(anchor);
    let place = respace::place(v.ring, uav, limits, pinned, holding);
    (true, place.map_or(0.0, |p| respace::rate(p, limits)))
}

/// Whether the UAV's own entry in the sample of tick `k` is usable: active, not flagged invalid,
/// measured at `k` and with valid values. A removed UAV still flies (so that it can rejoin).
fn own_ok(u: &UavState, k: u64) -> bool {
    u.has(flags::ACTIVE) && !u.has(flags::INVALID_STATE) && u.stamp_tick == k && u.is_valid()
}

impl Controller {
    pub fn new(scenario: &Scenario, uav: usize) -> Result<Self, ControllerError> {
        let n = scenario.swarm.n;
        if uav >= n {
            return Err(ControllerError::NoSuchUav { uav, n });
        }
        let law = Law::new(scenario, scenario.swarm.gamma)?;
        let g = scenario.swarm.recovery_gamma();
        let recovery = match scenario.swarm.respacing() {
            Respacing::Slots => Recovery::Slots {
                law: Law::new(scenario, 0.0)?,
                limits: RespaceLimits::of(scenario),
            },
            Respacing::Consensus if g != scenario.swarm.gamma => {
                Recovery::Consensus(Law::new(scenario, g)?)
            }
            Respacing::Consensus => Recovery::None,
        };
        let d = &scenario.debug;
        let delayed =
            d.solve_delay > 0.0 && (d.solve_delay_uav < 0 || d.solve_delay_uav as usize == uav);
        Ok(Self {
            uav,
            law,
            recovery,
            settled_n: n,
            ring: Ring::with_capacity(n),
            obstacles: Vec::with_capacity(n),
            grid: scenario.release_grid(),
            d_min: scenario.d_min(),
            horizon_s: scenario.controller.horizon as f64 * scenario.controller.dt,
            held: None,
            last_tick: None,
            last_good: None,
            seq: 0,
            solve_delay: delayed.then(|| Duration::from_secs_f64(d.solve_delay)),
            waiting: None,
            tick_s: scenario.tick_s(),
        })
    }

    /// The answer to `state` while the tactic waits ([`run_flags::WAITING`]): no solve, the
    /// command that holds the vehicle where it was when the wait began (latched from the first
    /// waiting sample with a usable own state), as an inner-loop setpoint flagged
    /// [`setpoint_flags::WAITING`] that holds no MPC solution (`mpc_tick` = [`NO_SETPOINT`]).
    /// The plan is forgotten at the latch, so the MPC starts clean when the wait ends. Like
    /// [`Controller::step`], `None` for a sample not newer than the last one acted on; before
    /// a latch, an unusable own state is held as [`Controller::step`] holds it.
    ///
    /// [`run_flags::WAITING`]: encircle_runtime::msg::run_flags::WAITING
    pub fn wait(&mut self, state: &StateView<'_>, release_ns: u64) -> Option<Setpoint> {
        let k = state.tick;
        if self.last_tick.is_some_and(|t| k <= t) {
            return None;
        }
        self.last_tick = Some(k);
        let own = state.uavs.get(self.uav).filter(|u| own_ok(u, k));
        let idle = match (self.waiting, own) {
            (Some(idle), _) => idle,
            (None, Some(u)) => self.latch(u),
            (None, None) => return Some(self.hold(state, release_ns)),
        };
        Some(Setpoint {
            uav: self.uav as u32,
            kind: SetpointKind::Inner as u32,
            reply_tick: k,
            seq: self.next_seq(),
            tick: k,
            mpc_tick: NO_SETPOINT,
            state_publish_ns: state.publish_ns,
            release_ns,
            finish_ns: monotonic_ns(),
            status: SolveStatus::Solved as u32,
            cmd: idle.command(own, self.tick_s),
            lead: NO_UAV,
            lag: NO_UAV,
            flags: setpoint_flags::WAITING,
            ..Default::default()
        })
    }

    /// Begins a wait at own state `own`: latches its idle command and forgets the plan (the
    /// held solution, the last good command, the NMPC's warm start).
    fn latch(&mut self, own: &UavState) -> Idle {
        let idle = match &self.law {
            Law::Lmpc { model: m, .. } => Idle::Hover([m.kx * own.x / m.bx, m.ky * own.y / m.by]),
            Law::Nmpc(n) => Idle::Loiter(n.sep.params().bounds),
        };
        self.waiting = Some(idle);
        self.held = None;
        self.last_good = None;
        let recovery = match &mut self.recovery {
            Recovery::None => None,
            Recovery::Consensus(law) | Recovery::Slots { law, .. } => Some(law),
        };
        for law in std::iter::once(&mut self.law).chain(recovery) {
            if let Law::Nmpc(pair) = law {
                pair.each().for_each(Nmpc::reset);
            }
        }
        idle
    }

    /// Whether the controller is waiting (it answered the last sample with [`Controller::wait`]).
    pub fn is_waiting(&self) -> bool {
        self.waiting.is_some()
    }

    /// The UAV this controller flies.
    pub fn uav(&self) -> usize {
        self.uav
    }

    /// The setpoint for the state sample `state`, woken at `release_ns`, sorting the swarm
    /// itself at a release. Returns `None` for a sample that is not newer than the last one acted
    /// on (stale or duplicate data), or before any release could be made.
    ///
    /// Invalid data never reaches a solver: a neighbour that is removed, flagged, non-finite, out
    /// of range or stale (its stamp is not the sample's tick) is treated as absent. If the UAV's
    /// own state is unusable, the agent holds its last good command, flagged
    /// [`setpoint_flags::HOLD`], or answers with a [`SetpointKind::Skip`] if it has none. A
    /// setpoint whose command is a fallback ([`Setpoint::is_fallback`]) is flagged
    /// [`setpoint_flags::FALLBACK`].
    pub fn step(&mut self, state: &StateView<'_>, release_ns: u64) -> Option<Setpoint> {
        self.step_with(state, None, release_ns)
    }

    /// [`Controller::step`] with the swarm sorted by the caller, once for every controller that
    /// steps on the same sample. The controller sorts by itself when `sorted` is of another
    /// sample, or does not hold its UAV (removed, but still flown by its own agent).
    pub fn step_sorted(
        &mut self,
        state: &StateView<'_>,
        sorted: &SortedSwarm,
        release_ns: u64,
    ) -> Option<Setpoint> {
        self.step_with(state, Some(sorted), release_ns)
    }

    /// Whether the sample of tick `k` is an MPC release for this controller: on its UAV's
    /// release grid (`timing.releases`), or at once when the held input is missing or older
    /// than one control period (start-up, or after a stall: never act on pre-stall data).
    pub fn releases_at(&self, k: u64) -> bool {
        self.grid
            .releases_at(self.uav, k, self.held.as_ref().map(|h| h.tick))
    }

    fn step_with(
        &mut self,
        state: &StateView<'_>,
        sorted: Option<&SortedSwarm>,
        release_ns: u64,
    ) -> Option<Setpoint> {
        let k = state.tick;
        if self.last_tick.is_some_and(|t| k <= t) {
            return None;
        }
        self.last_tick = Some(k);
        // The wait is over: no plan is held (forgotten at the latch), so this releases at once.
        self.waiting = None;
        let Some(own) = state.uavs.get(self.uav).filter(|u| own_ok(u, k)) else {
            return Some(self.hold(state, release_ns));
        };
        let release = self.releases_at(k);
        if release {
            self.release(state, own, sorted);
        }
        let held = self.held?;
        let sp = self.setpoint(state, own, &held, release, release_ns);
        if sp.cmd.iter().all(|c| c.is_finite()) {
            self.last_good = Some(sp);
            return Some(sp);
        }
        // A non-finite command is never sent: hold the last good one instead.
        let mut last = self.last_good?;
        last.status = SolveStatus::NumericalError as u32;
        last.flags |= setpoint_flags::HOLD | setpoint_flags::FALLBACK;
        // Its status is no longer the solution's: neither is the fast path's word.
        last.flags &= !setpoint_flags::FAST_PATH;
        self.restamp(&mut last, state, release_ns);
        Some(last)
    }

    /// The answer when the own state is unusable: the last good command, held, or a skip.
    fn hold(&mut self, state: &StateView<'_>, release_ns: u64) -> Setpoint {
        let mut sp = match self.last_good {
            Some(sp) => sp,
            None => self.skip(state, release_ns, setpoint_flags::HOLD),
        };
        sp.flags |= setpoint_flags::HOLD;
        self.restamp(&mut sp, state, release_ns);
        sp.solve_ns = 0;
        sp.finish_ns = monotonic_ns();
        if !sp.is_skip() {
            sp.kind = SetpointKind::Inner as u32;
        }
        sp
    }

    /// Makes `sp` the answer to `state`: its tick, a new sequence number and the release times.
    fn restamp(&mut self, sp: &mut Setpoint, state: &StateView<'_>, release_ns: u64) {
        sp.tick = state.tick;
        sp.reply_tick = state.tick;
        sp.seq = self.next_seq();
        sp.state_publish_ns = state.publish_ns;
        sp.release_ns = release_ns;
    }

    /// An MPC release: finds the neighbours, solves, and holds the solution.
    fn release(&mut self, state: &StateView<'_>, own: &UavState, sorted: Option<&SortedSwarm>) {
        let k = state.tick;
        let (ring, obstacles, absent, holding) = match sorted.and_then(|s| s.covering(self.uav, k))
        {
            Some(shared) => shared,
            None => {
                let (ring, obs) = (&mut self.ring, &mut self.obstacles);
                let (absent, holding) = rebuild_ring(ring, obs, state, Some(self.uav));
                (&self.ring, &self.obstacles[..], absent, holding)
            }
        };
        let nb: Option<Neighbours> = ring.neighbours(self.uav);
        let (t, uav) = (&state.target, self.uav);
        let near = gather_near(
            ring,
            obstacles,
            state.uavs,
            t,
            uav,
            self.d_min,
            self.horizon_s,
        );
        let (d_lead, d_lag) = nb.map_or((std::f64::consts::TAU, std::f64::consts::TAU), |n| {
            (n.d_lead, n.d_lag)
        });
        let p = polar(own.x - t.x, own.y - t.y, own.vx - t.vx, own.vy - t.vy);
        let started = monotonic_ns();
        let view = RingView {
            state,
            ring,
            obstacles,
            gaps: nb.map(|n| (n.d_lead, n.d_lag)),
            absent,
            holding,
        };
        let (respacing, respace) = respacing(&self.recovery, &mut self.settled_n, uav, &view);
        let situation = Situation {
            own,
            p,
            target: t,
            gaps: (d_lead, d_lag),
            respace,
            respacing,
        };
        let o = self.solve(&situation, &near);
        if let Some(d) = self.solve_delay {
            std::thread::sleep(d);
        }
        self.held = Some(Held {
            tick: k,
            v: o.v,
            status: o.status,
            iterations: o.iterations,
            phi_di: o.phi_di,
            solve_ns: monotonic_ns() - started,
            fast: o.fast,
            input: [p.r, p.phi, d_lead, d_lag],
            lead: nb.map_or(NO_UAV, |n| n.lead as u32),
            lag: nb.map_or(NO_UAV, |n| n.lag as u32),
            absent,
        });
    }

    /// One solve of the control law: with the recovery γ while re-spacing, if it has one.
    fn solve(&mut self, situation: &Situation<'_>, near: &Near) -> Solved {
        let Situation {
            own,
            p,
            target,
            gaps: (d_lead, d_lag),
            respace,
            respacing,
        } = *situation;
        let law = match (&mut self.recovery, respacing) {
            (Recovery::Consensus(law) | Recovery::Slots { law, .. }, true) => law,
            _ => &mut self.law,
        };
        match law {
            Law::Lmpc { lmpc, .. } => {
                let input = LmpcInput {
                    own: p,
                    d_lead,
                    d_lag,
                    respace,
                };
                let o = lmpc.pick(near).0.solve_with(&input, near);
                Solved {
                    v: o.v,
                    status: o.status,
                    iterations: o.iterations,
                    phi_di: o.phi_di,
                    fast: o.fast,
                }
            }
            Law::Nmpc(nmpc) => {
                let input = NmpcInput {
                    p: [own.x, own.y, own.theta, own.speed],
                    target: *target,
                    d_lead,
                    d_lag,
                    respace,
                };
                let (solver, last) = nmpc.pick(near);
                if let Some(last) = last {
                    solver.adopt_plan(last);
                }
                let o = solver.solve_with(&input, near);
                Solved {
                    v: o.u,
                    status: o.status,
                    iterations: o.iterations,
                    phi_di: o.phi_di,
                    fast: o.fast,
                }
            }
        }
    }

    /// The setpoint of tick `state.tick` from the held solution.
    fn setpoint(
        &mut self,
        state: &StateView<'_>,
        own: &UavState,
        held: &Held,
        release: bool,
        release_ns: u64,
    ) -> Setpoint {
        let cmd = match &self.law {
            Law::Lmpc { model, .. } => {
                feedback_linearise(model, [own.x, own.y, own.vx, own.vy], &state.target, held.v)
            }
            Law::Nmpc(_) => held.v,
        };
        let kind = if release {
            SetpointKind::Mpc
        } else {
            SetpointKind::Inner
        };
        let mut sp = Setpoint {
            uav: self.uav as u32,
            kind: kind as u32,
            reply_tick: state.tick,
            seq: self.next_seq(),
            tick: state.tick,
            mpc_tick: held.tick,
            state_publish_ns: state.publish_ns,
            release_ns,
            finish_ns: monotonic_ns(),
            publish_ns: 0,
            solve_ns: if release { held.solve_ns } else { 0 },
            status: held.status as u32,
            iterations: held.iterations,
            cmd,
            v: held.v,
            phi_di: held.phi_di,
            input: held.input,
            lead: held.lead,
            lag: held.lag,
            absent: held.absent,
            flags: 0,
        };
        if sp.is_fallback() {
            sp.flags |= setpoint_flags::FALLBACK;
        }
        // Like status and iterations, on every setpoint that holds the solution of `mpc_tick`.
        if held.fast {
            sp.flags |= setpoint_flags::FAST_PATH;
        }
        sp
    }

    /// An answer without a command, for tick `state.tick` (see [`SetpointKind::Skip`]).
    pub fn skip(&mut self, state: &StateView<'_>, release_ns: u64, flags: u32) -> Setpoint {
        Setpoint {
            uav: self.uav as u32,
            kind: SetpointKind::Skip as u32,
            reply_tick: state.tick,
            seq: self.next_seq(),
            tick: self.last_good.map_or(0, |s| s.tick),
            mpc_tick: self.held.map_or(0, |h| h.tick),
            state_publish_ns: state.publish_ns,
            release_ns,
            finish_ns: monotonic_ns(),
            lead: NO_UAV,
            lag: NO_UAV,
            flags,
            ..Default::default()
        }
    }

    fn next_seq(&mut self) -> u64 {
        let s = self.seq;
        self.seq += 1;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's swarm at tick `k`, hovering at its initial positions.
    fn sample(k: u64) -> Box<SwarmState> {
        let s = Scenario::default();
        let mut st = Box::new(SwarmState::default());
        st.tick = k;
        st.n = s.swarm.n as u32;
        for (u, p) in st.uavs.iter_mut().zip(&s.plant.initial) {
            u.x = p[0];
            u.y = p[1];
            u.flags = flags::ACTIVE;
            u.stamp_tick = k;
        }
        st
    }

    fn step(c: &mut Controller, st: &SwarmState) -> Setpoint {
        c.step(&StateView::from(st), 0).expect("a setpoint")
    }

    #[test]
    fn garbage_or_stale_neighbours_are_absent_and_never_reach_the_solver() {
        let s = Scenario::default();
        let mut c = Controller::new(&s, 0).unwrap();
        let clean = step(&mut c, &sample(0));
        assert_eq!(clean.absent, 0);
        assert!(clean.lead == 1 || clean.lead == 2);
        for (j, bad) in [
            (10u64, [f64::NAN, 0.0]),
            (20, [f64::INFINITY, 0.0]),
            (30, [1e9, 0.0]),
        ] {
            let mut st = sample(j);
            st.uavs[1].x = bad[0];
            let sp = step(&mut c, &st);
            assert!(sp.is_mpc());
            assert!(sp.input.iter().all(|v| v.is_finite()), "{:?}", sp.input);
            assert!(sp.cmd.iter().all(|v| v.is_finite()));
            assert_eq!(sp.absent, 1);
            assert!(sp.lead == 2 && sp.lag == 2, "UAV 1 is absent: {sp:?}");
        }
        // A stuck neighbour: its stamp is older than the sample.
        let mut st = sample(40);
        st.uavs[2].stamp_tick = 35;
        let sp = step(&mut c, &st);
        assert_eq!((sp.absent, sp.lead, sp.lag), (1, 1, 1));
        // A removed one.
        let mut st = sample(50);
        st.uavs[1].flags |= flags::REMOVED;
        assert_eq!(step(&mut c, &st).absent, 1);
    }

    #[test]
    fn an_invalid_own_state_holds_the_last_good_setpoint_and_flags_it() {
        let s = Scenario::default();
        let mut c = Controller::new(&s, 1).unwrap();
        let mut st = sample(0);
        st.uavs[1].vx = f64::NAN;
        let sp = step(&mut c, &st);
        assert!(
            sp.is_skip(),
            "no good setpoint yet: answer without a command"
        );
        let good = step(&mut c, &sample(1));
        let mut st = sample(2);
        st.uavs[1].y = f64::NEG_INFINITY;
        let held = step(&mut c, &st);
        assert_ne!(held.flags & setpoint_flags::HOLD, 0);
        assert_eq!(held.cmd, good.cmd);
        assert_eq!(held.tick, 2);
        // Removed, but valid: its own agent still flies it (so that it can rejoin).
        let mut st = sample(3);
        st.uavs[1].flags |= flags::REMOVED;
        let sp = step(&mut c, &st);
        assert_eq!(sp.flags & setpoint_flags::HOLD, 0);
        // Old or duplicate samples are ignored.
        assert!(c.step(&StateView::from(&*sample(3)), 0).is_none());
        assert!(c.step(&StateView::from(&*sample(1)), 0).is_none());
    }

    #[test]
    fn after_a_stall_the_first_setpoint_comes_from_a_fresh_release() {
        let s = Scenario::default();
        let mut c = Controller::new(&s, 0).unwrap();
        for k in 0..15 {
            step(&mut c, &sample(k));
        }
        // 0.5 s without samples, then tick 65 (not on the control grid).
        let sp = step(&mut c, &sample(65));
        assert!(sp.is_mpc(), "released at once on fresh state");
        assert_eq!(sp.mpc_tick, 65);
    }

    #[test]
    fn a_shared_sort_gives_the_setpoints_of_a_private_one() {
        let s = Scenario::default();
        let (mut own, mut shared) = (
            Controller::new(&s, 1).unwrap(),
            Controller::new(&s, 1).unwrap(),
        );
        let mut sorted = SortedSwarm::with_capacity(s.swarm.n);
        for k in 0..25u64 {
            let mut st = sample(k);
            if k >= 10 {
                // Removed but valid: only its own agent still counts it in.
                st.uavs[1].flags |= flags::REMOVED;
            }
            let view = StateView::from(&*st);
            // Sorted on the grid only: an off-grid release sorts by itself.
            if k % 10 == 0 {
                sorted.sort(&view);
            }
            let a = own.step(&view, 0).unwrap();
            let b = shared.step_sorted(&view, &sorted, 0).unwrap();
            assert_eq!(
                (a.lead, a.lag, a.absent, a.input),
                (b.lead, b.lag, b.absent, b.input)
            );
            assert_eq!(
                (a.kind, a.cmd, a.flags),
                (b.kind, b.cmd, b.flags),
                "tick {k}"
            );
        }
    }

    #[test]
    fn a_waiting_controller_hovers_where_the_wait_began_and_restarts_clean() {
        let s = Scenario::default();
        let m = s.controller.model;
        let mut c = Controller::new(&s, 1).unwrap();
        let (x0, y0) = (s.plant.initial[1][0], s.plant.initial[1][1]);
        let hover = [m.kx * x0 / m.bx, m.ky * y0 / m.by];
        for k in 0..25 {
            let mut st = sample(k);
            // Drifting off the latch: the command stays the latched hover.
            st.uavs[1].x += 0.001 * k as f64;
            let sp = c
                .wait(&StateView::from(&*st), 0)
                .expect("one answer per sample");
            assert_eq!(sp.cmd, hover, "tick {k}");
            assert_eq!(sp.flags, setpoint_flags::WAITING);
            assert!(!sp.is_mpc() && !sp.is_skip() && !sp.is_fallback());
            assert_eq!((sp.tick, sp.reply_tick, sp.mpc_tick), (k, k, NO_SETPOINT));
            assert_eq!(sp.solve_ns, 0);
        }
        assert!(c.is_waiting());
        assert!(
            c.wait(&StateView::from(&*sample(24)), 0).is_none(),
            "old sample"
        );
        // The wait ends off the control grid: an MPC release at once, not a held plan.
        let sp = step(&mut c, &sample(25));
        assert!(sp.is_mpc() && sp.mpc_tick == 25, "{sp:?}");
        assert_eq!(sp.flags & setpoint_flags::WAITING, 0);
        assert!(!c.is_waiting());
        // A STOP in flight latches the hover where the UAV is then.
        let mut st = sample(40);
        st.uavs[1].x = 1.0;
        st.uavs[1].y = -0.5;
        let sp = c.wait(&StateView::from(&*st), 0).unwrap();
        assert_eq!(sp.cmd, [m.kx * 1.0 / m.bx, m.ky * -0.5 / m.by]);
        let sp = step(&mut c, &sample(47));
        assert!(
            sp.is_mpc() && sp.mpc_tick == 47,
            "released again at once: {sp:?}"
        );
    }

    #[test]
    fn a_waiting_unicycle_loiters() {
        let s = encircle_runtime::scenario::ScenarioSource::from_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nmpc.toml"),
        )
        .unwrap()
        .load()
        .unwrap();
        let u = s.plant.unicycle;
        let mut c = Controller::new(&s, 0).unwrap();
        let mut st = sample(0);
        st.uavs[0].speed = u.v_min;
        let sp = c.wait(&StateView::from(&*st), 0).unwrap();
        assert_eq!(sp.cmd, [u.w_max, 0.0]);
        let mut st = sample(1);
        st.uavs[0].speed = u.v_max;
        let sp = c.wait(&StateView::from(&*st), 0).unwrap();
        assert_eq!(sp.cmd, [u.w_max, -u.a_max], "slows down to v_min");
        assert_ne!(sp.flags & setpoint_flags::WAITING, 0);
    }

    #[test]
    fn the_fallback_flag_is_the_setpoints_fallback() {
        let s = Scenario::default();
        let mut c = Controller::new(&s, 0).unwrap();
        let mut st = sample(0);
        // Well inside r_safe: r ≥ r_safe cannot hold over the horizon, the LMPC falls back.
        st.uavs[0].x = 0.05;
        st.uavs[0].y = 0.0;
        let sp = step(&mut c, &st);
        assert_eq!(sp.solve_status(), Ok(SolveStatus::Infeasible));
        assert!(sp.is_fallback());
        assert_ne!(sp.flags & setpoint_flags::FALLBACK, 0);
        let sp = step(&mut c, &sample(10));
        assert!(!sp.is_fallback());
        assert_eq!(sp.flags & setpoint_flags::FALLBACK, 0);
    }

    /// A sample of tick `k` with the UAVs evenly spaced on the orbit at φ_D.
    fn on_orbit(s: &Scenario, k: u64) -> Box<SwarmState> {
        let mut st = sample(k);
        let (r, w) = (s.swarm.r_d, s.swarm.phi_d);
        for (i, u) in st.uavs[..s.swarm.n].iter_mut().enumerate() {
            let phi = i as f64 * std::f64::consts::TAU / s.swarm.n as f64;
            (u.x, u.y) = (r * phi.cos(), r * phi.sin());
            (u.vx, u.vy) = (-r * w * phi.sin(), r * w * phi.cos());
        }
        st
    }

    #[test]
    fn the_fast_path_flag_says_clarabel_was_not_called() {
        let s = Scenario::default();
        let mut c = Controller::new(&s, 0).unwrap();
        let fast = |sp: &Setpoint| sp.flags & setpoint_flags::FAST_PATH != 0;
        // Settled: no bound binds, the closed form solves the release and its inner ticks.
        let sp = step(&mut c, &on_orbit(&s, 0));
        assert!(sp.is_mpc() && fast(&sp), "{sp:?}");
        assert_eq!(
            (sp.solve_status(), sp.iterations),
            (Ok(SolveStatus::Solved), 0)
        );
        let inner = step(&mut c, &on_orbit(&s, 1));
        assert!(!inner.is_mpc() && fast(&inner), "{inner:?}");
        // 1.5 m outside the orbit at rest: v1 saturates, and the closed form holds its bound
        // rows active (still clarabel-free, still the exact optimum: lmpc.rs tests that).
        let mut st = on_orbit(&s, 10);
        (st.uavs[0].x, st.uavs[0].y, st.uavs[0].vx, st.uavs[0].vy) = (3.0, 0.0, 0.0, 0.0);
        let sp = step(&mut c, &st);
        assert!(sp.is_mpc() && fast(&sp) && sp.iterations == 0, "{sp:?}");
        assert_eq!(sp.solve_status(), Ok(SolveStatus::Solved));
        // Inside r_safe: infeasible, clarabel said so, the fallback flies.
        let mut st = on_orbit(&s, 20);
        (st.uavs[0].x, st.uavs[0].y) = (0.05, 0.0);
        let sp = step(&mut c, &st);
        assert!(sp.is_fallback() && !fast(&sp), "{sp:?}");
        let sp = step(&mut c, &on_orbit(&s, 30));
        assert!(fast(&sp) && !sp.is_fallback(), "{sp:?}");
    }
}
