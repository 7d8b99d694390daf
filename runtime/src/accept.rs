//! Acceptance of what arrives on the transport (docs/ARCHITECTURE.md §5.1): pure checks that
//! every reader of a service applies to each message before anything else reads it, so that
//! hostile or buggy input (a HIL bench, a peer that is not ours) never reaches a solver, a
//! vehicle or a metric. The plant checks setpoints, the agents check states, and the monitor
//! checks both with the same functions, so what it records on `/fault` is what the readers
//! rejected.

use crate::msg::{Setpoint, StateHeader, MAX_UAVS};

/// Why a message was rejected. Each variant is a reason the monitor records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// A state sample claims more UAVs than `MAX_UAVS` or than the run's N.
    TooManyUavs,
    /// A state sample's header counts more UAVs than the entries the sample carries.
    ShortSample,
    /// A state sample's tick is older than the previous sample's.
    BackwardsTick,
    /// A state sample repeats the previous sample's tick (only the END sample may).
    RepeatedTick,
    /// A state sample's sim time is not its tick × the plant period.
    TimeJump,
    /// A setpoint names a UAV that the service it came on does not carry.
    ForeignUav,
    /// A setpoint answers a tick the plant has not published yet.
    FromFuture,
    /// More setpoints of one UAV answering one tick than any agent sends.
    Flood,
    /// A state sample carries more entries than the run's N (a plant must send exactly N).
    LongSample,
}

/// Every rejection, in the order of [`Rejection::index`].
pub const REJECTIONS: [Rejection; 9] = [
    Rejection::TooManyUavs,
    Rejection::ShortSample,
    Rejection::BackwardsTick,
    Rejection::RepeatedTick,
    Rejection::TimeJump,
    Rejection::ForeignUav,
    Rejection::FromFuture,
    Rejection::Flood,
    Rejection::LongSample,
];

impl Rejection {
    /// The name recorded as the reaction's `reason`.
    pub fn name(self) -> &'static str {
        match self {
            Self::TooManyUavs => "too_many_uavs",
            Self::ShortSample => "short_sample",
            Self::BackwardsTick => "backwards_tick",
            Self::RepeatedTick => "repeated_tick",
            Self::TimeJump => "time_jump",
            Self::ForeignUav => "foreign_uav",
            Self::FromFuture => "from_future",
            Self::Flood => "flood",
            Self::LongSample => "long_sample",
        }
    }

    /// The position in [`REJECTIONS`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Setpoints of one UAV answering one tick that a reader takes. An agent sends one per state
/// sample it reads; more is a flood.
pub const FLOOD_PER_TICK: u32 = 16;

/// Accepts the state sample of header `s` carrying `entries` UAV entries, of a run of `n` UAVs
/// with plant period `tick_ns`, after a previous accepted sample of tick `prev_tick` (`None`
/// before the first). A plant restarted with
/// `--resume` continues the tick clock, so ticks only ever go forward; the END sample may
/// repeat the last tick (a lockstep plant told to stop republishes it flagged END).
pub fn accept_state(
    prev_tick: Option<u64>,
    s: &StateHeader,
    entries: usize,
    n: usize,
    tick_ns: u64,
) -> Result<(), Rejection> {
    if s.n as usize > MAX_UAVS || s.n as usize > n {
        return Err(Rejection::TooManyUavs);
    }
    if s.n as usize > entries {
        return Err(Rejection::ShortSample);
    }
    if entries > n {
        return Err(Rejection::LongSample);
    }
    if s.tick.checked_mul(tick_ns) != Some(s.t_ns) {
        return Err(Rejection::TimeJump);
    }
    match prev_tick {
        Some(p) if s.tick < p => Err(Rejection::BackwardsTick),
        Some(p) if s.tick == p && !s.is_end() => Err(Rejection::RepeatedTick),
        _ => Ok(()),
    }
}

/// Accepts setpoint `sp`, read from the setpoint service of UAVs `service`, when the newest state
/// tick published is `newest_tick` and `taken` setpoints of its UAV answering the same tick
/// ([`answered_tick`]) were already taken.
pub fn accept_setpoint(
    service: core::ops::Range<usize>,
    newest_tick: u64,
    sp: &Setpoint,
    taken: u32,
) -> Result<(), Rejection> {
    if !service.contains(&(sp.uav as usize)) {
        return Err(Rejection::ForeignUav);
    }
    if answered_tick(sp) > newest_tick {
        return Err(Rejection::FromFuture);
    }
    if taken >= FLOOD_PER_TICK {
        return Err(Rejection::Flood);
    }
    Ok(())
}

/// The tick a setpoint answers: the state it was computed from, or the newer one it replies to
/// (a skip, a delayed state).
pub fn answered_tick(sp: &Setpoint) -> u64 {
    sp.tick.max(sp.reply_tick)
}

/// Counts of rejections by reason, and whether the first one was logged. No allocation.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rejections {
    counts: [u64; REJECTIONS.len()],
    logged: bool,
}

impl Rejections {
    /// Counts `r`; returns true for the very first rejection of the process, which the caller
    /// logs once (never per message).
    pub fn count(&mut self, r: Rejection) -> bool {
        self.counts[r.index()] += 1;
        !std::mem::replace(&mut self.logged, true)
    }

    /// How many messages were rejected for `r`.
    pub fn of(&self, r: Rejection) -> u64 {
        self.counts[r.index()]
    }

    /// How many messages were rejected in all.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::run_flags;

    const T: u64 = 10_000_000;

    fn state(tick: u64, n: u32) -> StateHeader {
        StateHeader {
            tick,
            t_ns: tick.wrapping_mul(T),
            n,
            ..Default::default()
        }
    }

    #[test]
    fn states_go_forward_in_ticks_of_one_period_with_at_most_n_uavs() {
        assert_eq!(accept_state(None, &state(0, 3), 3, 3, T), Ok(()));
        assert_eq!(accept_state(Some(4), &state(5, 3), 3, 3, T), Ok(()));
        // A restarted plant skips ticks forward: fine.
        assert_eq!(accept_state(Some(4), &state(90, 3), 3, 3, T), Ok(()));
        let r = |prev, s: &StateHeader| accept_state(prev, s, 3, 3, T);
        assert_eq!(r(Some(5), &state(4, 3)), Err(Rejection::BackwardsTick));
        assert_eq!(r(Some(5), &state(5, 3)), Err(Rejection::RepeatedTick));
        assert_eq!(r(None, &state(5, 4)), Err(Rejection::TooManyUavs));
        let big = MAX_UAVS as u32 + 1;
        assert_eq!(
            accept_state(None, &state(5, big), MAX_UAVS + 1, MAX_UAVS, T),
            Err(Rejection::TooManyUavs)
        );
        let mut jump = state(6, 3);
        jump.t_ns += 1;
        assert_eq!(r(Some(5), &jump), Err(Rejection::TimeJump));
        let mut overflow = state(u64::MAX, 3);
        overflow.t_ns = 0;
        assert_eq!(r(None, &overflow), Err(Rejection::TimeJump));
        // The END sample may repeat the last tick, never go back.
        let mut end = state(5, 3);
        end.run_flags = run_flags::END;
        assert_eq!(r(Some(5), &end), Ok(()));
        end.tick = 4;
        end.t_ns = 4 * T;
        assert_eq!(r(Some(5), &end), Err(Rejection::BackwardsTick));
    }

    #[test]
    fn a_header_counting_more_uavs_than_the_sample_carries_is_rejected() {
        // A foreign plant that sets n = 3 on a slice of 2 would make readers run off its end.
        assert_eq!(
            accept_state(None, &state(0, 3), 2, 3, T),
            Err(Rejection::ShortSample)
        );
        // Entries beyond n are ignored, as a reader only ever reads the first n; beyond the
        // run's N they are a plant's error (it must send exactly N), rejected, not read.
        assert_eq!(accept_state(None, &state(0, 2), 3, 3, T), Ok(()));
        assert_eq!(
            accept_state(None, &state(0, 3), 4, 3, T),
            Err(Rejection::LongSample)
        );
    }

    #[test]
    fn setpoints_come_from_their_own_service_answer_the_past_and_do_not_flood() {
        let sp = |uav: u32, tick: u64, reply: u64| Setpoint {
            uav,
            tick,
            reply_tick: reply,
            ..Default::default()
        };
        assert_eq!(accept_setpoint(1..2, 10, &sp(1, 10, 10), 0), Ok(()));
        assert_eq!(accept_setpoint(1..2, 10, &sp(1, 8, 10), 3), Ok(()));
        assert_eq!(
            accept_setpoint(2..3, 10, &sp(1, 10, 10), 0),
            Err(Rejection::ForeignUav)
        );
        // A host's service carries its UAVs, and only them.
        assert_eq!(accept_setpoint(0..4, 10, &sp(3, 10, 10), 0), Ok(()));
        assert_eq!(
            accept_setpoint(0..4, 10, &sp(4, 10, 10), 0),
            Err(Rejection::ForeignUav)
        );
        assert_eq!(
            accept_setpoint(1..2, 10, &sp(1, 11, 11), 0),
            Err(Rejection::FromFuture)
        );
        // A skip from the future would make a lockstep plant think every tick answered.
        assert_eq!(
            accept_setpoint(1..2, 10, &sp(1, 0, u64::MAX), 0),
            Err(Rejection::FromFuture)
        );
        assert_eq!(
            accept_setpoint(1..2, 10, &sp(1, 10, 10), FLOOD_PER_TICK),
            Err(Rejection::Flood)
        );
    }

    #[test]
    fn rejections_are_counted_by_reason_and_the_first_is_logged_once() {
        let mut r = Rejections::default();
        assert!(r.count(Rejection::Flood));
        assert!(!r.count(Rejection::Flood));
        assert!(!r.count(Rejection::TimeJump));
        assert_eq!(r.of(Rejection::Flood), 2);
        assert_eq!(r.total(), 3);
        for (i, k) in REJECTIONS.iter().enumerate() {
            assert_eq!(k.index(), i);
        }
    }
}
