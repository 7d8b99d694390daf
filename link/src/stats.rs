//! What a tunnel did and what it cost, kept in the loop (histograms allocated once) and written
//! as JSON when it ends (`--stats FILE`), for `encircle-bench link` to account for the far round
//! trip part by part.
//!
//! The state's stamps are the plant's (`StateHeader::publish_ns`, CLOCK_MONOTONIC of the plant's
//! host): on the plant's host, `woke` is the plant's publish → the tunnel's wake-up and `out` →
//! its frame handed to Zenoh; on another host, `in` is the plant's publish → the state in that
//! host's shared memory, which reads true only when the hosts share a clock (network namespaces
//! of one machine, as in the benchmark).

use std::time::Instant;

use hdrhistogram::Histogram;

/// A histogram of nanoseconds from 100 ns to 100 s.
fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(100, 100_000_000_000, 3).expect("valid bounds")
}

/// The figures of one histogram, ns.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Figures {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

fn figures(h: &Histogram<u64>) -> Figures {
    if h.is_empty() {
        return Figures::default();
    }
    Figures {
        count: h.len(),
        p50_ns: h.value_at_quantile(0.5),
        p99_ns: h.value_at_quantile(0.99),
        max_ns: h.max(),
    }
}

/// The loop's bookkeeping.
pub struct Stats {
    started: Instant,
    pub wakes: u64,
    pub failures: u64,
    pub discoveries: u64,
    discovery: Histogram<u64>,
    propagate: Histogram<u64>,
    woke: Histogram<u64>,
    moved: Histogram<u64>,
    setpoint_in: Histogram<u64>,
    pub cut_wakes: u64,
    pub refused: u64,
}

/// The JSON of a tunnel's end.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub host: String,
    pub plant_host: bool,
    pub wall_s: f64,
    /// CPU time of the whole process (its Zenoh threads too), s.
    pub cpu_s: f64,
    pub wakes: u64,
    pub failures: u64,
    pub discoveries: u64,
    pub discovery: Figures,
    /// One round of `propagate` (every bridge, both ways).
    pub propagate: Figures,
    /// The plant's publish of a state → this tunnel's wake-up that moved it.
    pub state_woke: Figures,
    /// The plant's publish of a state → the end of the round that moved it (out to Zenoh on the
    /// plant's host, into shared memory on another).
    pub state_moved: Figures,
    /// The plant's host: an agent's publish of a setpoint on another host → the setpoint in the
    /// plant's memory (the return leg; true when the hosts share a clock, as in the benchmark).
    pub setpoint_in: Figures,
    pub refused: u64,
}

impl Stats {
    pub fn new() -> Self {
        Self {
            started: Instant::now(),
            wakes: 0,
            failures: 0,
            discoveries: 0,
            discovery: histogram(),
            propagate: histogram(),
            woke: histogram(),
            moved: histogram(),
            setpoint_in: histogram(),
            cut_wakes: 0,
            refused: 0,
        }
    }

    pub fn discovered(&mut self, ns: u64) {
        self.discoveries += 1;
        let _ = self.discovery.record(ns.max(100));
    }

    pub fn propagated(&mut self, ns: u64) {
        let _ = self.propagate.record(ns.max(100));
    }

    /// A new state moved: `woke` and `moved` after the plant's publish, ns.
    pub fn state(&mut self, woke: u64, moved: u64) {
        let _ = self.woke.record(woke.max(100));
        let _ = self.moved.record(moved.max(100));
    }

    /// Another host's setpoint is in: `ns` after its agent published it.
    pub fn setpoint(&mut self, ns: u64) {
        let _ = self.setpoint_in.record(ns.max(100));
    }

    pub fn report(&self, host: &str, plant_host: bool) -> Report {
        Report {
            host: host.into(),
            plant_host,
            wall_s: self.started.elapsed().as_secs_f64(),
            cpu_s: process_cpu_s(),
            wakes: self.wakes,
            failures: self.failures,
            discoveries: self.discoveries,
            discovery: figures(&self.discovery),
            propagate: figures(&self.propagate),
            state_woke: figures(&self.woke),
            state_moved: figures(&self.moved),
            setpoint_in: figures(&self.setpoint_in),
            refused: self.refused,
        }
    }
}

/// User and system CPU time of this process, s.
fn process_cpu_s() -> f64 {
    // SAFETY: getrusage writes the struct it is given, which lives on this stack frame; an
    // all-zero rusage is a valid value to start from.
    let usage = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut u) != 0 {
            return 0.0;
        }
        u
    };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(usage.ru_utime) + tv(usage.ru_stime)
}
