//! The plant loop: newest setpoints → failsafe → RK4 step → publish, at the plant rate.
//!
//! Tick k's sample describes the swarm at k·T. Between the samples of k and k+1 the plant holds the
//! newest valid setpoint of each UAV (zero-order hold); a setpoint computed from tick k therefore
//! acts over [k, k+1] when it arrives before the plant publishes k+1 (the inner-loop deadline).
//! In realtime mode the plant sleeps to absolute deadlines; in lockstep mode it advances as soon
//! as every live agent has answered the current tick.

use core::time::Duration;
use std::fmt;
use std::ops::Range;

use encircle_runtime::accept::{accept_setpoint, answered_tick, Rejections};
use encircle_runtime::clock::{monotonic_ns, Clock, LockstepClock, MonotonicClock};
use encircle_runtime::fault::{FaultSet, Rng};
use encircle_runtime::msg::{
    control, fault_source, flags, run_flags, FaultCommand, FaultKind, Setpoint, StateHeader,
    SwarmState, TargetState, UavState, MAX_POSITION, NO_SETPOINT,
};
use encircle_runtime::scenario::{Mode, Scenario, Start};
use encircle_runtime::service::{
    react, termination_requested, ControlRx, Domain, FaultRx, Flow, ReactEnd, SetpointRx, Source,
    StateTx, TransportError, Wake, RECORDER_BUFFER,
};

use encircle_runtime::timing::{LatencyHistogram, LatencySummary};

use crate::dynamics::TargetPath;
use crate::model::{Builtin, VehicleModel};
use crate::separation::Separation;

/// How the plant is started.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// Subscribers of the state service (agents, recorder) to wait for before tick 0.
    pub expect_subscribers: usize,
    /// Realtime only: a restart after a crash. The plant continues the run's tick clock from the
    /// epoch the first plant left in the domain's directory, so that ticks never go backwards;
    /// the simulated vehicles start again from the scenario's initial state (a rebooted
    /// simulator).
    pub resume: bool,
}

/// How a plant run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantEnd {
    /// All ticks of the scenario were simulated.
    Completed,
    /// A SHUTDOWN control event, SIGINT or SIGTERM ended the run early.
    Shutdown,
}

/// What the plant saw, for the launcher's summary.
#[derive(Debug, Clone)]
pub struct PlantReport {
    pub end: PlantEnd,
    /// Ticks simulated.
    pub ticks: u64,
    /// Times any UAV entered failsafe.
    pub failsafe_entries: u64,
    /// Setpoints rejected as invalid, from the future, or of an unknown UAV.
    pub rejected_setpoints: u64,
    /// Setpoints discarded by an injected `setpoint_drop`.
    pub dropped_setpoints: u64,
    /// Setpoints held back by an injected `setpoint_delay`.
    pub delayed_setpoints: u64,
    /// UAVs declared dead (no setpoint within `timing.removal_timeout`) and removed.
    pub removals: u64,
    /// Removed UAVs that rejoined on a fresh setpoint.
    pub rejoins: u64,
    /// Vehicles in failsafe that landed (`plant.failsafe = "land"`).
    pub landings: u64,
    /// The first tick this plant published (0, or later after a restart).
    pub first_tick: u64,
    /// Lockstep: times an agent did not answer within the lockstep timeout.
    pub lockstep_timeouts: u64,
    /// Realtime: ticks whose wake-up came later than one period after the ideal time.
    pub overruns: u64,
    /// Response time of the setpoints taken (state publish → setpoint publish), as the plant sees
    /// it: the same figure with or without a monitor attached.
    pub response: LatencySummary,
}

/// Why the plant could not run.
#[derive(Debug)]
pub enum PlantError {
    /// The transport failed.
    Transport(TransportError),
    /// Not all expected subscribers connected within `timing.startup_timeout`.
    StartupTimeout {
        connected: usize,
        expected: usize,
        waited_s: f64,
    },
    /// `--resume` found no epoch of an earlier plant of this run, or is not in realtime mode.
    CannotResume { reason: String },
}

impl fmt::Display for PlantError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Transport(e) => write!(f, "{e}"),
            Self::StartupTimeout {
                connected,
                expected,
                waited_s,
            } => write!(
                f,
                "only {connected} of {expected} state subscribers connected within {waited_s} s \
                 (timing.startup_timeout): are the agents running with the same --domain?"
            ),
            Self::CannotResume { reason } => write!(f, "cannot resume the run: {reason}"),
        }
    }
}

impl std::error::Error for PlantError {}

impl From<TransportError> for PlantError {
    fn from(e: TransportError) -> Self {
        Self::Transport(e)
    }
}

/// The swarm under the plant's rules: the vehicles (a [`VehicleModel`], by default the built-in
/// ones) and the plant's bookkeeping. Every buffer is allocated in [`Vehicles::with_model`].
pub struct Vehicles<M: VehicleModel = Builtin> {
    pub(crate) model: M,
    /// The number of vehicles.
    n: usize,
    /// The target, which moves with the swarm's clock.
    target: TargetPath,
    /// The command held over the current tick.
    cmd: Vec<[f64; 2]>,
    /// The newest accepted setpoint's state tick and sequence number.
    sp_tick: Vec<Option<u64>>,
    sp_seq: Vec<Option<u64>>,
    sp_mpc_tick: Vec<Option<u64>>,
    /// The newest tick each agent has answered (any setpoint, a skip, or a dropped one).
    answered: Vec<Option<u64>>,
    /// Failsafe hover position, while in failsafe.
    failsafe: Vec<Option<[f64; 2]>>,
    /// Where each vehicle is in a failsafe landing.
    ground: Vec<Ground>,
    /// `plant.failsafe = "land"`: the setpoint age at which a vehicle in failsafe starts to
    /// land, and its descent, in ticks; `None` for `hover`.
    landing: Option<(u64, u64)>,
    /// `controller.d_min`: a landed vehicle takes off only with no vehicle this close above it.
    d_min: f64,
    flags: Vec<u32>,
    max_command: f64,
    timeout_ticks: u64,
    removal_ticks: u64,
    h: f64,
    tick_ns: u64,
    /// The tick the vehicles' states describe.
    tick: u64,
    /// The tick this plant started at: setpoint ages count from here.
    origin_tick: u64,
    /// The faults in force, and their random streams.
    faults: FaultSet,
    mass: f64,
    /// Setpoints held back by a `setpoint_delay`: (due tick, setpoint), per UAV.
    pending: Vec<Vec<(u64, Setpoint)>>,
    /// A stuck sensor's frozen entry, per UAV.
    stuck: Vec<Option<UavState>>,
    /// The near-miss check and the rotor wash, from the true positions at each tick.
    separation: Separation,
    dropped: Vec<u32>,
    /// Per UAV: the tick its last setpoint taken from the transport answered, and how many
    /// answering that tick were taken (a flood is rejected).
    per_tick: Vec<(u64, u32)>,
    /// Setpoints rejected where they arrive (docs/ARCHITECTURE.md §5.1), by reason.
    pub hostile: Rejections,
    pub failsafe_entries: u64,
    pub rejected_setpoints: u64,
    pub dropped_setpoints: u64,
    pub delayed_setpoints: u64,
    pub removals: u64,
    pub rejoins: u64,
    pub landings: u64,
    /// Response times of the setpoints taken.
    pub response: LatencyHistogram,
}

/// Setpoints one UAV can have in flight under a `setpoint_delay`; more are dropped (and counted).
pub const PENDING_SLOTS: usize = 64;

/// A vehicle's part in a failsafe landing (`plant.failsafe = "land"`), mirrored by the flags
/// [`flags::LANDING`] and [`flags::LANDED`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ground {
    /// Flying (in failsafe or not).
    Airborne,
    /// Landing: it holds where it is, and is on the ground at tick `down_at`.
    Descending { down_at: u64 },
    /// On the ground, at rest, out of the airspace.
    Landed,
}

impl Vehicles<Builtin> {
    /// The scenario's built-in vehicles (Qball-X4 or unicycle) at their initial state.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_model(scenario, Builtin::new(scenario))
    }
}

impl<M: VehicleModel> Vehicles<M> {
    /// The rules of `scenario` over `model`'s `swarm.n` vehicles, at their initial state.
    pub fn with_model(scenario: &Scenario, model: M) -> Self {
        let n = scenario.swarm.n;
        let cmd = (0..n).map(|i| model.initial_command(i)).collect();
        let mut v = Self {
            model,
            n,
            target: TargetPath::new(&scenario.target),
            cmd,
            sp_tick: vec![None; n],
            sp_seq: vec![None; n],
            sp_mpc_tick: vec![None; n],
            answered: vec![None; n],
            failsafe: vec![None; n],
            ground: vec![Ground::Airborne; n],
            landing: scenario.landing_ticks(),
            d_min: scenario.d_min(),
            flags: vec![flags::ACTIVE; n],
            max_command: scenario.plant.max_command,
            timeout_ticks: scenario.setpoint_timeout_ticks(),
            removal_ticks: scenario.removal_timeout_ticks(),
            h: scenario.tick_s(),
            tick_ns: scenario.tick_ns(),
            tick: 0,
            origin_tick: 0,
            faults: FaultSet::new(&scenario.fault),
            mass: scenario.plant.mass,
            pending: (0..n).map(|_| Vec::with_capacity(PENDING_SLOTS)).collect(),
            stuck: vec![None; n],
            separation: Separation::new(scenario),
            dropped: vec![0; n],
            per_tick: vec![(0, 0); n],
            hostile: Rejections::default(),
            failsafe_entries: 0,
            rejected_setpoints: 0,
            dropped_setpoints: 0,
            delayed_setpoints: 0,
            removals: 0,
            rejoins: 0,
            landings: 0,
            response: LatencyHistogram::new(10_000_000_000),
        };
        v.separate();
        v
    }

    /// The near misses and the wash at the current tick, from the true positions: sets or
    /// clears each vehicle's NEAR_MISS flag. A landed vehicle is out of the airspace: it takes
    /// no part.
    fn separate(&mut self) {
        if !self.separation.is_on() {
            return;
        }
        let (ground, model) = (&self.ground, &self.model);
        self.separation
            .update(ground.iter().enumerate().map(|(i, g)| match g {
                Ground::Landed => [f64::NAN; 2],
                _ => model.position(i),
            }));
        for (i, f) in self.flags.iter_mut().enumerate() {
            if self.separation.near_miss(i) {
                *f |= flags::NEAR_MISS;
            } else {
                *f &= !flags::NEAR_MISS;
            }
        }
    }

    /// Starts the bookkeeping at tick `k` (a restarted plant): the target moves on to `k`, and
    /// setpoint ages count from `k`.
    pub fn start_at(&mut self, k: u64) {
        for j in self.tick..k {
            self.target.advance(j, self.h);
        }
        self.tick = k;
        self.origin_tick = k;
    }

    /// The sim time of the current tick, ns.
    fn t_ns(&self) -> u64 {
        self.tick * self.tick_ns
    }

    /// Adds a live fault from `encircle inject`, starting at the next tick. Returns whether it
    /// was taken (the plant applies setpoint drops and delays, sensor faults, garbage and gusts).
    pub fn inject(&mut self, cmd: &FaultCommand) -> bool {
        use FaultKind as K;
        let plant_kind = matches!(
            cmd.fault_kind(),
            Ok(K::SetpointDrop
                | K::SetpointDelay
                | K::SensorNoise
                | K::SensorBias
                | K::SensorStuck
                | K::Garbage)
        ) || (matches!(cmd.fault_kind(), Ok(K::WindGust)) && self.model.takes_acceleration());
        if cmd.source != fault_source::INJECT || !plant_kind {
            return false;
        }
        let mut c = *cmd;
        c.at_ns = self.t_ns() + self.tick_ns;
        self.faults.push(c)
    }

    /// Whether a `plant_crash` of the timeline starts in (prev, now] (sim ticks).
    pub fn crash_due(&self, prev_tick: u64, tick: u64) -> bool {
        self.faults
            .crossed(
                FaultKind::PlantCrash,
                encircle_runtime::msg::PLANT as usize,
                prev_tick * self.tick_ns,
                tick * self.tick_ns,
            )
            .is_some()
    }

    /// The newest tick agent `i` has answered.
    pub fn answered(&self, i: usize) -> Option<u64> {
        self.answered[i]
    }

    /// A received setpoint, through the injected faults: a `setpoint_drop` may discard it, a
    /// `setpoint_delay` holds it back; otherwise [`Vehicles::accept`] takes it.
    pub fn intake(&mut self, sp: &Setpoint) {
        let i = sp.uav as usize;
        if i >= self.n || self.faults.is_empty() || sp.is_skip() {
            self.accept(sp);
            return;
        }
        let t = self.t_ns();
        // Keyed draws: the same setpoint meets the same fate whatever order setpoints arrive in.
        let key = (sp.tick << 20) ^ sp.seq;
        let mut drop = false;
        self.faults.each_on(FaultKind::SetpointDrop, i, t, |a| {
            drop |= a.keyed(i, key).uniform() < a.cmd.params[0];
        });
        if drop {
            self.note_answer(sp);
            self.dropped_setpoints += 1;
            self.dropped[i] = self.dropped[i].saturating_add(1);
            return;
        }
        let mut delay = 0.0f64;
        let mut delayed = false;
        self.faults.each_on(FaultKind::SetpointDelay, i, t, |a| {
            delayed = true;
            delay = delay.max(a.cmd.params[0] + a.cmd.params[1] * a.keyed(i, key).uniform());
        });
        if delayed {
            self.note_answer(sp);
            let due = self.tick + ((delay * 1e9) as u64).div_ceil(self.tick_ns);
            if self.pending[i].len() < PENDING_SLOTS {
                self.pending[i].push((due, *sp));
                self.delayed_setpoints += 1;
            } else {
                self.dropped_setpoints += 1;
                self.dropped[i] = self.dropped[i].saturating_add(1);
            }
            return;
        }
        self.accept(sp);
    }

    /// Takes the delayed setpoints that are due at the current tick.
    pub fn release_due(&mut self) {
        for i in 0..self.pending.len() {
            let mut j = 0;
            while j < self.pending[i].len() {
                if self.pending[i][j].0 <= self.tick {
                    let (_, sp) = self.pending[i].swap_remove(j);
                    self.accept(&sp);
                } else {
                    j += 1;
                }
            }
        }
    }

    fn note_answer(&mut self, sp: &Setpoint) {
        let i = sp.uav as usize;
        let reply = sp.reply_tick.max(sp.tick);
        if self.answered[i].is_none_or(|a| reply > a) {
            self.answered[i] = Some(reply);
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The vehicles.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The newest accepted setpoint's state tick of UAV `i`.
    pub fn setpoint_tick(&self, i: usize) -> Option<u64> {
        self.sp_tick[i]
    }

    /// Takes `sp` if it is valid and newer than the held one. Returns whether it was taken. A fresh
    /// setpoint takes the UAV out of failsafe.
    pub fn accept(&mut self, sp: &Setpoint) -> bool {
        let i = sp.uav as usize;
        if i >= self.n {
            self.rejected_setpoints += 1;
            return false;
        }
        if sp.tick > self.tick {
            // From the future: a setpoint cannot be based on a state not yet published.
            self.rejected_setpoints += 1;
            return false;
        }
        self.note_answer(sp);
        if sp.is_skip() {
            return false;
        }
        let valid = sp
            .cmd
            .iter()
            .all(|c| c.is_finite() && c.abs() <= self.max_command);
        if !valid {
            self.flags[i] |= flags::INVALID_SETPOINT;
            self.rejected_setpoints += 1;
            return false;
        }
        // Newer means a later state tick, or the same tick with a later sequence number (a
        // restarted agent starts its sequence again, so the tick decides first).
        let newer = match (self.sp_tick[i], self.sp_seq[i]) {
            (Some(t), Some(q)) => sp.tick > t || (sp.tick == t && sp.seq > q),
            _ => true,
        };
        if !newer {
            return false;
        }
        self.flags[i] &= !flags::INVALID_SETPOINT;
        if sp.state_publish_ns > 0 && sp.publish_ns >= sp.state_publish_ns {
            self.response.record(sp.publish_ns - sp.state_publish_ns);
        }
        self.sp_tick[i] = Some(sp.tick);
        self.sp_seq[i] = Some(sp.seq);
        self.sp_mpc_tick[i] = Some(sp.mpc_tick);
        if self.is_stale(i) {
            // Newer, but still too old to fly on: stay in failsafe.
            return true;
        }
        self.cmd[i] = sp.cmd;
        if self.failsafe[i].take().is_some() {
            self.flags[i] &= !(flags::STALE_SETPOINT | flags::FAILSAFE);
        }
        self.take_off(i);
        if self.flags[i] & flags::REMOVED != 0 {
            self.flags[i] &= !flags::REMOVED;
            self.rejoins += 1;
        }
        true
    }

    /// Takes every buffered sample of setpoint service `group` from `rx`, in one pass (per UAV,
    /// the newest valid setpoint wins).
    pub fn take(&mut self, rx: &SetpointRx, group: usize) -> Result<(), TransportError> {
        let service = rx.uavs(group);
        rx.drain(group, |sp| {
            if self.admit(service.clone(), sp) {
                self.intake(sp);
            }
        })
    }

    /// Whether `sp`, read from the setpoint service of UAVs `service`, may go any further: it
    /// names one of them, answers a tick already published, and is not one too many for that
    /// tick. A rejection is counted (in `rejected_setpoints` too) and the first one of the
    /// process logged.
    fn admit(&mut self, service: Range<usize>, sp: &Setpoint) -> bool {
        let uav = sp.uav as usize;
        let answers = answered_tick(sp);
        // An answer to an older tick counts against the newest tick's allowance.
        let taken = match self.per_tick.get(uav) {
            Some(slot) if answers <= slot.0 => slot.1,
            _ => 0,
        };
        let verdict = accept_setpoint(service.clone(), self.tick, sp, taken);
        match verdict.map(|()| self.per_tick.get_mut(uav)) {
            Ok(Some(slot)) => {
                *slot = (answers.max(slot.0), taken + 1);
                true
            }
            // Within the service's UAVs, and so within the run's: never without a slot.
            Ok(None) => false,
            Err(r) => {
                self.rejected_setpoints += 1;
                if self.hostile.count(r) {
                    let service = service.start;
                    tracing::warn!(
                        service,
                        uav,
                        tick = self.tick,
                        reason = r.name(),
                        "rejected a setpoint from the transport (further ones are only counted)"
                    );
                }
                false
            }
        }
    }

    /// Ticks since UAV `i`'s newest setpoint (since the plant started, before the first).
    fn age(&self, i: usize) -> u64 {
        let newest = self.sp_tick[i]
            .unwrap_or(self.origin_tick)
            .max(self.origin_tick)
            .min(self.tick);
        self.tick - newest
    }

    /// Whether UAV `i`'s newest setpoint is at least the setpoint timeout old at the current tick.
    fn is_stale(&self, i: usize) -> bool {
        self.age(i) >= self.timeout_ticks
    }

    /// Integrates every vehicle over [k, k+1] with its held command (the hover command in
    /// failsafe), then puts every UAV whose newest setpoint has reached the timeout at k+1 in
    /// failsafe: it hovers at its position at k+1.
    pub fn step(&mut self, k: u64) {
        let gusts = self.faults.has_kind(FaultKind::WindGust);
        let t = k * self.tick_ns;
        for i in 0..self.n {
            if self.ground[i] == Ground::Landed {
                // On the ground: at rest, no gust or wash moves it.
                continue;
            }
            // The wash of the tick's start, held over it like the command.
            let mut a = self.separation.wash(i);
            if gusts {
                let m = self.mass;
                self.faults.each_on(FaultKind::WindGust, i, t, |g| {
                    let p = g.profile(t);
                    a[0] += g.cmd.params[0] * p / m;
                    a[1] += g.cmd.params[1] * p / m;
                });
            }
            if let Some(hover) = self.failsafe[i] {
                // A vehicle that hovers holds one command; one that cannot (the unicycle's
                // loiter) is given its failsafe command afresh at every step.
                self.cmd[i] = self.model.failsafe_command(i, hover, self.h);
            }
            self.model.step(i, self.cmd[i], a, self.h);
        }
        self.target.advance(k, self.h);
        self.tick = k + 1;
        for i in 0..self.n {
            if self.age(i) >= self.removal_ticks && self.flags[i] & flags::REMOVED == 0 {
                // Declared dead: the survivors re-space without it.
                self.flags[i] |= flags::REMOVED;
                self.removals += 1;
            }
            if self.is_stale(i) && self.failsafe[i].is_none() {
                self.failsafe_entries += 1;
                let hover = self.model.position(i);
                self.failsafe[i] = Some(hover);
                self.flags[i] |= flags::STALE_SETPOINT | flags::FAILSAFE;
                self.cmd[i] = self.model.failsafe_command(i, hover, self.h);
            }
            self.land(i);
        }
        if self.landings > 0 {
            self.take_off_where_clear();
        }
        self.separate();
    }

    /// `plant.failsafe = "land"`, at the current tick: a vehicle in failsafe whose newest
    /// setpoint is `plant.landing.after` old starts to land (LANDING), holding its failsafe
    /// command, and after `plant.landing.descent` is on the ground (LANDED): at rest, applying
    /// no command.
    fn land(&mut self, i: usize) {
        let Some((after, descent)) = self.landing else {
            return;
        };
        if self.ground[i] == Ground::Airborne && self.failsafe[i].is_some() && self.age(i) >= after
        {
            self.ground[i] = Ground::Descending {
                down_at: self.tick + descent,
            };
            self.flags[i] |= flags::LANDING;
        }
        if let Ground::Descending { down_at } = self.ground[i] {
            if self.tick >= down_at {
                self.ground[i] = Ground::Landed;
                self.flags[i] = (self.flags[i] & !flags::LANDING) | flags::LANDED;
                self.landings += 1;
                self.cmd[i] = [0.0; 2];
                self.model.land(i);
            }
        }
    }

    /// A fresh setpoint for UAV `i`: a vehicle still landing flies it at once from where it is.
    /// One on the ground takes off at a later tick, once the airspace above it is clear
    /// ([`Vehicles::take_off_where_clear`]).
    fn take_off(&mut self, i: usize) {
        if let Ground::Descending { .. } = self.ground[i] {
            self.ground[i] = Ground::Airborne;
            self.flags[i] &= !flags::LANDING;
        }
    }

    /// At the current tick: every landed vehicle that has a fresh setpoint (no longer in
    /// failsafe) takes off if no vehicle in the air is within `controller.d_min` of it
    /// (d² < d_min², from the true positions), and flies its setpoints from the next tick; the
    /// climb is not modelled. A unicycle at rest starts at its least speed. Costs O(N) per
    /// vehicle waiting to take off, nothing otherwise.
    fn take_off_where_clear(&mut self) {
        let d2 = self.d_min * self.d_min;
        for i in 0..self.n {
            if self.ground[i] != Ground::Landed || self.failsafe[i].is_some() {
                continue;
            }
            let [x, y] = self.model.position(i);
            let crowded = (0..self.n).any(|j| {
                let p = self.model.position(j);
                let (dx, dy) = (p[0] - x, p[1] - y);
                j != i && self.ground[j] != Ground::Landed && dx * dx + dy * dy < d2
            });
            if crowded {
                continue;
            }
            self.ground[i] = Ground::Airborne;
            self.flags[i] &= !flags::LANDED;
            self.model.take_off(i);
        }
    }

    /// The target's state, for a sample's header.
    pub fn target_state(&self) -> TargetState {
        self.target.state()
    }

    /// UAV `i`'s entry of the state sample: what its sensors measure, after any injected sensor
    /// fault (noise, bias, a stuck value, garbage). The vehicle's true state is not touched.
    pub fn entry(&mut self, i: usize) -> UavState {
        let mut u = self.measured(i);
        if !self.faults.is_empty() {
            self.sensor_faults(i, &mut u);
        }
        u
    }

    /// A copy of the whole sample: the header's swarm fields and every entry (tests, and a
    /// reader of what a plant would publish).
    pub fn write(&mut self, out: &mut SwarmState) {
        out.n = self.n as u32;
        out.target = self.target_state();
        for i in 0..self.n {
            out.uavs[i] = self.entry(i);
        }
    }

    /// UAV `i` as measured without faults.
    fn measured(&self, i: usize) -> UavState {
        let m = self.model.measure(i, self.cmd[i]);
        UavState {
            x: m.x,
            y: m.y,
            vx: m.vx,
            vy: m.vy,
            theta: m.theta,
            speed: m.speed,
            applied: m.applied,
            stamp_tick: self.tick,
            setpoint_tick: self.sp_tick[i].unwrap_or(NO_SETPOINT),
            setpoint_mpc_tick: self.sp_mpc_tick[i].unwrap_or(NO_SETPOINT),
            flags: self.flags[i],
            dropped_setpoints: self.dropped[i],
        }
    }

    fn sensor_faults(&mut self, i: usize, u: &mut UavState) {
        let t = self.t_ns();
        self.faults.each_on(FaultKind::SensorNoise, i, t, |a| {
            let (sp, sv) = (a.cmd.params[0], a.cmd.params[1]);
            let rng: &mut Rng = &mut a.rng;
            u.x += sp * rng.normal();
            u.y += sp * rng.normal();
            u.vx += sv * rng.normal();
            u.vy += sv * rng.normal();
        });
        self.faults.each_on(FaultKind::SensorBias, i, t, |a| {
            u.x += a.cmd.params[0];
            u.y += a.cmd.params[1];
        });
        if self.faults.any_on(FaultKind::SensorStuck, i, t) {
            // The measured values and their stamp freeze; the plant's own flags stay live.
            let frozen = *self.stuck[i].get_or_insert(*u);
            let (flags, sp, mpc, dropped) = (
                u.flags,
                u.setpoint_tick,
                u.setpoint_mpc_tick,
                u.dropped_setpoints,
            );
            *u = frozen;
            u.flags = flags;
            u.setpoint_tick = sp;
            u.setpoint_mpc_tick = mpc;
            u.dropped_setpoints = dropped;
        } else {
            self.stuck[i] = None;
        }
        self.faults
            .each_on(FaultKind::Garbage, i, t, |a| match a.cmd.params[0] as u32 {
                0 => {
                    u.x = f64::NAN;
                    u.vy = f64::NAN;
                }
                1 => {
                    u.y = f64::INFINITY;
                    u.vx = f64::NEG_INFINITY;
                }
                _ => u.x = 10.0 * MAX_POSITION,
            });
    }
}

/// The header of the sample of tick `k` at sim time `t_ns`, with the plant's wake-up and ideal
/// times (`n` is the publish's).
fn header<M: VehicleModel>(
    v: &Vehicles<M>,
    k: u64,
    t_ns: u64,
    times: (u64, u64),
    run_flags: u32,
) -> StateHeader {
    let (wake_ns, ideal_ns) = times;
    StateHeader {
        tick: k,
        t_ns,
        wake_ns,
        ideal_ns,
        run_flags,
        target: v.target_state(),
        ..StateHeader::default()
    }
}

/// Runs the plant of `scenario` in `domain`, with the built-in vehicles, until the end of the
/// scenario or a shutdown.
pub fn run(
    scenario: &Scenario,
    domain: &Domain,
    opts: &PlantOptions,
) -> Result<PlantReport, PlantError> {
    run_with(scenario, domain, opts, Builtin::new(scenario))
}

/// [`run`] with the vehicles of `model` (`swarm.n` of them): the same rules, ports and
/// deadlines whatever the vehicles are.
pub fn run_with<M: VehicleModel>(
    scenario: &Scenario,
    domain: &Domain,
    opts: &PlantOptions,
    model: M,
) -> Result<PlantReport, PlantError> {
    let lockstep = scenario.timing.mode == Mode::Lockstep;
    if opts.resume && lockstep {
        return Err(PlantError::CannotResume {
            reason: "a lockstep run has no clock to resume on: start the run again".into(),
        });
    }
    let node = domain.join("plant")?;
    let state_tx = domain.state_tx(&node)?;
    let setpoints = domain.setpoint_rx(&node, RECORDER_BUFFER, lockstep)?;
    let control_rx = domain.control_rx(&node)?;
    let fault_rx = domain.fault_rx(&node)?;
    let mut vehicles = Vehicles::with_model(scenario, model);
    declare_faults(domain, vehicles.model.takes_acceleration());
    if !lockstep {
        encircle_runtime::rt::apply_or_warn("plant", &scenario.timing.realtime);
    }

    if !opts.resume {
        wait_for_subscribers(&state_tx, scenario, opts)?;
    }
    // Connections are made here, before the first deadline: the plant's to every agent's
    // setpoints, and every subscriber's to the state (each wakes once, without a sample).
    setpoints.connect()?;
    state_tx.announce()?;

    let tick_ns = scenario.tick_ns();
    let mode_flag = if lockstep { run_flags::LOCKSTEP } else { 0 };
    let publish = |v: &mut Vehicles<M>, k: u64, wake_ns: u64, ideal_ns: u64, flags: u32| {
        let head = header(v, k, k * tick_ns, (wake_ns, ideal_ns), mode_flag | flags);
        state_tx.publish(head, v.len(), |i| v.entry(i))
    };

    let mut report = PlantReport::new();
    let ports = Ports {
        domain,
        node: &node,
        setpoints: &setpoints,
        control_rx: &control_rx,
        fault_rx: &fault_rx,
    };

    if lockstep {
        run_lockstep(scenario, &mut vehicles, &ports, &publish, &mut report)?;
    } else {
        let (start, epoch) = resume_point(domain, opts)?;
        run_realtime(
            scenario,
            &mut vehicles,
            &ports,
            &publish,
            &mut report,
            start,
            &epoch,
        )?;
    }
    report.add(&vehicles);
    Ok(report)
}

/// The plant-side fault kinds this plant applies (docs/PROTOCOL.md §3.8), into the run
/// directory's `plant_faults`, before tick 0: the monitor measures recoveries of those only.
/// Every one, but `wind_gust` for vehicles that take no external acceleration.
fn declare_faults(domain: &Domain, gusts: bool) {
    use FaultKind as K;
    let kinds = [
        K::SetpointDrop,
        K::SetpointDelay,
        K::SensorNoise,
        K::SensorBias,
        K::SensorStuck,
        K::Garbage,
        K::WindGust,
        K::PlantCrash,
    ];
    let text: String = (kinds.iter())
        .filter(|k| gusts || **k != K::WindGust)
        .map(|k| format!("{}\n", k.name()))
        .collect();
    let path = domain.run_dir().plant_faults();
    if let Err(e) = std::fs::write(&path, text) {
        tracing::warn!(file = %path.display(), "cannot declare the faults this plant applies, so the monitor measures no recovery of them: {e}");
    }
}

impl PlantReport {
    fn new() -> Self {
        Self {
            end: PlantEnd::Completed,
            ticks: 0,
            failsafe_entries: 0,
            rejected_setpoints: 0,
            dropped_setpoints: 0,
            delayed_setpoints: 0,
            removals: 0,
            rejoins: 0,
            landings: 0,
            first_tick: 0,
            lockstep_timeouts: 0,
            overruns: 0,
            response: LatencySummary::default(),
        }
    }

    /// Takes the vehicles' counts at the end of the run.
    fn add<M: VehicleModel>(&mut self, vehicles: &Vehicles<M>) {
        self.response = vehicles.response.summary();
        self.failsafe_entries = vehicles.failsafe_entries;
        self.rejected_setpoints = vehicles.rejected_setpoints;
        self.dropped_setpoints = vehicles.dropped_setpoints;
        self.delayed_setpoints = vehicles.delayed_setpoints;
        self.removals = vehicles.removals;
        self.rejoins = vehicles.rejoins;
        self.landings = vehicles.landings;
    }
}

/// Where a realtime plant starts its clock: at the epoch an earlier plant of the run left if it
/// resumes (else now), and the file that holds the epoch.
fn resume_point(
    domain: &Domain,
    opts: &PlantOptions,
) -> Result<(Option<u64>, std::path::PathBuf), PlantError> {
    let epoch = domain.run_dir().plant_epoch();
    let start = if opts.resume {
        Some(read_epoch(&epoch)?)
    } else {
        None
    };
    Ok((start, epoch))
}

/// The epoch an earlier plant of the run left (CLOCK_MONOTONIC of tick 0, ns), for `--resume`.
fn read_epoch(path: &std::path::Path) -> Result<u64, PlantError> {
    let cannot = |e: &dyn fmt::Display| PlantError::CannotResume {
        reason: format!("{}: {e}", path.display()),
    };
    let text = std::fs::read_to_string(path).map_err(|e| cannot(&e))?;
    text.trim().parse::<u64>().map_err(|e| cannot(&e))
}

/// The tactic's phase (docs/ARCHITECTURE.md §3.7): the plant decides it and publishes it as
/// [`run_flags::WAITING`] on every sample that is not [`Phase::Encircling`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Before the start: the agents hover where the vehicles are.
    Waiting,
    /// The encirclement runs.
    Encircling,
    /// A STOP holds the swarm in hover; only a START resumes.
    Stopped,
}

impl Phase {
    /// The phase at sim time `t_ns` after the control event `command` (a [`control`] id, or
    /// `None` for a tick without one), from `self`. `timing.start` decides only the first wait
    /// (`Immediately` ends it at once, `At(t)` at sim time t, so that a lockstep run reproduces);
    /// START ends any wait, STOP begins one, whatever the start rule. Other ids change nothing.
    pub fn next(self, start: Start, t_ns: u64, command: Option<usize>) -> Phase {
        let timed = match (self, start.at_ns()) {
            (Phase::Waiting, Some(at)) if t_ns >= at => Phase::Encircling,
            (p, _) => p,
        };
        match command {
            Some(control::START) => Phase::Encircling,
            Some(control::STOP) => Phase::Stopped,
            _ => timed,
        }
    }

    /// The run flag of the phase.
    pub fn run_flags(self) -> u32 {
        match self {
            Phase::Encircling => 0,
            Phase::Waiting | Phase::Stopped => run_flags::WAITING,
        }
    }
}

/// `timing.commands`: the STOPs and STARTs the plant applies itself, at sim times, in order.
#[derive(Debug, Clone)]
pub struct Schedule {
    /// (sim time ns, `control` id), rising.
    commands: Vec<(u64, usize)>,
    /// The first not yet applied.
    next: usize,
}

impl Schedule {
    pub fn new(scenario: &Scenario) -> Self {
        let commands = (scenario.timing.commands.iter())
            .map(|c| (c.at_ns(), c.command.control_id()))
            .collect();
        Self { commands, next: 0 }
    }

    /// The phase the sample of sim time `t_ns` carries, from `phase` (the last sample's):
    /// `timing.start`'s rule, then every scheduled command due by `t_ns` not yet applied.
    pub fn phase_at(&mut self, phase: Phase, rule: Start, t_ns: u64) -> Phase {
        let mut p = phase.next(rule, t_ns, None);
        while let Some(&(at, id)) = self.commands.get(self.next) {
            if at > t_ns {
                break;
            }
            p = p.next(rule, t_ns, Some(id));
            self.next += 1;
        }
        p
    }
}

/// The plant's ports.
struct Ports<'a> {
    domain: &'a Domain,
    node: &'a encircle_runtime::service::RunNode,
    setpoints: &'a SetpointRx,
    control_rx: &'a ControlRx,
    fault_rx: &'a FaultRx,
}

/// Realtime: how long after the last expected subscriber connected the plant publishes tick 0.
/// A process that has just subscribed is still starting (its wait loop, its first mapping of the
/// plant's memory, page faults of code run once); without this settle, its first wake-ups can
/// miss the inner-loop deadlines of ticks 0 and 1.
pub const START_SETTLE_NS: u64 = 100_000_000;

fn wait_for_subscribers(
    state_tx: &StateTx,
    scenario: &Scenario,
    opts: &PlantOptions,
) -> Result<(), PlantError> {
    let limit = Duration::from_secs_f64(scenario.timing.startup_timeout);
    state_tx
        .wait_for_subscribers(opts.expect_subscribers, limit)
        .map_err(|connected| PlantError::StartupTimeout {
            connected,
            expected: opts.expect_subscribers,
            waited_s: scenario.timing.startup_timeout,
        })
}

/// Lockstep: whether every live agent has answered tick `k`.
fn all_answered<M: VehicleModel>(vehicles: &Vehicles<M>, live: &[bool], k: u64) -> bool {
    live.iter()
        .enumerate()
        .all(|(i, l)| !l || vehicles.answered(i).is_some_and(|t| t >= k))
}

/// Lockstep: how long the plant polls (yielding) for the agents' answers before it blocks.
const LOCKSTEP_POLL_NS: u64 = 300_000;

/// Publishes a sample: the vehicles, tick, wake and ideal times, and run flags (`END`,
/// `WAITING`; the mode's flag is added).
type Publish<'a, M> =
    dyn Fn(&mut Vehicles<M>, u64, u64, u64, u32) -> Result<(), TransportError> + 'a;

/// `END` if `end`.
fn end_flag(end: bool) -> u32 {
    if end {
        run_flags::END
    } else {
        0
    }
}

/// The run's epoch and the first tick this plant publishes: a restart's next tick of the run's
/// clock (one period from now at least), or tick 0 of a new epoch, which it saves for a restart.
fn realtime_start(
    clock: &MonotonicClock,
    tick_ns: u64,
    total: u64,
    resume_epoch: Option<u64>,
    epoch_file: &std::path::Path,
) -> (u64, u64) {
    match resume_epoch {
        // A restart: the next tick of the run's clock, one period from now at least.
        Some(epoch) => {
            let now = clock.now_ns();
            let k = now.saturating_sub(epoch) / tick_ns + 1;
            (epoch, k.min(total))
        }
        // Tick 0 a start-up settle from now (and at least a period, so that the first sleep is
        // a real one): every process has then finished its own start-up, and its first wake-up
        // on the announcement, before the first deadline.
        None => {
            let start = clock.now_ns() + tick_ns.max(START_SETTLE_NS);
            if let Err(e) = std::fs::write(epoch_file, format!("{start}\n")) {
                tracing::warn!(file = %epoch_file.display(), "cannot save the run's epoch, so a restarted plant cannot resume: {e}");
            }
            (start, 0)
        }
    }
}

fn run_realtime<M: VehicleModel>(
    scenario: &Scenario,
    vehicles: &mut Vehicles<M>,
    ports: &Ports<'_>,
    publish: &Publish<'_, M>,
    report: &mut PlantReport,
    resume_epoch: Option<u64>,
    epoch_file: &std::path::Path,
) -> Result<(), PlantError> {
    let clock = MonotonicClock::default();
    let total = scenario.total_ticks();
    let tick_ns = scenario.tick_ns();
    let (start, first) = realtime_start(&clock, tick_ns, total, resume_epoch, epoch_file);
    vehicles.start_at(first);
    report.first_tick = first;
    let rule = scenario.timing.start;
    // A resumed plant restarts the phase too: by sim time it is the same, a START is needed again.
    let mut schedule = Schedule::new(scenario);
    let mut phase = schedule.phase_at(Phase::Waiting, rule, first * tick_ns);
    clock.sleep_until(start + first * tick_ns);
    publish(
        vehicles,
        first,
        clock.now_ns(),
        start + first * tick_ns,
        end_flag(first >= total) | phase.run_flags(),
    )?;
    let mut shutdown = false;
    for k in first..total {
        let ideal = start + (k + 1) * tick_ns;
        clock.sleep_until(ideal);
        let wake = clock.now_ns();
        if wake > ideal + tick_ns {
            report.overruns += 1;
        }
        vehicles.release_due();
        for g in 0..ports.setpoints.groups() {
            vehicles.take(ports.setpoints, g)?;
        }
        vehicles.step(k);
        let end = k + 1 == total || shutdown;
        phase = schedule.phase_at(phase, rule, (k + 1) * tick_ns);
        publish(
            vehicles,
            k + 1,
            wake,
            ideal,
            end_flag(end) | phase.run_flags(),
        )?;
        report.ticks = k + 1;
        if end {
            break;
        }
        shutdown |= between_ticks(vehicles, ports, k, (k + 1) * tick_ns, (rule, &mut phase));
    }
    if shutdown {
        report.end = PlantEnd::Shutdown;
    }
    Ok(())
}

/// Realtime, outside the deadline after tick `k` was published (at sim time `t_ns`): a due
/// `plant_crash`, the injected faults, and the control events (the tactic's start and stop,
/// moving `phase` under `rule`). True if a shutdown was requested.
fn between_ticks<M: VehicleModel>(
    vehicles: &mut Vehicles<M>,
    ports: &Ports<'_>,
    k: u64,
    t_ns: u64,
    (rule, phase): (Start, &mut Phase),
) -> bool {
    if vehicles.crash_due(k, k + 1) {
        tracing::warn!(tick = k + 1, "fault: plant_crash (SIGKILL)");
        encircle_runtime::fault::kill_self();
    }
    let _ = ports.fault_rx.poll(|_, c| {
        vehicles.inject(c);
    });
    let mut shutdown = false;
    let _ = ports.control_rx.listener().try_wait(|act| {
        let id = act.id.as_value();
        shutdown |= id == control::SHUTDOWN;
        *phase = phase.next(rule, t_ns, Some(id));
    });
    shutdown || termination_requested()
}

fn run_lockstep<M: VehicleModel>(
    scenario: &Scenario,
    vehicles: &mut Vehicles<M>,
    ports: &Ports<'_>,
    publish: &Publish<'_, M>,
    report: &mut PlantReport,
) -> Result<(), PlantError> {
    let total = scenario.total_ticks();
    let rule = scenario.timing.start;
    let mut schedule = Schedule::new(scenario);
    let phase = schedule.phase_at(Phase::Waiting, rule, 0);
    publish(
        vehicles,
        0,
        monotonic_ns(),
        0,
        end_flag(total == 0) | phase.run_flags(),
    )?;
    if total == 0 {
        return Ok(());
    }
    let Some(listener) = ports.setpoints.listener() else {
        return Ok(());
    };
    let timeout = Duration::from_secs_f64(scenario.timing.lockstep_timeout);
    let sources = [
        Source {
            listener,
            deadline: None,
        },
        Source {
            listener: ports.control_rx.listener(),
            deadline: None,
        },
    ];
    let mut ls = Lockstep {
        live: vec![true; vehicles.len()],
        vehicles,
        ports,
        publish,
        report,
        // Lockstep time is virtual: the clock jumps to each tick, and samples carry no ideal
        // wall time (ideal_ns = 0), so that no one reads lateness into them.
        clock: LockstepClock::new(0),
        k: 0,
        total,
        tick_ns: scenario.tick_ns(),
        rule,
        phase,
        schedule,
        shutdown: false,
        error: None,
    };
    let end = react(&sources, timeout, |wake| ls.on_wake(wake))?;
    if let Some(e) = ls.error {
        return Err(e.into());
    }
    if ls.shutdown || end == ReactEnd::TerminationRequest {
        ls.report.end = PlantEnd::Shutdown;
        if end == ReactEnd::TerminationRequest {
            // Tell the subscribers that the run is over.
            let flags = run_flags::END | ls.phase.run_flags();
            publish(ls.vehicles, ls.k, monotonic_ns(), 0, flags)?;
        }
    }
    Ok(())
}

/// The lockstep loop between its wake-ups: tick `k` is published, and the plant waits for the
/// answers of the `live` agents to it.
struct Lockstep<'a, 'p, M: VehicleModel> {
    vehicles: &'a mut Vehicles<M>,
    ports: &'a Ports<'p>,
    publish: &'a Publish<'p, M>,
    report: &'a mut PlantReport,
    clock: LockstepClock,
    /// Agents the plant waits for; one that misses the lockstep timeout is left out until it
    /// answers again.
    live: Vec<bool>,
    k: u64,
    total: u64,
    tick_ns: u64,
    /// `timing.start`, and the phase of the last published tick (START and STOP take effect
    /// from the next).
    rule: Start,
    phase: Phase,
    schedule: Schedule,
    shutdown: bool,
    /// The transport error that stopped the loop.
    error: Option<TransportError>,
}

impl<M: VehicleModel> Lockstep<'_, '_, M> {
    fn on_wake(&mut self, wake: Wake) -> Flow {
        let mut timed_out = false;
        match wake {
            Wake::Event { source: 0, id } if id < self.ports.setpoints.groups() => {
                if let Err(e) = self.vehicles.take(self.ports.setpoints, id) {
                    return self.fail(e);
                }
                for i in self.ports.setpoints.uavs(id) {
                    if self.vehicles.answered(i).is_some() {
                        self.live[i] = true;
                    }
                }
            }
            Wake::Event { source: 1, id } if id == control::SHUTDOWN => self.shutdown = true,
            Wake::Event { source: 1, id } => {
                let t = self.k * self.tick_ns;
                self.phase = self.phase.next(self.rule, t, Some(id));
            }
            Wake::Timeout => {
                timed_out = true;
                self.drop_silent();
            }
            _ => {}
        }
        self.advance(timed_out)
    }

    fn fail(&mut self, e: TransportError) -> Flow {
        self.error = Some(e);
        Flow::Stop
    }

    /// After a timeout: removes dead nodes' ports (a SIGKILLed agent's subscriber would hold
    /// every lossless publish back), and stops waiting for the agents that did not answer.
    fn drop_silent(&mut self) {
        let (k, ports) = (self.k, self.ports);
        let cleaned = ports.domain.remove_dead_nodes(ports.node);
        if cleaned > 0 {
            tracing::warn!(cleaned, tick = k, "removed the resources of dead nodes");
        }
        for i in 0..self.live.len() {
            if self.live[i] && self.vehicles.answered(i).is_none_or(|t| t < k) {
                self.live[i] = false;
                self.report.lockstep_timeouts += 1;
                tracing::warn!(
                    uav = i,
                    tick = k,
                    "agent did not answer within timing.lockstep_timeout"
                );
            }
        }
    }

    /// Advances while every live agent has answered the current tick. With no live agent, the
    /// plant advances one tick per timeout, so that failsafe still plays out.
    fn advance(&mut self, timed_out: bool) -> Flow {
        loop {
            let any_live = self.live.iter().any(|l| *l);
            let answered = all_answered(self.vehicles, &self.live, self.k);
            if !(self.shutdown || (any_live && answered) || (!any_live && timed_out)) {
                return Flow::Continue;
            }
            match self.tick() {
                Ok(true) => return Flow::Stop,
                Ok(false) => {}
                Err(e) => return self.fail(e),
            }
            if !any_live {
                return Flow::Continue;
            }
            match self.poll_answers() {
                Ok(true) => {}
                Ok(false) => return Flow::Continue,
                Err(e) => return self.fail(e),
            }
        }
    }

    /// Steps to tick k + 1 and publishes it; true if it was the last.
    fn tick(&mut self) -> Result<bool, TransportError> {
        self.vehicles.step(self.k);
        self.k += 1;
        let k = self.k;
        self.clock.sleep_until(k * self.tick_ns);
        let vehicles = &mut *self.vehicles;
        let _ = self.ports.fault_rx.poll(|_, c| {
            vehicles.inject(c);
        });
        self.vehicles.release_due();
        let last = k == self.total || self.shutdown;
        self.phase = (self.schedule).phase_at(self.phase, self.rule, k * self.tick_ns);
        let flags = end_flag(last) | self.phase.run_flags();
        (self.publish)(self.vehicles, k, monotonic_ns(), 0, flags)?;
        self.report.ticks = k;
        Ok(last)
    }

    /// The answers usually come within tens of µs, faster than a blocked process wakes up on
    /// this class of machine (docs/ARCHITECTURE.md §9): polls for them, yielding the CPU, for
    /// [`LOCKSTEP_POLL_NS`] before the loop blocks on its WaitSet again. True if all came.
    fn poll_answers(&mut self) -> Result<bool, TransportError> {
        let (k, polled) = (self.k, monotonic_ns());
        while !all_answered(self.vehicles, &self.live, k) {
            if monotonic_ns() - polled > LOCKSTEP_POLL_NS {
                return Ok(false);
            }
            std::thread::yield_now();
            let rx = self.ports.setpoints;
            for g in 0..rx.groups() {
                let owed =
                    |i: usize| self.live[i] && self.vehicles.answered(i).is_none_or(|t| t < k);
                if rx.uavs(g).any(owed) {
                    self.vehicles.take(rx, g)?;
                }
            }
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Qball;
    use encircle_runtime::msg::SetpointKind;

    fn setpoint(uav: u32, tick: u64, seq: u64, cmd: [f64; 2]) -> Setpoint {
        Setpoint {
            uav,
            tick,
            seq,
            cmd,
            ..Default::default()
        }
    }

    #[test]
    fn the_phase_follows_the_start_rule_and_the_commands() {
        use control::{SHUTDOWN, START, STOP};
        let s = 1_000_000_000u64;
        let w = Phase::Waiting;
        // Immediately: encircling from tick 0; commands still stop and restart it.
        assert_eq!(w.next(Start::Immediately, 0, None), Phase::Encircling);
        // At(20): waiting up to 20 s, by sim time alone.
        let at = Start::At(20.0);
        assert_eq!(w.next(at, 20 * s - 10_000_000, None), Phase::Waiting);
        assert_eq!(w.next(at, 20 * s, None), Phase::Encircling);
        // On command: only START ends the wait; SHUTDOWN or an unknown id changes nothing.
        let cmd = Start::OnCommand;
        assert_eq!(w.next(cmd, 1000 * s, None), Phase::Waiting);
        assert_eq!(w.next(cmd, 0, Some(SHUTDOWN)), Phase::Waiting);
        assert_eq!(w.next(cmd, 0, Some(99)), Phase::Waiting);
        assert_eq!(w.next(cmd, 3 * s, Some(START)), Phase::Encircling);
        // STOP holds; time never resumes a stop (not even past an At start); START does.
        let e = Phase::Encircling;
        assert_eq!(e.next(at, 30 * s, Some(STOP)), Phase::Stopped);
        assert_eq!(Phase::Stopped.next(at, 40 * s, None), Phase::Stopped);
        assert_eq!(
            Phase::Stopped.next(at, 40 * s, Some(START)),
            Phase::Encircling
        );
        assert_eq!(e.next(at, 40 * s, Some(START)), Phase::Encircling);
        // A STOP before an At start: the wait becomes a stop, which the time does not end.
        assert_eq!(w.next(at, 5 * s, Some(STOP)), Phase::Stopped);
        assert_eq!(Phase::Stopped.next(at, 25 * s, None), Phase::Stopped);
        // Flags: WAITING for every phase but encircling.
        assert_eq!(w.run_flags(), run_flags::WAITING);
        assert_eq!(Phase::Stopped.run_flags(), run_flags::WAITING);
        assert_eq!(e.run_flags(), 0);
    }

    #[test]
    fn scheduled_commands_stop_and_start_the_tactic_at_their_sim_times() {
        let s = scenario_with(
            "[timing]\nstart = \"at 0.5\"\ncommands = [{ at = 1.0, command = \"stop\" }, \
             { at = 1.5, command = \"start\" }]\n",
        );
        let mut schedule = Schedule::new(&s);
        let ms = 1_000_000u64;
        let mut phase = Phase::Waiting;
        let mut seen = Vec::new();
        for k in 0..200u64 {
            phase = schedule.phase_at(phase, s.timing.start, k * 10 * ms);
            seen.push(phase);
        }
        assert_eq!(seen[49], Phase::Waiting);
        assert_eq!(seen[50], Phase::Encircling, "the start at 0.5 s");
        assert_eq!(seen[99], Phase::Encircling);
        assert_eq!(
            seen[100],
            Phase::Stopped,
            "the sample of 1.0 s carries the STOP"
        );
        assert_eq!(seen[149], Phase::Stopped);
        assert_eq!(seen[150], Phase::Encircling, "and of 1.5 s the START");
        assert_eq!(seen[199], Phase::Encircling);
    }

    #[test]
    fn stale_setpoints_put_the_uav_in_failsafe_and_a_fresh_one_takes_it_out() {
        let s = Scenario::default();
        let mut v = Vehicles::new(&s);
        let timeout = s.setpoint_timeout_ticks();
        assert!(v.accept(&setpoint(0, 0, 0, [1.0, 0.0])));
        // The state of tick j is flagged when the newest setpoint (tick 0) is j ≥ timeout old.
        for k in 0..timeout - 1 {
            v.step(k);
            assert_eq!(v.flags[0] & flags::FAILSAFE, 0, "tick {}", k + 1);
        }
        v.step(timeout - 1);
        assert_ne!(v.flags[0] & flags::FAILSAFE, 0, "tick {timeout}");
        assert_eq!(v.failsafe_entries, 3, "UAVs 1 and 2 never got a setpoint");
        // Hovering: the held command is the hover command of the latched position.
        let hover = v.failsafe[0].unwrap();
        let Some(q) = v.model.qball() else {
            panic!("the paper case flies the Qball-X4")
        };
        assert_eq!(v.cmd[0], q.hover_command(hover[0], hover[1]));
        // A setpoint that is newer but itself too old does not end the failsafe.
        assert!(v.accept(&setpoint(0, 0, 1, [0.5, 0.5])));
        assert_ne!(v.flags[0] & flags::FAILSAFE, 0);
        // A fresh one does.
        assert!(v.accept(&setpoint(0, timeout, 2, [0.5, 0.5])));
        assert_eq!(v.flags[0] & flags::FAILSAFE, 0);
        assert_eq!(v.cmd[0], [0.5, 0.5]);
        v.step(timeout);
        assert_eq!(v.flags[0] & flags::FAILSAFE, 0);
    }

    fn scenario_with(faults: &str) -> Scenario {
        encircle_runtime::scenario::ScenarioSource::from_str("t", faults)
            .unwrap()
            .load()
            .unwrap()
    }

    #[test]
    fn a_silent_uav_is_removed_after_the_removal_timeout_and_rejoins_on_a_fresh_setpoint() {
        let s = Scenario::default();
        let mut v = Vehicles::new(&s);
        let removal = s.removal_timeout_ticks();
        for k in 0..removal + 5 {
            for i in 1..3u32 {
                assert!(v.accept(&setpoint(i, k, k, v.cmd[i as usize])));
            }
            v.step(k);
            let removed = v.flags[0] & flags::REMOVED != 0;
            assert_eq!(removed, k + 1 >= removal, "tick {}", k + 1);
            assert_eq!(v.flags[1] & flags::REMOVED, 0);
        }
        assert_eq!(v.removals, 1);
        let k = v.tick;
        assert!(v.accept(&setpoint(0, k, 0, [0.1, 0.1])));
        assert_eq!(v.flags[0] & (flags::REMOVED | flags::FAILSAFE), 0);
        assert_eq!(v.rejoins, 1);
    }

    /// Flies UAVs 1 and 2 on held setpoints while UAV 0 is silent, from tick `from` to `to`.
    fn fly_silent_0(v: &mut Vehicles, from: u64, to: u64) {
        for k in from..to {
            for i in 1..3u32 {
                assert!(v.accept(&setpoint(i, k, k, v.cmd[i as usize])));
            }
            v.step(k);
        }
    }

    #[test]
    fn a_silent_uav_lands_leaves_the_airspace_and_takes_off_once_the_air_above_is_clear() {
        let s = Scenario::default();
        let (after, descent) = s.landing_ticks().expect("lands by default");
        let mut v = Vehicles::new(&s);
        let flag = |v: &Vehicles, f: u32| v.flags[0] & f != 0;
        fly_silent_0(&mut v, 0, after - 1);
        assert!(flag(&v, flags::FAILSAFE) && !flag(&v, flags::LANDING));
        fly_silent_0(&mut v, after - 1, after);
        assert!(
            flag(&v, flags::LANDING | flags::REMOVED),
            "landing from the removal timeout"
        );
        let hover = v.failsafe[0].unwrap();
        fly_silent_0(&mut v, after, after + descent - 1);
        assert!(flag(&v, flags::LANDING) && !flag(&v, flags::LANDED));
        fly_silent_0(&mut v, after + descent - 1, after + descent);
        assert!(flag(&v, flags::LANDED) && !flag(&v, flags::LANDING));
        assert_eq!(v.landings, 1);
        // On the ground: at rest where it held, applying nothing, flags FAILSAFE and REMOVED.
        let at = v.model.s[0];
        assert!(
            (at[0] - hover[0]).hypot(at[1] - hover[1]) < 1e-3,
            "{at:?} {hover:?}"
        );
        assert_eq!((at[2], at[3], v.cmd[0]), (0.0, 0.0, [0.0; 2]));
        fly_silent_0(&mut v, after + descent, after + descent + 50);
        assert_eq!(v.model.s[0], at, "no dynamics on the ground");
        // Out of the airspace: another vehicle right above it is no near miss.
        v.model.s[1] = [at[0] + 0.1, at[1], 0.0, 0.0];
        let k = v.tick;
        fly_silent_0(&mut v, k, k + 1);
        assert_eq!(v.flags[1] & flags::NEAR_MISS, 0);
        // A fresh setpoint rejoins it, but it takes off only once UAV 1 has moved away.
        let k = v.tick;
        assert!(v.accept(&setpoint(
            0,
            k,
            0,
            Qball::new(s.plant.qball).hover_command(at[0], at[1])
        )));
        assert!(!flag(&v, flags::REMOVED | flags::FAILSAFE) && flag(&v, flags::LANDED));
        v.model.s[1] = [at[0] + 0.1, at[1], 0.0, 0.0];
        v.step(k);
        assert!(flag(&v, flags::LANDED), "UAV 1 is 0.1 m away: it waits");
        v.model.s[1] = [at[0] + 0.81, at[1], 0.0, 0.0];
        v.step(k + 1);
        assert!(!flag(&v, flags::LANDED), "0.81 m > d_min: it takes off");
        assert_eq!(v.landings, 1);
    }

    #[test]
    fn under_hover_a_silent_uav_holds_its_hover_point_to_the_end() {
        let s = scenario_with("[plant]\nfailsafe = \"hover\"\n");
        let mut v = Vehicles::new(&s);
        fly_silent_0(&mut v, 0, 2000);
        let hover = v.failsafe[0].unwrap();
        assert_eq!(v.flags[0] & (flags::LANDING | flags::LANDED), 0);
        assert!((v.model.s[0][0] - hover[0]).hypot(v.model.s[0][1] - hover[1]) < 1e-6);
        assert_eq!(v.landings, 0);
    }

    #[test]
    fn hostile_setpoints_are_rejected_at_the_intake_and_never_flown() {
        use encircle_runtime::accept::{Rejection, FLOOD_PER_TICK};
        let s = Scenario::default();
        let mut v = Vehicles::new(&s);
        v.step(0);
        let held = v.cmd[0];
        // Another UAV's service, and a skip claiming every future tick.
        assert!(!v.admit(2..3, &setpoint(0, 1, 0, [9.0, 9.0])));
        let mut skip = setpoint(0, 0, 1, [0.0; 2]);
        skip.kind = SetpointKind::Skip as u32;
        skip.reply_tick = u64::MAX;
        assert!(!v.admit(0..1, &skip));
        assert_eq!(v.answered(0), None, "a future skip answers nothing");
        // A flood: the first FLOOD_PER_TICK of one tick pass, the rest are rejected.
        let passed = (0..3 * FLOOD_PER_TICK as u64)
            .filter(|q| v.admit(1..2, &setpoint(1, 1 - q % 2, *q, [0.1, 0.1])))
            .count();
        assert_eq!(passed, FLOOD_PER_TICK as usize);
        assert_eq!(v.cmd[0], held);
        assert_eq!(v.hostile.of(Rejection::ForeignUav), 1);
        assert_eq!(v.hostile.of(Rejection::FromFuture), 1);
        assert_eq!(v.hostile.of(Rejection::Flood), 2 * FLOOD_PER_TICK as u64);
        assert_eq!(v.rejected_setpoints, v.hostile.total());
        // An answer to the next tick starts a new count.
        v.step(1);
        assert!(v.admit(1..2, &setpoint(1, 2, 0, [0.1, 0.1])));
        // Older answers count against the newest tick's allowance.
        assert!((1..FLOOD_PER_TICK).all(|q| v.admit(1..2, &setpoint(1, 1, q.into(), [0.1; 2]))));
        assert!(!v.admit(1..2, &setpoint(1, 2, 99, [0.1, 0.1])));
    }

    #[test]
    fn setpoints_from_the_future_are_rejected_and_a_skip_only_answers() {
        let s = Scenario::default();
        let mut v = Vehicles::new(&s);
        assert!(
            !v.accept(&setpoint(0, 5, 0, [1.0, 1.0])),
            "tick 5 is not published yet"
        );
        assert_eq!(v.rejected_setpoints, 1);
        let skip = Setpoint {
            uav: 1,
            kind: SetpointKind::Skip as u32,
            reply_tick: 0,
            ..Default::default()
        };
        let before = v.cmd[1];
        assert!(!v.accept(&skip));
        assert_eq!(v.answered(1), Some(0));
        assert_eq!(v.setpoint_tick(1), None);
        assert_eq!(v.cmd[1], before);
    }

    #[test]
    fn injected_drops_are_counted_and_delays_apply_late() {
        let s = scenario_with(
            "[[fault]]\nat = 0.0\nduration = 1.0\nuav = 0\nkind = \"setpoint_drop\"\nprobability = 1.0\n\
             [[fault]]\nat = 0.0\nduration = 1.0\nuav = 1\nkind = \"setpoint_delay\"\ndelay = 0.03\n",
        );
        let mut v = Vehicles::new(&s);
        v.intake(&setpoint(0, 0, 0, [1.0, 1.0]));
        assert_eq!(v.setpoint_tick(0), None, "dropped");
        assert_eq!(v.answered(0), Some(0), "but answered");
        assert_eq!(v.dropped_setpoints, 1);
        v.intake(&setpoint(1, 0, 0, [2.0, 2.0]));
        assert_eq!(v.setpoint_tick(1), None, "held back");
        let mut out = Box::new(SwarmState::default());
        for k in 0..3 {
            v.step(k);
            v.release_due();
            assert_eq!(v.setpoint_tick(1).is_some(), k + 1 >= 3, "tick {}", k + 1);
        }
        v.write(&mut out);
        assert_eq!(out.uavs[0].dropped_setpoints, 1);
        assert_eq!(v.delayed_setpoints, 1);
    }

    #[test]
    fn sensor_faults_change_what_is_published_not_the_vehicle() {
        let s = scenario_with(
            "[[fault]]\nat = 0.0\nduration = 1.0\nuav = 0\nkind = \"garbage\"\nvalue = \"nan\"\n\
             [[fault]]\nat = 0.0\nduration = 1.0\nuav = 1\nkind = \"sensor_stuck\"\n\
             [[fault]]\nat = 0.0\nduration = 1.0\nuav = 2\nkind = \"sensor_bias\"\nbias = [0.5, 0.0]\n",
        );
        let mut v = Vehicles::new(&s);
        let mut out = Box::new(SwarmState::default());
        v.write(&mut out);
        let first = out.uavs[1];
        assert!(out.uavs[0].x.is_nan() && !out.uavs[0].is_valid());
        assert!(v.model.s[0][0].is_finite(), "the vehicle itself is fine");
        assert!((out.uavs[2].x - (v.model.s[2][0] + 0.5)).abs() < 1e-12);
        for k in 0..5 {
            v.step(k);
        }
        v.write(&mut out);
        assert_eq!(
            out.uavs[1].stamp_tick, first.stamp_tick,
            "stuck: the stamp is frozen"
        );
        assert_eq!(out.uavs[1].x, first.x);
        assert!(!out.uavs[1].is_live(out_tick(&v)));
        assert_eq!(out.uavs[2].stamp_tick, 5);
    }

    fn out_tick(v: &Vehicles) -> u64 {
        v.tick
    }

    #[test]
    fn a_gust_pushes_the_vehicle_it_hits() {
        let calm = Scenario::default();
        let gusty = scenario_with(
            "[[fault]]\nat = 0.0\nduration = 1.0\nuav = 0\nkind = \"wind_gust\"\nforce = [2.8, 0.0]\n",
        );
        let (mut a, mut b) = (Vehicles::new(&calm), Vehicles::new(&gusty));
        for k in 0..100 {
            a.step(k);
            b.step(k);
        }
        let dx = b.model.s[0][0] - a.model.s[0][0];
        assert!(dx > 0.05, "pushed along +x by {dx}");
        assert_eq!(a.model.s[1], b.model.s[1], "the others are not hit");
    }

    #[test]
    fn vehicles_closer_than_d_min_are_flagged_near_miss_while_they_are() {
        let near = |v: &Vehicles| -> Vec<bool> {
            v.flags.iter().map(|f| f & flags::NEAR_MISS != 0).collect()
        };
        let mut v = Vehicles::new(&Scenario::default());
        assert_eq!(
            near(&v),
            [false; 3],
            "the paper's start is 2.6 m apart and more"
        );
        v.model.s[1] = [v.model.s[0][0], v.model.s[0][1] + 0.5, 0.0, 0.0];
        v.step(0);
        assert_eq!(near(&v), [true, true, false]);
        let mut out = Box::new(SwarmState::default());
        v.write(&mut out);
        assert!(out.uavs[1].has(flags::NEAR_MISS) && !out.uavs[2].has(flags::NEAR_MISS));
        v.model.s[1] = [v.model.s[0][0], v.model.s[0][1] + 0.81, 0.0, 0.0];
        v.step(1);
        assert_eq!(near(&v), [false; 3], "0.81 m: apart again");
        // Removed or in failsafe, a vehicle is still there: the check is of all of them.
        let mut v = Vehicles::new(&scenario_with("[controller]\nd_min = 1.2\n"));
        v.flags[2] |= flags::REMOVED | flags::FAILSAFE;
        v.model.s[0] = [v.model.s[2][0] + 1.0, v.model.s[2][1], 0.0, 0.0];
        v.step(0);
        assert_eq!(near(&v), [true, false, true], "1.0 m < d_min = 1.2 m");
        let mut off = Vehicles::new(&scenario_with("[controller]\nd_min = 0.0\n"));
        off.model.s[1] = off.model.s[0];
        off.step(0);
        assert_eq!(near(&off), [false; 3], "d_min = 0 turns the check off");
    }

    #[test]
    fn the_wash_pushes_neighbours_apart_reproducibly_and_is_off_by_default() {
        // Two vehicles 0.9 m apart, each holding its start; `plant` adds keys to [plant].
        let text = |plant: &str, seed: Option<u64>, turbulence: f64| {
            let mut t =
                format!("[swarm]\nn = 2\n[plant]\ninitial = [[1.5, 0.0], [1.5, 0.9]]\n{plant}");
            if let Some(seed) = seed {
                t += &format!(
                    "[plant.wash]\nstrength = 0.3\nlength = 0.6\nturbulence = {turbulence:?}\nseed = {seed}\n"
                );
            }
            if plant.contains("unicycle") {
                t += "[controller]\nkind = \"nmpc\"\n";
            }
            t
        };
        let fly = |text: String| {
            let mut v = Vehicles::new(&scenario_with(&text));
            for k in 0..1000 {
                v.step(k);
            }
            v.model.s.clone()
        };
        let gap = |s: &[[f64; 4]]| (s[0][0] - s[1][0]).hypot(s[0][1] - s[1][1]);
        let calm = fly(text("", None, 0.0));
        assert!((gap(&calm) - 0.9).abs() < 1e-9, "hovering: {calm:?}");
        let steady = fly(text("", Some(11), 0.0));
        // 0.3 e^(−0.9/0.6) ≈ 0.067 m/s² against k_y = 1.4 /s²: about 5 cm each way in y.
        assert!(gap(&steady) > 0.97, "pushed apart: {}", gap(&steady));
        let washed = fly(text("", Some(11), 1.0));
        assert_eq!(
            fly(text("", Some(11), 1.0)),
            washed,
            "same seed, same flight"
        );
        assert_ne!(
            fly(text("", Some(12), 1.0)),
            washed,
            "another seed, other turbulence"
        );
        // The unicycle drifts sideways under it, as under a gust.
        let uni = "vehicle = \"unicycle\"\n";
        let (calm, washed) = (fly(text(uni, None, 0.0)), fly(text(uni, Some(11), 1.0)));
        assert!(
            gap(&washed) > gap(&calm) + 0.01,
            "{} vs {}",
            gap(&washed),
            gap(&calm)
        );
    }

    #[test]
    fn invalid_and_old_setpoints_are_rejected() {
        let s = Scenario::default();
        let mut v = Vehicles::new(&s);
        assert!(!v.accept(&setpoint(0, 0, 0, [f64::NAN, 0.0])));
        assert_ne!(v.flags[0] & flags::INVALID_SETPOINT, 0);
        assert!(!v.accept(&setpoint(0, 0, 0, [1e9, 0.0])));
        assert!(
            !v.accept(&setpoint(7, 0, 0, [0.0, 0.0])),
            "UAV out of range"
        );
        assert_eq!(v.rejected_setpoints, 3);
        for k in 0..5 {
            v.step(k);
        }
        assert!(v.accept(&setpoint(0, 5, 3, [1.0, 1.0])));
        assert!(!v.accept(&setpoint(0, 4, 9, [2.0, 2.0])), "older tick");
        assert!(
            v.accept(&setpoint(0, 5, 4, [3.0, 3.0])),
            "same tick, later sequence"
        );
        assert_eq!(v.cmd[0], [3.0, 3.0]);
    }
}
