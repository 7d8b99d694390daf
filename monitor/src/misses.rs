//! Why each deadline miss happened (docs/ARCHITECTURE.md §3.8).
//!
//! The deadline book decides a miss from the plant's samples; the setpoint that answered the
//! release, if one came at all, may reach the monitor before that decision or after it. The
//! ledger pairs the two: it keeps each UAV's last few answers and its undecided misses, and
//! explains a miss once its answer is known, or once a later answer shows that none will come.
//! An answer's stamps split its time into the plant's wake-up lateness, the agent's wake-up,
//! its queueing behind the other UAVs of its host, the solve, the publish and the transport;
//! the decision of the cause is a pure function of those parts.

use std::collections::VecDeque;

use encircle_record::{MissCauseCount, MissMsg};
use encircle_runtime::msg::{FaultKind, Setpoint};
use encircle_runtime::timing::{Loop, Release};

/// Inner-loop answers kept per UAV, by tick, for misses decided after their answer came: the
/// monitor may read setpoints this many ticks ahead of the states it has decided.
const KEPT_TICKS: usize = 128;
/// MPC answers kept per UAV, by release.
const KEPT_RELEASES: usize = 16;
/// Misses kept per UAV while their answer may still come; the oldest beyond this is decided
/// as unanswered (no agent answers 32 releases late).
const KEPT_PENDING: usize = 32;
/// The plant's lateness is kept for this many recent ticks.
const LATENESS_RING: usize = 1024;

/// Why a release missed its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// An injected fault that delays or drops messages, or stops the agent, was active.
    Fault,
    /// The plant woke late at the release, or cut the window short.
    PlantLate,
    /// No answer to the release ever came.
    NoAnswer,
    /// The agent woke late on the release's state.
    WakeUp,
    /// The agent's host solved other UAVs first.
    Queueing,
    Solve,
    /// The rest of the host's batch, after this UAV's computation.
    Publish,
    Transport,
}

impl Cause {
    pub const ALL: [Cause; 8] = [
        Cause::Fault,
        Cause::PlantLate,
        Cause::NoAnswer,
        Cause::WakeUp,
        Cause::Queueing,
        Cause::Solve,
        Cause::Publish,
        Cause::Transport,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Cause::Fault => "fault",
            Cause::PlantLate => "plant_late",
            Cause::NoAnswer => "no_answer",
            Cause::WakeUp => "wake_up",
            Cause::Queueing => "queueing",
            Cause::Solve => "solve",
            Cause::Publish => "publish",
            Cause::Transport => "transport",
        }
    }
}

/// The stamps of one setpoint as the monitor received it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Answer {
    pub tick: u64,
    pub mpc_tick: u64,
    pub mpc: bool,
    pub skip: bool,
    pub state_publish_ns: u64,
    pub release_ns: u64,
    pub finish_ns: u64,
    pub publish_ns: u64,
    pub solve_ns: u64,
    pub recv_ns: u64,
    /// Its agent is on the far side of a link: its stamps are another host's clock.
    pub far: bool,
}

impl Answer {
    pub fn of(sp: &Setpoint, recv_ns: u64, far: bool) -> Self {
        Self {
            tick: sp.tick,
            mpc_tick: sp.mpc_tick,
            mpc: sp.is_mpc(),
            skip: sp.is_skip(),
            state_publish_ns: sp.state_publish_ns,
            release_ns: sp.release_ns,
            finish_ns: sp.finish_ns,
            publish_ns: sp.publish_ns,
            solve_ns: if sp.is_mpc() { sp.solve_ns } else { 0 },
            recv_ns,
            far,
        }
    }

    /// Whether this answers release `tick` of loop `lp`.
    fn answers(&self, lp: Loop, tick: u64) -> bool {
        match lp {
            Loop::Mpc => self.mpc && self.mpc_tick == tick,
            Loop::Inner => !self.skip && self.tick == tick,
        }
    }

    /// Whether this answers a later release of loop `lp` than `tick`: in a UAV's setpoints,
    /// which come in order, the answer to `tick` then never comes.
    fn passes(&self, lp: Loop, tick: u64) -> bool {
        match lp {
            Loop::Mpc => self.mpc && self.mpc_tick > tick,
            Loop::Inner => !self.skip && self.tick > tick,
        }
    }
}

/// The durations one answer's time is made of, ns; `None` where there is no data.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Parts {
    pub release_late: Option<u64>,
    pub wake: Option<u64>,
    pub queue: Option<u64>,
    pub solve: Option<u64>,
    pub publish: Option<u64>,
    pub transport: Option<u64>,
}

/// The parts of answer `a` (if one came), the plant having woken `release_late` ns late. On
/// the far side of a link the wake-up and the transport are on two clocks: their sum, the
/// round trip less the agent's own time, is the transport.
pub fn parts(a: Option<&Answer>, release_late: Option<u64>) -> Parts {
    let Some(a) = a else {
        return Parts {
            release_late,
            ..Parts::default()
        };
    };
    let own = a.finish_ns.saturating_sub(a.release_ns);
    let (wake, transport) = if a.far {
        let rt = a.recv_ns.saturating_sub(a.state_publish_ns);
        let own_all = a.publish_ns.saturating_sub(a.release_ns);
        (None, Some(rt.saturating_sub(own_all)))
    } else {
        (
            Some(a.release_ns.saturating_sub(a.state_publish_ns)),
            Some(a.recv_ns.saturating_sub(a.publish_ns)),
        )
    };
    Parts {
        release_late,
        wake,
        queue: Some(own.saturating_sub(a.solve_ns)),
        solve: Some(a.solve_ns),
        publish: Some(a.publish_ns.saturating_sub(a.finish_ns)),
        transport,
    }
}

/// The cause of a miss: an active fault first, then a window the plant cut short, then no
/// answer, else the largest part of the answer's time.
pub fn cause(p: &Parts, plant_cut: bool, fault: Option<FaultKind>, answered: bool) -> Cause {
    if fault.is_some() {
        return Cause::Fault;
    }
    if plant_cut {
        return Cause::PlantLate;
    }
    if !answered {
        return Cause::NoAnswer;
    }
    let ranked = [
        (p.release_late, Cause::PlantLate),
        (p.wake, Cause::WakeUp),
        (p.queue, Cause::Queueing),
        (p.solve, Cause::Solve),
        (p.publish, Cause::Publish),
        (p.transport, Cause::Transport),
    ];
    // The first of equal parts wins: ties go to the earlier stage.
    let mut best = (0, Cause::Transport);
    let mut any = false;
    for (v, c) in ranked {
        if let Some(v) = v {
            if !any || v > best.0 {
                best = (v, c);
                any = true;
            }
        }
    }
    best.1
}

/// A miss waiting for its answer.
#[derive(Debug, Clone, Copy)]
struct Pending {
    release: Release,
    fault: Option<FaultKind>,
}

/// One UAV's recent answers of one loop, by release tick, and the newest release answered.
struct Answers {
    slots: Vec<Option<Answer>>,
    newest: Option<u64>,
}

impl Answers {
    fn new(len: usize) -> Self {
        Self {
            slots: vec![None; len],
            newest: None,
        }
    }

    fn slot(&self, release: u64, per: u64) -> usize {
        (release / per) as usize % self.slots.len()
    }

    fn put(&mut self, release: u64, per: u64, a: Answer) {
        let i = self.slot(release, per);
        self.slots[i] = Some(a);
        self.newest = Some(self.newest.map_or(release, |n| n.max(release)));
    }

    /// The answer to `release`, if it came and is still kept; `Err` if a later release was
    /// answered already (so this one never will be); `Ok(None)` if it may still come.
    fn find(&self, lp: Loop, release: u64, per: u64) -> Result<Option<Answer>, ()> {
        let kept = self.slots[self.slot(release, per)].filter(|a| a.answers(lp, release));
        match (kept, self.newest) {
            (Some(a), _) => Ok(Some(a)),
            (None, Some(n)) if n > release => Err(()),
            _ => Ok(None),
        }
    }
}

/// Per UAV: its answers of each loop, and its misses still waiting for theirs.
struct UavLedger {
    inner: Answers,
    mpc: Answers,
    pending: VecDeque<Pending>,
}

/// The misses and answers of a run, paired.
pub struct MissLedger {
    tick_s: f64,
    /// Plant ticks per control period: MPC releases are this far apart.
    per_control: u64,
    /// By tick modulo the ring: (tick, the plant's wake-up lateness (realtime), its publish
    /// time), ns.
    lateness: Vec<(u64, Option<u64>, u64)>,
    uavs: Vec<UavLedger>,
    /// Decided misses, until the loop records them.
    out: Vec<MissMsg>,
    /// Per loop (MPC, inner) and [`Cause::ALL`] index.
    counts: [[u64; Cause::ALL.len()]; 2],
}

impl MissLedger {
    pub fn new(n: usize, tick_s: f64, per_control: u64) -> Self {
        Self {
            tick_s,
            per_control: per_control.max(1),
            lateness: vec![(u64::MAX, None, 0); LATENESS_RING],
            uavs: (0..n)
                .map(|_| UavLedger {
                    inner: Answers::new(KEPT_TICKS),
                    mpc: Answers::new(KEPT_RELEASES),
                    pending: VecDeque::with_capacity(KEPT_PENDING),
                })
                .collect(),
            out: Vec::with_capacity(64),
            counts: [[0; Cause::ALL.len()]; 2],
        }
    }

    /// The plant published `tick` at `publish_ns`, having woken `late_ns` late (realtime).
    pub fn on_tick(&mut self, tick: u64, late_ns: Option<u64>, publish_ns: u64) {
        self.lateness[tick as usize % LATENESS_RING] = (tick, late_ns, publish_ns);
    }

    /// The answer UAV `uav` was still computing when the state of `tick` was published at
    /// `publish_ns` (its wake-up before, its publish after): why it could not answer `tick`.
    /// The answers come in order, so the last one computed before `tick` decides: it is the
    /// newest kept answer of an earlier tick, found walking back from `tick` (a few slots when
    /// the agent is busy or late, at most the ring).
    fn busy_with(&self, uav: usize, tick: u64, publish_ns: u64) -> Option<Answer> {
        let inner = &self.uavs.get(uav)?.inner;
        let kept = inner.slots.len() as u64;
        let last = (1..=kept.min(tick)).find_map(|back| {
            let j = tick - back;
            inner.slots[inner.slot(j, 1)].filter(|b| b.tick == j)
        })?;
        (last.release_ns <= publish_ns && publish_ns < last.publish_ns).then_some(last)
    }

    /// A miss, with the timing fault active for its UAV at its release, if any.
    pub fn on_miss(&mut self, release: Release, fault: Option<FaultKind>) {
        let per = self.per_control;
        let Some(u) = self.uavs.get_mut(release.uav) else {
            return;
        };
        let (lp, tick) = (release.loop_, release.tick);
        let found = match lp {
            Loop::Mpc => u.mpc.find(lp, tick, per),
            Loop::Inner => u.inner.find(lp, tick, 1),
        };
        let p = Pending { release, fault };
        match found {
            Ok(Some(a)) => self.decide(p, Some(&a)),
            Err(()) => self.decide(p, None),
            Ok(None) => {
                let old = (u.pending.len() == KEPT_PENDING)
                    .then(|| u.pending.pop_front())
                    .flatten();
                u.pending.push_back(p);
                if let Some(old) = old {
                    self.decide(old, None);
                }
            }
        }
    }

    /// A setpoint of UAV `uav` received: it explains the misses it answers, and shows that
    /// those it passes were never answered.
    pub fn on_answer(&mut self, uav: usize, a: Answer) {
        let per = self.per_control;
        let Some(u) = self.uavs.get_mut(uav) else {
            return;
        };
        if !a.skip {
            u.inner.put(a.tick, 1, a);
        }
        if a.mpc {
            u.mpc.put(a.mpc_tick, per, a);
        }
        let mut i = 0;
        while i < self.uavs[uav].pending.len() {
            let p = self.uavs[uav].pending[i];
            let (lp, tick) = (p.release.loop_, p.release.tick);
            if a.answers(lp, tick) || a.passes(lp, tick) {
                self.uavs[uav].pending.remove(i);
                self.decide(p, a.answers(lp, tick).then_some(&a));
                continue;
            }
            i += 1;
        }
    }

    /// The end of the run: every miss still waiting was never answered.
    pub fn finish(&mut self) {
        for uav in 0..self.uavs.len() {
            while let Some(p) = self.uavs[uav].pending.pop_front() {
                self.decide(p, None);
            }
        }
    }

    /// The misses decided since the last call, for the record.
    pub fn take(&mut self) -> std::vec::Drain<'_, MissMsg> {
        self.out.drain(..)
    }

    /// The misses of each loop by cause, most first.
    pub fn counts(&self) -> Vec<MissCauseCount> {
        let mut rows: Vec<MissCauseCount> = [Loop::Mpc, Loop::Inner]
            .iter()
            .enumerate()
            .flat_map(|(l, lp)| {
                Cause::ALL
                    .iter()
                    .enumerate()
                    .map(move |(c, cause)| (l, lp, c, cause))
            })
            .filter(|&(l, _, c, _)| self.counts[l][c] > 0)
            .map(|(l, lp, c, cause)| MissCauseCount {
                loop_: lp.as_str().into(),
                cause: cause.name().into(),
                misses: self.counts[l][c],
            })
            .collect();
        rows.sort_by_key(|r| std::cmp::Reverse(r.misses));
        rows
    }

    /// Explains miss `p`, answered late by `a` or never. One never answered, whose state came
    /// while its agent was still computing an earlier answer, is explained by that answer's
    /// work (its queueing, solve and publish: the agent was busy), else it is `no_answer`.
    fn decide(&mut self, p: Pending, a: Option<&Answer>) {
        let r = p.release;
        let (tick, late, published) = self.lateness[r.tick as usize % LATENESS_RING];
        let release_late = late.filter(|_| tick == r.tick);
        let busy = match a {
            None if tick == r.tick => self.busy_with(r.uav, r.tick, published),
            _ => None,
        };
        let (parts, cause) = match (a, &busy) {
            (None, Some(b)) => {
                let own = parts(Some(b), release_late);
                let work = Parts {
                    wake: None,
                    transport: None,
                    ..own
                };
                (work, cause(&work, r.plant_late, p.fault, true))
            }
            _ => {
                let parts = parts(a, release_late);
                (parts, cause(&parts, r.plant_late, p.fault, a.is_some()))
            }
        };
        let l = usize::from(r.loop_ == Loop::Inner);
        let c = Cause::ALL.iter().position(|x| *x == cause).unwrap_or(0);
        self.counts[l][c] += 1;
        self.out.push(MissMsg {
            t: r.tick as f64 * self.tick_s,
            uav: r.uav,
            loop_: r.loop_.as_str().into(),
            tick: r.tick,
            cause: cause.name().into(),
            fault: p.fault.map(|k| k.name().into()),
            release_late_ns: parts.release_late,
            wake_ns: parts.wake,
            queue_ns: parts.queue,
            solve_ns: parts.solve,
            publish_ns: parts.publish,
            transport_ns: parts.transport,
            answered_by: a.map(|a| a.tick),
            busy_with: busy.map(|b| b.tick),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn release(uav: usize, loop_: Loop, tick: u64) -> Release {
        Release {
            uav,
            loop_,
            tick,
            met: false,
            plant_late: false,
        }
    }

    /// An MPC answer to `tick`: woke 1 ms after the state, queued `queue` ms, solved `solve`
    /// ms, published 1 ms later, received 1 ms after that.
    fn mpc(tick: u64, queue: u64, solve: u64) -> Answer {
        let publish = tick * 10 * MS;
        let release = publish + MS;
        let finish = release + (queue + solve) * MS;
        Answer {
            tick,
            mpc_tick: tick,
            mpc: true,
            skip: false,
            state_publish_ns: publish,
            release_ns: release,
            finish_ns: finish,
            publish_ns: finish + MS,
            solve_ns: solve * MS,
            recv_ns: finish + 2 * MS,
            far: false,
        }
    }

    #[test]
    fn the_largest_part_is_the_cause_unless_a_fault_the_plant_or_silence_explains_it() {
        let a = mpc(10, 80, 30);
        let p = parts(Some(&a), Some(2 * MS));
        assert_eq!(
            (p.wake, p.queue, p.solve, p.publish, p.transport),
            (Some(MS), Some(80 * MS), Some(30 * MS), Some(MS), Some(MS))
        );
        assert_eq!(cause(&p, false, None, true), Cause::Queueing);
        let b = mpc(10, 5, 120);
        assert_eq!(
            cause(&parts(Some(&b), None), false, None, true),
            Cause::Solve
        );
        let late = parts(Some(&b), Some(200 * MS));
        assert_eq!(cause(&late, false, None, true), Cause::PlantLate);
        assert_eq!(cause(&p, true, None, true), Cause::PlantLate);
        assert_eq!(
            cause(&p, true, Some(FaultKind::SetpointDelay), true),
            Cause::Fault
        );
        assert_eq!(
            cause(&parts(None, None), false, None, false),
            Cause::NoAnswer
        );
        // Far side: the wake-up is another clock's, so it joins the transport.
        let far = Answer { far: true, ..a };
        let p = parts(Some(&far), None);
        assert_eq!((p.wake, p.transport), (None, Some(2 * MS)));
    }

    #[test]
    fn an_answer_before_or_after_the_decision_explains_its_miss() {
        let mut l = MissLedger::new(2, 0.01, 10);
        l.on_tick(10, Some(3 * MS), 100 * MS);
        // UAV 0: the answer came before the miss was decided.
        l.on_answer(0, mpc(10, 90, 20));
        l.on_miss(release(0, Loop::Mpc, 10), None);
        // UAV 1: decided first, answered later.
        l.on_miss(release(1, Loop::Mpc, 10), None);
        assert_eq!(l.take().count(), 1);
        l.on_answer(1, mpc(10, 1, 150));
        let out: Vec<MissMsg> = l.take().collect();
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].uav, out[0].cause.as_str()), (1, "solve"));
        assert_eq!(out[0].release_late_ns, Some(3 * MS));
        assert_eq!(out[0].answered_by, Some(10));
        let counts = l.counts();
        assert_eq!(counts.len(), 2);
        assert!(counts.iter().all(|c| c.loop_ == "mpc" && c.misses == 1));
    }

    #[test]
    fn a_later_answer_or_the_end_shows_a_miss_was_never_answered() {
        let mut l = MissLedger::new(1, 0.01, 10);
        l.on_miss(release(0, Loop::Inner, 5), None);
        l.on_miss(release(0, Loop::Mpc, 10), Some(FaultKind::AgentStall));
        l.on_miss(release(0, Loop::Inner, 6), None);
        // An inner answer to tick 7 passes 5 and 6; the MPC release waits on.
        let inner = Answer {
            mpc: false,
            ..mpc(7, 0, 0)
        };
        l.on_answer(0, inner);
        let out: Vec<MissMsg> = l.take().collect();
        let got: Vec<_> = out.iter().map(|m| (m.tick, m.cause.as_str())).collect();
        assert_eq!(got, [(5, "no_answer"), (6, "no_answer")]);
        assert!(out
            .iter()
            .all(|m| m.answered_by.is_none() && m.wake_ns.is_none()));
        l.finish();
        let out: Vec<MissMsg> = l.take().collect();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].fault.as_deref(), Some("agent_stall"));
        assert_eq!(out[0].cause, "fault");
        // A miss decided after a later answer came is unanswered at once.
        l.on_miss(release(0, Loop::Inner, 6), None);
        assert_eq!(l.take().next().unwrap().cause, "no_answer");
    }

    #[test]
    fn an_mpc_answer_is_found_after_the_inner_answers_of_its_whole_window() {
        // The MPC miss of release 10 is decided at its deadline, tick 20, after ten inner
        // answers; the monitor may also have read answers well past it.
        let mut l = MissLedger::new(1, 0.01, 10);
        l.on_answer(0, mpc(10, 0, 150));
        for k in 11..60 {
            l.on_answer(
                0,
                Answer {
                    mpc: false,
                    ..mpc(k, 0, 0)
                },
            );
        }
        l.on_miss(release(0, Loop::Mpc, 10), None);
        l.on_miss(release(0, Loop::Inner, 12), None);
        let out: Vec<MissMsg> = l.take().collect();
        let got: Vec<_> = out
            .iter()
            .map(|m| (m.loop_.as_str(), m.cause.as_str(), m.answered_by))
            .collect();
        assert_eq!(
            got,
            [("mpc", "solve", Some(10)), ("inner", "wake_up", Some(12))]
        );
    }

    #[test]
    fn a_release_whose_state_came_while_its_agent_was_solving_is_blamed_on_that_solve() {
        // Release 10 takes a 150 ms solve; the states of ticks 11..=25 come meanwhile, and the
        // agent next answers tick 26: the inner releases between were never answered, because
        // it was busy, and so was MPC release 20.
        let mut l = MissLedger::new(1, 0.01, 10);
        for k in 0..30 {
            l.on_tick(k, None, k * 10 * MS);
        }
        l.on_answer(0, mpc(10, 0, 150));
        for k in 11..=25 {
            l.on_miss(release(0, Loop::Inner, k), None);
        }
        l.on_miss(release(0, Loop::Mpc, 20), None);
        l.on_answer(
            0,
            Answer {
                mpc: false,
                ..mpc(26, 0, 0)
            },
        );
        l.on_answer(0, mpc(30, 0, 150));
        let out: Vec<MissMsg> = l.take().collect();
        assert_eq!(out.len(), 16);
        for m in &out {
            assert_eq!(
                (m.cause.as_str(), m.busy_with, m.answered_by),
                ("solve", Some(10), None),
                "{m:?}"
            );
            assert_eq!(m.solve_ns, Some(150 * MS));
        }
        // A state that came when the agent was idle, never answered: no answer.
        l.on_miss(release(0, Loop::Inner, 28), None);
        l.finish();
        assert_eq!(l.take().next().unwrap().cause, "no_answer");
    }

    #[test]
    fn too_many_waiting_misses_decide_the_oldest_unanswered() {
        let mut l = MissLedger::new(1, 0.01, 10);
        for k in 0..=KEPT_PENDING as u64 {
            l.on_miss(release(0, Loop::Inner, k), None);
        }
        let out: Vec<MissMsg> = l.take().collect();
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].tick, out[0].cause.as_str()), (0, "no_answer"));
    }
}
