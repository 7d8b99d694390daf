//! The thin loop that drives the [`Book`]: it owns the iceoryx2 subscribers, the live view and
//! the record writer, feeds the book every sample with the time it read it, and writes what the
//! book decides.

use std::ops::Range;
use std::path::Path;
use std::time::Duration;

use crate::deadlines::DeadlineBook;
use encircle_record::{Recorder, RunInfo, Summary};
use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{control, Setpoint, SwarmState};
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_runtime::service::{
    react, ControlRx, Domain, FaultRx, Flow, LifecycleRx, ReactEnd, RunNode, SetpointRx, Source,
    StateRx, StateSample, TransportError, Wake, RECORDER_BUFFER,
};
use encircle_runtime::timing::Loop;

use crate::book::Book;
use crate::view::{show, Progress, View};
use crate::watch::Watch;
use crate::MonitorError;

/// After the final sample: how long the recorder waits for setpoints the plant took but it has
/// not received yet.
const END_GRACE: Duration = Duration::from_secs(1);

/// The wait's sources, in the order [`Ports::react`] attaches them (the setpoints' listener only
/// in realtime).
const STATE: usize = 0;
const CONTROL: usize = 1;
const SETPOINTS: usize = 2;

/// The subscribers of the monitor's node.
struct Ports {
    setpoints: SetpointRx,
    /// Whether the setpoint subscribers were connected to the agents' publishers, which every
    /// agent creates before it subscribes to the state, so all exist once a sample comes.
    connected: std::cell::Cell<bool>,
    control: ControlRx,
    faults: FaultRx,
    lifecycle: LifecycleRx,
    state: StateRx,
}

/// The book, the record it is written to, and the live view.
struct Sink {
    book: Book,
    rec: Option<Recorder>,
    watch: Option<Watch>,
    tick_ns: u64,
    /// Timing messages every this many plant ticks (once per simulated second).
    timing_every: u64,
    /// The sample being handled, copied off the transport into room reserved once, so that
    /// the subscriber's sample is released at once.
    copy: SwarmState,
}

impl Sink {
    /// Writes the fault events the book decided since the last call.
    fn events(&mut self) -> Result<(), MonitorError> {
        for (e, log_ns) in self.book.events() {
            if let Some(w) = self.watch.as_mut() {
                w.fault(&e, log_ns);
            }
            if let Some(rec) = self.rec.as_mut() {
                rec.fault(&e, log_ns)?;
            }
        }
        let decided_ns = self.book.sim_ns();
        for m in self.book.take_misses() {
            if let Some(rec) = self.rec.as_mut() {
                rec.miss(&m, decided_ns)?;
            }
        }
        Ok(())
    }

    /// Handles a sample read off the transport at `now_ns`.
    fn sample(&mut self, sample: &StateSample, now_ns: u64) -> Result<(), MonitorError> {
        let mut copy = std::mem::replace(&mut self.copy, SwarmState::empty());
        copy.load(sample.user_header(), sample.payload());
        let handled = self.state(&copy, now_ns);
        self.copy = copy;
        handled
    }

    fn state(&mut self, s: &SwarmState, now_ns: u64) -> Result<(), MonitorError> {
        let accepted = self.book.on_state(s, now_ns);
        self.events()?;
        if !accepted {
            return Ok(());
        }
        if let Some(w) = self.watch.as_mut() {
            w.state(s, now_ns);
        }
        if let Some(rec) = self.rec.as_mut() {
            rec.state(s)?;
            if s.ideal_ns > 0 {
                let late = s.wake_ns.saturating_sub(s.ideal_ns);
                rec.jitter(s.t_ns, s.tick, late, late > self.tick_ns)?;
            }
        }
        if s.tick.is_multiple_of(self.timing_every) || s.is_end() {
            self.timing(s.t_ns)?;
        }
        Ok(())
    }

    /// Every agent's cumulative timing, at sim time `t_ns`.
    fn timing(&mut self, t_ns: u64) -> Result<(), MonitorError> {
        for (i, a) in self.book.deadlines().agents.iter().enumerate() {
            for (lp, stats) in [(Loop::Mpc, &a.mpc), (Loop::Inner, &a.inner)] {
                if let Some(w) = self.watch.as_mut() {
                    w.timing(lp, i, t_ns, stats);
                }
                if let Some(rec) = self.rec.as_mut() {
                    rec.timing(lp, i, t_ns, stats)?;
                }
            }
        }
        Ok(())
    }

    /// Handles setpoint `sp`, read at `recv_ns` from the setpoint service of UAVs `service`.
    fn setpoint(
        &mut self,
        service: Range<usize>,
        sp: &Setpoint,
        recv_ns: u64,
    ) -> Result<(), MonitorError> {
        let a = self.book.on_setpoint(service, sp, recv_ns);
        self.events()?;
        let Some(a) = a else {
            return Ok(());
        };
        let link = DeadlineBook::round_trip(sp, recv_ns);
        if let Some(w) = self.watch.as_mut() {
            w.setpoint(sp, a.tick_ns, a.response_ns, link, recv_ns);
        }
        if let Some(rec) = self.rec.as_mut() {
            rec.setpoint(sp, a.tick_ns, a.response_ns, link)?;
        }
        Ok(())
    }
}

impl Ports {
    /// The injections and the lifecycle events. The lifecycle events are taken before the
    /// injections and handled after them: a crash is injected before its signal is sent, so an
    /// exit taken here finds its injection in the book.
    fn faults(&self, sink: &mut Sink) -> Result<(), MonitorError> {
        // Lifecycle events are rare: this stays empty, and allocates nothing, on almost every
        // wake-up.
        let mut events = Vec::new();
        self.lifecycle.poll(|e| events.push(e))?;
        self.faults
            .poll(|kind, cmd| sink.book.on_fault(kind, cmd))?;
        for e in events {
            sink.book.on_lifecycle(e);
        }
        sink.events()
    }

    /// Every buffered setpoint sample of every service. Called after each state sample, not after a batch
    /// of them: in lockstep a recorder that is behind keeps finding a next state (each one it
    /// reads frees a slot for the plant's next), and would leave its setpoint buffers unread. A
    /// buffer never read is not yet connected, and iceoryx2 drops what overflows it, even in
    /// lockstep (docs/ARCHITECTURE.md §9).
    fn setpoints(&self, sink: &mut Sink) -> Result<(), MonitorError> {
        // Receipt times are this pass's, on this host's (the plant's) clock: round trips need no
        // other clock.
        let recv_ns = monotonic_ns();
        for group in 0..self.setpoints.groups() {
            self.setpoints_of(sink, group, recv_ns)?;
        }
        Ok(())
    }

    /// Every buffered sample of setpoint service `group`, received at `recv_ns`.
    fn setpoints_of(
        &self,
        sink: &mut Sink,
        group: usize,
        recv_ns: u64,
    ) -> Result<(), MonitorError> {
        let mut result = Ok(());
        let service = self.setpoints.uavs(group);
        self.setpoints.drain(group, |sp| {
            if result.is_ok() {
                result = sink.setpoint(service.clone(), sp, recv_ns);
            }
        })?;
        result
    }

    /// Each state, then the setpoints that arrived with it, so that most setpoints find the
    /// time of their tick (a later one falls back to tick × period, which is the same).
    fn drain(&self, sink: &mut Sink) -> Result<(), MonitorError> {
        if !self.connected.get() {
            // Before the first state is read, which lets a lockstep plant run past the 64
            // setpoints a buffer holds: until its reader connects, iceoryx2 drops what
            // overflows it (docs/ARCHITECTURE.md §2.3).
            self.setpoints.connect()?;
            self.connected.set(true);
        }
        while let Some(sample) = self.state.receive()? {
            sink.sample(&sample, monotonic_ns())?;
            drop(sample);
            self.setpoints(sink)?;
        }
        self.setpoints(sink)
    }

    /// One wake-up of the loop: faults, states and setpoints, the plant-lost check, the record's
    /// flush, the progress and (every second) the view.
    fn step(&self, sink: &mut Sink, out: &mut Output, wake: Wake) -> Result<Flow, MonitorError> {
        match wake {
            Wake::Event {
                source: CONTROL,
                id,
            } if id == control::SHUTDOWN => return Ok(Flow::Stop),
            Wake::Event {
                source: CONTROL, ..
            } => return Ok(Flow::Continue),
            // Realtime: a setpoint notification names its service, whose buffer alone is read,
            // so that a tick's notifications (one per agent process) cost one read each, not one
            // of every buffer; the states' wake-ups still read every buffer, which catches any
            // notification merged or missed.
            Wake::Event {
                source: SETPOINTS,
                id,
            } if id < self.setpoints.groups() && self.connected.get() => {
                self.setpoints_of(sink, id, monotonic_ns())?;
                return Ok(Flow::Continue);
            }
            Wake::MissedDeadline { source: STATE } => sink.book.on_silence(),
            _ => {}
        }
        self.faults(sink)?;
        self.drain(sink)?;
        let now = monotonic_ns();
        sink.book.on_wake(now);
        sink.events()?;
        if let Some(r) = sink.rec.as_mut() {
            r.flush_due(sink.book.sim_ns(), now)?;
        }
        out.update(&mut sink.book, now);
        Ok(if sink.book.complete() {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    /// After the plant's last sample, the setpoints the plant took that have not arrived yet,
    /// for at most [`END_GRACE`]: a setpoint reaches the plant's buffer and then the recorder's.
    fn owed(&self, sink: &mut Sink) -> Result<(), MonitorError> {
        let until = monotonic_ns() + END_GRACE.as_nanos() as u64;
        while sink.book.owed_setpoints() > 0 && monotonic_ns() < until {
            std::thread::sleep(Duration::from_millis(1));
            self.setpoints(sink)?;
        }
        let missing = sink.book.owed_setpoints();
        if missing > 0 {
            tracing::warn!(
                uavs = missing,
                "the record lacks the last setpoint the plant took of some UAVs (not received within {END_GRACE:?})"
            );
        }
        Ok(())
    }
}

/// The view and the progress line.
struct Output {
    view: View,
    progress: Option<Progress>,
    tick_s: f64,
    last_view: u64,
}

impl Output {
    fn update(&mut self, book: &mut Book, now: u64) {
        if let Some(p) = self.progress.as_mut() {
            p.update(now, book.tick(), book.worst_now(), book.misses());
        }
        if now - self.last_view >= 1_000_000_000 {
            self.last_view = now;
            show(&mut self.view, book, self.tick_s, now);
        }
    }
}

/// Connects to the run, feeds `book` until the plant's last sample (or a shutdown), and
/// returns the summary, also written to `record` if given.
pub(crate) fn run(
    scenario: &Scenario,
    domain: &Domain,
    record: Option<&Path>,
    book: Book,
    view: View,
    progress: Option<Progress>,
    watch: Option<Watch>,
) -> Result<Summary, MonitorError> {
    let node = domain.join("monitor")?;
    let (ports, rec) = Ports::open(scenario, domain, &node, record)?;
    let mut sink = Sink {
        book,
        rec,
        watch,
        tick_ns: scenario.tick_ns(),
        timing_every: scenario.plant.rate_hz.round().max(1.0) as u64,
        copy: SwarmState::default(),
    };
    let mut out = Output {
        view,
        progress,
        tick_s: scenario.tick_s(),
        last_view: monotonic_ns(),
    };
    let (end, error) = ports.react(&mut sink, &mut out);
    // Whatever ended the loop, keep what arrived: the last faults and setpoints, then the summary.
    let mut drained = ports.faults(&mut sink).and_then(|_| ports.drain(&mut sink));
    if sink.book.complete() && drained.is_ok() {
        drained = ports.owed(&mut sink);
    }
    let summary = sink.finish(out)?;
    if let Some(e) = error {
        return Err(e);
    }
    drained?;
    end?;
    Ok(summary)
}

impl Sink {
    /// Ends the view, the live watch and the record with the summary, and returns it.
    fn finish(mut self, mut out: Output) -> Result<Summary, MonitorError> {
        if let Some(p) = out.progress.take() {
            p.finish();
        }
        show(&mut out.view, &mut self.book, out.tick_s, monotonic_ns());
        self.book.close_misses();
        self.events()?;
        let last_ns = self.book.tick() * self.tick_ns;
        let summary = self.book.finish();
        if let Some(w) = self.watch {
            w.finish(&summary, last_ns);
        }
        if let Some(mut rec) = self.rec {
            rec.summary(&summary, last_ns)?;
            rec.finish()?;
        }
        Ok(summary)
    }
}

/// The longest the monitor waits for the run's writers before it lets the plant count it.
const WRITERS_WAIT: Duration = Duration::from_secs(5);

/// Waits (at most [`WRITERS_WAIT`], or the startup timeout if shorter) until the plant and the
/// agents of this host have their writers, then attaches to every setpoint writer, before the
/// monitor creates the state reader the plant counts to start. Until a reader has attached, a
/// lockstep writer drops what overflows its buffer, and a lockstep plant runs its first 64
/// ticks in a few ms: a monitor that attached on its first wake-up lost the 65th sample of each
/// writer whenever that wake-up came late (docs/ARCHITECTURE.md §2.3). Services of agents on
/// the far side of a link are not waited for: their relay appears when the link is up.
fn attach_writers(
    scenario: &Scenario,
    domain: &Domain,
    node: &RunNode,
    setpoints: &SetpointRx,
) -> Result<(), MonitorError> {
    let watch = domain.state_watch(node)?;
    let far = scenario.deploy.far_uavs(scenario.swarm.n);
    let local = |g: usize| !setpoints.uavs(g).any(|u| far.contains(&u));
    let limit = WRITERS_WAIT.min(Duration::from_secs_f64(
        scenario.timing.startup_timeout.max(0.0),
    ));
    let until = std::time::Instant::now() + limit;
    while std::time::Instant::now() < until {
        let missing = (0..setpoints.groups()).any(|g| local(g) && !setpoints.has_writer(g));
        if watch.has_writer() && !missing {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    setpoints.connect()?;
    Ok(())
}

impl Ports {
    /// The monitor's subscribers on `node`, and the record it writes if given one. The state
    /// subscriber comes last: the plant starts on counting it.
    fn open(
        scenario: &Scenario,
        domain: &Domain,
        node: &RunNode,
        record: Option<&Path>,
    ) -> Result<(Self, Option<Recorder>), MonitorError> {
        let lockstep = scenario.timing.mode == Mode::Lockstep;
        // In realtime the monitor also wakes on every setpoint; in lockstep it drains them with
        // each state sample, which keeps it to one wake-up per tick.
        let setpoints = domain.setpoint_rx(node, RECORDER_BUFFER, !lockstep)?;
        let control = domain.control_rx(node)?;
        let faults = domain.fault_rx(node)?;
        let lifecycle = domain.lifecycle_rx(node)?;
        let rec = match record {
            Some(p) => Some(Recorder::create(
                p,
                &RunInfo::of(domain.run_id(), scenario),
            )?),
            None => None,
        };
        attach_writers(scenario, domain, node, &setpoints)?;
        let state = domain.state_rx(node, RECORDER_BUFFER)?;
        // The plant may be counting this reader to start: attach to it at once.
        state.connect()?;
        let ports = Ports {
            setpoints,
            connected: std::cell::Cell::new(false),
            control,
            faults,
            lifecycle,
            state,
        };
        Ok((ports, rec))
    }

    /// Waits on the state (with its deadline), the control events and, in realtime, the
    /// setpoints, stepping at each wake-up until the run ends. Returns how the wait ended and
    /// the error that stopped a step.
    fn react(
        &self,
        sink: &mut Sink,
        out: &mut Output,
    ) -> (Result<ReactEnd, TransportError>, Option<MonitorError>) {
        let state_deadline = Duration::from_nanos(sink.tick_ns * 5);
        let mut sources = vec![
            Source {
                listener: self.state.listener(),
                deadline: Some(state_deadline),
            },
            Source {
                listener: self.control.listener(),
                deadline: None,
            },
        ];
        if let Some(l) = self.setpoints.listener() {
            sources.push(Source {
                listener: l,
                deadline: None,
            });
        }
        let mut error = None;
        let end = react(&sources, Duration::from_millis(500), |wake| {
            match self.step(sink, out, wake) {
                Ok(flow) => flow,
                Err(e) => {
                    error = Some(e);
                    Flow::Stop
                }
            }
        });
        (end, error)
    }
}
