//! The cuts of one tunnel's link (`link_cut`), decided from the sim time its side has seen and
//! the wall clock, and reported as `link_down` and `link_up` on its side's `lifecycle` service.
//!
//! The plant host's tunnel takes the cuts of every link (`uav = "all"`): it carries nothing to
//! or from any host. Another host's tunnel takes those that name a UAV of its own: that host
//! alone is cut off. A timeline cut starts once the state its side sees reaches the cut's sim
//! time, and lasts its duration of wall time; a live injection (`encircle inject link_cut`)
//! starts when it arrives.

use encircle_runtime::msg::{fault_source, FaultCommand, FaultKind, Lifecycle, NO_UAV};
use encircle_runtime::scenario::{Scenario, UavSelect};

/// A cut in progress, in the wall clock (CLOCK_MONOTONIC, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cut {
    pub from_ns: u64,
    pub until_ns: u64,
    /// Sim time of its start, for the record.
    pub at_sim_ns: u64,
}

/// A cut's news, for the `lifecycle` service.
pub type News = Lifecycle;

/// The cuts one tunnel applies: the timeline's (sim ns, duration ns, by onset) and the one in
/// progress. Pure: time is passed in.
#[derive(Debug, Clone)]
pub struct Cuts {
    timeline: Vec<(u64, u64)>,
    next: usize,
    cut: Option<Cut>,
    /// The UAV that names this tunnel's host in its events ([`NO_UAV`]: every host's link).
    uav: u32,
    /// The UAVs of this host (empty for the plant's, which takes the cuts of every link).
    own: Vec<u32>,
}

impl Cuts {
    /// The cuts of the tunnel of `host` (an index in `deploy.host`).
    pub fn of(scenario: &Scenario, host: usize) -> Self {
        let d = &scenario.deploy;
        let plant = host == d.plant_index();
        let own: Vec<u32> = if plant {
            Vec::new()
        } else {
            (d.uavs_of(host, scenario.swarm.n).into_iter())
                .map(|u| u as u32)
                .collect()
        };
        let mine = |f: &&encircle_runtime::scenario::Fault| match f.uav {
            UavSelect::All(_) => plant,
            UavSelect::One(u) => own.contains(&(u as u32)),
        };
        let mut timeline: Vec<(u64, u64)> = (scenario.fault.iter())
            .filter(|f| f.kind() == FaultKind::LinkCut)
            .filter(mine)
            .map(|f| ((f.at * 1e9) as u64, (f.duration * 1e9) as u64))
            .collect();
        timeline.sort_unstable();
        Self {
            timeline,
            next: 0,
            cut: None,
            uav: own.first().copied().unwrap_or(NO_UAV),
            own,
        }
    }

    /// Whether an injected command is a cut of this tunnel's link.
    pub fn is_mine(&self, c: &FaultCommand) -> bool {
        let cut = c.kind == FaultKind::LinkCut.code() && c.source == fault_source::INJECT;
        cut && if self.own.is_empty() {
            c.uav == NO_UAV
        } else {
            self.own.contains(&c.uav)
        }
    }

    /// Starts an injected cut of `duration_ns` at `now` (its sim time `sim`, if known).
    pub fn inject(&mut self, now: u64, sim: Option<u64>, duration_ns: u64) -> News {
        self.begin(Cut {
            from_ns: now,
            until_ns: now + duration_ns,
            at_sim_ns: sim.unwrap_or(0),
        })
    }

    /// Whether the link is cut at `now`, with the news of a cut that starts or ends; `sim` is
    /// the sim time of the newest state this side has seen.
    pub fn step(&mut self, now: u64, sim: Option<u64>) -> (bool, Option<News>) {
        if let (Some(sim), Some(&(at, dur))) = (sim, self.timeline.get(self.next)) {
            if sim >= at {
                self.next += 1;
                let start = now.saturating_sub(sim - at);
                let news = self.begin(Cut {
                    from_ns: now,
                    until_ns: (start + dur).max(now),
                    at_sim_ns: at,
                });
                return (true, Some(news));
            }
        }
        let Some(c) = self.cut else {
            return (false, None);
        };
        if now < c.until_ns {
            return (true, None);
        }
        self.cut = None;
        let duration_ns = c.until_ns - c.from_ns;
        let up = Lifecycle::LinkUp {
            uav: self.uav,
            at_ns: c.at_sim_ns + duration_ns,
            duration_ns,
        };
        (false, Some(up))
    }

    fn begin(&mut self, c: Cut) -> News {
        self.cut = Some(c);
        Lifecycle::LinkDown {
            uav: self.uav,
            at_ns: c.at_sim_ns,
            duration_ns: c.until_ns - c.from_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;

    const S: u64 = 1_000_000_000;

    fn scenario() -> Scenario {
        let text = "[timing]\nmode = \"realtime\"\nduration = 60.0\n\
            [[deploy.host]]\nname = \"sim\"\nplant = true\nendpoint = \"tcp/127.0.0.1:7447\"\n\
            [[deploy.host]]\nname = \"u1\"\nagents = [1]\n\
            [[deploy.host]]\nname = \"u2\"\nagents = [2]\n\
            [[fault]]\nat = 20.0\nduration = 1.0\nuav = 1\nkind = \"link_cut\"\n\
            [[fault]]\nat = 30.0\nduration = 2.0\nkind = \"link_cut\"\n";
        ScenarioSource::from_str("c.toml", text)
            .unwrap()
            .load()
            .unwrap()
    }

    #[test]
    fn each_tunnel_takes_the_cuts_of_its_own_link() {
        let s = scenario();
        let (mut plant, mut u1, mut u2) = (Cuts::of(&s, 0), Cuts::of(&s, 1), Cuts::of(&s, 2));
        // UAV 1's host is cut at 20 s for 1 s; the others carry on.
        let t0 = 100 * S;
        assert_eq!(u1.step(t0, Some(19 * S)), (false, None));
        let (cut, news) = u1.step(t0 + S, Some(20 * S));
        assert!(cut);
        assert_eq!(
            news,
            Some(Lifecycle::LinkDown {
                uav: 1,
                at_ns: 20 * S,
                duration_ns: S
            })
        );
        assert_eq!(plant.step(t0 + S, Some(20 * S)), (false, None));
        assert_eq!(u2.step(t0 + S, Some(20 * S)), (false, None));
        assert_eq!(u1.step(t0 + S + S / 2, Some(20 * S)), (true, None));
        let (cut, news) = u1.step(t0 + 2 * S, Some(21 * S));
        assert!(!cut);
        assert!(matches!(news, Some(Lifecycle::LinkUp { uav: 1, .. })));
        // Every link at 30 s: the plant host's tunnel alone.
        let (cut, news) = plant.step(t0 + 12 * S, Some(30 * S));
        assert!(cut && matches!(news, Some(Lifecycle::LinkDown { uav: NO_UAV, .. })));
        assert_eq!(u2.step(t0 + 12 * S, Some(30 * S)), (false, None));
    }

    #[test]
    fn an_injection_is_taken_by_the_tunnel_it_names() {
        let s = scenario();
        let (plant, u1) = (Cuts::of(&s, 0), Cuts::of(&s, 1));
        let cmd = |uav| FaultCommand {
            kind: FaultKind::LinkCut.code(),
            uav,
            source: fault_source::INJECT,
            ..FaultCommand::default()
        };
        assert!(plant.is_mine(&cmd(NO_UAV)) && !plant.is_mine(&cmd(1)));
        assert!(u1.is_mine(&cmd(1)) && !u1.is_mine(&cmd(NO_UAV)) && !u1.is_mine(&cmd(2)));
    }
}
