//! Shrinking a failed run's scenario while it still fails: a pure planner that proposes the
//! next candidate given the verdict on the last one; the runner runs each (docs/ARCHITECTURE.md
//! §6.2). In order: drop faults one at a time; end earlier, halving the span between the last
//! fault's onset and the end; then fewer UAVs, keeping those the faults name.

use encircle_runtime::scenario::{Scenario, UavSelect};

/// The shortest span of end times the halving still splits, s.
const DURATION_RESOLUTION_S: f64 = 0.5;
/// End times are rounded up to this, s.
const DURATION_STEP_S: f64 = 0.1;
/// The fewest UAVs a shrunk swarm keeps (an encirclement of one has no gaps).
const MIN_UAVS: usize = 2;

/// Where the shrinking is.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Try without fault `next` of the current best.
    Faults {
        next: usize,
    },
    /// The end lies in (lo, hi]: hi still fails, lo is too early (or the last onset).
    Duration {
        lo: f64,
        hi: f64,
    },
    /// Try one UAV fewer.
    Uavs,
    Done,
}

/// The planner. [`Shrinker::next`] takes the verdict on the candidate it proposed last
/// (`true`: it still fails) and proposes the next, until it has none; [`Shrinker::best`] is
/// then the smallest failing scenario found.
#[derive(Debug, Clone)]
pub struct Shrinker {
    best: Scenario,
    phase: Phase,
    pending: Option<Scenario>,
    /// Candidates left to propose.
    budget: usize,
}

impl Shrinker {
    /// Starts from `failing`, a scenario that failed, proposing at most `budget` candidates.
    pub fn new(failing: Scenario, budget: usize) -> Self {
        Self {
            best: failing,
            phase: Phase::Faults { next: 0 },
            pending: None,
            budget,
        }
    }

    /// The smallest failing scenario so far.
    pub fn best(&self) -> &Scenario {
        &self.best
    }

    /// The next candidate to run, after the verdict on the last one (ignored before the first
    /// proposal); `None`: done.
    pub fn next(&mut self, still_fails: bool) -> Option<Scenario> {
        if let Some(tried) = self.pending.take() {
            self.advance(tried, still_fails);
        }
        while self.phase != Phase::Done {
            if self.budget == 0 {
                self.phase = Phase::Done;
                break;
            }
            if let Some(c) = self.propose() {
                self.budget -= 1;
                self.pending = Some(c.clone());
                return Some(c);
            }
        }
        None
    }

    /// Takes the verdict on `tried`.
    fn advance(&mut self, tried: Scenario, still_fails: bool) {
        match &mut self.phase {
            Phase::Faults { next } => {
                if still_fails {
                    self.best = tried;
                } else {
                    *next += 1;
                }
            }
            Phase::Duration { lo, hi } => {
                let end = tried.timing.duration;
                if still_fails {
                    *hi = end;
                    self.best = tried;
                } else {
                    *lo = end;
                }
            }
            Phase::Uavs => {
                if still_fails {
                    self.best = tried;
                } else {
                    self.phase = Phase::Done;
                }
            }
            Phase::Done => {}
        }
    }

    /// The candidate of the current phase, moving on to the next phase when it has none.
    fn propose(&mut self) -> Option<Scenario> {
        match self.phase {
            Phase::Faults { next } => {
                if next >= self.best.fault.len() {
                    let lo = last_onset(&self.best);
                    self.phase = Phase::Duration {
                        lo,
                        hi: self.best.timing.duration,
                    };
                    return None;
                }
                let mut c = self.best.clone();
                c.fault.remove(next);
                Some(c)
            }
            Phase::Duration { lo, hi } => {
                let mid = round_up((lo + hi) / 2.0);
                if hi - lo <= DURATION_RESOLUTION_S || mid >= hi || mid <= lo {
                    self.phase = Phase::Uavs;
                    return None;
                }
                let mut c = self.best.clone();
                c.timing.duration = mid;
                Some(c)
            }
            Phase::Uavs => {
                let c = without_one_uav(&self.best);
                if c.is_none() {
                    self.phase = Phase::Done;
                }
                c
            }
            Phase::Done => None,
        }
    }
}

/// `t` rounded up to a whole [`DURATION_STEP_S`] (divided, not multiplied, so that 2.8 is
/// written 2.8).
fn round_up(t: f64) -> f64 {
    let per_s = (1.0 / DURATION_STEP_S).round();
    (t * per_s).ceil() / per_s
}

/// The latest onset of a fault (a fault must start before the end), or 0.
fn last_onset(s: &Scenario) -> f64 {
    s.fault.iter().map(|f| f.at).fold(0.0, f64::max)
}

/// `s` with one UAV fewer: the highest-numbered UAV no fault names, removed, and the UAVs
/// above it renumbered. `None` when that cannot be done safely: at [`MIN_UAVS`], every UAV
/// named, or a scenario that lists UAVs elsewhere (a bench's agents, a link's far side).
pub fn without_one_uav(s: &Scenario) -> Option<Scenario> {
    let n = s.swarm.n;
    let lists_uavs = !s.swarm.external_agents.is_empty() || s.deploy.is_split();
    if n <= MIN_UAVS || lists_uavs || s.plant.initial.len() != n {
        return None;
    }
    let named = |u: usize| {
        s.fault
            .iter()
            .any(|f| matches!(f.uav, UavSelect::One(v) if v == u))
    };
    let gone = (0..n).rev().find(|&u| !named(u))?;
    let mut c = s.clone();
    c.swarm.n = n - 1;
    c.plant.initial.remove(gone);
    for f in &mut c.fault {
        if let UavSelect::One(u) = &mut f.uav {
            if *u > gone {
                *u -= 1;
            }
        }
    }
    Some(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::{Fault, FaultKind, ScenarioSource};

    fn fault(kind: &str, at: f64, uav: usize) -> Fault {
        let probability = if kind.ends_with("_drop") {
            "probability = 0.5\n"
        } else {
            ""
        };
        let text = format!(
            "[[fault]]\nat = {at}\nduration = 1.0\nuav = 0\nkind = \"{kind}\"\n{probability}"
        );
        let s = ScenarioSource::from_str("t", &text)
            .unwrap()
            .load()
            .unwrap();
        Fault {
            uav: UavSelect::One(uav),
            ..s.fault[0]
        }
    }

    /// Four UAVs for 20 s with four faults.
    fn failing() -> Scenario {
        let mut s = ScenarioSource::from_str(
            "t",
            "[swarm]\nn = 4\n[plant]\ninitial = [[2.0, 0.3], [-0.4, 1.9], [-2.2, -0.5], [0.6, -1.7]]\n\
             [timing]\nduration = 20.0\n",
        )
        .unwrap()
        .load()
        .unwrap();
        s.fault = vec![
            fault("setpoint_drop", 2.0, 0),
            fault("agent_crash", 4.0, 1),
            fault("state_drop", 6.0, 3),
            fault("setpoint_drop", 9.0, 2),
        ];
        s
    }

    /// Runs the planner against `fails` as the runner would; returns the result and the count
    /// of candidates run.
    fn shrink(s: Scenario, fails: impl Fn(&Scenario) -> bool, budget: usize) -> (Scenario, usize) {
        let mut p = Shrinker::new(s, budget);
        let mut verdict = false;
        let mut runs = 0;
        while let Some(c) = p.next(verdict) {
            runs += 1;
            verdict = fails(&c);
        }
        (p.best().clone(), runs)
    }

    #[test]
    fn a_failure_that_needs_one_fault_shrinks_to_it_an_early_end_and_fewer_uavs() {
        // Fails while the crash of UAV 1 is in and the run lasts past 7 s.
        let fails = |s: &Scenario| {
            s.timing.duration > 7.0 && s.fault.iter().any(|f| f.kind() == FaultKind::AgentCrash)
        };
        let (best, runs) = shrink(failing(), fails, 100);
        assert!(fails(&best));
        assert_eq!(best.fault.len(), 1);
        assert_eq!(best.fault[0].kind(), FaultKind::AgentCrash);
        assert_eq!(best.fault[0].uav, UavSelect::One(1));
        assert!(
            best.timing.duration > 7.0 && best.timing.duration <= 7.6,
            "{}",
            best.timing.duration
        );
        // UAVs 3 and 2 go; UAV 0 stays, as two are the fewest.
        assert_eq!(best.swarm.n, 2);
        assert_eq!(best.plant.initial, vec![[2.0, 0.3], [-0.4, 1.9]]);
        assert!(runs < 30, "{runs}");
    }

    #[test]
    fn named_uavs_are_kept_and_renumbered() {
        // Fails while a fault hits the UAV that started at (0.6, -1.7) (UAV 3).
        let hits_it = |s: &Scenario| {
            s.fault.iter().any(|f| match f.uav {
                UavSelect::One(u) => s.plant.initial[u] == [0.6, -1.7],
                _ => false,
            })
        };
        let (best, _) = shrink(failing(), hits_it, 100);
        assert_eq!(best.fault.len(), 1);
        assert_eq!(best.fault[0].kind(), FaultKind::StateDrop);
        assert_eq!(best.swarm.n, 2);
        // UAV 3 is now UAV 1; its position came along.
        assert_eq!(best.fault[0].uav, UavSelect::One(1));
        assert_eq!(best.plant.initial[1], [0.6, -1.7]);
        // The end stays after the fault's onset.
        assert!(best.timing.duration > 6.0);
    }

    #[test]
    fn a_failure_that_needs_everything_is_kept_whole_and_the_budget_bounds_the_runs() {
        let whole = failing();
        let (best, _) = shrink(whole.clone(), |s| *s == whole, 100);
        assert_eq!(best, whole);
        let (_, runs) = shrink(whole.clone(), |_| true, 3);
        assert_eq!(runs, 3);
        // Without a verdict that it fails, nothing is ever proposed past the budget.
        let mut p = Shrinker::new(whole.clone(), 0);
        assert!(p.next(true).is_none());
        assert_eq!(*p.best(), whole);
    }

    #[test]
    fn a_swarm_with_uavs_listed_elsewhere_keeps_its_size() {
        let mut s = failing();
        s.swarm.external_agents = vec![0];
        assert!(without_one_uav(&s).is_none());
        let mut at_least = failing();
        at_least.fault.truncate(0);
        at_least.swarm.n = 2;
        at_least.plant.initial.truncate(2);
        assert!(without_one_uav(&at_least).is_none());
        // Every UAV named by a fault: none can go.
        let mut named = failing();
        named.fault.truncate(3);
        named.fault[2].uav = UavSelect::One(2);
        named.swarm.n = 3;
        named.plant.initial.truncate(3);
        assert!(without_one_uav(&named).is_none());
    }
}
