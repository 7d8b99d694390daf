//! An injected `state_delay` (docs/ARCHITECTURE.md §5): the samples an agent reads late.

use encircle_runtime::msg::{TargetState, UavState};

use crate::agent::StateView;

/// Slots of the state delay line: at most this many samples can be in flight at once.
pub(crate) const DELAY_SLOTS: usize = 64;

/// Copies of recent samples, each read once its due tick comes. Every slot is allocated for N
/// UAVs in [`DelayLine::new`]; pushing and reading do not allocate.
pub(crate) struct DelayLine {
    slots: Vec<Delayed>,
}

struct Delayed {
    used: bool,
    due_tick: u64,
    tick: u64,
    publish_ns: u64,
    target: TargetState,
    uavs: Vec<UavState>,
}

impl DelayLine {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            slots: (0..DELAY_SLOTS)
                .map(|_| Delayed {
                    used: false,
                    due_tick: 0,
                    tick: 0,
                    publish_ns: 0,
                    target: TargetState::default(),
                    uavs: Vec::with_capacity(n),
                })
                .collect(),
        }
    }

    /// Queues a copy of `state`, to be read at `due_tick`. A full line overwrites its oldest entry.
    pub(crate) fn push(&mut self, state: &StateView<'_>, due_tick: u64) {
        let slot = match self.slots.iter().position(|d| !d.used) {
            Some(i) => i,
            None => (0..self.slots.len())
                .min_by_key(|&i| self.slots[i].tick)
                .unwrap_or(0),
        };
        let d = &mut self.slots[slot];
        d.used = true;
        d.due_tick = due_tick;
        d.tick = state.tick;
        d.publish_ns = state.publish_ns;
        d.target = state.target;
        d.uavs.clear();
        let take = state.uavs.len().min(d.uavs.capacity());
        d.uavs.extend_from_slice(&state.uavs[..take]);
    }

    /// The newest entry due at `now_tick`; it and every older entry leave the line.
    pub(crate) fn take_due(&mut self, now_tick: u64) -> Option<usize> {
        let newest = (0..self.slots.len())
            .filter(|&i| self.slots[i].used && self.slots[i].due_tick <= now_tick)
            .max_by_key(|&i| self.slots[i].tick)?;
        let tick = self.slots[newest].tick;
        for (i, d) in self.slots.iter_mut().enumerate() {
            if d.used && d.tick <= tick && i != newest {
                d.used = false;
            }
        }
        self.slots[newest].used = false;
        Some(newest)
    }

    pub(crate) fn view(&self, i: usize) -> StateView<'_> {
        let d = &self.slots[i];
        StateView {
            tick: d.tick,
            publish_ns: d.publish_ns,
            target: d.target,
            uavs: &d.uavs,
        }
    }

    /// Empties the line: the delay is over, and the newest sample is fresher than anything in it.
    pub(crate) fn clear(&mut self) {
        for d in &mut self.slots {
            d.used = false;
        }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.slots.iter().all(|d| !d.used)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::msg::{flags, SwarmState};

    fn sample(k: u64) -> Box<SwarmState> {
        let mut st = Box::new(SwarmState::default());
        st.tick = k;
        st.n = 3;
        for u in &mut st.uavs[..3] {
            u.flags = flags::ACTIVE;
            u.stamp_tick = k;
        }
        st
    }

    #[test]
    fn the_delay_line_hands_out_the_newest_due_sample_once() {
        let mut line = DelayLine::new(3);
        for k in 0..5u64 {
            let st = sample(k);
            line.push(&StateView::from(&*st), k + 3);
        }
        assert!(line.take_due(2).is_none());
        let i = line.take_due(4).unwrap();
        assert_eq!(
            line.view(i).tick,
            1,
            "due at 3 and 4: ticks 0 and 1, the newest wins"
        );
        assert_eq!(line.view(i).uavs.len(), 3);
        assert!(line.take_due(4).is_none(), "taken once, older ones gone");
        let i = line.take_due(10).unwrap();
        assert_eq!(line.view(i).tick, 4);
        assert!(line.is_empty());
    }
}
