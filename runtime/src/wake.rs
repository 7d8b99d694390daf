//! Waking for a sample whose time is known (docs/ARCHITECTURE.md §2.4): a realtime plant
//! publishes on a schedule, `ideal_ns` of tick k plus its own wake-up and fill, so a reader need
//! not be woken by the sample at all. It can sleep to just before the sample is due and find it
//! already there, or poll for it briefly: the process wake-up (60–100 µs on a VM, §9) then
//! happens before the sample, off the path from the plant's publish to the reader's answer, and
//! the plant's notify finds no blocked reader to wake.
//!
//! [`Schedule`] learns when samples come; [`PollWake::plan`] decides, as a pure function of the
//! clock, whether to block on the event as usual or to sleep and then poll, and until when. The
//! loop that applies it is [`crate::service::react_with`] and the agent task.

use crate::clock::{monotonic_ns, Clock, MonotonicClock};
use crate::scenario::{RealtimeOptions, Wake as WakeMode};
use crate::service::StateRx;

/// The pause between two polls for a sample (with the timer slack of `rt::precise_timers`).
const POLL_NAP: std::time::Duration = std::time::Duration::from_micros(10);

/// Samples whose publish offset the schedule keeps.
const WINDOW: usize = 32;
/// The rank of the offset the schedule expects, in the sorted window: a low quantile (1/4), so
/// that most samples come after the poll starts, and the few that come earlier wait only for
/// the reader's own timer, not for a wake-up.
const RANK: usize = WINDOW / 4;

/// When the next state sample is due, learned from the ones read: the plant's next ideal time
/// plus a low quantile of its recent publish offsets (`publish_ns − ideal_ns`).
#[derive(Debug, Clone)]
pub struct Schedule {
    period_ns: u64,
    offsets: [u64; WINDOW],
    len: usize,
    next: usize,
    last_ideal_ns: Option<u64>,
}

impl Schedule {
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            offsets: [0; WINDOW],
            len: 0,
            next: 0,
            last_ideal_ns: None,
        }
    }

    /// Learns from a sample stamped `ideal_ns` (0 in lockstep: no schedule) and `publish_ns`.
    pub fn observe(&mut self, ideal_ns: u64, publish_ns: u64) {
        if ideal_ns == 0 || publish_ns < ideal_ns {
            return;
        }
        self.offsets[self.next] = publish_ns - ideal_ns;
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        self.last_ideal_ns = Some(ideal_ns);
    }

    /// When the sample after the last one observed is expected, once a whole window was seen.
    pub fn expected_ns(&self) -> Option<u64> {
        Some(self.last_ideal_ns? + self.period_ns + self.offset_ns()?)
    }

    /// The publish offset a sample is expected at, `publish_ns − ideal_ns`: the low quantile of
    /// the window, once a whole window was seen. A reader that knows the plant's epoch wakes for
    /// tick k at `epoch + k·T + offset` (`encircle-bench delivery` does, to measure this learner).
    pub fn offset_ns(&self) -> Option<u64> {
        if self.len < WINDOW {
            return None;
        }
        let mut sorted = self.offsets;
        sorted.sort_unstable();
        Some(sorted[RANK])
    }
}

/// What a reader does before it blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plan {
    /// Block on the event, as without a schedule.
    Block,
    /// Sleep until `sleep_until_ns` (if it is in the future), then poll for the sample until
    /// `poll_until_ns`, then block.
    Poll {
        sleep_until_ns: u64,
        poll_until_ns: u64,
    },
}

/// The `timing.realtime.wake` policy of a reader.
#[derive(Debug, Clone)]
pub struct PollWake {
    pub schedule: Schedule,
    enabled: bool,
    lead_ns: u64,
    poll_ns: u64,
    /// Samples found by sleeping and polling, and poll windows that passed without one.
    pub found: u64,
    pub missed: u64,
}

impl PollWake {
    /// The policy of `opts` for a plant period of `period_ns`; `realtime` false (lockstep,
    /// where there is no schedule) always blocks.
    pub fn new(opts: &RealtimeOptions, period_ns: u64, realtime: bool) -> Self {
        Self {
            schedule: Schedule::new(period_ns),
            enabled: realtime && opts.wake == WakeMode::Poll,
            lead_ns: opts.wake_lead_us * 1_000,
            poll_ns: opts.wake_poll_us * 1_000,
            found: 0,
            missed: 0,
        }
    }

    /// Whether the policy ever polls (`wake = "poll"` in a realtime run).
    pub fn polls(&self) -> bool {
        self.enabled
    }

    /// Before a reader blocks on the state event: learns from the sample it handled last
    /// (`stamps`: its `ideal_ns` and `publish_ns`), then sleeps and polls for the next one as
    /// [`Self::plan`] says. True if a sample is there to read; false to block as usual (the
    /// policy is `event`, the schedule is not learned yet, or the poll window passed).
    pub fn before_wait(&mut self, stamps: Option<(u64, u64)>, rx: &StateRx) -> bool {
        if !self.enabled {
            return false;
        }
        if let Some((ideal, publish)) = stamps {
            self.schedule.observe(ideal, publish);
        }
        if rx.has_sample() {
            return true;
        }
        let Plan::Poll {
            sleep_until_ns,
            poll_until_ns,
        } = self.plan(monotonic_ns())
        else {
            return false;
        };
        MonotonicClock::default().sleep_until(sleep_until_ns);
        while !rx.has_sample() {
            if monotonic_ns() >= poll_until_ns {
                self.missed += 1;
                return false;
            }
            // A nap, not a yield: a reader that stays runnable can keep the plant itself off a
            // core (`encircle-bench delivery --pause`: naps won 23 of 24 figures against the
            // socket, yields 21, at a tail that yields lose at small N).
            std::thread::sleep(POLL_NAP);
        }
        self.found += 1;
        true
    }

    /// What to do at `now_ns`, after the last sample was handled. It polls only around a due
    /// sample: a schedule not yet learned, or a sample due more than a period away or already
    /// past its poll window, blocks.
    pub fn plan(&self, now_ns: u64) -> Plan {
        let Some(due) = self.schedule.expected_ns().filter(|_| self.enabled) else {
            return Plan::Block;
        };
        let start = due.saturating_sub(self.lead_ns);
        let poll_until_ns = due + self.poll_ns;
        if now_ns >= poll_until_ns || start > now_ns + self.schedule.period_ns {
            return Plan::Block;
        }
        Plan::Poll {
            sleep_until_ns: start,
            poll_until_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: u64 = 10_000_000;

    fn policy(wake: WakeMode) -> PollWake {
        let opts = RealtimeOptions {
            wake,
            wake_lead_us: 50,
            wake_poll_us: 300,
            ..RealtimeOptions::default()
        };
        PollWake::new(&opts, T, true)
    }

    /// Offsets 100, 101, … µs, one window of them, for ticks 0..WINDOW of epoch `e`.
    fn learn(p: &mut PollWake, e: u64) {
        for k in 0..WINDOW as u64 {
            let ideal = e + k * T;
            p.schedule.observe(ideal, ideal + 100_000 + 1_000 * k);
        }
    }

    #[test]
    fn the_next_sample_is_due_at_the_next_ideal_time_plus_a_low_quantile_of_the_offsets() {
        let mut p = policy(WakeMode::Poll);
        let e = 1_000_000_000;
        assert_eq!(p.schedule.expected_ns(), None, "not before a whole window");
        learn(&mut p, e);
        let last = e + (WINDOW as u64 - 1) * T;
        assert_eq!(p.schedule.expected_ns(), Some(last + T + 108_000));
        // A lockstep sample (no ideal time) teaches nothing.
        p.schedule.observe(0, 5);
        assert_eq!(p.schedule.expected_ns(), Some(last + T + 108_000));
    }

    #[test]
    fn a_reader_sleeps_to_the_lead_before_the_due_time_and_polls_a_bounded_while() {
        let mut p = policy(WakeMode::Poll);
        let e = 1_000_000_000;
        learn(&mut p, e);
        let due = p.schedule.expected_ns().unwrap();
        let plan = Plan::Poll {
            sleep_until_ns: due - 50_000,
            poll_until_ns: due + 300_000,
        };
        assert_eq!(p.plan(due - 5_000_000), plan, "just after the last sample");
        assert_eq!(
            p.plan(due + 100_000),
            plan,
            "late: it polls at once, up to the bound"
        );
        assert_eq!(p.plan(due + 300_000), Plan::Block, "past the window: block");
        assert_eq!(
            p.plan(due - 3 * T),
            Plan::Block,
            "more than a period early: block"
        );
    }

    #[test]
    fn the_event_policy_and_lockstep_always_block() {
        let mut p = policy(WakeMode::Event);
        learn(&mut p, 1_000_000_000);
        let due = p.schedule.expected_ns().unwrap();
        assert_eq!(p.plan(due - 1_000), Plan::Block);
        let opts = RealtimeOptions {
            wake: WakeMode::Poll,
            ..RealtimeOptions::default()
        };
        let mut lockstep = PollWake::new(&opts, T, false);
        learn(&mut lockstep, 1_000_000_000);
        assert_eq!(lockstep.plan(due - 1_000), Plan::Block);
    }
}
