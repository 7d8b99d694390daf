//! Timing bookkeeping: latency histograms with the figures cyclictest and ROS 2 performance_test
//! report (count, min, p50, p99, p99.9, max, overflows), the counters of one loop
//! ([`LoopStats`]), the release grid, the timing figures a run reports ([`TimingSummary`]) and the
//! contract a `--check` holds them to. Deciding each release met or missed is the monitor's
//! (`encircle_monitor::deadlines`); the agents read the release grid from here.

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
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LatencySummary {
    pub count: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// Values over the histogram's range (counted at its maximum).
    pub overflows: u64,
}

impl LatencyHistogram {
    /// Values up to `range_ns` are binned with 3 significant digits.
    pub fn new(range_ns: u64) -> Self {
        Self::with_precision(range_ns, 3)
    }

    /// Values from 100 ns up to `range_ns`, binned with `digits` significant digits (2 uses about
    /// 8× less memory than 3: for a range of 10 s, about 30 KB against 250 KB).
    pub fn with_precision(range_ns: u64, digits: u8) -> Self {
        let hist = Histogram::new_with_bounds(100, range_ns.max(200), digits.clamp(1, 5))
            .expect("bounds 100..range with 1 to 5 significant digits are valid");
        Self {
            hist,
            overflows: 0,
            max_ns: 0,
        }
    }

    pub fn record(&mut self, value_ns: u64) {
        self.max_ns = self.max_ns.max(value_ns);
        if self.hist.record(value_ns.max(100)).is_err() {
            self.overflows += 1;
        }
    }

    /// The figures of `parts` taken together (a host's agents); allocates one histogram, so
    /// for a run's summary, not a loop.
    pub fn merged<'a>(parts: impl IntoIterator<Item = &'a LatencyHistogram>) -> LatencySummary {
        let mut parts = parts.into_iter();
        let Some(first) = parts.next() else {
            return LatencySummary::default();
        };
        let mut all = LatencyHistogram {
            hist: first.hist.clone(),
            overflows: first.overflows,
            max_ns: first.max_ns,
        };
        for p in parts {
            let _ = all.hist.add(&p.hist);
            all.overflows += p.overflows;
            all.max_ns = all.max_ns.max(p.max_ns);
        }
        all.summary()
    }

    pub fn summary(&self) -> LatencySummary {
        let h = &self.hist;
        LatencySummary {
            count: h.len() + self.overflows,
            min_ns: if h.is_empty() { 0 } else { h.min() },
            // Bucket edges can exceed the exact maximum; a percentile never does.
            p50_ns: h.value_at_quantile(0.5).min(self.max_ns),
            p99_ns: h.value_at_quantile(0.99).min(self.max_ns),
            p999_ns: h.value_at_quantile(0.999).min(self.max_ns),
            max_ns: self.max_ns,
            overflows: self.overflows,
        }
    }
}

/// The two control loops of an agent (docs/ARCHITECTURE.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loop {
    /// MPC: released at every control tick, deadline D.
    Mpc,
    /// Inner loop: released at every plant tick, deadline T.
    Inner,
}

impl Loop {
    pub fn as_str(self) -> &'static str {
        match self {
            Loop::Mpc => "mpc",
            Loop::Inner => "inner",
        }
    }
}

/// The outcome of one release, decided from the plant's own samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Release {
    pub uav: usize,
    pub loop_: Loop,
    /// The release tick.
    pub tick: u64,
    /// Whether its setpoint reached the plant before the deadline.
    pub met: bool,
    /// A miss whose window the plant cut short (see the monitor's `DeadlineBook`): the plant's or the
    /// host's lateness, not the agent's.
    pub plant_late: bool,
}

/// How many miss ticks each loop keeps, to say when the contract broke.
pub const KEPT_MISSES: usize = 16;

/// Releases, responses and misses of one loop of one agent.
pub struct LoopStats {
    pub releases: u64,
    pub responses: u64,
    pub misses: u64,
    /// Of `misses`, those whose window the plant cut short (it published the deadline tick
    /// early relative to the release, catching up after waking late).
    pub plant_late: u64,
    /// `misses` at the last [`LoopStats::take_new_misses`].
    reported: u64,
    /// State publish → setpoint publish, for every setpoint of the loop.
    pub response: LatencyHistogram,
    first_misses: [u64; KEPT_MISSES],
}

impl Default for LoopStats {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopStats {
    pub fn new() -> Self {
        Self {
            releases: 0,
            responses: 0,
            misses: 0,
            plant_late: 0,
            reported: 0,
            response: LatencyHistogram::with_precision(10_000_000_000, 2),
            first_misses: [0; KEPT_MISSES],
        }
    }

    /// Counts one decided release of tick `tick`: met, or missed (and then whether the plant
    /// cut its window short).
    pub fn count(&mut self, met: bool, plant_late: bool, tick: u64) {
        self.releases += 1;
        if met {
            self.responses += 1;
        } else {
            self.plant_late += u64::from(plant_late);
            if (self.misses as usize) < KEPT_MISSES {
                self.first_misses[self.misses as usize] = tick;
            }
            self.misses += 1;
        }
    }

    /// Misses since the last call.
    pub fn take_new_misses(&mut self) -> u64 {
        let new = self.misses - self.reported;
        self.reported = self.misses;
        new
    }

    /// The first release ticks that missed (at most [`KEPT_MISSES`]).
    pub fn first_misses(&self) -> &[u64] {
        &self.first_misses[..(self.misses as usize).min(KEPT_MISSES)]
    }

    pub fn summary(&self) -> LoopSummary {
        LoopSummary {
            releases: self.releases,
            responses: self.responses,
            misses: self.misses,
            plant_late: self.plant_late,
            response: self.response.summary(),
            first_misses: self.first_misses().to_vec(),
        }
    }
}

/// The figures of a [`LoopStats`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct LoopSummary {
    pub releases: u64,
    pub responses: u64,
    pub misses: u64,
    /// Of `misses`, those whose window the plant cut short: the plant's or the host's
    /// lateness, not the agent's.
    #[serde(default)]
    pub plant_late: u64,
    pub response: LatencySummary,
    /// Release ticks of the first misses.
    pub first_misses: Vec<u64>,
}

/// Per-agent timing, as the run's summary and JSON report carry it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct AgentTimingSummary {
    pub uav: usize,
    pub mpc: LoopSummary,
    pub inner: LoopSummary,
    pub solve: LatencySummary,
    /// State publish → the monitor's receipt of the setpoint, on the plant host's clock.
    #[serde(default)]
    pub round_trip: LatencySummary,
    /// The round trip less the agent's own time: the transport's share.
    #[serde(default)]
    pub transport: LatencySummary,
    /// The agent ran on the far side of a link.
    #[serde(default)]
    pub far: bool,
    /// Setpoints the plant dropped on purpose: compare with the misses they cause.
    #[serde(default)]
    pub dropped_setpoints: u64,
    /// Samples in which the UAV was removed (declared dead): releases not counted.
    #[serde(default)]
    pub removed_ticks: u64,
    /// Skip answers ("no new command"), which are not responses.
    #[serde(default)]
    pub skips: u64,
}

/// The plant's timing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct PlantTimingSummary {
    pub ticks: u64,
    /// Wake time minus ideal tick time (realtime mode).
    pub lateness: LatencySummary,
    /// Ticks that woke more than one period late.
    pub overruns: u64,
    /// Ticks the monitor did not see (it was too slow, or attached late).
    pub unseen_ticks: u64,
    /// The first gaps of unseen ticks, `[first, last]` each (at most [`KEPT_MISSES`]): where
    /// to look in the record.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub first_unseen: Vec<[u64; 2]>,
}

/// The timing section of a run's report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct TimingSummary {
    pub agents: Vec<AgentTimingSummary>,
    pub plant: PlantTimingSummary,
    pub mpc_releases: u64,
    pub mpc_misses: u64,
    pub inner_releases: u64,
    pub inner_misses: u64,
    /// Setpoints the plant dropped on purpose, over all agents.
    #[serde(default)]
    pub dropped_setpoints: u64,
    /// Releases that were due in ticks the monitor never saw (`plant.unseen_ticks`), over all
    /// agents: neither met nor missed, but not decided, which `--check` fails on.
    #[serde(default)]
    pub unseen_mpc_releases: u64,
    #[serde(default)]
    pub unseen_inner_releases: u64,
}

/// The ticks in `first..=last` on the control grid (multiples of `per_control`).
fn control_ticks(first: u64, last: u64, per_control: u64) -> u64 {
    let upto = |t: u64| t / per_control + 1; // multiples in 0..=t
    upto(last) - if first == 0 { 0 } else { upto(first - 1) }
}

/// On which plant ticks each UAV's MPC is released (`timing.releases`, docs/ARCHITECTURE.md
/// §3.1): every Tc/T ticks, at a phase that is 0 for every UAV (`aligned`, the paper's
/// schedule) or UAV i's index modulo Tc/T (`spread`), so that a large swarm's solves fall evenly
/// on the ticks of a period instead of all on one. The agents and the deadline book read the
/// grid from here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReleaseGrid {
    per: u64,
    spread: bool,
}

impl ReleaseGrid {
    /// Every UAV released on the multiples of `per` ticks.
    pub fn aligned(per: u64) -> Self {
        Self {
            per: per.max(1),
            spread: false,
        }
    }

    /// UAV i released on the ticks k with k mod `per` = i mod `per`.
    pub fn spread(per: u64) -> Self {
        Self {
            per: per.max(1),
            spread: true,
        }
    }

    /// Plant ticks per control period, Tc/T.
    pub fn per(&self) -> u64 {
        self.per
    }

    /// Whether the phases differ between UAVs.
    pub fn is_spread(&self) -> bool {
        self.spread
    }

    /// UAV `uav`'s phase: its releases are the ticks k with k mod Tc/T = phase.
    pub fn phase(&self, uav: usize) -> u64 {
        if self.spread {
            uav as u64 % self.per
        } else {
            0
        }
    }

    /// Whether tick `k` is on UAV `uav`'s grid.
    pub fn on_grid(&self, uav: usize, k: u64) -> bool {
        k % self.per == self.phase(uav)
    }

    /// Whether the sample of tick `k` is an MPC release of UAV `uav`, whose last release (the
    /// tick of the input it holds) was `last`: on its grid, or at once when it has none or that
    /// is a control period old (start-up, or after a stall: never act on pre-stall data).
    pub fn releases_at(&self, uav: usize, k: u64, last: Option<u64>) -> bool {
        self.on_grid(uav, k) || last.is_none_or(|t| k >= t + self.per)
    }

    /// The ticks of UAV `uav`'s grid in `first..=last`.
    pub fn count(&self, uav: usize, first: u64, last: u64) -> u64 {
        let shift = (self.per - self.phase(uav)) % self.per;
        control_ticks(first + shift, last + shift, self.per)
    }
}

/// The contract a `--check` holds a run to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contract {
    /// MPC-loop misses allowed, over all agents.
    pub max_mpc_misses: u64,
    /// Inner-loop misses allowed, as a fraction of its releases (per agent).
    pub max_inner_miss_rate: f64,
    /// Plant ticks allowed to wake more than one period late, as a fraction of its ticks.
    pub max_plant_overrun_rate: f64,
}

impl Default for Contract {
    /// The defaults of `--check`: no MPC miss, and on a shared, non-realtime kernel the rare
    /// honest miss of a 10 ms deadline (1 in 1000) and the rare host stall (1 tick in 100).
    fn default() -> Self {
        Self {
            max_mpc_misses: 0,
            max_inner_miss_rate: 0.001,
            max_plant_overrun_rate: 0.01,
        }
    }
}

impl LoopSummary {
    /// The misses the agent had time to avoid (not plant-late).
    pub fn agent_misses(&self) -> u64 {
        self.misses - self.plant_late.min(self.misses)
    }
}

/// Release ticks as times, s: `0.10, 0.20`.
fn times_of(ticks: &[u64], tick_s: f64) -> String {
    let t: Vec<String> = ticks
        .iter()
        .map(|k| format!("{:.2}", *k as f64 * tick_s))
        .collect();
    t.join(", ")
}

/// Gaps of ticks, `[first, last]` each: `tick 64 (t = 0.64 s), ticks 8..=21 (t = 0.08 s)`.
fn gaps_of(gaps: &[[u64; 2]], tick_s: f64) -> String {
    let gap = |&[a, b]: &[u64; 2]| match a == b {
        true => format!("tick {a} (t = {:.2} s)", a as f64 * tick_s),
        false => format!("ticks {a}..={b} (t = {:.2} s)", a as f64 * tick_s),
    };
    gaps.iter().map(gap).collect::<Vec<_>>().join(", ")
}

impl TimingSummary {
    /// The ways the run broke `contract`, one line each; empty when it held. The agents are held
    /// to the releases they had time for (plant-late misses are not theirs); the plant to its
    /// overruns.
    pub fn violations(&self, contract: &Contract, tick_s: f64) -> Vec<String> {
        let mut out = Vec::new();
        let times = |ticks: &[u64]| times_of(ticks, tick_s);
        let plant_late = |l: &LoopSummary| match l.plant_late {
            0 => String::new(),
            n => format!(" ({n} more plant-late)"),
        };
        let mpc: u64 = self.agents.iter().map(|a| a.mpc.agent_misses()).sum();
        if mpc > contract.max_mpc_misses {
            for a in self.agents.iter().filter(|a| a.mpc.agent_misses() > 0) {
                out.push(format!(
                    "agent {}: {} of {} MPC releases missed their deadline{}, first at t = {} s",
                    a.uav,
                    a.mpc.agent_misses(),
                    a.mpc.releases,
                    plant_late(&a.mpc),
                    times(&a.mpc.first_misses)
                ));
            }
        }
        for a in &self.agents {
            let allowed = (contract.max_inner_miss_rate * a.inner.releases as f64).floor() as u64;
            if a.inner.agent_misses() > allowed {
                out.push(format!(
                    "agent {}: {} of {} inner-loop releases missed (allowed {allowed}){}, first at t = {} s",
                    a.uav,
                    a.inner.agent_misses(),
                    a.inner.releases,
                    plant_late(&a.inner),
                    times(&a.inner.first_misses)
                ));
            }
        }
        let p = &self.plant;
        if p.unseen_ticks > 0 {
            out.push(format!(
                "monitor: {} of {} plant ticks were never seen, so {} MPC and {} inner-loop \
                 releases due in them are undecided (the monitor fell behind or lost samples); \
                 first unseen: {}",
                p.unseen_ticks,
                p.ticks + p.unseen_ticks,
                self.unseen_mpc_releases,
                self.unseen_inner_releases,
                gaps_of(&p.first_unseen, tick_s)
            ));
        }
        let allowed = (contract.max_plant_overrun_rate * p.ticks as f64).floor() as u64;
        if p.overruns > allowed {
            let (mpc, inner) = self.agents.iter().fold((0, 0), |(m, i), a| {
                (m + a.mpc.plant_late, i + a.inner.plant_late)
            });
            out.push(format!(
                "plant: {} of {} ticks woke more than one period late (allowed {allowed}), worst {:.1} ms late; they cut {mpc} MPC and {inner} inner-loop windows short",
                p.overruns,
                p.ticks,
                p.lateness.max_ns as f64 * 1e-6
            ));
        }
        out
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_ticks_count_the_multiples_of_the_period() {
        assert_eq!(control_ticks(0, 0, 10), 1);
        assert_eq!(control_ticks(1, 9, 10), 0);
        assert_eq!(control_ticks(10, 10, 10), 1);
        assert_eq!(control_ticks(9, 31, 10), 3);
    }

    #[test]
    fn a_spread_grid_gives_each_uav_its_own_phase() {
        let g = ReleaseGrid::spread(10);
        assert_eq!((g.phase(0), g.phase(3), g.phase(13)), (0, 3, 3));
        assert!(g.on_grid(13, 23) && !g.on_grid(13, 20) && g.on_grid(10, 20));
        assert_eq!(g.count(3, 0, 29), 3, "ticks 3, 13, 23");
        assert_eq!(g.count(3, 4, 12), 0);
        assert_eq!(g.count(3, 3, 3), 1);
        assert_eq!(g.count(9, 0, 9), 1);
        let a = ReleaseGrid::aligned(10);
        assert_eq!((a.phase(13), a.count(13, 0, 29)), (0, 3));
        assert!(a.on_grid(13, 20) && !a.on_grid(13, 23));
    }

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
