//! Timing bookkeeping: latency histograms with the figures cyclictest and ROS 2 performance_test
//! report (count, min, p50, p99, p99.9, max, overflows).

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// A latency histogram in ns, with a fixed range; values past the range count as overflows and
/// still set the maximum. All memory is allocated in [`LatencyHistogram::new`].
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    overflows: u64,
    max_ns: u64,
}

/// The figures of a [`LatencyHistogram`], in ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub overflows: u64,
}

impl LatencyHistogram {
    /// Values up to `range_ns` are binned with 3 significant digits.
    pub fn new(range_ns: u64) -> Self {
        let hist = Histogram::new_with_bounds(1, range_ns.max(2), 3)
            .expect("bounds 1..range with 3 significant digits are valid");
        Self {
            hist,
            overflows: 0,
            max_ns: 0,
        }
    }

    pub fn record(&mut self, value_ns: u64) {
        self.max_ns = self.max_ns.max(value_ns);
        if self.hist.record(value_ns.max(1)).is_err() {
            self.overflows += 1;
        }
    }

    pub fn summary(&self) -> LatencySummary {
        let h = &self.hist;
        LatencySummary {
            count: h.len() + self.overflows,
            min_ns: if h.is_empty() { 0 } else { h.min() },
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: self.max_ns,
            overflows: self.overflows,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_overflows() {
        let mut h = LatencyHistogram::new(1_000_000);
        for v in 1..=1000u64 {
            h.record(v * 100);
        }
        h.record(5_000_000);
        let s = h.summary();
        assert_eq!(s.count, 1001);
        assert_eq!(s.overflows, 1);
        assert_eq!(s.max_ns, 5_000_000);
        assert!((s.p50_ns as f64 - 50_000.0).abs() < 100.0, "{s:?}");
        assert!((s.p99_ns as f64 - 99_000.0).abs() < 200.0, "{s:?}");
    }
}
