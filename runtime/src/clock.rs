//! The run's clock. Everything that paces a loop goes through a [`Clock`], so that a lockstep run
//! replays exactly and a realtime run sleeps to absolute deadlines.
//!
//! Stamps in messages (`publish_ns`, `release_ns`, …) are always CLOCK_MONOTONIC, read with
//! [`monotonic_ns`]: they measure, they do not pace.

use std::cell::Cell;

/// CLOCK_MONOTONIC, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A loop's notion of time.
pub trait Clock {
    /// The current time on this clock, ns.
    fn now_ns(&self) -> u64;
    /// Blocks until `deadline_ns` on this clock (returns at once if it has passed).
    fn sleep_until(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC with absolute-deadline sleeps (`clock_nanosleep(TIMER_ABSTIME)`), and an optional
/// short spin at the end of each sleep.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock {
    /// Wake this many ns early and spin the rest (0: no spin). docs/ARCHITECTURE.md §9: spinning cuts the median
    /// but hurts under CPU contention, so it is off by default.
    pub spin_ns: u64,
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let wake = deadline_ns.saturating_sub(self.spin_ns);
        let ts = libc::timespec {
            tv_sec: (wake / 1_000_000_000) as libc::time_t,
            tv_nsec: (wake % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                break;
            }
        }
        while self.spin_ns > 0 && monotonic_ns() < deadline_ns {
            std::hint::spin_loop();
        }
    }
}

/// A virtual clock for lockstep runs: time moves only when the loop says so, and sleeping to a
/// deadline moves it there at once.
#[derive(Debug, Default)]
pub struct LockstepClock {
    now: Cell<u64>,
}

impl LockstepClock {
    pub fn new(start_ns: u64) -> Self {
        Self {
            now: Cell::new(start_ns),
        }
    }
}

impl Clock for LockstepClock {
    fn now_ns(&self) -> u64 {
        self.now.get()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        if deadline_ns > self.now.get() {
            self.now.set(deadline_ns);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_clock_jumps_to_deadlines_and_never_goes_back() {
        let c = LockstepClock::new(5);
        c.sleep_until(100);
        assert_eq!(c.now_ns(), 100);
        c.sleep_until(50);
        assert_eq!(c.now_ns(), 100);
    }

    #[test]
    fn monotonic_clock_sleeps_to_an_absolute_deadline() {
        let c = MonotonicClock::default();
        let deadline = c.now_ns() + 2_000_000;
        c.sleep_until(deadline);
        assert!(c.now_ns() >= deadline);
        // A deadline in the past returns at once.
        c.sleep_until(deadline - 1_000_000);
    }
}
