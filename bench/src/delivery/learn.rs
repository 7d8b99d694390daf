//! When the plant publishes, as a reader learns it: the offset `publish_ns − ideal_ns` of recent
//! samples, of which a low percentile is the time to be awake by.

/// Offsets kept: the last this many iceoryx2 samples.
pub(super) const WINDOW: usize = 64;
/// The percentile taken: low, so that a reader is usually awake before the sample, but not the
/// minimum, which one early outlier would hold for a whole window.
const PERCENTILE: usize = 10;
/// Samples needed before the learner answers.
const MIN_SAMPLES: usize = 8;

/// A ring of the last [`WINDOW`] publish offsets, ns. Fixed size: nothing is allocated per tick.
#[derive(Debug, Clone)]
pub(super) struct OffsetLearner {
    ring: [u64; WINDOW],
    len: usize,
    head: usize,
}

impl Default for OffsetLearner {
    fn default() -> Self {
        Self {
            ring: [0; WINDOW],
            len: 0,
            head: 0,
        }
    }
}

impl OffsetLearner {
    /// Notes one sample's `publish_ns − ideal_ns` (0 if it was published before its ideal time,
    /// which a plant sleeping to that time does not do).
    pub(super) fn add(&mut self, publish_ns: u64, ideal_ns: u64) {
        self.ring[self.head] = publish_ns.saturating_sub(ideal_ns);
        self.head = (self.head + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
    }

    /// The [`PERCENTILE`]th percentile of the offsets kept, or `None` before [`MIN_SAMPLES`].
    pub(super) fn offset(&self) -> Option<u64> {
        if self.len < MIN_SAMPLES {
            return None;
        }
        let mut sorted = self.ring;
        let kept = &mut sorted[..self.len];
        let rank = self.len * PERCENTILE / 100;
        Some(*kept.select_nth_unstable(rank).1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_only_after_enough_samples() {
        let mut l = OffsetLearner::default();
        for k in 0..MIN_SAMPLES as u64 - 1 {
            l.add(1_000 + k, 1_000);
            assert_eq!(l.offset(), None);
        }
        l.add(1_000, 1_000);
        assert!(l.offset().is_some());
    }

    #[test]
    fn takes_a_low_percentile_not_the_minimum() {
        let mut l = OffsetLearner::default();
        // Offsets 100..=163 µs, one early outlier of 5 µs among them.
        for k in 0..WINDOW as u64 {
            let off = if k == 7 { 5_000 } else { 100_000 + k * 1_000 };
            l.add(10_000_000 + off, 10_000_000);
        }
        let got = l.offset().unwrap();
        assert!(got > 5_000, "the outlier is not the answer: {got}");
        assert!((100_000..=110_000).contains(&got), "about p10: {got}");
    }

    #[test]
    fn forgets_offsets_older_than_the_window() {
        let mut l = OffsetLearner::default();
        for _ in 0..WINDOW {
            l.add(50_000, 0);
        }
        assert_eq!(l.offset(), Some(50_000));
        // The plant got slower: after a whole window, only the new offsets count.
        for _ in 0..WINDOW {
            l.add(300_000, 0);
        }
        assert_eq!(l.offset(), Some(300_000));
        l.add(0, 10);
        assert_eq!(l.offset(), Some(300_000), "one sample does not move p10");
    }
}
