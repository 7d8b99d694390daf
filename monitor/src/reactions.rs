//! The reactions the monitor derives from what the plant and the agents publish.

use std::borrow::Cow;

use encircle_record::{EventClass, EventSource, FaultEvent, Reaction, UavRef};
use std::ops::Range;

use encircle_runtime::accept::{
    accept_setpoint, accept_state, answered_tick, Rejection, Rejections, REJECTIONS,
};
use encircle_runtime::grid::Grid;
use encircle_runtime::msg::{flags, setpoint_flags, Setpoint, SwarmState, MAX_UAVS};
use encircle_runtime::service::RECORDER_BUFFER;

/// Sim time between two `input_rejected` reports of one reason while rejections go on.
const REJECTION_REPORT_NS: u64 = 1_000_000_000;

/// How far past the newest state this monitor has read a setpoint may answer and still be taken
/// as from the present, ticks. The monitor reads states and setpoints from separate buffers of
/// [`RECORDER_BUFFER`] samples each, so the plant can be that far ahead of its reading (in
/// lockstep the plant runs on while the monitor works through its state buffer, and the agents
/// answer the newer ticks). Only the plant, which knows what it published, can judge the present
/// tick exactly; it rejects every answer to a tick it has not published. The monitor's own check
/// catches what is beyond any lag it can have.
const MONITOR_LAG_TICKS: u64 = 2 * RECORDER_BUFFER as u64;

/// Hostile input on the transport (docs/ARCHITECTURE.md §5.1), seen by the monitor itself: it
/// reads every state and every setpoint service, and applies to each message the checks its
/// readers apply ([`accept_state`] as the agents do, [`accept_setpoint`] as the plant does), so
/// a rejected message reaches neither the book nor the record. Reactions `input_rejected`
/// (reason, cumulative count): at the first rejection of a reason, then at most once per sim
/// second while the count grows, and on the plant's last sample; the last one of a reason holds
/// its total. No allocation per message.
pub struct Hostile {
    n: usize,
    tick_ns: u64,
    accepted_tick: Option<u64>,
    /// Per UAV: the newest tick a setpoint answered, and how many answering it were taken.
    per_tick: Vec<(u64, u32)>,
    counts: Rejections,
    reported: [u64; REJECTIONS.len()],
    reported_at: [u64; REJECTIONS.len()],
}

impl Hostile {
    pub fn new(n: usize, tick_ns: u64) -> Self {
        Self {
            n: n.min(MAX_UAVS),
            tick_ns,
            accepted_tick: None,
            per_tick: vec![(0, 0); n.min(MAX_UAVS)],
            counts: Rejections::default(),
            reported: [0; REJECTIONS.len()],
            reported_at: [0; REJECTIONS.len()],
        }
    }

    /// Whether state sample `s` may be read; reports rejections through `emit`.
    pub fn state(&mut self, s: &SwarmState, mut emit: impl FnMut(FaultEvent)) -> bool {
        match accept_state(
            self.accepted_tick,
            &s.head,
            s.uavs.len(),
            self.n,
            self.tick_ns,
        ) {
            Ok(()) => {
                self.accepted_tick = Some(s.tick);
                self.report_due(s.t_ns, s.tick, s.is_end(), &mut emit);
                true
            }
            Err(r) => {
                self.reject(r, UavRef::All, &mut emit);
                false
            }
        }
    }

    /// Whether setpoint `sp`, read from the setpoint service of UAVs `service`, may be read. A
    /// rejection names the setpoint's UAV, or for one the service does not carry, the
    /// service's first.
    pub fn setpoint(
        &mut self,
        service: Range<usize>,
        sp: &Setpoint,
        mut emit: impl FnMut(FaultEvent),
    ) -> bool {
        let uav = sp.uav as usize;
        let answers = answered_tick(sp);
        let taken = match self.per_tick.get(uav) {
            Some(slot) if answers <= slot.0 => slot.1,
            _ => 0,
        };
        let newest = self.accepted_tick.unwrap_or(0) + MONITOR_LAG_TICKS;
        let verdict = accept_setpoint(service.clone(), newest, sp, taken);
        match verdict.map(|()| self.per_tick.get_mut(uav)) {
            Ok(Some(slot)) => {
                *slot = (answers.max(slot.0), taken + 1);
                true
            }
            // Within the service's UAVs, and so within the run's: never without a slot.
            Ok(None) => false,
            Err(r) => {
                let named = if service.contains(&uav) {
                    uav
                } else {
                    service.start
                };
                self.reject(r, UavRef::One(named as u32), &mut emit);
                false
            }
        }
    }

    /// How many messages were rejected for `r`.
    #[cfg(test)]
    pub fn count(&self, r: Rejection) -> u64 {
        self.counts.of(r)
    }

    fn reject(&mut self, r: Rejection, uav: UavRef, emit: &mut impl FnMut(FaultEvent)) {
        if self.counts.count(r) {
            tracing::warn!(reason = r.name(), "rejected a message from the transport (further ones are only counted, and recorded on /fault)");
        }
        if self.reported[r.index()] == 0 {
            let t_ns = self.accepted_tick.unwrap_or(0) * self.tick_ns;
            emit(self.event(r, uav, t_ns));
        }
    }

    /// Reports the counts that grew, once a second or at the end.
    fn report_due(&mut self, t_ns: u64, tick: u64, end: bool, emit: &mut impl FnMut(FaultEvent)) {
        for r in REJECTIONS {
            let i = r.index();
            let due = end || t_ns >= self.reported_at[i] + REJECTION_REPORT_NS;
            if self.counts.of(r) > self.reported[i] && due {
                let mut e = self.event(r, UavRef::All, t_ns);
                e.tick = Some(tick);
                emit(e);
            }
        }
    }

    /// The reaction for reason `r` now, and marks its count reported.
    fn event(&mut self, r: Rejection, uav: UavRef, t_ns: u64) -> FaultEvent {
        let i = r.index();
        self.reported[i] = self.counts.of(r);
        self.reported_at[i] = t_ns;
        let t = t_ns as f64 / 1e9;
        let mut e = FaultEvent::new(
            t,
            EventClass::Reaction,
            Reaction::InputRejected,
            uav,
            EventSource::Monitor,
        );
        e.tick = self.accepted_tick;
        e.reason = Some(Cow::Borrowed(r.name()));
        e.count = Some(self.counts.of(r));
        e
    }
}

/// The reactions (docs/ARCHITECTURE.md §5) the monitor derives from what it reads: the plant's per-UAV flags
/// and the validity of the published state, and the agents' setpoint flags. Only changes are
/// reported. All memory is allocated in [`Reactions::new`]; a sample costs a few comparisons per
/// UAV, and O(N) more when a near miss begins.
pub struct Reactions {
    uavs: Vec<Watch>,
    /// UAVs whose NEAR_MISS flag rose in the current sample.
    near: Vec<u32>,
    /// Finds the other UAV of a near miss (the plant flags each vehicle, not the pair).
    grid: Grid,
}

/// The grid's cell, m: about the separation kept, so the partner of a near miss is a few cells
/// away at most (any distance is found, only slower).
const NEAR_CELL: f64 = 1.0;

/// The plant's flags whose rising and falling edges are reactions, and their names: the end's
/// carries how long the episode lasted.
const EPISODES: [(u32, Reaction, Reaction); 3] = [
    (
        flags::FAILSAFE,
        Reaction::FailsafeEntered,
        Reaction::FailsafeLeft,
    ),
    (flags::REMOVED, Reaction::Removed, Reaction::Rejoined),
    (flags::LANDED, Reaction::Landed, Reaction::TookOff),
];

#[derive(Debug, Clone, Copy, Default)]
struct Watch {
    /// Flags of the previous sample.
    flags: u32,
    /// Since when each of [`EPISODES`] has been on, sim ns.
    since: [u64; EPISODES.len()],
    /// The entry is invalid or stale, since `bad_since`.
    bad: bool,
    bad_since: u64,
    /// The agent holds its last good command (setpoint HOLD), since `hold_since`.
    hold: bool,
    hold_since: u64,
    /// In a run of FALLBACK setpoints.
    fallback: bool,
}

impl Reactions {
    pub fn new(n: usize) -> Self {
        let n = n.min(MAX_UAVS);
        Self {
            uavs: vec![Watch::default(); n],
            near: Vec::with_capacity(n),
            grid: Grid::new(n, NEAR_CELL),
        }
    }

    /// The plant's reactions and the state's validity in sample `s`.
    pub fn on_state(&mut self, s: &SwarmState, mut emit: impl FnMut(FaultEvent)) {
        let t_ns = s.t_ns;
        let t = t_ns as f64 / 1e9;
        let lasted = |since: u64| Some(t_ns.saturating_sub(since) as f64 / 1e9);
        for (i, u) in s.active().iter().enumerate().take(self.uavs.len()) {
            let w = &mut self.uavs[i];
            let uav = UavRef::One(i as u32);
            let ev = |kind: Reaction, source: EventSource| {
                let mut e = FaultEvent::new(t, EventClass::Reaction, kind, uav, source);
                e.tick = Some(s.tick);
                e
            };
            let changed = u.flags ^ w.flags;
            if changed != 0 {
                for (k, &(flag, began, ended)) in EPISODES.iter().enumerate() {
                    if changed & flag == 0 {
                        continue;
                    }
                    if u.has(flag) {
                        w.since[k] = t_ns;
                        emit(ev(began, EventSource::Plant));
                    } else {
                        let mut e = ev(ended, EventSource::Plant);
                        e.lasted_s = lasted(w.since[k]);
                        emit(e);
                    }
                }
                if changed & flags::LANDING != 0 && u.has(flags::LANDING) {
                    emit(ev(Reaction::Landing, EventSource::Plant));
                }
                if changed & flags::INVALID_SETPOINT != 0 && u.has(flags::INVALID_SETPOINT) {
                    emit(ev(Reaction::SetpointRejected, EventSource::Plant));
                }
                if changed & flags::NEAR_MISS != 0 && u.has(flags::NEAR_MISS) {
                    self.near.push(i as u32);
                }
                w.flags = u.flags;
            }
            let reason = if u.has(flags::INVALID_STATE) {
                Some("flagged")
            } else if !u.is_valid() {
                Some("invalid")
            } else if u.stamp_tick != s.tick {
                Some("stale")
            } else {
                None
            };
            if reason.is_some() != w.bad {
                w.bad = reason.is_some();
                if let Some(r) = reason {
                    w.bad_since = t_ns;
                    let mut e = ev(Reaction::StateInvalid, EventSource::Monitor);
                    e.reason = Some(Cow::Borrowed(r));
                    emit(e);
                } else {
                    let mut e = ev(Reaction::StateValidAgain, EventSource::Monitor);
                    e.lasted_s = lasted(w.bad_since);
                    emit(e);
                }
            }
        }
        self.near_misses(s, &mut emit);
    }

    /// `near_miss` for each UAV whose flag rose in `s`, naming the UAV nearest to it by the
    /// published positions, and their distance. The plant judges by the true positions; under a
    /// sensor fault the published ones may disagree, and a UAV whose own entry is unusable has
    /// no partner named.
    fn near_misses(&mut self, s: &SwarmState, emit: &mut impl FnMut(FaultEvent)) {
        if self.near.is_empty() {
            return;
        }
        let uavs = &s.active()[..s.active().len().min(self.uavs.len())];
        // A landed vehicle is out of the airspace: never a partner.
        self.grid.rebuild(uavs.iter().map(|u| {
            if u.is_valid() && !u.has(flags::LANDED) {
                [u.x, u.y]
            } else {
                [f64::NAN; 2]
            }
        }));
        for &i in &self.near {
            let mut e = FaultEvent::new(
                s.t_ns as f64 / 1e9,
                EventClass::Reaction,
                Reaction::NearMiss,
                UavRef::One(i),
                EventSource::Plant,
            );
            e.tick = Some(s.tick);
            if let Some((j, d)) = self.grid.nearest(i as usize, f64::INFINITY) {
                (e.other, e.distance_m) = (Some(j as u32), Some(d));
            }
            emit(e);
        }
        self.near.clear();
    }

    /// The agent's reactions in setpoint `sp`, which answers a state of sim time `t_ns`.
    pub fn on_setpoint(&mut self, sp: &Setpoint, t_ns: u64, mut emit: impl FnMut(FaultEvent)) {
        let Some(w) = self.uavs.get_mut(sp.uav as usize) else {
            return;
        };
        let t = t_ns as f64 / 1e9;
        let ev = |kind: Reaction| {
            let mut e = FaultEvent::new(
                t,
                EventClass::Reaction,
                kind,
                UavRef::One(sp.uav),
                EventSource::Agent,
            );
            e.tick = Some(if sp.is_skip() { sp.reply_tick } else { sp.tick });
            e
        };
        let hold = sp.flags & setpoint_flags::HOLD != 0;
        // A skip for a dropped or late sample says nothing about a hold; a held skip does.
        if (!sp.is_skip() || hold) && hold != w.hold {
            w.hold = hold;
            if hold {
                w.hold_since = t_ns;
                emit(ev(Reaction::HoldEntered));
            } else {
                let mut e = ev(Reaction::HoldLeft);
                e.lasted_s = Some(t_ns.saturating_sub(w.hold_since) as f64 / 1e9);
                emit(e);
            }
        }
        if !sp.is_skip() {
            let fallback = sp.flags & setpoint_flags::FALLBACK != 0;
            if fallback && !w.fallback {
                let mut e = ev(Reaction::Fallback);
                e.status = Some(sp.status);
                emit(e);
            }
            w.fallback = fallback;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::SetpointKind;

    fn sample(tick: u64, n: usize) -> Box<SwarmState> {
        let mut s = Box::new(SwarmState::default());
        s.tick = tick;
        s.t_ns = tick * 10_000_000;
        s.n = n as u32;
        for (i, u) in s.uavs.iter_mut().take(n).enumerate() {
            u.x = 1.5 * (i as f64).cos();
            u.y = 1.5 * (i as f64).sin();
            u.flags = flags::ACTIVE;
            u.stamp_tick = tick;
        }
        s.uavs.truncate(n);
        s
    }

    fn kinds(events: &[FaultEvent]) -> Vec<(u64, String, String)> {
        events
            .iter()
            .map(|e| (e.tick.unwrap(), e.uav.to_string(), e.kind.to_string()))
            .collect()
    }

    #[test]
    fn reactions_are_the_changes_of_the_plants_flags_and_of_the_states_validity() {
        let mut r = Reactions::new(2);
        let mut out = Vec::new();
        for tick in 0..100u64 {
            let mut s = sample(tick, 2);
            let u = &mut s.uavs[0];
            if (20..60).contains(&tick) {
                u.flags |= flags::FAILSAFE | flags::STALE_SETPOINT;
            }
            if (40..60).contains(&tick) {
                u.flags |= flags::REMOVED;
            }
            if (70..72).contains(&tick) {
                u.flags |= flags::INVALID_SETPOINT;
            }
            let u = &mut s.uavs[1];
            if (10..15).contains(&tick) {
                u.x = f64::NAN;
            }
            if (15..30).contains(&tick) {
                u.stamp_tick = 14;
            }
            if (50..55).contains(&tick) {
                u.y = 2.0e4;
            }
            r.on_state(&s, |e| out.push(e));
        }
        let k = |t: u64, u: &str, kind: &str| (t, u.to_string(), kind.to_string());
        assert_eq!(
            kinds(&out),
            vec![
                k(10, "1", "state_invalid"),
                // NaN then a frozen stamp: one run of bad samples.
                k(20, "0", "failsafe_entered"),
                k(30, "1", "state_valid_again"),
                k(40, "0", "removed"),
                k(50, "1", "state_invalid"),
                k(55, "1", "state_valid_again"),
                k(60, "0", "failsafe_left"),
                k(60, "0", "rejoined"),
                k(70, "0", "setpoint_rejected"),
            ]
        );
        assert_eq!(out[0].reason.as_deref(), Some("invalid"));
        assert_eq!(out[2].lasted_s, Some(0.2));
        assert_eq!(out[4].reason.as_deref(), Some("invalid"));
        assert!((out[6].lasted_s.unwrap() - 0.4).abs() < 1e-9);
        assert!((out[7].lasted_s.unwrap() - 0.2).abs() < 1e-9);
        assert!(out.iter().all(|e| e.event == EventClass::Reaction));
        assert_eq!(out[1].source, "plant");

        // A stuck sensor alone: the stamp freezes while the values stay valid.
        let mut r = Reactions::new(1);
        let mut out = Vec::new();
        for tick in 0..10u64 {
            let mut s = sample(tick, 1);
            if tick >= 5 {
                s.uavs[0].stamp_tick = 4;
            }
            r.on_state(&s, |e| out.push(e));
        }
        assert_eq!(kinds(&out), vec![k(5, "0", "state_invalid")]);
        assert_eq!(out[0].reason.as_deref(), Some("stale"));

        // A landing: its start, the touch-down, and the take-off with how long it was down.
        let mut r = Reactions::new(1);
        let mut out = Vec::new();
        for tick in 0..60u64 {
            let mut s = sample(tick, 1);
            if (10..20).contains(&tick) {
                s.uavs[0].flags |= flags::LANDING;
            }
            if (20..50).contains(&tick) {
                s.uavs[0].flags |= flags::LANDED;
            }
            r.on_state(&s, |e| out.push(e));
        }
        assert_eq!(
            kinds(&out),
            vec![
                k(10, "0", "landing"),
                k(20, "0", "landed"),
                k(50, "0", "took_off")
            ]
        );
        assert!((out[2].lasted_s.unwrap() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_near_miss_is_reported_once_per_episode_with_the_other_uav_and_the_distance() {
        let mut r = Reactions::new(4);
        let mut out = Vec::new();
        for tick in 0..50u64 {
            let mut s = sample(tick, 4);
            let close = (10..20).contains(&tick) || (30..35).contains(&tick);
            if close {
                // UAV 2 comes within 0.5 m of UAV 0; the plant flags both.
                (s.uavs[2].x, s.uavs[2].y) = (s.uavs[0].x, s.uavs[0].y + 0.5);
                s.uavs[0].flags |= flags::NEAR_MISS;
                s.uavs[2].flags |= flags::NEAR_MISS;
            }
            if tick == 30 {
                s.uavs[3].x = f64::NAN; // garbage elsewhere does not matter
            }
            r.on_state(&s, |e| out.push(e));
        }
        let near: Vec<_> = out.iter().filter(|e| e.kind == "near_miss").collect();
        let seen: Vec<_> = near
            .iter()
            .map(|e| (e.tick.unwrap(), e.uav, e.other))
            .collect();
        assert_eq!(
            seen,
            [
                (10, UavRef::One(0), Some(2)),
                (10, UavRef::One(2), Some(0)),
                (30, UavRef::One(0), Some(2)),
                (30, UavRef::One(2), Some(0)),
            ]
        );
        assert!(near
            .iter()
            .all(|e| (e.distance_m.unwrap() - 0.5).abs() < 1e-9 && e.source == "plant"));
        assert!((near[2].t - 0.3).abs() < 1e-9);
        // A flagged UAV whose own entry is garbage has no partner named.
        let mut s = sample(60, 2);
        s.uavs[0].flags |= flags::NEAR_MISS;
        s.uavs[0].y = f64::INFINITY;
        let mut out = Vec::new();
        Reactions::new(2).on_state(&s, |e| out.push(e));
        let e = out.iter().find(|e| e.kind == "near_miss").unwrap();
        assert_eq!((e.other, e.distance_m), (None, None));
    }

    #[test]
    fn hostile_input_is_rejected_counted_and_reported_with_its_count() {
        let mut h = Hostile::new(2, 10_000_000);
        let mut out = Vec::new();
        let mut run = |s: &SwarmState, out: &mut Vec<FaultEvent>| h.state(s, |e| out.push(e));
        let mut accepted = 0;
        for tick in 0..300u64 {
            accepted += run(&sample(tick, 2), &mut out) as u32;
            // Every tick a hostile sample repeats an old tick.
            accepted += run(&sample(tick / 2, 2), &mut out) as u32;
        }
        assert_eq!(accepted, 300);
        let big = sample(300, 3);
        assert!(!run(&big, &mut out));
        let mut end = sample(301, 2);
        end.run_flags = encircle_runtime::msg::run_flags::END;
        assert!(run(&end, &mut out));
        let last = |reason: &str| {
            out.iter()
                .filter(|e| e.reason.as_deref() == Some(reason))
                .map(|e| e.count.unwrap())
                .max()
        };
        assert!(out
            .iter()
            .all(|e| e.kind == "input_rejected" && e.source == "monitor"));
        assert_eq!(last("too_many_uavs"), Some(1));
        let back = h.count(Rejection::BackwardsTick) + h.count(Rejection::RepeatedTick);
        assert_eq!(back, 300);
        assert_eq!(
            last("backwards_tick").unwrap() + last("repeated_tick").unwrap(),
            back
        );
        // Reported at the first, about once per sim second, and at the end: never per message.
        assert!(out.len() < 12, "{}", out.len());
        // Setpoints: another UAV's, and one from the future. An answer to a tick the monitor has
        // not read yet, but within its lag behind the plant, is of the present.
        let sp = Setpoint {
            uav: 1,
            tick: 301,
            reply_tick: 301,
            ..Default::default()
        };
        assert!(h.setpoint(1..2, &sp, |_| {}));
        assert!(!h.setpoint(0..1, &sp, |_| {}));
        // A host's service: any of its UAVs, none other.
        assert!(h.setpoint(0..4, &Setpoint { seq: 1, ..sp }, |_| {}));
        assert!(!h.setpoint(2..4, &sp, |_| {}));
        let newest = h.accepted_tick.unwrap();
        let ahead = Setpoint {
            tick: newest + MONITOR_LAG_TICKS,
            reply_tick: newest + MONITOR_LAG_TICKS,
            ..sp
        };
        assert!(h.setpoint(1..2, &ahead, |_| {}));
        let future = Setpoint {
            tick: newest + MONITOR_LAG_TICKS + 1,
            reply_tick: newest + MONITOR_LAG_TICKS + 1,
            ..sp
        };
        assert!(!h.setpoint(1..2, &future, |_| {}));
        assert_eq!(h.count(Rejection::ForeignUav), 2);
        assert_eq!(h.count(Rejection::FromFuture), 1);
    }

    #[test]
    fn agent_reactions_hold_and_fallback_once_per_episode() {
        let mut r = Reactions::new(1);
        let mut out = Vec::new();
        let sp = |tick: u64, kind: SetpointKind, fl: u32| Setpoint {
            uav: 0,
            kind: kind as u32,
            tick,
            reply_tick: tick,
            flags: fl,
            status: if fl & setpoint_flags::FALLBACK != 0 {
                5
            } else {
                0
            },
            ..Default::default()
        };
        let seq = [
            sp(1, SetpointKind::Inner, 0),
            sp(2, SetpointKind::Inner, setpoint_flags::HOLD),
            sp(3, SetpointKind::Skip, setpoint_flags::DROPPED_STATE),
            sp(4, SetpointKind::Inner, setpoint_flags::HOLD),
            sp(5, SetpointKind::Inner, 0),
            sp(6, SetpointKind::Mpc, setpoint_flags::FALLBACK),
            sp(7, SetpointKind::Inner, setpoint_flags::FALLBACK),
            sp(8, SetpointKind::Skip, setpoint_flags::DELAYED_STATE),
            sp(9, SetpointKind::Inner, setpoint_flags::FALLBACK),
            sp(10, SetpointKind::Mpc, 0),
            sp(20, SetpointKind::Mpc, setpoint_flags::FALLBACK),
            // A held skip (own state invalid before any good command) is a hold.
            sp(21, SetpointKind::Skip, setpoint_flags::HOLD),
        ];
        for s in &seq {
            r.on_setpoint(s, s.tick * 10_000_000, |e| out.push(e));
        }
        let k = |t: u64, kind: &str| (t, "0".to_string(), kind.to_string());
        assert_eq!(
            kinds(&out),
            vec![
                k(2, "hold_entered"),
                k(5, "hold_left"),
                k(6, "fallback"),
                k(20, "fallback"),
                k(21, "hold_entered"),
            ]
        );
        assert_eq!(out[2].status, Some(5));
        assert!((out[1].lasted_s.unwrap() - 0.03).abs() < 1e-9);
        assert!(out.iter().all(|e| e.source == "agent"));
    }
}
