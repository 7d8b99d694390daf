//! The monitor's book: everything it learns from the run's samples, with no IPC and no clock.
//! The loop in `live` feeds it what it reads, with the wall time of each read, and writes what
//! the book decides (fault events, the summary) to the record.

use encircle_record::expect::{ExpectResult, Expectations};
use encircle_record::metrics::{gaps_settle, FormationMetrics, SeparationMetrics};
use encircle_record::{EventClass, EventSource, FaultEvent, Reaction, Summary, UavRef};
use encircle_runtime::msg::{
    flags, FaultCommand, FaultKind, Lifecycle, Setpoint, SwarmState, NO_SETPOINT,
};
use std::ops::Range;

use crate::deadlines::DeadlineBook;
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_runtime::timing::{Contract, LatencyHistogram, Loop, TimingSummary};

use crate::faults::Faults;
use crate::misses::{self, MissLedger};
use crate::reactions::{Hostile, Reactions};

/// Ticks of state times kept for matching setpoints to their state.
const PUBLISH_RING: usize = 1024;

/// What the book made of one setpoint, for its record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answer {
    /// Sim time of the state tick the setpoint answers, ns.
    pub tick_ns: u64,
    /// State publish → setpoint publish (a round trip for a far agent), ns; `None` for a skip or
    /// a setpoint without a state stamp.
    pub response_ns: Option<u64>,
}

/// The run's deadline book, control metrics, reactions and faults. All per-UAV memory is
/// allocated in [`Book::new`].
pub struct Book {
    run_id: String,
    scenario: String,
    mode: Mode,
    n: usize,
    tick_ns: u64,
    tick_s: f64,
    /// The control period, s.
    control_s: f64,
    /// No state sample for this long (wall ns) means the plant is lost.
    lost_after_ns: u64,
    contract: Contract,
    metrics: FormationMetrics,
    separation: SeparationMetrics,
    deadlines: DeadlineBook,
    solve_all: LatencyHistogram,
    inner_all: LatencyHistogram,
    mpc_all: LatencyHistogram,
    /// (tick, t_ns) of recent state samples, indexed by tick mod PUBLISH_RING.
    published: Vec<(u64, u64)>,
    /// Per UAV: 1 + the newest tick of a (non-skip) setpoint taken, 0 before the first.
    taken: Vec<u64>,
    /// Per UAV, from the final state: 1 + the tick of the newest setpoint the plant took.
    owed: Vec<u64>,
    /// Per UAV: the sequence number of the newest setpoint received.
    last_seq: Vec<Option<u64>>,
    /// Setpoints the agents sent that never reached the recorder: gaps in their sequence
    /// numbers (a restarted agent counts from 0 again, which is not a gap).
    lost_setpoints: u64,
    /// The first gap: its UAV and the tick of the setpoint received after it.
    first_lost: Option<(usize, u64)>,
    fallbacks: u64,
    failsafe_ticks: u64,
    /// Per UAV: the samples in which the plant did not set its `ACTIVE` (nor removed it): its
    /// agent holds or skips on them, a bench plant's error the summary names.
    inactive: Vec<u64>,
    /// Wall time of the first and of the newest state sample, ns.
    first_wall: Option<u64>,
    last_wall: u64,
    ticks: u64,
    /// Sim time of the newest state sample, ns: "now" for a live injection.
    sim_ns: u64,
    complete: bool,
    plant_silences: u64,
    reactions: Reactions,
    /// What no reader may take (docs/ARCHITECTURE.md §5.1), checked before anything else.
    hostile: Hostile,
    faults: Faults,
    /// Each miss and why it happened (docs/ARCHITECTURE.md §3.8).
    misses: MissLedger,
    /// No state sample for longer than `lost_after_ns`: `plant_lost` was reported.
    plant_lost: bool,
    /// Whether the last sample was flagged `WAITING` (the tactic not running).
    was_waiting: Option<bool>,
    /// The scenario's `[[expect]]` rules, fed what the record gets.
    expect: Expectations,
    /// The run's hosts, for the summary's.
    deploy: encircle_runtime::deploy::Deploy,
}

impl Book {
    /// The book of run `run_id` of `scenario`, which `finish` holds to `contract`.
    /// Reads which plant-side fault kinds the plant applies from its declaration at `path`
    /// (the run directory's `plant_faults`), at the first such fault.
    pub fn plant_declaration(&mut self, path: std::path::PathBuf) {
        self.faults.declared_in(path);
    }

    pub fn new(scenario: &Scenario, run_id: &str, contract: Contract) -> Self {
        let n = scenario.swarm.n;
        let tick_ns = scenario.tick_ns();
        let mut deadlines = DeadlineBook::new(
            n,
            scenario.release_grid(),
            scenario.mpc_deadline_ticks(),
            tick_ns,
        );
        deadlines.set_far(&scenario.deploy.far_uavs(scenario.swarm.n));
        // The plant is lost after a setpoint timeout without a sample; in lockstep it may wait
        // that long for a silent agent on purpose, so allow for that too.
        let lockstep = scenario.timing.mode == Mode::Lockstep;
        let wait = if lockstep {
            scenario.timing.lockstep_timeout
        } else {
            0.0
        };
        Self {
            run_id: run_id.into(),
            scenario: scenario.name.clone(),
            mode: scenario.timing.mode,
            n,
            tick_ns,
            tick_s: scenario.tick_s(),
            control_s: scenario.tick_s() * scenario.ticks_per_control() as f64,
            lost_after_ns: ((scenario.timing.setpoint_timeout + wait) * 1e9) as u64,
            contract,
            metrics: FormationMetrics::new(n, scenario.swarm.r_d, scenario.swarm.phi_d),
            separation: SeparationMetrics::new(n, scenario.d_min()),
            deadlines,
            solve_all: LatencyHistogram::new(10_000_000_000),
            inner_all: LatencyHistogram::new(10_000_000_000),
            mpc_all: LatencyHistogram::new(10_000_000_000),
            published: vec![(u64::MAX, 0); PUBLISH_RING],
            taken: vec![0; n],
            owed: vec![0; n],
            last_seq: vec![None; n],
            lost_setpoints: 0,
            first_lost: None,
            fallbacks: 0,
            failsafe_ticks: 0,
            inactive: vec![0; n],
            first_wall: None,
            last_wall: 0,
            ticks: 0,
            sim_ns: 0,
            complete: false,
            plant_silences: 0,
            reactions: Reactions::new(n),
            hostile: Hostile::new(n, tick_ns),
            faults: Faults::new(&scenario.fault).with_hosts(
                match scenario.deploy.is_split() {
                    true => (0..n).map(|u| scenario.deploy.host_of(u)).collect(),
                    false => Vec::new(),
                },
                n,
            ),
            deploy: scenario.deploy.clone(),
            misses: MissLedger::new(n, scenario.tick_s(), scenario.ticks_per_control()),
            plant_lost: false,
            was_waiting: None,
            expect: Expectations::new(&scenario.expect),
        }
    }

    /// A state sample, read at wall time `now_ns`: its releases, metrics, reactions, and the
    /// timeline's faults whose onset it reaches. Returns false for a sample rejected as hostile
    /// input, which is only counted (and must not be recorded).
    pub fn on_state(&mut self, s: &SwarmState, now_ns: u64) -> bool {
        let faults = &mut self.faults;
        if !self.hostile.state(s, |e| {
            let t = (e.t * 1e9) as u64;
            faults.emit(e, t)
        }) {
            return false;
        }
        self.published[(s.tick as usize) % PUBLISH_RING] = (s.tick, s.t_ns);
        if std::mem::take(&mut self.plant_lost) {
            let mut e = reaction(s.t_ns, Reaction::PlantBack, s.tick);
            e.gap_s = Some(now_ns.saturating_sub(self.last_wall) as f64 / 1e9);
            self.faults.emit(e, s.t_ns);
        }
        self.first_wall.get_or_insert(now_ns);
        self.last_wall = now_ns;
        self.ticks = s.tick;
        self.sim_ns = s.t_ns;
        self.faults.due(s.t_ns);
        self.tactic(s);
        self.failsafe_ticks += s.active().iter().filter(|u| u.has(flags::FAILSAFE)).count() as u64;
        for (i, u) in s.active().iter().enumerate().take(self.inactive.len()) {
            if !u.has(flags::ACTIVE) && !u.has(flags::REMOVED) {
                self.inactive[i] += 1;
            }
        }
        let late = (s.ideal_ns > 0).then(|| s.wake_ns.saturating_sub(s.ideal_ns));
        self.misses.on_tick(s.tick, late, s.publish_ns);
        let (expect, tick_s, tick_ns) = (&mut self.expect, self.tick_s, self.tick_ns);
        let (ledger, faults) = (&mut self.misses, &self.faults);
        self.deadlines.on_state(s, |r| {
            if r.met {
                return;
            }
            if r.loop_ == Loop::Mpc {
                expect.on_mpc_miss(r.uav, r.tick as f64 * tick_s);
            }
            ledger.on_miss(r, faults.timing_fault(r.uav, r.tick * tick_ns));
        });
        let formation = self.metrics.observe(s);
        self.expect.on_state(s, &formation);
        self.separation.observe(s);
        self.faults.recovery.observe(&formation);
        let faults = &mut self.faults;
        self.reactions.on_state(s, |e| faults.emit(e, s.t_ns));
        if s.is_end() {
            self.complete = true;
            // What the plant took last, per UAV: the record must hold it too.
            for (owed, u) in self.owed.iter_mut().zip(s.active()) {
                *owed = if u.setpoint_tick == NO_SETPOINT {
                    0
                } else {
                    u.setpoint_tick + 1
                };
            }
        }
        true
    }

    /// Marks each start and stop of the tactic (a change of the plant's `WAITING` flag) with a
    /// `tactic_started` or `tactic_stopped` reaction. A run that does not begin waiting has no
    /// start to mark.
    fn tactic(&mut self, s: &SwarmState) {
        let waiting = s.is_waiting();
        let was = self.was_waiting.replace(waiting);
        if was.is_none_or(|w| w == waiting) || s.is_end() {
            return;
        }
        let kind = if waiting {
            Reaction::TacticStopped
        } else {
            Reaction::TacticStarted
        };
        let mut e = reaction(s.t_ns, kind, s.tick);
        e.uav = UavRef::All;
        e.source = EventSource::Plant;
        self.faults.emit(e, s.t_ns);
    }

    /// A setpoint of the setpoint service of UAVs `service`, received at wall time `recv_ns` (on the plant
    /// host's clock): its response time, solve time and reactions; `None` for a setpoint
    /// rejected as hostile input, which is only counted (and must not be recorded).
    pub fn on_setpoint(
        &mut self,
        service: Range<usize>,
        sp: &Setpoint,
        recv_ns: u64,
    ) -> Option<Answer> {
        let faults = &mut self.faults;
        if !self.hostile.setpoint(service, sp, |e| {
            let t = (e.t * 1e9) as u64;
            faults.emit(e, t)
        }) {
            return None;
        }
        // Accepted: one of the service's UAVs, and so of the run's.
        let uav = sp.uav as usize;
        self.count_gap(uav, sp.seq, sp.tick);
        if !sp.is_skip() {
            if let Some(seen) = self.taken.get_mut(uav) {
                *seen = (*seen).max(sp.tick + 1);
            }
        }
        // A skip answers `reply_tick`; it holds no computation of its own.
        let tick = if sp.is_skip() { sp.reply_tick } else { sp.tick };
        let slot = self.published[(tick as usize) % PUBLISH_RING];
        let tick_ns = if slot.0 == tick {
            slot.1
        } else {
            tick * self.tick_ns
        };
        let far = self.deadlines.agents.get(uav).is_some_and(|a| a.far);
        self.misses
            .on_answer(uav, misses::Answer::of(sp, recv_ns, far));
        let response_ns = self.deadlines.on_setpoint(sp, recv_ns);
        if sp.is_mpc() {
            self.solve_all.record(sp.solve_ns);
            if sp.is_fallback() {
                self.fallbacks += 1;
            }
        }
        if let Some(r) = response_ns {
            if sp.is_mpc() {
                self.mpc_all.record(r)
            } else {
                self.inner_all.record(r)
            }
        }
        let faults = &mut self.faults;
        self.reactions
            .on_setpoint(sp, tick_ns, |e| faults.emit(e, tick_ns));
        Some(Answer {
            tick_ns,
            response_ns,
        })
    }

    /// An injection of `kind` from the `fault` service, at the sim time of the newest state
    /// sample.
    pub fn on_fault(&mut self, kind: FaultKind, cmd: &FaultCommand) {
        self.faults.received(kind, cmd, self.sim_ns);
    }

    /// An event of the `lifecycle` service (a process exit or restart, a link or side event), at
    /// the sim time of the newest state sample.
    pub fn on_lifecycle(&mut self, event: Lifecycle) {
        self.faults.lifecycle(event, self.sim_ns);
    }

    /// The state did not arrive within its deadline (5 plant periods).
    pub fn on_silence(&mut self) {
        if self.started() && !self.complete {
            self.plant_silences += 1;
        }
    }

    /// The loop woke at wall time `now_ns`: a plant silent for longer than the plant-lost
    /// limit is reported once, as `plant_lost`.
    pub fn on_wake(&mut self, now_ns: u64) {
        if self.started()
            && !self.complete
            && !self.plant_lost
            && now_ns.saturating_sub(self.last_wall) > self.lost_after_ns
        {
            self.plant_lost = true;
            let e = reaction(self.sim_ns, Reaction::PlantLost, self.ticks);
            self.faults.emit(e, self.sim_ns);
        }
    }

    /// The fault events decided since the last call, with their log time (sim ns), in order.
    pub fn events(&mut self) -> std::vec::Drain<'_, (FaultEvent, u64)> {
        for (e, _) in &self.faults.out {
            self.expect.on_event(e);
        }
        self.faults.out.drain(..)
    }

    /// The misses explained since the last call, for the record.
    pub fn take_misses(&mut self) -> std::vec::Drain<'_, encircle_record::MissMsg> {
        self.misses.take()
    }

    /// The run is over: misses still waiting for an answer were never answered
    /// ([`Book::take_misses`] then has them).
    pub fn close_misses(&mut self) {
        self.misses.finish();
    }

    /// The deadline book: per agent and loop, releases, responses and misses so far.
    pub fn deadlines(&self) -> &DeadlineBook {
        &self.deadlines
    }

    /// The change in misses since the last call, per agent: MPC, inner.
    pub fn take_new_misses(&mut self) -> Vec<[u64; 2]> {
        self.deadlines
            .agents
            .iter_mut()
            .map(|a| [a.mpc.take_new_misses(), a.inner.take_new_misses()])
            .collect()
    }

    pub fn timing(&self) -> TimingSummary {
        self.deadlines.summary()
    }

    /// Misses so far, over all agents and loops.
    pub fn misses(&self) -> u64 {
        let a = &self.deadlines.agents;
        a.iter().map(|a| a.mpc.misses + a.inner.misses).sum()
    }

    /// The worst current errors over the live UAVs: |r − R_D|, |φ̇ − φ_D|, |gap − 2π/n_live|.
    pub fn worst_now(&self) -> [f64; 3] {
        self.metrics.worst_now()
    }

    /// The tick of the newest state sample.
    pub fn tick(&self) -> u64 {
        self.ticks
    }

    /// Sim time of the newest state sample, ns.
    pub fn sim_ns(&self) -> u64 {
        self.sim_ns
    }

    /// A state sample has arrived.
    pub fn started(&self) -> bool {
        self.first_wall.is_some()
    }

    /// The plant's last sample has arrived.
    pub fn complete(&self) -> bool {
        self.complete
    }

    /// Whether, at wall time `now_ns`, the run has started and not ended, and no state sample
    /// came for more than `ns`.
    pub fn silent_for(&self, now_ns: u64, ns: u64) -> bool {
        self.started() && !self.complete && now_ns.saturating_sub(self.last_wall) > ns
    }

    /// Counts the setpoints of UAV `uav` sent between its previous one and sequence number `seq`.
    fn count_gap(&mut self, uav: usize, seq: u64, tick: u64) {
        if let Some(last) = self.last_seq.get_mut(uav) {
            if let Some(l) = *last {
                let lost = seq.saturating_sub(l + 1);
                self.lost_setpoints += lost;
                if lost > 0 && self.first_lost.is_none() {
                    self.first_lost = Some((uav, tick));
                }
            }
            *last = Some(seq);
        }
    }

    /// Setpoints that never reached the recorder: the gaps, and the last one the plant took of
    /// each UAV if it has not arrived by the end.
    pub fn lost_setpoints(&self) -> u64 {
        let owed = if self.complete {
            self.owed_setpoints() as u64
        } else {
            0
        };
        self.lost_setpoints + owed
    }

    /// UAVs whose last setpoint taken by the plant has not been received yet.
    pub fn owed_setpoints(&self) -> usize {
        (0..self.n)
            .filter(|&i| self.taken[i] < self.owed[i])
            .count()
    }

    /// Each `[[expect]]` rule's result at the newest sample, the broken ones' violations added
    /// to `violations`; events decided since the loop's last drain count too.
    fn expectations(&mut self, violations: &mut Vec<String>) -> Vec<ExpectResult> {
        for (e, _) in &self.faults.out {
            self.expect.on_event(e);
        }
        let results = self.expect.finish(self.metrics.last_t);
        violations.extend(results.iter().flat_map(|r| r.violations.iter().cloned()));
        results
    }

    /// The violation that setpoints were lost, if some were, with where the first gap is.
    fn lost_line(&self) -> Option<String> {
        let lost = self.lost_setpoints();
        let first = match self.first_lost {
            Some((uav, tick)) => {
                format!("; the first, of UAV {uav}, before its setpoint of tick {tick}")
            }
            None => String::new(),
        };
        (lost > 0).then(|| {
            format!("monitor: {lost} setpoints the agents sent were never received: the record lacks them{first}")
        })
    }

    /// The run's summary.
    pub fn finish(mut self) -> Summary {
        let results = self.metrics.results();
        let gaps_settle_s = gaps_settle(&results);
        let timing = self.deadlines.summary();
        let mut violations = timing.violations(&self.contract, self.tick_s);
        let lost_setpoints = self.lost_setpoints();
        violations.extend(self.lost_line());
        let ran_s = (self.metrics.started()).map_or(0.0, |t0| self.metrics.last_t - t0);
        let mut warnings = silent_agents(&timing, ran_s, self.control_s);
        warnings.extend(inactive_uavs(&self.inactive, self.ticks + 1));
        violations.extend(warnings.iter().cloned());
        let expectations = self.expectations(&mut violations);
        let faults = self.faults.reports();
        let hosts = crate::hosts::reports(
            &self.deploy,
            &timing,
            |uavs| self.deadlines.merged_round_trip(uavs),
            &self.faults.failsafe,
            &faults,
        );
        // Setpoints are taken after the states they answer; list the reactions in sim time.
        let mut reactions = std::mem::take(&mut self.faults.reactions);
        reactions.sort_by(|a, b| a.t.total_cmp(&b.t));
        Summary {
            run_id: self.run_id,
            scenario: self.scenario,
            mode: self.mode.as_str().into(),
            n: self.n,
            complete: self.complete,
            ticks: self.ticks,
            sim_time_s: self.metrics.last_t,
            wall_time_s: self
                .first_wall
                .map(|f| (self.last_wall - f) as f64 / 1e9)
                .unwrap_or(0.0),
            n_live: self.metrics.last().n_live,
            formation_settle_s: self.metrics.formation_settle(),
            tolerances: self.metrics.tolerances(),
            tactic_started_s: self.metrics.started(),
            uavs: results,
            gaps_settle_s,
            faults,
            reactions,
            reaction_counts: std::mem::take(&mut self.faults.counts),
            separation: self.separation.results(),
            solve_time: self.solve_all.summary(),
            response_time_inner: self.inner_all.summary(),
            response_time_mpc: self.mpc_all.summary(),
            solver_fallbacks: self.fallbacks,
            lost_state_samples: timing.plant.unseen_ticks,
            lost_setpoints,
            failsafe_ticks: self.failsafe_ticks,
            plant_silences: self.plant_silences,
            timing,
            violations,
            warnings,
            expectations,
            miss_causes: {
                self.misses.finish();
                self.misses.counts()
            },
            hosts,
        }
    }
}

/// The agents that made no MPC release although the tactic ran for `ran_s` (at least two
/// control periods of `control_s`): each answered only with holds or skips, which a plant that
/// omits `ACTIVE` or stamps the wrong tick causes, or never answered at all. One line for a
/// swarm where no agent made one.
fn silent_agents(timing: &TimingSummary, ran_s: f64, control_s: f64) -> Vec<String> {
    if ran_s < 2.0 * control_s {
        return Vec::new();
    }
    let silent: Vec<usize> = (timing.agents.iter())
        .filter(|a| a.mpc.releases == 0)
        .map(|a| a.uav)
        .collect();
    let hint = "is its UAV live in the plant's samples (ACTIVE set, stamp_tick = tick, not \
                REMOVED)? the agent's log names the reason";
    if !silent.is_empty() && silent.len() == timing.agents.len() {
        return vec![format!(
            "no agent made an MPC release in {ran_s:.1} s of tactic: {hint}"
        )];
    }
    (silent.iter())
        .map(|i| format!("agent {i}: no MPC release in {ran_s:.1} s of tactic: {hint}"))
        .collect()
}

/// The UAVs the plant published without `ACTIVE` (and not `REMOVED`) in some of its `samples`
/// samples (`inactive`, per UAV): their agents hold or skip there, so their vehicles fly no
/// new command, whatever the agents' releases say.
fn inactive_uavs(inactive: &[u64], samples: u64) -> Vec<String> {
    (inactive.iter().enumerate())
        .filter(|(_, &k)| k > 0)
        .map(|(i, k)| {
            format!(
                "UAV {i}: not ACTIVE in {k} of the plant's {samples} samples: its agent holds \
                 its command (or skips) on those; a plant sets ACTIVE on every vehicle it flies"
            )
        })
        .collect()
}

/// A reaction of the monitor about the plant, at sim time `t_ns` and tick `tick`.
fn reaction(t_ns: u64, kind: Reaction, tick: u64) -> FaultEvent {
    let mut e = FaultEvent::new(
        t_ns as f64 / 1e9,
        EventClass::Reaction,
        kind,
        UavRef::Plant,
        EventSource::Monitor,
    );
    e.tick = Some(tick);
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::{run_flags, setpoint_flags, SetpointKind, NO_SETPOINT};
    use encircle_runtime::scenario::ScenarioSource;

    const MS: u64 = 1_000_000;
    /// CLOCK_MONOTONIC of tick 0.
    const BASE: u64 = 5_000 * MS;

    fn scenario() -> Scenario {
        let text = "[swarm]\nn = 2\n\n[timing]\nmode = \"realtime\"\n\n[plant]\ninitial = [[1.5, 0.0], [-1.5, 0.0]]\n";
        ScenarioSource::from_str("book.toml", text)
            .unwrap()
            .load()
            .unwrap()
    }

    /// The realtime sample of tick `j` (10 ms a tick, published on time), each UAV holding the
    /// setpoint of the previous tick and the newest MPC release before it.
    fn sample(j: u64) -> Box<SwarmState> {
        let mut s = Box::new(SwarmState::default());
        s.tick = j;
        s.t_ns = j * 10 * MS;
        s.n = 2;
        (s.ideal_ns, s.wake_ns, s.publish_ns) = (BASE + s.t_ns, BASE + s.t_ns, BASE + s.t_ns);
        for (i, u) in s.uavs.iter_mut().take(2).enumerate() {
            let a = i as f64 * std::f64::consts::PI + 0.0015 * j as f64;
            (u.x, u.y) = (1.5 * a.cos(), 1.5 * a.sin());
            u.flags = flags::ACTIVE;
            u.stamp_tick = j;
            (u.setpoint_tick, u.setpoint_mpc_tick) = match j {
                0 => (NO_SETPOINT, NO_SETPOINT),
                _ => (j - 1, (j - 1) / 10 * 10),
            };
        }
        s.uavs.truncate(2);
        s
    }

    fn inner(uav: u32, j: u64) -> Setpoint {
        let published = BASE + j * 10 * MS;
        Setpoint {
            uav,
            kind: SetpointKind::Inner as u32,
            tick: j,
            reply_tick: j,
            state_publish_ns: published,
            release_ns: published + MS / 20,
            publish_ns: published + MS / 5,
            ..Default::default()
        }
    }

    #[test]
    fn each_start_and_stop_of_the_tactic_is_marked_and_settle_counts_from_the_start() {
        let mut book = Book::new(&scenario(), "t", Contract::default());
        for j in 0..=60u64 {
            let mut s = sample(j);
            if j < 20 || (40..50).contains(&j) {
                s.run_flags |= run_flags::WAITING;
            }
            if j == 60 {
                s.run_flags |= run_flags::END;
            }
            book.on_state(&s, s.publish_ns);
        }
        let marks: Vec<(String, u64, UavRef)> = book
            .events()
            .filter(|(e, _)| e.kind.as_str().starts_with("tactic_"))
            .map(|(e, _)| (e.kind.to_string(), e.tick.unwrap(), e.uav))
            .collect();
        let want = [
            ("tactic_started", 20),
            ("tactic_stopped", 40),
            ("tactic_started", 50),
        ];
        let want: Vec<_> = want
            .iter()
            .map(|(k, t)| (k.to_string(), *t, UavRef::All))
            .collect();
        assert_eq!(marks, want);
        let summary = book.finish();
        assert_eq!(summary.tactic_started_s, Some(0.2));
        assert_eq!(summary.reaction_counts["tactic_started"], 2);
    }

    /// 0.5 s of a two-UAV run: UAV 1 answers tick 24 late and never has its MPC release 20
    /// held; the plant publishes tick 40 1 ms after tick 39 (catching up), before UAV 0's answer
    /// to 39 reaches it.
    fn run(book: &mut Book) -> Vec<Answer> {
        let mut answers = Vec::new();
        for j in 0..=50u64 {
            let mut s = sample(j);
            if j == 25 {
                s.uavs[1].setpoint_tick = 23;
            }
            if (21..=30).contains(&j) {
                s.uavs[1].setpoint_mpc_tick = 10;
            }
            if j == 40 {
                s.publish_ns = BASE + 391 * MS;
                s.uavs[0].setpoint_tick = 38;
            }
            if j == 50 {
                s.run_flags |= run_flags::END;
            }
            book.on_state(&s, s.publish_ns + MS / 10);
            answers.push(
                book.on_setpoint(0..1, &inner(0, j), s.publish_ns + 3 * MS / 10)
                    .unwrap(),
            );
            if j == 10 {
                let mut sp = inner(0, j);
                sp.kind = SetpointKind::Mpc as u32;
                (sp.status, sp.flags, sp.solve_ns) = (5, setpoint_flags::FALLBACK, MS);
                book.on_setpoint(0..1, &sp, s.publish_ns + MS).unwrap();
            }
            if j == 24 {
                let mut sp = inner(1, j);
                sp.kind = SetpointKind::Skip as u32;
                answers.push(book.on_setpoint(1..2, &sp, s.publish_ns + MS).unwrap());
            }
        }
        answers
    }

    #[test]
    fn releases_responses_and_misses_come_from_the_plants_samples() {
        let mut book = Book::new(&scenario(), "book", Contract::default());
        let answers = run(&mut book);
        // A setpoint's answer: its tick's sim time, and state publish → setpoint publish.
        assert_eq!(
            answers[3],
            Answer {
                tick_ns: 30 * MS,
                response_ns: Some(MS / 5)
            }
        );
        let skip = answers[25];
        assert_eq!((skip.tick_ns, skip.response_ns), (240 * MS, None));
        let t = book.timing();
        let (a0, a1) = (&t.agents[0], &t.agents[1]);
        // 50 inner releases (ticks 0..49, each decided by the next sample), and MPC releases at
        // 0, 10, 20, 30, 40 (the end sample opens none).
        for a in [a0, a1] {
            assert_eq!((a.inner.releases, a.mpc.releases), (50, 5));
        }
        // UAV 1: its late answer to 24, and its MPC release 20 never held within D.
        assert_eq!(
            (a1.inner.misses, a1.inner.first_misses.clone()),
            (1, vec![24])
        );
        assert_eq!((a1.mpc.misses, a1.mpc.first_misses.clone()), (1, vec![20]));
        assert_eq!(a1.inner.plant_late + a1.mpc.plant_late, 0);
        assert_eq!(a1.skips, 1);
        // UAV 0: one miss, in the window the plant cut short.
        assert_eq!((a0.inner.misses, a0.inner.plant_late), (1, 1));
        assert_eq!((a0.mpc.misses, a0.inner.responses), (0, 49));
        assert_eq!(book.misses(), 3);
        assert_eq!(book.take_new_misses(), vec![[0, 1], [1, 1]]);
        assert_eq!(book.take_new_misses(), vec![[0, 0], [0, 0]]);
        // The fallback MPC setpoint is a reaction of the agent.
        let events: Vec<_> = book.events().map(|(e, ns)| (e.kind, ns)).collect();
        assert_eq!(events, vec![(Reaction::Fallback.into(), 100 * MS)]);
        // UAV 1's last setpoint taken (tick 49) has not been received.
        assert!(book.complete());
        assert_eq!(book.owed_setpoints(), 1);
    }

    #[test]
    fn the_summary_holds_the_book_and_the_contract() {
        let mut book = Book::new(&scenario(), "book", Contract::default());
        run(&mut book);
        let s = book.finish();
        assert_eq!(
            (s.run_id.as_str(), s.mode.as_str(), s.n),
            ("book", "realtime", 2)
        );
        assert!(s.complete);
        assert_eq!((s.ticks, s.sim_time_s), (50, 0.5));
        assert!((s.wall_time_s - 0.5).abs() < 1e-9, "{}", s.wall_time_s);
        assert_eq!((s.timing.inner_misses, s.timing.mpc_misses), (2, 1));
        assert_eq!(s.solver_fallbacks, 1);
        assert_eq!(s.reaction_counts.get("fallback"), Some(&1));
        assert_eq!((s.lost_state_samples, s.plant_silences), (0, 0));
        let p50 = s.response_time_inner.p50_ns as f64;
        assert!((p50 / (MS / 5) as f64 - 1.0).abs() < 0.01, "{p50}");
        assert_eq!(s.solve_time.max_ns / 1000, MS / 1000);
        // UAV 1's misses break the default contract; UAV 0's plant-late one is the plant's.
        // UAV 1's last setpoint taken never came: the record lacks it, which breaks it too.
        let v = &s.violations;
        assert_eq!(v.len(), 3, "{v:?}");
        assert!(
            v[..2].iter().all(|v| v.starts_with("agent 1: 1 of")),
            "{v:?}"
        );
        assert!(v[0].contains("MPC releases missed"), "{v:?}");
        assert_eq!(s.lost_setpoints, 1);
        assert!(v[2].starts_with("monitor: 1 setpoints the agents sent were never received"));
        assert_eq!(s.uavs.len(), 2);
    }

    #[test]
    fn setpoints_missing_from_an_agents_sequence_are_counted_lost() {
        let mut book = Book::new(&scenario(), "book", Contract::default());
        let s = sample(0);
        book.on_state(&s, s.publish_ns);
        // UAV 0 sends 0, 1, 4 (2 and 3 lost), then restarts and counts from 0 again.
        for seq in [0, 1, 4, 0, 1] {
            let sp = Setpoint { seq, ..inner(0, 0) };
            book.on_setpoint(0..1, &sp, s.publish_ns + MS);
        }
        assert_eq!(book.lost_setpoints(), 2);
        let v = book.finish().violations;
        assert!(
            v.iter().any(|v| v.starts_with("monitor: 2 setpoints")
                && v.ends_with("the first, of UAV 0, before its setpoint of tick 0")),
            "{v:?}"
        );
    }

    #[test]
    fn a_silent_plant_is_lost_once_and_back_with_its_gap() {
        let sc = scenario();
        let mut book = Book::new(&sc, "book", Contract::default());
        book.on_silence();
        book.on_wake(u64::MAX / 2);
        assert_eq!(book.events().count(), 0, "nothing before the first sample");
        let s = sample(0);
        book.on_state(&s, BASE);
        let lost_after = (sc.timing.setpoint_timeout * 1e9) as u64;
        book.on_wake(BASE + lost_after);
        assert_eq!(book.events().count(), 0, "not yet");
        book.on_silence();
        book.on_wake(BASE + lost_after + MS);
        book.on_wake(BASE + lost_after + 2 * MS);
        book.on_state(&sample(1), BASE + 2 * lost_after);
        let events: Vec<_> = book.events().map(|(e, _)| e).collect();
        let kinds: Vec<_> = events.iter().map(|e| e.kind.as_ref()).collect();
        assert_eq!(kinds, ["plant_lost", "plant_back"]);
        assert_eq!(events[0].uav, UavRef::Plant);
        assert_eq!(events[1].gap_s, Some(2.0 * lost_after as f64 / 1e9));
        assert!(book.silent_for(BASE + 3 * lost_after, MS));
        let s = book.finish();
        assert_eq!(s.plant_silences, 1);
        assert_eq!(s.reaction_counts.get("plant_lost"), Some(&1));
    }
}
