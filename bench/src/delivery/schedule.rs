//! The delivery modes, the `--wake` names of the iceoryx2 ones, and the schedule that gives each
//! tick its mode.

/// How one tick is delivered and awaited. Arrays of per-mode figures are indexed by it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Mode {
    /// iceoryx2, readers blocked in a WaitSet.
    Wait = 0,
    /// iceoryx2, readers sleeping to a fixed lead before the tick, then yield-polling.
    Sleep = 1,
    /// iceoryx2, readers sleeping to the learned publish time, polling briefly, then blocking;
    /// a wake-up a poll made needless is left pending, so that the plant's next notify is free.
    Learn = 2,
    /// As [`Mode::Learn`], but every wake-up is consumed (as `Sleep` does): isolates the saving
    /// of the pending one.
    LearnDrain = 3,
    /// iceoryx2 with the semaphore event (our own service type), readers blocked in `sem_wait`.
    Sem = 4,
    /// The semaphore event, readers sleeping to the learned publish time, polling, then blocking.
    SemLearn = 5,
    /// Unix domain socket, readers blocked in `recv()`.
    Uds = 6,
}

/// Number of modes.
pub(super) const NMODES: usize = 7;

pub(super) const MODES: [Mode; NMODES] = [
    Mode::Wait,
    Mode::Sleep,
    Mode::Learn,
    Mode::LearnDrain,
    Mode::Sem,
    Mode::SemLearn,
    Mode::Uds,
];

impl Mode {
    pub(super) fn idx(self) -> usize {
        self as usize
    }

    pub(super) fn label(self) -> &'static str {
        match self {
            Self::Wait => "iceoryx2, WaitSet",
            Self::Sleep => "iceoryx2, sleep + yield-poll",
            Self::Learn => "iceoryx2, learned time",
            Self::LearnDrain => "iceoryx2, learned, drained",
            Self::Sem => "iceoryx2-sem, sem_wait",
            Self::SemLearn => "iceoryx2-sem, learned time",
            Self::Uds => "UDS (SEQPACKET), recv()",
        }
    }

    /// Delivered over the service type with the semaphore event.
    pub(super) fn is_sem(self) -> bool {
        matches!(self, Self::Sem | Self::SemLearn)
    }

    /// Readers sleep to the learned publish time.
    pub(super) fn learns(self) -> bool {
        matches!(self, Self::Learn | Self::LearnDrain | Self::SemLearn)
    }
}

/// A wake-up strategy of the iceoryx2 readers, as `--wake` names it.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeChoice {
    /// Blocking WaitSet on the state event.
    Wait,
    /// Sleep until a fixed lead before the tick's known time, then yield-poll.
    Sleep,
    /// Sleep to the learned publish time, poll briefly, then block on the listener.
    Learn,
    /// As `learn`, but consuming every wake-up (isolates the free notify of `learn`).
    LearnDrain,
    /// Our service type with a semaphore event; block in `sem_wait`.
    Sem,
    /// The semaphore event with the learned publish time.
    SemLearn,
}

/// The strategies measured when `--wake` is not given.
pub(super) const DEFAULT_WAKE: [WakeChoice; 5] = [
    WakeChoice::Wait,
    WakeChoice::Sleep,
    WakeChoice::Learn,
    WakeChoice::Sem,
    WakeChoice::SemLearn,
];

impl WakeChoice {
    pub(super) fn mode(self) -> Mode {
        match self {
            Self::Wait => Mode::Wait,
            Self::Sleep => Mode::Sleep,
            Self::Learn => Mode::Learn,
            Self::LearnDrain => Mode::LearnDrain,
            Self::Sem => Mode::Sem,
            Self::SemLearn => Mode::SemLearn,
        }
    }

    pub(super) fn as_arg(self) -> &'static str {
        match self {
            Self::Wait => "wait",
            Self::Sleep => "sleep",
            Self::Learn => "learn",
            Self::LearnDrain => "learn-drain",
            Self::Sem => "sem",
            Self::SemLearn => "sem-learn",
        }
    }
}

/// The `--wake` argument that names `wakes`.
pub(super) fn wake_arg(wakes: &[WakeChoice]) -> String {
    wakes
        .iter()
        .map(|w| w.as_arg())
        .collect::<Vec<_>>()
        .join(",")
}

/// Which mode each tick uses: blocks of `block` ticks, taking turns. The plant and the readers
/// compute it alike from the tick number.
#[derive(Clone, Copy, Debug)]
pub(super) struct Schedule {
    modes: [Mode; NMODES],
    len: usize,
    pub(super) block: u64,
}

impl Schedule {
    /// The strategies of `wakes` (duplicates dropped), with the socket baseline second, as it
    /// always was, so that it follows the WaitSet when both run.
    pub(super) fn new(wakes: &[WakeChoice], block: u64) -> Self {
        let mut s = Self {
            modes: [Mode::Uds; NMODES],
            len: 0,
            block: block.max(1),
        };
        for m in wakes.iter().map(|w| w.mode()) {
            if !s.has(m) {
                s.push(m);
            }
            if s.len == 1 {
                s.push(Mode::Uds);
            }
        }
        if s.len == 0 {
            s.push(Mode::Uds);
        }
        s
    }

    fn push(&mut self, m: Mode) {
        self.modes[self.len] = m;
        self.len += 1;
    }

    pub(super) fn modes(&self) -> &[Mode] {
        &self.modes[..self.len]
    }

    pub(super) fn mode(&self, tick: u64) -> Mode {
        self.modes[((tick / self.block) % self.len as u64) as usize]
    }

    /// Ticks of the uncounted warm-up: one full cycle of blocks.
    pub(super) fn warm_up(&self) -> u64 {
        self.block * self.len as u64
    }

    pub(super) fn has(&self, m: Mode) -> bool {
        self.modes().contains(&m)
    }

    /// Some mode uses the semaphore service.
    pub(super) fn has_sem(&self) -> bool {
        self.modes().iter().any(|m| m.is_sem())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_baseline_comes_second_and_duplicates_drop() {
        let s = Schedule::new(&[WakeChoice::Sem, WakeChoice::Learn, WakeChoice::Sem], 10);
        assert_eq!(s.modes(), &[Mode::Sem, Mode::Uds, Mode::Learn]);
        assert_eq!(s.mode(0), Mode::Sem);
        assert_eq!(s.mode(10), Mode::Uds);
        assert_eq!(s.mode(29), Mode::Learn);
        assert_eq!(s.mode(30), Mode::Sem);
        assert_eq!(s.warm_up(), 30);
        assert!(s.has_sem());
        assert!(!Schedule::new(&[WakeChoice::Wait], 1).has_sem());
    }
}
