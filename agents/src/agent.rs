//! The agent: a plain [`Controller`] (state in → setpoint out, no IPC), and the thin task
//! [`run`] that wires it to the transport.
//!
//! The two-rate loop (DESIGN §4.3): at each control release (tick k with k mod Tc/T = 0) the
//! controller sorts the swarm by angle, applies the adaptive law and solves its LMPC, and holds the
//! first input v = (r̈, φ̈). At every plant tick it re-evaluates the exact feedback linearisation
//! from the newest state with the held v, and publishes a fresh `Xd, Yd`.

use core::time::Duration;
use std::fmt;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{
    control, fault_kind, fault_source, flags, setpoint_flags, Setpoint, SetpointKind, SwarmState,
    TargetState, UavState, MAX_UAVS, NO_UAV,
};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::service::{
    react, Domain, Flow, ReactEnd, Source, TransportError, Wake, AGENT_BUFFER,
};

use encircle_runtime::fault::FaultSet;

use crate::geometry::{polar, Ring};
use crate::lmpc::{
    feedback_linearise, Lmpc, LmpcError, LmpcInput, LmpcParams, QballModel, SolveStatus,
};
use crate::nmpc::{Nmpc, NmpcError, NmpcInput, NmpcParams, SqpMode, UnicycleBounds};
use encircle_runtime::scenario::{ControllerKind, NmpcMode};

/// Why an agent could not start or run.
#[derive(Debug)]
pub enum AgentError {
    /// `--uav` is not a UAV of the scenario.
    NoSuchUav { uav: usize, n: usize },
    /// The LMPC's parameters are invalid.
    Controller(LmpcError),
    /// The NMPC's parameters are invalid.
    Nmpc(NmpcError),
    /// The transport failed.
    Transport(TransportError),
    /// An agent host's worker thread ended unexpectedly (it panicked).
    WorkerLost,
}

impl fmt::Display for AgentError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSuchUav { uav, n } => {
                write!(
                    f,
                    "--uav {uav} is out of range: the scenario has UAVs 0..{n}"
                )
            }
            Self::Controller(e) => write!(f, "controller: {e}"),
            Self::Nmpc(e) => write!(f, "controller: {e}"),
            Self::Transport(e) => write!(f, "{e}"),
            Self::WorkerLost => write!(f, "a worker thread of the agent host ended unexpectedly"),
        }
    }
}

impl std::error::Error for AgentError {}

impl From<TransportError> for AgentError {
    fn from(e: TransportError) -> Self {
        Self::Transport(e)
    }
}

impl From<LmpcError> for AgentError {
    fn from(e: LmpcError) -> Self {
        Self::Controller(e)
    }
}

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
    }
}

/// One UAV's controller. It owns its solver and scratch buffers, all allocated in
/// [`Controller::new`]; [`Controller::step`] does not allocate.
pub struct Controller {
    uav: usize,
    law: Law,
    ring: Ring,
    ticks_per_control: u64,
    /// The held MPC solution.
    held: Option<Held>,
    /// The newest state tick acted on: older or duplicate samples are ignored.
    last_tick: Option<u64>,
    /// The last setpoint computed from a valid own state.
    last_good: Option<Setpoint>,
    seq: u64,
    /// Test-only: extra time spent in every solve (`[debug] solve_delay`).
    solve_delay: Option<Duration>,
}

/// The control law of an agent.
enum Law {
    /// LMPC on the feedback-linearised Qball-X4; the inner loop re-linearises every tick.
    Lmpc { lmpc: Lmpc, model: QballModel },
    /// NMPC on the unicycle; its command (ω, a) is held between releases.
    Nmpc(Box<Nmpc>),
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
    /// What the solver was given: r, φ, Δlead, Δlag.
    input: [f64; 4],
    lead: u32,
    lag: u32,
    absent: u32,
}

/// What a controller reads of one state sample: the sample in shared memory, or a delayed copy.
#[derive(Debug, Clone, Copy)]
pub struct StateView<'a> {
    pub tick: u64,
    pub publish_ns: u64,
    pub target: TargetState,
    pub uavs: &'a [UavState],
}

impl<'a> From<&'a SwarmState> for StateView<'a> {
    fn from(s: &'a SwarmState) -> Self {
        Self {
            tick: s.tick,
            publish_ns: s.publish_ns,
            target: s.target,
            uavs: s.active(),
        }
    }
}

impl Controller {
    pub fn new(scenario: &Scenario, uav: usize) -> Result<Self, AgentError> {
        let n = scenario.swarm.n;
        if uav >= n {
            return Err(AgentError::NoSuchUav { uav, n });
        }
        let law = match scenario.controller.kind {
            ControllerKind::Lmpc => Law::Lmpc {
                lmpc: Lmpc::new(lmpc_params(scenario))?,
                model: scenario.controller.model,
            },
            ControllerKind::Nmpc => Law::Nmpc(Box::new(
                Nmpc::new(nmpc_params(scenario)).map_err(AgentError::Nmpc)?,
            )),
        };
        Ok(Self {
            uav,
            law,
            ring: Ring::with_capacity(MAX_UAVS),
            ticks_per_control: scenario.ticks_per_control(),
            held: None,
            last_tick: None,
            last_good: None,
            seq: 0,
            solve_delay: {
                let d = &scenario.debug;
                (d.solve_delay > 0.0
                    && (d.solve_delay_uav < 0 || d.solve_delay_uav as usize == uav))
                    .then(|| Duration::from_secs_f64(d.solve_delay))
            },
        })
    }

    /// The setpoint for the state sample `state`, woken at `release_ns`. Returns `None` for a
    /// sample that is not newer than the last one acted on (stale or duplicate data).
    ///
    /// Invalid data never reaches a solver: a neighbour that is removed, flagged, non-finite, out
    /// of range or stale (its stamp is not the sample's tick) is treated as absent. If the UAV's own
    /// state is unusable, the agent holds its last good command, flagged
    /// [`setpoint_flags::HOLD`], or answers with a [`SetpointKind::Skip`] if it has none.
    pub fn step(&mut self, state: &StateView<'_>, release_ns: u64) -> Option<Setpoint> {
        // Its own ring, rebuilt at its releases; an agent host shares one ring instead.
        let mut ring = std::mem::replace(&mut self.ring, Ring::with_capacity(0));
        let absent = if self.releases_at(state.tick) {
            rebuild_ring(&mut ring, state, Some(self.uav))
        } else {
            0
        };
        let sp = self.step_shared(state, &ring, absent, release_ns);
        self.ring = ring;
        sp
    }

    /// Whether the sample of tick `k` is an MPC release for this controller: on the control
    /// grid, or at once when the held input is missing or older than one control period
    /// (start-up, or after a stall: never act on pre-stall data).
    pub fn releases_at(&self, k: u64) -> bool {
        k.is_multiple_of(self.ticks_per_control)
            || self
                .held
                .is_none_or(|h| k >= h.tick + self.ticks_per_control)
    }

    /// [`Controller::step`] with a ring built by the caller with [`rebuild_ring`] from the same
    /// sample, shared by every controller of an agent host: one sort per sample. `absent` is what
    /// [`rebuild_ring`] returned.
    pub fn step_shared(
        &mut self,
        state: &StateView<'_>,
        ring: &Ring,
        absent: u32,
        release_ns: u64,
    ) -> Option<Setpoint> {
        let k = state.tick;
        if self.last_tick.is_some_and(|t| k <= t) {
            return None;
        }
        self.last_tick = Some(k);
        let uavs = state.uavs;
        let own_ok = |u: &&UavState| {
            u.has(flags::ACTIVE)
                && !u.has(flags::INVALID_STATE)
                && u.stamp_tick == k
                && u.is_valid()
        };
        let Some(own) = uavs.get(self.uav).filter(own_ok) else {
            let mut sp = match self.last_good {
                Some(sp) => sp,
                None => self.skip(state, release_ns, setpoint_flags::HOLD),
            };
            sp.flags |= setpoint_flags::HOLD;
            sp.tick = k;
            sp.reply_tick = k;
            sp.seq = self.next_seq();
            sp.state_publish_ns = state.publish_ns;
            sp.release_ns = release_ns;
            sp.solve_ns = 0;
            sp.finish_ns = monotonic_ns();
            if !sp.is_skip() {
                sp.kind = SetpointKind::Inner as u32;
            }
            return Some(sp);
        };
        let t = &state.target;
        let target = *t;
        let p = polar(own.x - t.x, own.y - t.y, own.vx - t.vx, own.vy - t.vy);

        let release = self.releases_at(k);
        if release {
            let nb = ring.neighbours(self.uav);
            let (d_lead, d_lag) = match nb {
                Some(nb) => (nb.d_lead, nb.d_lag),
                None => (std::f64::consts::TAU, std::f64::consts::TAU),
            };
            let started = monotonic_ns();
            let (v, status, iterations, phi_di) = match &mut self.law {
                Law::Lmpc { lmpc, .. } => {
                    let o = lmpc.solve(&LmpcInput {
                        own: p,
                        d_lead,
                        d_lag,
                    });
                    (o.v, o.status, o.iterations, o.phi_di)
                }
                Law::Nmpc(nmpc) => {
                    let o = nmpc.solve(&NmpcInput {
                        p: [own.x, own.y, own.theta, own.speed],
                        target,
                        d_lead,
                        d_lag,
                    });
                    (o.u, o.status, o.iterations, o.phi_di)
                }
            };
            if let Some(d) = self.solve_delay {
                std::thread::sleep(d);
            }
            let solve_ns = monotonic_ns() - started;
            self.held = Some(Held {
                tick: k,
                v,
                status,
                iterations,
                phi_di,
                solve_ns,
                input: [p.r, p.phi, d_lead, d_lag],
                lead: nb.map_or(NO_UAV, |n| n.lead as u32),
                lag: nb.map_or(NO_UAV, |n| n.lag as u32),
                absent,
            });
        }
        let held = self.held?;
        let (mpc_tick, solve_ns) = (held.tick, held.solve_ns);
        let cmd = match &self.law {
            Law::Lmpc { model, .. } => {
                feedback_linearise(model, [own.x, own.y, own.vx, own.vy], &target, held.v)
            }
            Law::Nmpc(_) => held.v,
        };
        let sp = Setpoint {
            uav: self.uav as u32,
            kind: if release {
                SetpointKind::Mpc
            } else {
                SetpointKind::Inner
            } as u32,
            reply_tick: k,
            seq: self.next_seq(),
            tick: k,
            mpc_tick,
            state_publish_ns: state.publish_ns,
            release_ns,
            finish_ns: monotonic_ns(),
            publish_ns: 0,
            solve_ns: if release { solve_ns } else { 0 },
            status: held.status as u32,
            iterations: held.iterations,
            cmd,
            v: held.v,
            phi_di: held.phi_di,
            input: held.input,
            lead: held.lead,
            lag: held.lag,
            absent: held.absent,
            flags: if held.status.is_usable() {
                0
            } else {
                setpoint_flags::FALLBACK
            },
        };
        if cmd.iter().all(|c| c.is_finite()) {
            self.last_good = Some(sp);
            Some(sp)
        } else {
            let mut held = self.last_good?;
            held.status = SolveStatus::NumericalError as u32;
            held.flags |= setpoint_flags::HOLD | setpoint_flags::FALLBACK;
            held.tick = k;
            held.reply_tick = k;
            held.seq = self.next_seq();
            held.state_publish_ns = state.publish_ns;
            held.release_ns = release_ns;
            Some(held)
        }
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

/// The state loop of an agent or an agent host: waits on `sources` (the state listener first,
/// with the setpoint timeout as its deadline, then the control listener) and calls `handle` for
/// each state wake-up until it returns `Stop` or a shutdown arrives. `handle` returns `None` when
/// there was no new sample. In lockstep the next sample follows within tens of µs, sooner than a
/// blocked process wakes up, so after each sample it polls for the next, yielding the CPU, for
/// [`LOCKSTEP_POLL_NS`] before blocking again.
pub(crate) fn serve_states(
    sources: &[Source<'_>],
    lockstep: bool,
    report: &mut AgentReport,
    mut handle: impl FnMut(&mut AgentReport) -> Option<Flow>,
) -> Result<ReactEnd, TransportError> {
    react(sources, Duration::from_secs(1), |wake| match wake {
        Wake::Event { source: 0, .. } => {
            if handle(report) == Some(Flow::Stop) {
                return Flow::Stop;
            }
            if !lockstep {
                return Flow::Continue;
            }
            let mut since = monotonic_ns();
            loop {
                match handle(report) {
                    Some(Flow::Stop) => return Flow::Stop,
                    Some(Flow::Continue) => since = monotonic_ns(),
                    None if monotonic_ns() - since > LOCKSTEP_POLL_NS => return Flow::Continue,
                    None => std::thread::yield_now(),
                }
            }
        }
        Wake::MissedDeadline { source: 0 } => {
            report.state_gaps += 1;
            Flow::Continue
        }
        Wake::Event { source: 1, id } if id == control::SHUTDOWN => Flow::Stop,
        _ => Flow::Continue,
    })
}

/// Sorts the live UAVs of `state` by angle about the target into `ring`; returns how many were
/// left out as absent (removed, flagged, invalid or stale). `include` is a UAV kept in even while
/// removed (an agent's own: a fresh setpoint makes it rejoin), if its values are valid.
pub fn rebuild_ring(ring: &mut Ring, state: &StateView<'_>, include: Option<usize>) -> u32 {
    let (k, t) = (state.tick, state.target);
    let mut absent = 0u32;
    ring.rebuild(
        state
            .uavs
            .iter()
            .enumerate()
            .filter(|(i, u)| {
                let live = u.is_live(k) || (include == Some(*i) && u.is_valid());
                absent += u32::from(!live);
                live
            })
            .map(|(i, u)| (i, (u.y - t.y).atan2(u.x - t.x))),
    );
    absent
}

/// Lockstep only: how long an agent polls (yielding) for the next state before it blocks.
const LOCKSTEP_POLL_NS: u64 = 200_000;

/// What an agent saw, for its exit line.
#[derive(Debug, Clone, Default)]
pub struct AgentReport {
    pub setpoints: u64,
    pub releases: u64,
    /// Times no state arrived within the setpoint timeout (the plant stalled or is gone).
    pub state_gaps: u64,
    /// Setpoints that could not be sent.
    pub send_errors: u64,
    /// State samples ignored by an injected `state_drop`.
    pub dropped_states: u64,
    /// State samples read late through an injected `state_delay`.
    pub delayed_states: u64,
    /// Realtime: setpoints not sent because their state was older than the setpoint timeout by
    /// the time they were ready (the agent was stopped mid-computation).
    pub stale_discarded: u64,
}

/// Slots of the state delay line: at most this many samples can be in flight at once.
pub const DELAY_SLOTS: usize = 64;

/// An injected `state_delay`: copies of recent samples, each read once its due tick comes. Every
/// slot is allocated for N UAVs in [`DelayLine::new`]; pushing and reading do not allocate.
struct DelayLine {
    slots: Vec<Delayed>,
}

struct Delayed {
    used: bool,
    due_tick: u64,
    tick: u64,
    publish_ns: u64,
    target: TargetState,
    uavs: Vec<UavState>,
}

impl DelayLine {
    fn new(n: usize) -> Self {
        Self {
            slots: (0..DELAY_SLOTS)
                .map(|_| Delayed {
                    used: false,
                    due_tick: 0,
                    tick: 0,
                    publish_ns: 0,
                    target: TargetState::default(),
                    uavs: Vec::with_capacity(n),
                })
                .collect(),
        }
    }

    /// Queues a copy of `state`, to be read at `due_tick`. A full line overwrites its oldest entry.
    fn push(&mut self, state: &StateView<'_>, due_tick: u64) {
        let slot = match self.slots.iter().position(|d| !d.used) {
            Some(i) => i,
            None => (0..self.slots.len())
                .min_by_key(|&i| self.slots[i].tick)
                .unwrap_or(0),
        };
        let d = &mut self.slots[slot];
        d.used = true;
        d.due_tick = due_tick;
        d.tick = state.tick;
        d.publish_ns = state.publish_ns;
        d.target = state.target;
        d.uavs.clear();
        let take = state.uavs.len().min(d.uavs.capacity());
        d.uavs.extend_from_slice(&state.uavs[..take]);
    }

    /// The newest entry due at `now_tick`; it and every older entry leave the line.
    fn take_due(&mut self, now_tick: u64) -> Option<usize> {
        let newest = (0..self.slots.len())
            .filter(|&i| self.slots[i].used && self.slots[i].due_tick <= now_tick)
            .max_by_key(|&i| self.slots[i].tick)?;
        let tick = self.slots[newest].tick;
        for (i, d) in self.slots.iter_mut().enumerate() {
            if d.used && d.tick <= tick && i != newest {
                d.used = false;
            }
        }
        self.slots[newest].used = false;
        Some(newest)
    }

    fn view(&self, i: usize) -> StateView<'_> {
        let d = &self.slots[i];
        StateView {
            tick: d.tick,
            publish_ns: d.publish_ns,
            target: d.target,
            uavs: &d.uavs,
        }
    }

    fn clear(&mut self) {
        for d in &mut self.slots {
            d.used = false;
        }
    }

    fn is_empty(&self) -> bool {
        self.slots.iter().all(|d| !d.used)
    }
}

/// Runs agent `uav` of `scenario` in `domain`, until the plant's last sample or a shutdown.
///
/// Faults this task applies (DESIGN §5): `agent_crash` and `agent_stall` of the timeline (a
/// SIGKILL of itself; a stall sleeps, reading and sending nothing), and `state_drop` and
/// `state_delay` from the timeline or from `encircle inject`. A delay is counted in plant ticks.
/// A dropped or not yet due sample is answered with a [`SetpointKind::Skip`], so that a lockstep
/// plant knows the agent has seen the tick.
pub fn run(scenario: &Scenario, domain: &Domain, uav: usize) -> Result<AgentReport, AgentError> {
    let mut controller = Controller::new(scenario, uav)?;
    if scenario.timing.mode == encircle_runtime::scenario::Mode::Realtime {
        encircle_runtime::rt::apply_or_warn(&format!("agent {uav}"), &scenario.timing.realtime);
    }
    let mut faults = FaultSet::new(&scenario.fault);
    let mut delay_line = DelayLine::new(scenario.swarm.n);
    let tick_ns = scenario.tick_ns();
    let node = domain.node(&format!("agent-{uav}"))?;
    let setpoint_tx = domain.setpoint_tx(&node, uav)?;
    let control_rx = domain.control_rx(&node)?;
    let fault_rx = domain.fault_rx(&node)?;
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain.state_rx(&node, AGENT_BUFFER)?;
    let mut report = AgentReport::default();
    let mut error = None;
    let mut prev_t_ns: Option<u64> = None;
    let stale_after_ns = (scenario.timing.setpoint_timeout * 1e9) as u64;
    // Across a link the state's publish stamp is another host's clock: age is then measured
    // from this agent's own reading of the sample (a stall mid-computation). What the link
    // delivered too late the plant judges by tick: a UAV whose newest setpoint is older than the
    // timeout stays in failsafe.
    let far = scenario.deploy.is_far(uav);

    let sources = [
        Source {
            listener: state_rx.listener(),
            deadline: Some(Duration::from_secs_f64(scenario.timing.setpoint_timeout)),
        },
        Source {
            listener: control_rx.listener(),
            deadline: None,
        },
    ];
    let lockstep = domain.is_lockstep();
    // Handles the newest state sample, if any. Returns None when there was none.
    let handle = |report: &mut AgentReport| -> Option<Flow> {
        let release_ns = monotonic_ns();
        let sample = match state_rx.latest() {
            Ok(Some(s)) => s,
            Ok(None) => {
                if prev_t_ns.is_none() {
                    // The plant's announcement (or a spurious wake-up) before the first sample:
                    // connect to the plant and the recorder now, not inside the first deadline.
                    // A failure shows on the first publish, which is counted.
                    let _ = setpoint_tx.connect();
                }
                return None;
            }
            Err(e) => {
                error = Some(e);
                return Some(Flow::Stop);
            }
        };
        let state = sample.payload();
        if state.is_end() {
            // The run is over: nothing will apply another setpoint.
            return Some(Flow::Stop);
        }
        let t = state.t_ns;
        let _ = fault_rx.poll(|c| {
            if c.source == fault_source::INJECT
                && matches!(c.kind, fault_kind::STATE_DROP | fault_kind::STATE_DELAY)
            {
                let mut c = *c;
                c.at_ns = t;
                faults.push(c);
            }
        });
        let prev = prev_t_ns.replace(t);
        if let Some(prev) = prev {
            if faults
                .crossed(fault_kind::AGENT_CRASH, uav, prev, t)
                .is_some()
            {
                tracing::warn!(uav, t_s = t as f64 * 1e-9, "fault: agent_crash (SIGKILL)");
                encircle_runtime::fault::kill_self();
            }
            if let Some(a) = faults.crossed(fault_kind::AGENT_STALL, uav, prev, t) {
                // Outside any deadline on purpose: this is the fault.
                std::thread::sleep(Duration::from_nanos(a.cmd.duration_ns));
                return Some(Flow::Continue);
            }
        }
        let view = StateView::from(state);
        let send = |sp: &Setpoint, report: &mut AgentReport| {
            let since = if far {
                sp.release_ns
            } else {
                sp.state_publish_ns
            };
            if !lockstep && monotonic_ns().saturating_sub(since) > stale_after_ns {
                // Computed before a stall (SIGSTOP in the middle of a solve): too old to send.
                report.stale_discarded += 1;
                return;
            }
            report.setpoints += 1;
            report.releases += sp.is_mpc() as u64;
            if setpoint_tx.publish(sp).is_err() {
                report.send_errors += 1;
            }
        };
        let mut dropped = false;
        faults.each_on(fault_kind::STATE_DROP, uav, t, |a| {
            dropped |= a.rng.uniform() < a.cmd.params[0];
        });
        if dropped {
            report.dropped_states += 1;
            let sp = controller.skip(&view, release_ns, setpoint_flags::DROPPED_STATE);
            send(&sp, report);
            return Some(Flow::Continue);
        }
        if faults.any_on(fault_kind::STATE_DELAY, uav, t) {
            let mut delay_ns = 0u64;
            faults.each_on(fault_kind::STATE_DELAY, uav, t, |a| {
                let d = a.cmd.params[0] + a.cmd.params[1] * a.rng.uniform();
                delay_ns = delay_ns.max((d * 1e9) as u64);
            });
            delay_line.push(&view, state.tick + delay_ns.div_ceil(tick_ns));
            report.delayed_states += 1;
            let sp = match delay_line.take_due(state.tick) {
                Some(i) => controller
                    .step(&delay_line.view(i), release_ns)
                    .map(|mut sp| {
                        sp.reply_tick = state.tick;
                        sp.flags |= setpoint_flags::DELAYED_STATE;
                        sp
                    }),
                None => None,
            };
            let sp = sp.unwrap_or_else(|| {
                controller.skip(&view, release_ns, setpoint_flags::DELAYED_STATE)
            });
            send(&sp, report);
            return Some(Flow::Continue);
        }
        if !delay_line.is_empty() {
            // The delay is over: the newest sample is fresher than anything still queued.
            delay_line.clear();
        }
        if let Some(sp) = controller.step(&view, release_ns) {
            send(&sp, report);
        }
        Some(Flow::Continue)
    };
    let end = serve_states(&sources, lockstep, &mut report, handle)?;
    if let Some(e) = error {
        return Err(e.into());
    }
    if end == ReactEnd::TerminationRequest {
        tracing::info!(uav, "termination requested");
    }
    Ok(report)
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
    fn the_delay_line_hands_out_the_newest_due_sample_once() {
        let mut line = DelayLine::new(3);
        for k in 0..5u64 {
            let st = sample(k);
            line.push(&StateView::from(&*st), k + 3);
        }
        assert!(line.take_due(2).is_none());
        let i = line.take_due(4).unwrap();
        assert_eq!(
            line.view(i).tick,
            1,
            "due at 3 and 4: ticks 0 and 1, the newest wins"
        );
        assert_eq!(line.view(i).uavs.len(), 3);
        assert!(line.take_due(4).is_none(), "taken once, older ones gone");
        let i = line.take_due(10).unwrap();
        assert_eq!(line.view(i).tick, 4);
        assert!(line.is_empty());
    }
}
