//! The agent task (docs/ARCHITECTURE.md §1, §5, §8): the one loop that wires [`Controller`]s to
//! the transport, for one UAV (`encircle agent --uav I`) and for an agent host of many
//! (`encircle agent --uavs A..B`). A single agent is a host of one, stepped on the caller's
//! thread; a host steps its controllers on a pool of `threads` threads (crossbeam). Every rule
//! lives here once, for both:
//!
//! - **Start-up.** Ports are created before the first deadline, the state subscriber last (the
//!   plant starts on counting it). A second agent for a UAV finds its setpoint service taken and
//!   exits as bad input ([`AgentError::is_bad_input`]). On the plant's announcement (a wake-up
//!   with no sample before the first one) the setpoint publishers connect, not inside the first
//!   deadline.
//! - **Per sample.** One sort of the swarm, shared by every controller, when a release may need
//!   it; the sample is read in place. The team's setpoints go out together, as one sample of its
//!   setpoint service with one wake-up of the plant. The END sample ends the task.
//! - **Process faults** hit the process as a whole, as they would on a bench: a timeline
//!   `agent_crash` or `agent_stall` of any of its UAVs crashes (SIGKILL) or stalls (reads and
//!   sends nothing for the duration) the process, and so all of its UAVs.
//! - **Data faults** hit one UAV: `state_drop` and `state_delay`, from the timeline or
//!   `encircle inject`, each UAV drawing from its own fault streams as its own agent would. A
//!   delay is counted in plant ticks. A dropped or not yet due sample is answered with a
//!   [`SetpointKind::Skip`], so that a lockstep plant knows the agent has seen the tick.
//! - **Waiting.** On a sample flagged `run_flags::WAITING` (before the tactic's start, or after
//!   a STOP) no controller solves: each answers with the hover (or loiter) latched when the wait
//!   began, flagged `setpoint_flags::WAITING` ([`Controller::wait`]), one answer per sample as
//!   always; the first sample without the flag releases every MPC at once, from a clean plan.
//! - **Age rule.** In realtime a setpoint older than the setpoint timeout when it is ready (the
//!   agent was stopped mid-computation) is discarded, not sent. Its age counts from the state's
//!   publish stamp, or, for a UAV on the far side of a link (whose state stamp is another host's
//!   clock), from the agent's own reading of the sample.
//!
//! [`SetpointKind::Skip`]: encircle_runtime::msg::SetpointKind::Skip

use core::time::Duration;
use std::cell::Cell;
use std::fmt;
use std::ops::Range;

use encircle_runtime::accept::{accept_state, Rejections};
use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::fault::{FaultSet, FaultSpec, MAX_FAULTS};
use encircle_runtime::msg::{
    control, fault_source, setpoint_flags, FaultCommand, FaultKind, Setpoint, NO_UAV,
};
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_runtime::service::{
    react_with, ControlRx, Domain, FaultRx, Flow, ReactEnd, SetpointTx, Source, StateRx,
    TransportError, Wake, AGENT_BUFFER,
};
use encircle_runtime::timing::ReleaseGrid;
use encircle_runtime::wake::PollWake;

use crate::agent::{Controller, ControllerError, SortedSwarm, StateView};
use crate::delay::DelayLine;
use crate::liveness::Notices;
use crate::lmpc::LmpcError;
use crate::misbehave::Misbehave;
use crate::nmpc::NmpcError;
use crate::pool::{self, Pool, Share};

/// The UAVs one agent process controls.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Team {
    /// One UAV: `encircle agent --uav I`, node `agent-I`.
    One(usize),
    /// An agent host of UAVs `A..B` (B excluded): `encircle agent --uavs A..B`, node
    /// `agents-A-B`.
    Host(Range<usize>),
}

impl Team {
    /// The UAVs, as a range.
    pub fn uavs(&self) -> Range<usize> {
        match self {
            Team::One(i) => *i..*i + 1,
            Team::Host(r) => r.clone(),
        }
    }

    /// The process's node name, by which `encircle inject` finds it.
    pub fn node_name(&self) -> String {
        match self {
            Team::One(i) => format!("agent-{i}"),
            Team::Host(r) => format!("agents-{}-{}", r.start, r.end),
        }
    }
}

impl fmt::Display for Team {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Team::One(i) => write!(f, "agent {i}"),
            Team::Host(r) => write!(f, "agents {}..{}", r.start, r.end),
        }
    }
}

/// Why an agent could not start or run.
#[derive(Debug)]
pub enum AgentError {
    /// `--uav` (or the end of `--uavs`) is not a UAV of the scenario.
    NoSuchUav { uav: usize, n: usize },
    /// The LMPC's parameters are invalid.
    Controller(LmpcError),
    /// The NMPC's parameters are invalid.
    Nmpc(NmpcError),
    /// The transport failed.
    Transport(TransportError),
    /// An agent host's worker thread ended unexpectedly (it panicked).
    WorkerLost,
    /// The team's UAVs are not the UAVs of one setpoint service: with
    /// `swarm.agents_per_process` = K, service g carries UAVs g·K .. (g+1)·K, and one process
    /// controls all of them.
    NotASetpointGroup {
        uavs: Range<usize>,
        /// The service of the team's first UAV, and its UAVs.
        group: usize,
        service: Range<usize>,
    },
}

impl AgentError {
    /// Whether the error is bad input, like a bad `--uav`: no such UAV, or a UAV that another
    /// agent already controls (its setpoint service is taken). Nothing was started.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            AgentError::NoSuchUav { .. }
                | AgentError::NotASetpointGroup { .. }
                | AgentError::Transport(TransportError::Taken { .. })
        )
    }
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
            Self::NotASetpointGroup {
                uavs,
                group,
                service,
            } => {
                let (a, b) = (service.start, service.end);
                write!(
                    f,
                    "UAVs {}..{} are not one agent process's: the scenario's \
                     swarm.agents_per_process puts UAV {} with UAVs {a}..{b} on setpoint/{group}; \
                     start {}",
                    uavs.start,
                    uavs.end,
                    uavs.start,
                    if b - a == 1 {
                        format!("`encircle agent --uav {a}`")
                    } else {
                        format!("`encircle agent --uavs {a}..{b}`")
                    }
                )
            }
        }
    }
}

impl std::error::Error for AgentError {}

impl From<TransportError> for AgentError {
    fn from(e: TransportError) -> Self {
        Self::Transport(e)
    }
}

impl From<ControllerError> for AgentError {
    fn from(e: ControllerError) -> Self {
        match e {
            ControllerError::NoSuchUav { uav, n } => Self::NoSuchUav { uav, n },
            ControllerError::Lmpc(e) => Self::Controller(e),
            ControllerError::Nmpc(e) => Self::Nmpc(e),
        }
    }
}

/// What an agent saw, for its exit line.
#[derive(Debug, Clone, Default)]
pub struct AgentReport {
    pub setpoints: u64,
    pub releases: u64,
    /// Times no state arrived within the setpoint timeout (the plant stalled or is gone).
    pub state_gaps: u64,
    /// Setpoints that could not be sent.
    pub send_errors: u64,
    /// State samples ignored by an injected `state_drop`, summed over the UAVs.
    pub dropped_states: u64,
    /// State samples read late through an injected `state_delay`, summed over the UAVs.
    pub delayed_states: u64,
    /// Realtime: setpoints not sent because their state was older than the setpoint timeout by
    /// the time they were ready (the agent was stopped mid-computation).
    pub stale_discarded: u64,
    /// State samples rejected where they arrived (docs/ARCHITECTURE.md §5.1): too many UAVs, a
    /// tick that goes back or repeats, a sim time that jumps.
    pub rejected_states: u64,
    /// `timing.realtime.wake = "poll"`: samples found by sleeping and polling, and poll windows
    /// that passed without one (the agent then blocked on the event).
    pub polled_states: u64,
    pub poll_misses: u64,
}

/// Runs the controllers of `team` in `domain` on `threads` threads (one for [`Team::One`]),
/// until the plant's last sample or a shutdown.
pub fn run(
    scenario: &Scenario,
    domain: &Domain,
    team: &Team,
    threads: usize,
) -> Result<AgentReport, AgentError> {
    run_misbehaving(scenario, domain, team, threads, None)
}

/// [`run`], with the answers sent wrongly by `misbehave` (`encircle conform`'s hostile agent).
pub fn run_misbehaving(
    scenario: &Scenario,
    domain: &Domain,
    team: &Team,
    threads: usize,
    misbehave: Option<Misbehave>,
) -> Result<AgentReport, AgentError> {
    let uavs = team.uavs();
    let n = scenario.swarm.n;
    if uavs.is_empty() || uavs.end > n {
        let uav = uavs.end.saturating_sub(1);
        return Err(AgentError::NoSuchUav { uav, n });
    }
    // Before any resource of the run is touched: a process for the wrong UAVs changes nothing.
    let group = setpoint_group(domain, &uavs)?;
    let mut seats = uavs
        .clone()
        .map(|i| Seat::new(scenario, i))
        .collect::<Result<Vec<_>, _>>()?;
    if scenario.timing.mode == Mode::Realtime {
        encircle_runtime::rt::apply_or_warn(&team.to_string(), &scenario.timing.realtime);
    }
    let node = domain.join(&team.node_name())?;
    // A flooding agent sends each answer with its copies in one sample.
    let most = match misbehave {
        Some(_) => crate::misbehave::FLOOD_COPIES as usize * uavs.len(),
        None => uavs.len(),
    };
    let ports = Ports::open(domain, &node, group, most)?;
    let mut task = Task::new(scenario, domain, team);
    if let Some(m) = misbehave {
        task.outbox.wrong.reserve(most);
        task.outbox.misbehave = Some(m);
    }
    let mut report = AgentReport::default();
    let threads = if matches!(team, Team::One(_)) {
        1
    } else {
        threads
    };
    let mut wake = wake_policy(scenario, team);
    // The stamps of the sample handled last, from the handler to the policy before each wait.
    let stamps = Cell::new(None);
    let end = pool::scoped(&mut seats, threads, |pool| {
        let sources = ports.sources(scenario);
        let before_wait = || wake.before_wait(stamps.take(), &ports.state_rx);
        serve_states(
            &sources,
            task.lockstep,
            &mut report,
            before_wait,
            |report| {
                let flow = task.on_wake(&ports, pool, report);
                stamps.set(task.stamps.take());
                flow
            },
        )
    })
    .map_err(|_| AgentError::WorkerLost)?;
    if let Some(e) = task.error {
        return Err(e);
    }
    let end = end?;
    report.rejected_states = task.hostile.total();
    (report.polled_states, report.poll_misses) = (wake.found, wake.missed);
    for seat in &seats {
        report.dropped_states += seat.dropped_states;
        report.delayed_states += seat.delayed_states;
    }
    if end == ReactEnd::TerminationRequest {
        tracing::info!(agent = %team, "termination requested");
    }
    Ok(report)
}

/// The setpoint service of `uavs`: they must be exactly one service's UAVs, which a launcher's
/// plan gives every agent process (docs/ARCHITECTURE.md §2.2).
fn setpoint_group(domain: &Domain, uavs: &Range<usize>) -> Result<usize, AgentError> {
    let shape = domain.shape();
    let group = shape.setpoint_group_of(uavs.start);
    let service = shape.setpoint_uavs(group);
    if service == *uavs {
        Ok(group)
    } else {
        Err(AgentError::NotASetpointGroup {
            uavs: uavs.clone(),
            service,
            group,
        })
    }
}

/// How the agent waits for its samples (`timing.realtime.wake`), its timers made precise if it
/// polls.
fn wake_policy(scenario: &Scenario, team: &Team) -> PollWake {
    let realtime = scenario.timing.mode == Mode::Realtime;
    let wake = PollWake::new(&scenario.timing.realtime, scenario.tick_ns(), realtime);
    if wake.polls() {
        if let Err(e) = encircle_runtime::rt::precise_timers() {
            tracing::warn!(agent = %team, "wake = \"poll\" without precise timers: {e}");
        }
    }
    wake
}

/// The ports of an agent process, all created before the first deadline.
struct Ports {
    /// The setpoint service of the team's UAVs: one sample per state sample for all of them.
    setpoint_tx: SetpointTx,
    control_rx: ControlRx,
    fault_rx: FaultRx,
    state_rx: StateRx,
}

impl Ports {
    /// The ports of setpoint service `group`, whose samples hold `room` setpoints.
    fn open(
        domain: &Domain,
        node: &encircle_runtime::service::RunNode,
        group: usize,
        room: usize,
    ) -> Result<Self, TransportError> {
        let setpoint_tx = domain.setpoint_tx_with_room(node, group, room)?;
        let control_rx = domain.control_rx(node)?;
        let fault_rx = domain.fault_rx(node)?;
        // Last: the plant starts on counting this subscriber.
        let state_rx = domain.state_rx(node, AGENT_BUFFER)?;
        Ok(Self {
            setpoint_tx,
            control_rx,
            fault_rx,
            state_rx,
        })
    }

    /// What the state loop waits on: the state listener, with the setpoint timeout as its
    /// deadline, then the control listener.
    fn sources(&self, scenario: &Scenario) -> [Source<'_>; 2] {
        [
            Source {
                listener: self.state_rx.listener(),
                deadline: Some(Duration::from_secs_f64(scenario.timing.setpoint_timeout)),
            },
            Source {
                listener: self.control_rx.listener(),
                deadline: None,
            },
        ]
    }
}

/// What every controller reads of one state sample.
pub(crate) struct Tick<'a> {
    state: StateView<'a>,
    /// Sim time of the sample, ns.
    t_ns: u64,
    sorted: &'a SortedSwarm,
    /// Live data-fault injections that arrived since the last sample handed out, re-based to
    /// this process's sim time.
    injected: &'a [FaultCommand],
    /// When the task woke for the sample.
    release_ns: u64,
    /// The tactic is not running (`run_flags::WAITING`): every controller answers with its
    /// idle command, and none solves.
    waiting: bool,
}

/// One UAV of the team: its controller and its data faults.
struct Seat {
    controller: Controller,
    faults: FaultSet,
    /// Allocated once a delay that hits the UAV is known (in the timeline at start, or on an
    /// injection's arrival), never per sample.
    delay: Option<DelayLine>,
    n: usize,
    tick_ns: u64,
    dropped_states: u64,
    delayed_states: u64,
}

impl Seat {
    fn new(scenario: &Scenario, uav: usize) -> Result<Self, ControllerError> {
        let mut seat = Self {
            controller: Controller::new(scenario, uav)?,
            faults: FaultSet::new(&scenario.fault),
            delay: None,
            n: scenario.swarm.n,
            tick_ns: scenario.tick_ns(),
            dropped_states: 0,
            delayed_states: 0,
        };
        for f in &scenario.fault {
            seat.prepare_for(&f.command());
        }
        Ok(seat)
    }

    /// Allocates the delay line if `c` is a state delay that hits this UAV.
    fn prepare_for(&mut self, c: &FaultCommand) {
        let uav = self.controller.uav();
        let hits = c.uav == NO_UAV || c.uav as usize == uav;
        if matches!(c.fault_kind(), Ok(FaultKind::StateDelay)) && hits && self.delay.is_none() {
            self.delay = Some(DelayLine::new(self.n));
        }
    }

    /// The answer to one sample, through the UAV's data faults.
    fn answer(&mut self, tick: &Tick<'_>) -> Option<Setpoint> {
        let (uav, t, view) = (self.controller.uav(), tick.t_ns, &tick.state);
        let mut dropped = false;
        for a in self.faults.on(uav, t) {
            if let FaultSpec::StateDrop { probability } = a.spec {
                dropped |= a.rng.uniform() < probability;
            }
        }
        if dropped {
            self.dropped_states += 1;
            let flag = setpoint_flags::DROPPED_STATE;
            return Some(self.controller.skip(view, tick.release_ns, flag));
        }
        if tick.waiting {
            // The idle command needs no fresh state (only the latch reads one), so a delay has
            // nothing to hold back.
            return self.controller.wait(view, tick.release_ns);
        }
        if self.faults.any_on(FaultKind::StateDelay, uav, t) {
            self.delayed_states += 1;
            return Some(self.delayed(tick));
        }
        if let Some(line) = self.delay.as_mut().filter(|l| !l.is_empty()) {
            // The delay is over: the newest sample is fresher than anything still queued.
            line.clear();
        }
        self.controller
            .step_sorted(view, tick.sorted, tick.release_ns)
    }

    /// Queues the sample with its drawn delay, and answers from the newest one now due.
    fn delayed(&mut self, tick: &Tick<'_>) -> Setpoint {
        let (uav, t, view) = (self.controller.uav(), tick.t_ns, &tick.state);
        let mut delay_ns = 0u64;
        for a in self.faults.on(uav, t) {
            if let FaultSpec::StateDelay { delay, jitter } = a.spec {
                let d = delay + jitter * a.rng.uniform();
                delay_ns = delay_ns.max((d * 1e9) as u64);
            }
        }
        let n = self.n;
        let line = self.delay.get_or_insert_with(|| DelayLine::new(n));
        line.push(view, view.tick + delay_ns.div_ceil(self.tick_ns));
        let late = line.take_due(view.tick).and_then(|i| {
            let mut sp = self.controller.step(&line.view(i), tick.release_ns)?;
            sp.reply_tick = view.tick;
            sp.flags |= setpoint_flags::DELAYED_STATE;
            Some(sp)
        });
        late.unwrap_or_else(|| {
            let flag = setpoint_flags::DELAYED_STATE;
            self.controller.skip(view, tick.release_ns, flag)
        })
    }
}

impl Share for Seat {
    type Input<'t> = Tick<'t>;

    fn step(&mut self, tick: &Tick<'_>, out: &mut Vec<Setpoint>) {
        for c in tick.injected {
            self.prepare_for(c);
            self.faults.push(*c);
        }
        if let Some(sp) = self.answer(tick) {
            out.push(sp);
        }
    }
}

/// The per-process state of the loop, on the thread that owns the ports.
struct Task {
    team: Team,
    /// The timeline, for the process faults (`agent_crash`, `agent_stall`).
    process_faults: FaultSet,
    sorted: SortedSwarm,
    /// The team's release ticks.
    grid: ReleaseGrid,
    /// The tick of the last sample handled.
    last_tick: Option<u64>,
    /// The sim time of the last sample read.
    prev_t_ns: Option<u64>,
    /// Injections not yet handed to the controllers (room for [`MAX_FAULTS`]).
    injected: Vec<FaultCommand>,
    outbox: Outbox,
    lockstep: bool,
    /// The run's N and plant period, and the tick of the last accepted sample, for
    /// [`accept_state`].
    n: usize,
    tick_ns: u64,
    accepted_tick: Option<u64>,
    /// `ideal_ns` and `publish_ns` of the sample accepted last, for the wake-up policy.
    stamps: Option<(u64, u64)>,
    hostile: Rejections,
    /// Why an own UAV is not live, said once per reason ([`crate::liveness`]).
    notices: Notices,
    error: Option<AgentError>,
}

impl Task {
    fn new(scenario: &Scenario, domain: &Domain, team: &Team) -> Self {
        let uavs = team.uavs();
        let team_size = uavs.len();
        Self {
            team: team.clone(),
            process_faults: FaultSet::new(&scenario.fault),
            sorted: SortedSwarm::with_capacity(scenario.swarm.n),
            grid: scenario.release_grid(),
            last_tick: None,
            prev_t_ns: None,
            injected: Vec::with_capacity(MAX_FAULTS),
            outbox: Outbox {
                first: uavs.start,
                far: uavs.map(|i| scenario.deploy.is_far(i)).collect(),
                stale_after_ns: (!domain.is_lockstep())
                    .then_some((scenario.timing.setpoint_timeout * 1e9) as u64),
                batch: Vec::with_capacity(team_size),
                misbehave: None,
                wrong: Vec::new(),
            },
            lockstep: domain.is_lockstep(),
            n: scenario.swarm.n,
            tick_ns: scenario.tick_ns(),
            accepted_tick: None,
            stamps: None,
            hostile: Rejections::default(),
            notices: Notices::new(team_size),
            error: None,
        }
    }

    /// Handles the newest state sample, if any: `None` when there was none.
    fn on_wake(
        &mut self,
        ports: &Ports,
        pool: &mut Pool<'_, Seat>,
        report: &mut AgentReport,
    ) -> Option<Flow> {
        let release_ns = monotonic_ns();
        let sample = match ports.state_rx.latest() {
            Ok(Some(s)) => s,
            Ok(None) => {
                if self.prev_t_ns.is_none() {
                    // The plant's announcement (or a spurious wake-up) before the first sample:
                    // connect to the plant and the recorder now, not inside the first deadline.
                    // A failure shows on the first publish, which is counted.
                    let _ = ports.setpoint_tx.connect();
                }
                return None;
            }
            Err(e) => return Some(self.fail(e.into())),
        };
        let (state, uavs) = (sample.user_header(), sample.payload());
        if let Err(r) = accept_state(self.accepted_tick, state, uavs.len(), self.n, self.tick_ns) {
            // Never handed to a controller; counted, the first one logged.
            if self.hostile.count(r) {
                let (agent, tick) = (&self.team, state.tick);
                tracing::warn!(%agent, tick, reason = r.name(), "rejected a state sample from the transport (further ones are only counted)");
            }
            return Some(Flow::Continue);
        }
        self.accepted_tick = Some(state.tick);
        self.stamps = Some((state.ideal_ns, state.publish_ns));
        if state.is_end() {
            // The run is over: nothing will apply another setpoint.
            return Some(Flow::Stop);
        }
        self.poll_injections(ports, state.t_ns);
        if let Some(flow) = self.process_faults(state.t_ns) {
            return Some(flow);
        }
        let view = StateView::of(state, uavs);
        let waiting = state.is_waiting();
        if !waiting {
            self.sort_for_releases(&view);
        }
        let tick = Tick {
            state: view,
            t_ns: state.t_ns,
            sorted: &self.sorted,
            injected: &self.injected,
            release_ns,
            waiting,
        };
        let outbox = &mut self.outbox;
        outbox.batch.clear();
        let stepped = pool.step(&tick, |sp| outbox.admit(sp, report));
        outbox.send(ports, report);
        self.injected.clear();
        // After the setpoints are out: the log line is not in the deadline.
        self.say_why_not_live(&view);
        // Every worker is done with the sample and the sort: both may go now.
        drop(sample);
        match stepped {
            Ok(()) => Some(Flow::Continue),
            Err(pool::WorkerLost) => Some(self.fail(AgentError::WorkerLost)),
        }
    }

    /// Logs, once per reason and UAV, why an own UAV's state is unusable: its agent then holds
    /// or skips, which a bench's plant would otherwise never learn.
    fn say_why_not_live(&mut self, view: &StateView<'_>) {
        for (j, i) in self.team.uavs().enumerate() {
            let Some(u) = view.uavs.get(i) else { continue };
            if let Some(why) = self.notices.first(j, u, view.tick) {
                let tick = view.tick;
                tracing::warn!(uav = i, tick, "UAV {i} is not live: {}; its agent holds its last command (or skips) until it is", why.explain());
            }
        }
    }

    fn fail(&mut self, e: AgentError) -> Flow {
        self.error = Some(e);
        Flow::Stop
    }

    /// Takes the live `state_drop` and `state_delay` injections, starting now (`t_ns`).
    fn poll_injections(&mut self, ports: &Ports, t_ns: u64) {
        let injected = &mut self.injected;
        let _ = ports.fault_rx.poll(|kind, c| {
            let data = matches!(kind, FaultKind::StateDrop | FaultKind::StateDelay);
            if c.source == fault_source::INJECT && data && injected.len() < MAX_FAULTS {
                let mut c = *c;
                c.at_ns = t_ns;
                injected.push(c);
            }
        });
    }

    /// Crashes or stalls the process if a timeline `agent_crash` or `agent_stall` of one of its
    /// UAVs started since the last sample. `Some` when the sample is to be left unanswered.
    fn process_faults(&mut self, t: u64) -> Option<Flow> {
        let prev = self.prev_t_ns.replace(t)?;
        for uav in self.team.uavs() {
            let faults = &self.process_faults;
            if faults
                .crossed(FaultKind::AgentCrash, uav, prev, t)
                .is_some()
            {
                let t_s = t as f64 * 1e-9;
                tracing::warn!(uav, t_s, agent = %self.team, "fault: agent_crash (SIGKILL)");
                encircle_runtime::fault::kill_self();
            }
            if let Some(a) = faults.crossed(FaultKind::AgentStall, uav, prev, t) {
                // Outside any deadline on purpose: this is the fault.
                std::thread::sleep(Duration::from_nanos(a.cmd.duration_ns));
                return Some(Flow::Continue);
            }
        }
        None
    }

    /// Sorts the swarm once for every controller, when a release may need it: on the control
    /// grid, or when a grid tick was skipped (the controllers then release at once), and on
    /// every tick when the releases are spread over the period. A controller that releases off
    /// this schedule sorts by itself.
    fn sort_for_releases(&mut self, view: &StateView<'_>) {
        let (k, per) = (view.tick, self.grid.per());
        let period = |k: u64| k / per;
        if self.grid.is_spread()
            || self
                .last_tick
                .is_none_or(|l| k.is_multiple_of(per) || period(k) > period(l))
        {
            self.sorted.sort(view);
        }
        self.last_tick = Some(k);
    }
}

/// The setpoints of one state sample, gathered from every controller of the team and sent as
/// one sample of the team's setpoint service.
struct Outbox {
    first: usize,
    /// Per UAV: whether it is on the far side of a link (see the age rule).
    far: Vec<bool>,
    /// Realtime: the age rule's limit, the setpoint timeout in ns (none in lockstep).
    stale_after_ns: Option<u64>,
    /// Room for the team, reserved once.
    batch: Vec<Setpoint>,
    /// `encircle conform`'s hostile agent only: how its answers are sent wrongly, and room
    /// for the wrong ones.
    misbehave: Option<Misbehave>,
    wrong: Vec<Setpoint>,
}

impl Outbox {
    /// Adds `sp` to the sample's batch, unless the age rule discards it.
    fn admit(&mut self, sp: &Setpoint, report: &mut AgentReport) {
        let j = sp.uav as usize - self.first;
        let since = if self.far[j] {
            sp.release_ns
        } else {
            sp.state_publish_ns
        };
        if let Some(limit) = self.stale_after_ns {
            if monotonic_ns().saturating_sub(since) > limit {
                // Computed before a stall (SIGSTOP in the middle of a solve): too old to send.
                report.stale_discarded += 1;
                return;
            }
        }
        report.setpoints += 1;
        report.releases += sp.is_mpc() as u64;
        self.batch.push(*sp);
    }

    /// Publishes the batch: one sample for every UAV of the team that answered, none if none did.
    fn send(&mut self, ports: &Ports, report: &mut AgentReport) {
        if let Some(m) = self.misbehave {
            return self.send_wrongly(m, ports, report);
        }
        if ports.setpoint_tx.publish(&self.batch).is_err() {
            report.send_errors += self.batch.len() as u64;
        }
    }

    /// The batch as `m` changes it, and a flood's copies after it, as one sample: in lockstep a
    /// plant takes a sample as soon as it answers the tick, so copies in samples of their own
    /// could fall into either of two intakes and the run would not repeat.
    fn send_wrongly(&mut self, m: Misbehave, ports: &Ports, report: &mut AgentReport) {
        m.apply(&self.batch, &mut self.wrong);
        m.extra(&self.batch, &mut self.wrong);
        if ports.setpoint_tx.publish(&self.wrong).is_err() {
            report.send_errors += self.wrong.len() as u64;
        }
    }
}

/// The state loop: waits on `sources` (the state listener first, with the setpoint timeout as its
/// deadline, then the control listener) and calls `handle` for each state wake-up until it
/// returns `Stop` or a shutdown arrives. `handle` returns `None` when there was no new sample. In
/// lockstep the next sample follows within tens of µs, sooner than a blocked process wakes up,
/// so after each sample it polls for the next, yielding the CPU, for [`LOCKSTEP_POLL_NS`] before
/// blocking again.
fn serve_states(
    sources: &[Source<'_>],
    lockstep: bool,
    report: &mut AgentReport,
    mut before_wait: impl FnMut() -> bool,
    mut handle: impl FnMut(&mut AgentReport) -> Option<Flow>,
) -> Result<ReactEnd, TransportError> {
    let polled = || before_wait().then_some(Wake::Event { source: 0, id: 0 });
    react_with(sources, Duration::from_secs(1), polled, |wake| match wake {
        Wake::Event { source: 0, .. } => on_state_event(lockstep, report, &mut handle),
        Wake::MissedDeadline { source: 0 } => {
            report.state_gaps += 1;
            Flow::Continue
        }
        Wake::Event { source: 1, id } if id == control::SHUTDOWN => Flow::Stop,
        _ => Flow::Continue,
    })
}

/// A state wake-up: handles the sample and, in lockstep, the ones that follow it closely.
fn on_state_event(
    lockstep: bool,
    report: &mut AgentReport,
    handle: &mut impl FnMut(&mut AgentReport) -> Option<Flow>,
) -> Flow {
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

/// Lockstep only: how long an agent polls (yielding) for the next state before it blocks.
const LOCKSTEP_POLL_NS: u64 = 200_000;
