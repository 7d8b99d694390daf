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
use encircle_runtime::msg::{control, Setpoint, SetpointKind, SwarmState, MAX_UAVS};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::service::{
    react, Domain, Flow, ReactEnd, Source, TransportError, Wake, AGENT_BUFFER,
};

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
    pub fn step(&mut self, state: &SwarmState, release_ns: u64) -> Option<Setpoint> {
        let k = state.tick;
        if self.last_tick.is_some_and(|t| k <= t) {
            return None;
        }
        self.last_tick = Some(k);
        let uavs = state.active();
        let Some(own) = uavs.get(self.uav).filter(|u| u.is_live()) else {
            // Invalid own state: hold the last good setpoint, flagged.
            let mut sp = self.last_good.unwrap_or(Setpoint {
                uav: self.uav as u32,
                cmd: [0.0; 2],
                ..Default::default()
            });
            sp.status = SolveStatus::InvalidInput as u32;
            sp.tick = k;
            sp.seq = self.next_seq();
            sp.kind = SetpointKind::Inner as u32;
            sp.state_publish_ns = state.publish_ns;
            sp.release_ns = release_ns;
            sp.finish_ns = monotonic_ns();
            return Some(sp);
        };
        let t = &state.target;
        let target = *t;
        let p = polar(own.x - t.x, own.y - t.y, own.vx - t.vx, own.vy - t.vy);

        // An MPC release on the control grid, or at once when the held input is missing or older
        // than one control period (start-up, or after a stall: never act on pre-stall data).
        let release = k.is_multiple_of(self.ticks_per_control)
            || self
                .held
                .is_none_or(|h| k >= h.tick + self.ticks_per_control);
        if release {
            self.ring.rebuild(
                uavs.iter()
                    .enumerate()
                    .filter(|(_, u)| u.is_live())
                    .map(|(i, u)| (i, (u.y - t.y).atan2(u.x - t.x))),
            );
            let (d_lead, d_lag) = match self.ring.neighbours(self.uav) {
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
        };
        if cmd.iter().all(|c| c.is_finite()) {
            self.last_good = Some(sp);
            Some(sp)
        } else {
            let mut held = self.last_good?;
            held.status = SolveStatus::NumericalError as u32;
            held.tick = k;
            held.state_publish_ns = state.publish_ns;
            held.release_ns = release_ns;
            Some(held)
        }
    }

    fn next_seq(&mut self) -> u64 {
        let s = self.seq;
        self.seq += 1;
        s
    }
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
}

/// Runs agent `uav` of `scenario` in `domain`, until the plant's last sample or a shutdown.
pub fn run(scenario: &Scenario, domain: &Domain, uav: usize) -> Result<AgentReport, AgentError> {
    let mut controller = Controller::new(scenario, uav)?;
    if scenario.timing.mode == encircle_runtime::scenario::Mode::Realtime {
        encircle_runtime::rt::apply_or_warn(&format!("agent {uav}"), &scenario.timing.realtime);
    }
    let node = domain.node(&format!("agent-{uav}"))?;
    let setpoint_tx = domain.setpoint_tx(&node, uav)?;
    let control_rx = domain.control_rx(&node)?;
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain.state_rx(&node, AGENT_BUFFER)?;
    let mut report = AgentReport::default();
    let mut error = None;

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
    let mut handle = |report: &mut AgentReport| -> Option<Flow> {
        let release_ns = monotonic_ns();
        let sample = match state_rx.latest() {
            Ok(Some(s)) => s,
            Ok(None) => return None,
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
        if let Some(sp) = controller.step(state, release_ns) {
            report.setpoints += 1;
            report.releases += sp.is_mpc() as u64;
            if setpoint_tx.publish(&sp).is_err() {
                report.send_errors += 1;
            }
        }
        Some(Flow::Continue)
    };
    let end = react(&sources, Duration::from_secs(1), |wake| match wake {
        Wake::Event { source: 0, .. } => {
            if handle(&mut report) == Some(Flow::Stop) {
                return Flow::Stop;
            }
            if !lockstep {
                return Flow::Continue;
            }
            // Lockstep: the next sample follows within tens of µs, sooner than a blocked
            // process wakes up; poll for it, yielding the CPU, before blocking again.
            let mut since = monotonic_ns();
            loop {
                match handle(&mut report) {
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
    })?;
    if let Some(e) = error {
        return Err(e.into());
    }
    if end == ReactEnd::TerminationRequest {
        tracing::info!(uav, "termination requested");
    }
    Ok(report)
}
