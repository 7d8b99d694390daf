//! The deadline book (docs/ARCHITECTURE.md §3): every release of every agent decided met or
//! missed from the plant's own samples, with the response, round-trip and transport times, and
//! the plant's lateness. It is the monitor's: the agents and the plant only stamp what the book
//! reads. The figures it produces (`TimingSummary` and its parts) and the counters of one loop
//! (`LoopStats`) are `encircle_runtime::timing`'s, which the record also reads.

use encircle_runtime::msg::{flags, Setpoint, SwarmState, UavState, NO_SETPOINT};
use encircle_runtime::timing::{
    AgentTimingSummary, LatencyHistogram, LatencySummary, Loop, LoopStats, PlantTimingSummary,
    Release, ReleaseGrid, TimingSummary, KEPT_MISSES,
};

/// One agent's timing.
pub struct AgentTiming {
    pub mpc: LoopStats,
    pub inner: LoopStats,
    pub solve: LatencyHistogram,
    /// Setpoints the plant discarded on purpose (an injected `setpoint_drop`), summed over plant
    /// restarts.
    pub dropped_setpoints: u64,
    /// State samples in which the UAV was removed: no release is counted for them.
    pub removed_ticks: u64,
    /// [`SetpointKind::Skip`](encircle_runtime::msg::SetpointKind::Skip) answers received: not responses.
    pub skips: u64,
    /// State publish → the monitor's receipt of the setpoint, both on the plant host's clock
    /// (the monitor runs beside the plant): a round trip that does not depend on two hosts'
    /// clocks agreeing.
    pub round_trip: LatencyHistogram,
    /// The round trip less the agent's own time (its wake-up to its publish, a duration on its
    /// own clock): what the transport (shared memory, or the link and the tunnels) took.
    pub transport: LatencyHistogram,
    /// The agent runs on the far side of a link: its response times are round trips.
    pub far: bool,
    /// Open MPC releases (tick, the plant's publish time of that tick), oldest first; at most
    /// `pending_len` are in use.
    pending: [(u64, u64); 8],
    pending_len: usize,
    /// Whether the UAV was removed (or not active) in the previous sample.
    was_removed: bool,
    /// `UavState::dropped_setpoints` in the previous sample.
    last_dropped: u32,
}

/// What one plant sample decides releases against, computed once per sample by
/// [`DeadlineBook::on_state`].
struct Sample {
    /// The sample's tick j.
    tick: u64,
    /// The plant's publish time of the sample.
    publish_ns: u64,
    /// Realtime samples have windows that the plant can cut short; lockstep ones do not.
    realtime: bool,
    /// The plant period T, ns.
    tick_ns: u64,
    /// The MPC deadline D, in plant ticks.
    deadline_ticks: u64,
    /// The sample of tick j − 1 was seen, so inner release j − 1 can be decided.
    contiguous: bool,
    /// The plant published this sample less than half a period after tick j − 1's.
    inner_cut: bool,
    /// Tick j may open MPC releases (it is not the run's end sample, nor a sample of a tactic
    /// that is waiting): it opens one for each UAV whose grid it is on.
    opens_control: bool,
    grid: ReleaseGrid,
    /// The tactic is not running (`run_flags::WAITING`): no MPC release is owed.
    waiting: bool,
}

impl Sample {
    /// Whether the plant published this sample less than `ticks` periods (less half a period)
    /// after a sample it published at `since_ns`: a window the plant cut short.
    fn cut_short(&self, since_ns: u64, ticks: u64) -> bool {
        self.realtime
            && since_ns > 0
            && self.publish_ns.saturating_sub(since_ns) + self.tick_ns / 2 < ticks * self.tick_ns
    }
}

impl AgentTiming {
    /// Accounts for UAV `uav`'s entry `u` of `sample`, in the order the deadlines are defined:
    /// the injected drops, inner release j − 1, the open MPC releases, then the release j opens.
    fn on_sample(
        &mut self,
        uav: usize,
        u: &UavState,
        sample: &Sample,
        on_release: &mut impl FnMut(Release),
    ) {
        // Injected drops: a cumulative count, which restarts with a restarted plant.
        let d = u.dropped_setpoints;
        self.dropped_setpoints += u64::from(if d >= self.last_dropped {
            d - self.last_dropped
        } else {
            d
        });
        self.last_dropped = d;
        let removed = !u.has(flags::ACTIVE) || u.has(flags::REMOVED);
        if removed {
            self.removed_ticks += 1;
        }
        // Inner loop: release j − 1, decided only if its sample was seen, and only if the UAV
        // was in the formation when it was released.
        if sample.contiguous && !self.was_removed {
            let j = sample.tick;
            let met = u.setpoint_tick != NO_SETPOINT && u.setpoint_tick + 1 >= j;
            self.inner.count(met, sample.inner_cut, j - 1);
            on_release(Release {
                uav,
                loop_: Loop::Inner,
                tick: j - 1,
                met,
                plant_late: !met && sample.inner_cut,
            });
        }
        self.was_removed = removed;
        self.close_mpc(uav, u, sample, on_release);
        if sample.waiting {
            // The tactic stopped: what is still open is owed no more (neither met nor missed).
            self.pending_len = 0;
        }
        if sample.opens_control && sample.grid.on_grid(uav, sample.tick) && !removed {
            self.open_mpc(uav, sample, on_release);
        }
    }

    /// MPC loop: closes the open releases that the plant now holds, or whose deadline passed.
    fn close_mpc(
        &mut self,
        uav: usize,
        u: &UavState,
        sample: &Sample,
        on_release: &mut impl FnMut(Release),
    ) {
        let held = (u.setpoint_mpc_tick != NO_SETPOINT).then_some(u.setpoint_mpc_tick);
        let mut keep = 0;
        for p in 0..self.pending_len {
            let (k, released_ns) = self.pending[p];
            let met = held.is_some_and(|m| m >= k);
            if met || sample.tick >= k + sample.deadline_ticks {
                let late = !met && sample.cut_short(released_ns, sample.deadline_ticks);
                self.mpc.count(met, late, k);
                on_release(Release {
                    uav,
                    loop_: Loop::Mpc,
                    tick: k,
                    met,
                    plant_late: late,
                });
            } else {
                self.pending[keep] = self.pending[p];
                keep += 1;
            }
        }
        self.pending_len = keep;
    }

    /// Opens the MPC release of the sample's tick.
    fn open_mpc(&mut self, uav: usize, sample: &Sample, on_release: &mut impl FnMut(Release)) {
        if self.pending_len == self.pending.len() {
            // More open releases than the deadline allows: the oldest counts as missed.
            let (k, _) = self.pending[0];
            self.mpc.count(false, false, k);
            on_release(Release {
                uav,
                loop_: Loop::Mpc,
                tick: k,
                met: false,
                plant_late: false,
            });
            self.pending.copy_within(1.., 0);
            self.pending_len -= 1;
        }
        self.pending[self.pending_len] = (sample.tick, sample.publish_ns);
        self.pending_len += 1;
    }
}

/// The deadline bookkeeping of a run (docs/ARCHITECTURE.md §3), decided from the plant's own
/// samples: the sample of tick j tells which setpoint the plant had taken when it published j.
///
/// - Inner loop: the release of tick k met its deadline iff the sample of k + 1 shows a setpoint
///   based on a tick ≥ k.
/// - MPC loop: the release of control tick k met its deadline iff a sample up to tick k + D/T shows
///   the plant holding an MPC solution of release k or later (an agent that woke late and read a
///   newer sample answers with a fresher solution); otherwise it is a miss, whether its setpoint
///   came late or never.
///
/// A miss is **plant-late** when the plant cut its window short: in realtime, it published the
/// deadline's sample less than the deadline minus half a period after the release's sample. That
/// happens when the plant (or the whole host) stalls and then publishes the ticks it owes back to
/// back; no agent could have met it. Plant-late misses are counted within `misses` and apart,
/// so that [`TimingSummary::violations`] holds the agents to the releases they had time for and
/// the plant to its own overruns.
///
/// A UAV that is removed (declared dead) opens no release while removed, so a dead agent's
/// silence after its removal is not counted against it; its releases from before the removal
/// (failsafe but not yet removed) are still decided, and count as misses when unanswered.
///
/// Response times (state publish → setpoint publish) come from the setpoints; a
/// [`SetpointKind::Skip`](encircle_runtime::msg::SetpointKind::Skip) is not a response. All memory is
/// allocated in [`DeadlineBook::new`].
pub struct DeadlineBook {
    pub agents: Vec<AgentTiming>,
    grid: ReleaseGrid,
    deadline_ticks: u64,
    tick_ns: u64,
    pub lateness: LatencyHistogram,
    pub overruns: u64,
    pub ticks: u64,
    pub unseen_ticks: u64,
    /// Releases due in the unseen ticks, over all agents.
    pub unseen_mpc_releases: u64,
    pub unseen_inner_releases: u64,
    /// The first gaps of unseen ticks, `[first, last]`, and how many gaps there were.
    first_unseen: [[u64; 2]; KEPT_MISSES],
    unseen_gaps: usize,
    last_tick: Option<u64>,
    /// The plant's publish time of the last sample.
    last_publish_ns: u64,
}

impl DeadlineBook {
    pub fn new(n: usize, grid: ReleaseGrid, deadline_ticks: u64, tick_ns: u64) -> Self {
        Self {
            agents: (0..n)
                .map(|_| AgentTiming {
                    mpc: LoopStats::new(),
                    inner: LoopStats::new(),
                    solve: LatencyHistogram::with_precision(10_000_000_000, 2),
                    round_trip: LatencyHistogram::with_precision(10_000_000_000, 2),
                    transport: LatencyHistogram::with_precision(10_000_000_000, 2),
                    far: false,
                    dropped_setpoints: 0,
                    removed_ticks: 0,
                    skips: 0,
                    pending: [(0, 0); 8],
                    pending_len: 0,
                    was_removed: false,
                    last_dropped: 0,
                })
                .collect(),
            grid,
            deadline_ticks: deadline_ticks.max(1),
            tick_ns,
            lateness: LatencyHistogram::new(10_000_000_000),
            overruns: 0,
            ticks: 0,
            unseen_ticks: 0,
            unseen_mpc_releases: 0,
            unseen_inner_releases: 0,
            first_unseen: [[0; 2]; KEPT_MISSES],
            unseen_gaps: 0,
            last_tick: None,
            last_publish_ns: 0,
        }
    }

    /// Accounts for the state sample `s`, and calls `on_release` for every release it decides.
    pub fn on_state(&mut self, s: &SwarmState, mut on_release: impl FnMut(Release)) {
        let sample = self.advance(s);
        for (i, u) in s.active().iter().enumerate().take(self.agents.len()) {
            self.agents[i].on_sample(i, u, &sample, &mut on_release);
        }
    }

    /// The plant's side of sample `s`: its wake-up lateness, the ticks the monitor did not see,
    /// and what the agents' releases are decided against.
    fn advance(&mut self, s: &SwarmState) -> Sample {
        let j = s.tick;
        // Realtime samples carry their ideal time; lockstep ones do not, and have no windows.
        let realtime = s.ideal_ns > 0;
        if realtime && s.wake_ns >= s.ideal_ns {
            let late = s.wake_ns - s.ideal_ns;
            self.lateness.record(late);
            if late > self.tick_ns {
                self.overruns += 1;
            }
        }
        let contiguous = self.last_tick.is_some_and(|t| j == t + 1);
        if let Some(t) = self.last_tick.filter(|t| j > t + 1) {
            self.count_unseen(t + 1, j - 1);
        }
        self.last_tick = Some(j);
        let mut sample = Sample {
            tick: j,
            publish_ns: s.publish_ns,
            realtime,
            tick_ns: self.tick_ns,
            deadline_ticks: self.deadline_ticks,
            contiguous,
            inner_cut: false,
            opens_control: !s.is_end() && !s.is_waiting(),
            grid: self.grid,
            waiting: s.is_waiting(),
        };
        sample.inner_cut = contiguous && sample.cut_short(self.last_publish_ns, 1);
        self.last_publish_ns = s.publish_ns;
        self.ticks += 1;
        sample
    }

    /// Ticks `first..=last` were published but never seen: every agent had an inner release in
    /// each, and an MPC release in each on the control grid.
    fn count_unseen(&mut self, first: u64, last: u64) {
        let agents = self.agents.len() as u64;
        let grid = self.grid;
        let control: u64 = (0..self.agents.len())
            .map(|i| grid.count(i, first, last))
            .sum();
        self.unseen_ticks += last - first + 1;
        if let Some(gap) = self.first_unseen.get_mut(self.unseen_gaps) {
            *gap = [first, last];
        }
        self.unseen_gaps += 1;
        self.unseen_inner_releases += (last - first + 1) * agents;
        self.unseen_mpc_releases += control;
    }

    /// The round trip of setpoint `sp` received at `recv_ns` (state publish → receipt, on the
    /// plant host's clock) and the transport's share of it (the round trip less the agent's own
    /// wake-up → publish, a duration on its clock); `None` for a skip or a setpoint without a
    /// state stamp.
    pub fn round_trip(sp: &Setpoint, recv_ns: u64) -> Option<(u64, u64)> {
        if sp.is_skip() || sp.state_publish_ns == 0 {
            return None;
        }
        let rt = recv_ns.checked_sub(sp.state_publish_ns)?;
        let own = sp.publish_ns.saturating_sub(sp.release_ns);
        Some((rt, rt.saturating_sub(own)))
    }

    /// The round trip and the transport's share of the agents of `uavs` taken together (a
    /// host's), for the run's summary.
    pub fn merged_round_trip(&self, uavs: &[usize]) -> (LatencySummary, LatencySummary) {
        let agents = || uavs.iter().filter_map(|&u| self.agents.get(u));
        (
            LatencyHistogram::merged(agents().map(|a| &a.round_trip)),
            LatencyHistogram::merged(agents().map(|a| &a.transport)),
        )
    }

    /// Marks the agents of `uavs` as running on the far side of a link.
    pub fn set_far(&mut self, uavs: &[usize]) {
        for &u in uavs {
            if let Some(a) = self.agents.get_mut(u) {
                a.far = true;
            }
        }
    }

    /// Accounts for one setpoint, which the monitor received at `recv_ns` (its clock, the
    /// plant's host's); returns its response time: state publish → setpoint publish, or for an
    /// agent on the far side of a link (another host's clock), the round trip. A
    /// [`SetpointKind::Skip`](encircle_runtime::msg::SetpointKind::Skip) carries no command: it is counted,
    /// and is not a response.
    pub fn on_setpoint(&mut self, sp: &Setpoint, recv_ns: u64) -> Option<u64> {
        let a = self.agents.get_mut(sp.uav as usize)?;
        if sp.is_skip() {
            a.skips += 1;
            return None;
        }
        if sp.state_publish_ns == 0 {
            return None;
        }
        let round_trip = Self::round_trip(sp, recv_ns);
        if let Some((rt, transport)) = round_trip {
            a.round_trip.record(rt);
            a.transport.record(transport);
        }
        let round_trip = round_trip.map(|(rt, _)| rt);
        let response = if a.far {
            round_trip?
        } else {
            sp.publish_ns.checked_sub(sp.state_publish_ns)?
        };
        if sp.is_mpc() {
            a.mpc.response.record(response);
            a.solve.record(sp.solve_ns);
        } else {
            a.inner.response.record(response);
        }
        Some(response)
    }

    pub fn summary(&self) -> TimingSummary {
        let agents: Vec<AgentTimingSummary> = self
            .agents
            .iter()
            .enumerate()
            .map(|(uav, a)| AgentTimingSummary {
                uav,
                mpc: a.mpc.summary(),
                inner: a.inner.summary(),
                solve: a.solve.summary(),
                round_trip: a.round_trip.summary(),
                transport: a.transport.summary(),
                far: a.far,
                dropped_setpoints: a.dropped_setpoints,
                removed_ticks: a.removed_ticks,
                skips: a.skips,
            })
            .collect();
        TimingSummary {
            mpc_releases: agents.iter().map(|a| a.mpc.releases).sum(),
            mpc_misses: agents.iter().map(|a| a.mpc.misses).sum(),
            inner_releases: agents.iter().map(|a| a.inner.releases).sum(),
            inner_misses: agents.iter().map(|a| a.inner.misses).sum(),
            dropped_setpoints: agents.iter().map(|a| a.dropped_setpoints).sum(),
            unseen_mpc_releases: self.unseen_mpc_releases,
            unseen_inner_releases: self.unseen_inner_releases,
            agents,
            plant: PlantTimingSummary {
                ticks: self.ticks,
                lateness: self.lateness.summary(),
                overruns: self.overruns,
                unseen_ticks: self.unseen_ticks,
                first_unseen: self.first_unseen[..self.unseen_gaps.min(KEPT_MISSES)].to_vec(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use encircle_runtime::msg::{SetpointKind, MAX_UAVS};
    use encircle_runtime::timing::Contract;

    fn state(tick: u64, sp_ticks: &[(u64, u64)]) -> Box<SwarmState> {
        let mut s = Box::new(SwarmState::default());
        s.tick = tick;
        s.n = sp_ticks.len() as u32;
        for (i, (t, m)) in sp_ticks.iter().enumerate() {
            s.uavs[i].flags = flags::ACTIVE;
            s.uavs[i].setpoint_tick = *t;
            s.uavs[i].setpoint_mpc_tick = *m;
        }
        assert!(sp_ticks.len() <= MAX_UAVS);
        s
    }

    #[test]
    fn a_stalled_agent_misses_exactly_its_stalled_releases() {
        // Two agents, 10 ticks per control period, D = 10 ticks. Agent 1 stalls over ticks
        // 20..=69: its newest setpoint stays the one of tick 19 (MPC release 10).
        let mut book = DeadlineBook::new(2, ReleaseGrid::aligned(10), 10, 10_000_000);
        let mut missed = Vec::new();
        for j in 0..=120u64 {
            let ok = (j.saturating_sub(1), (j.saturating_sub(1) / 10) * 10);
            let agent1 = if (21..=70).contains(&j) { (19, 10) } else { ok };
            let s = if j == 0 {
                state(0, &[(NO_SETPOINT, NO_SETPOINT); 2])
            } else {
                state(j, &[ok, agent1])
            };
            book.on_state(&s, |r| {
                if !r.met {
                    missed.push(r)
                }
            });
        }
        let t = book.summary();
        assert_eq!(t.agents[0].inner.misses, 0);
        assert_eq!(t.agents[0].mpc.misses, 0);
        assert_eq!(t.agents[1].inner.misses, 50, "{missed:?}");
        // Releases 20, 30, 40, 50 and 60 were never answered in time.
        assert_eq!(t.agents[1].mpc.misses, 5, "{missed:?}");
        assert_eq!(t.agents[1].mpc.first_misses, vec![20, 30, 40, 50, 60]);
        assert_eq!(t.agents[0].inner.releases, 120);
        assert_eq!(
            t.agents[0].mpc.releases, 12,
            "releases 0..=110 decided by tick 120"
        );
        let c = Contract::default();
        let v = t.violations(&c, 0.01);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v[0].contains("agent 1") && v[0].contains("0.20"), "{v:?}");
    }

    #[test]
    fn spread_releases_are_decided_on_each_uavs_own_grid() {
        // Three agents on a spread grid, D = 10 ticks. Agents 0 and 1 answer each of their own
        // releases one tick later; agent 2 answers its inner loop but never solves after tick
        // 0, so it misses every release of its own grid (phase 2) after that.
        let grid = ReleaseGrid::spread(10);
        let mut book = DeadlineBook::new(3, grid, 10, 10_000_000);
        let own = |i: usize, j: u64| {
            let k = j - 1;
            // The newest release at or before k on i's grid (tick 0 for the first, at once).
            let p = grid.phase(i);
            let m = if k < p { 0 } else { (k - p) / 10 * 10 + p };
            (k, m)
        };
        let mut missed = Vec::new();
        for j in 0..=60u64 {
            let s = if j == 0 {
                state(0, &[(NO_SETPOINT, NO_SETPOINT); 3])
            } else {
                state(j, &[own(0, j), own(1, j), (j - 1, 0)])
            };
            book.on_state(&s, |r| {
                if !r.met && r.loop_ == Loop::Mpc {
                    missed.push((r.uav, r.tick))
                }
            });
        }
        let t = book.summary();
        assert_eq!((t.agents[0].mpc.misses, t.agents[1].mpc.misses), (0, 0));
        assert_eq!(
            t.agents[1].mpc.releases, 6,
            "releases 1, 11, .., 51, each met at once"
        );
        assert_eq!(
            t.agents[2].mpc.first_misses,
            vec![2, 12, 22, 32, 42],
            "{missed:?}"
        );
        // Ticks 25..=34 unseen: each UAV owes one release of its own (30, 31 and 32).
        let mut gap = DeadlineBook::new(3, grid, 10, 10_000_000);
        gap.count_unseen(25, 34);
        assert_eq!(gap.unseen_mpc_releases, 3);
        gap.count_unseen(36, 39);
        assert_eq!(gap.unseen_mpc_releases, 3, "no UAV of phase 6..=9 among 3");
    }

    #[test]
    fn no_mpc_release_is_owed_while_the_tactic_waits() {
        use encircle_runtime::msg::run_flags::WAITING;
        // One agent; waiting over ticks 0..30, encircling 30..58, stopped 58..90 (the STOP
        // comes with release 50 open and unanswered), encircling again from 90.
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        let mut misses = Vec::new();
        for j in 0..=120u64 {
            let waiting = j < 30 || (58..90).contains(&j);
            // The hover holds no MPC solution; the MPC answers each release at once, except
            // release 50, which is never answered.
            let mpc = match j {
                ..=30 | 59..=90 => NO_SETPOINT,
                51..=58 => 40,
                _ => (j - 1) / 10 * 10,
            };
            let mut s = state(j, &[(j.saturating_sub(1), mpc)]);
            if waiting {
                s.run_flags |= WAITING;
            }
            book.on_state(&s, |r| {
                if !r.met {
                    misses.push((r.loop_, r.tick));
                }
            });
        }
        let t = book.summary();
        // Releases 30, 40 and 90..=110 decided (120 still open); 50 was cut by the STOP, and
        // the waiting samples opened none.
        assert_eq!(t.agents[0].mpc.releases, 5, "{misses:?}");
        assert_eq!(t.agents[0].mpc.misses, 0, "{misses:?}");
        // The inner loop is owed every tick, waiting or not.
        assert_eq!(t.agents[0].inner.releases, 120);
    }

    /// A realtime sample of tick `tick`, published at `publish_ms`, ideal at `ideal_ms`.
    fn timed(tick: u64, sp: (u64, u64), publish_ms: u64, ideal_ms: u64) -> Box<SwarmState> {
        let mut s = state(tick, &[sp]);
        s.publish_ns = publish_ms * 1_000_000;
        s.wake_ns = s.publish_ns;
        s.ideal_ns = ideal_ms * 1_000_000;
        s
    }

    #[test]
    fn a_fresher_solution_meets_an_earlier_release() {
        // The agent woke late and first read tick 2: its solution of tick 2 is held by tick 3,
        // within release 0's deadline. Release 10 is answered by nothing newer than 2: missed.
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        for j in 0..=25u64 {
            let sp = match j {
                0..=2 => (NO_SETPOINT, NO_SETPOINT),
                _ => (j - 1, 2),
            };
            book.on_state(&timed(j, sp, 10 * j + 1, 10 * j), |_| {});
        }
        let t = book.summary();
        assert_eq!(t.agents[0].mpc.releases, 2, "releases 0 and 10");
        assert_eq!(t.agents[0].mpc.misses, 1);
        assert_eq!(t.agents[0].mpc.first_misses, vec![10]);
        assert_eq!(t.agents[0].mpc.plant_late, 0, "the plant was on time");
    }

    #[test]
    fn misses_in_a_plant_catch_up_burst_are_plant_late() {
        // The plant stalls 35 ms after tick 4, then publishes ticks 5..=8 back to back: nobody
        // could answer 5, 6 or 7 before the next sample. Release 4 had its full window (it is
        // decided by the sample of 5, published 39 ms after it, late as the agent is): its miss
        // is the agent's. Ticks 11..=12 miss with the plant on time: the agent's too.
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        let mut late = Vec::new();
        for j in 0..=20u64 {
            let publish = match j {
                5..=8 => 85 + (j - 5),
                _ => 10 * j + 1,
            };
            let sp = match j {
                0 => (NO_SETPOINT, NO_SETPOINT),
                5..=8 | 12 | 13 => (3, 0),
                _ => (j - 1, (j - 1) / 10 * 10),
            };
            book.on_state(&timed(j, sp, publish, 10 * j), |r| {
                if !r.met {
                    late.push((r.tick, r.plant_late));
                }
            });
        }
        assert_eq!(
            late,
            vec![
                (4, false),
                (5, true),
                (6, true),
                (7, true),
                (11, false),
                (12, false)
            ]
        );
        let t = book.summary();
        assert_eq!(
            (t.agents[0].inner.misses, t.agents[0].inner.plant_late),
            (6, 3)
        );
        assert_eq!(t.agents[0].inner.agent_misses(), 3);
        assert_eq!(
            t.plant.overruns, 3,
            "ticks 5, 6 and 7 woke more than 10 ms late"
        );
        // The contract: 3 agent misses of 20 inner releases break a rate of 0.001; 3 overruns of
        // 21 ticks break the plant's 1 in 100.
        let v = t.violations(&Contract::default(), 0.01);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(
            v[0].starts_with(
                "agent 0: 3 of 20 inner-loop releases missed (allowed 0) (3 more plant-late)"
            ),
            "{v:?}"
        );
        assert!(v[1].starts_with("plant: 3 of 21 ticks"), "{v:?}");
        assert!(
            v[1].contains("cut 0 MPC and 3 inner-loop windows short"),
            "{v:?}"
        );
        let lenient = Contract {
            max_inner_miss_rate: 0.2,
            max_plant_overrun_rate: 0.2,
            ..Contract::default()
        };
        assert!(t.violations(&lenient, 0.01).is_empty());
    }

    #[test]
    fn lockstep_misses_are_never_plant_late() {
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        for j in 0..=12u64 {
            // Lockstep samples carry no ideal time, and are published microseconds apart.
            let mut s = state(j, &[(NO_SETPOINT, NO_SETPOINT)]);
            s.publish_ns = 1_000 + j * 1_000;
            book.on_state(&s, |_| {});
        }
        let t = book.summary();
        assert_eq!(t.agents[0].inner.misses, 12);
        assert_eq!(t.agents[0].inner.plant_late, 0);
        assert_eq!(t.agents[0].mpc.plant_late, 0);
    }

    #[test]
    fn late_answers_and_lost_samples() {
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        book.on_state(&state(0, &[(NO_SETPOINT, NO_SETPOINT)]), |_| {});
        // The answer to tick 0 arrives only after tick 1 was published: a miss, though it came.
        book.on_state(&state(1, &[(NO_SETPOINT, NO_SETPOINT)]), |_| {});
        book.on_state(&state(2, &[(0, 0)]), |_| {});
        // Ticks 3..=4 unseen by the monitor: not decided, counted as unseen.
        book.on_state(&state(5, &[(4, 0)]), |_| {});
        let t = book.summary();
        assert_eq!(t.agents[0].inner.releases, 2);
        assert_eq!(t.agents[0].inner.misses, 2, "ticks 0 and 1");
        assert_eq!(
            t.agents[0].mpc.misses, 0,
            "release 0 is held by tick 2, within D"
        );
        assert_eq!(t.plant.unseen_ticks, 2);
        assert_eq!(t.plant.first_unseen, vec![[3, 4]]);
        assert_eq!((t.unseen_inner_releases, t.unseen_mpc_releases), (2, 0));
    }

    #[test]
    fn releases_due_in_unseen_ticks_are_counted_and_fail_the_check() {
        // Two agents, a control tick every 10: ticks 8..=21 are never seen, with the control
        // ticks 10 and 20 among them.
        let mut book = DeadlineBook::new(2, ReleaseGrid::aligned(10), 10, 10_000_000);
        let none = [(NO_SETPOINT, NO_SETPOINT); 2];
        book.on_state(&state(7, &none), |_| {});
        book.on_state(&state(22, &none), |_| {});
        let t = book.summary();
        assert_eq!(t.plant.unseen_ticks, 14);
        assert_eq!(t.plant.first_unseen, vec![[8, 21]]);
        assert_eq!(t.unseen_inner_releases, 28);
        assert_eq!(t.unseen_mpc_releases, 4);
        let v = t.violations(&Contract::default(), 0.01);
        let unseen = v.iter().find(|l| l.starts_with("monitor:"));
        assert!(
            unseen.is_some_and(|l| l.contains("14 of 16 plant ticks were never seen")
                && l.contains("4 MPC and 28 inner-loop releases")
                && l.contains("first unseen: ticks 8..=21 (t = 0.08 s)")),
            "{v:?}"
        );
    }

    #[test]
    fn response_times_come_from_the_setpoints() {
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        let sp = Setpoint {
            kind: SetpointKind::Mpc as u32,
            state_publish_ns: 1_000,
            publish_ns: 51_000,
            solve_ns: 40_000,
            ..Default::default()
        };
        assert_eq!(book.on_setpoint(&sp, 61_000), Some(50_000));
        let t = book.summary();
        assert_eq!(t.agents[0].mpc.response.count, 1);
        assert!((t.agents[0].solve.p50_ns as f64 - 40_000.0).abs() < 500.0);
    }

    #[test]
    fn a_far_agent_is_timed_by_round_trip_on_the_plant_hosts_clock() {
        // Agent 1 is across a link, its host's clock 5 s ahead: its publish stamp means nothing
        // against the plant's. The round trip (state publish → receipt here) and the agent's own
        // time (release → publish, one clock) do.
        let mut book = DeadlineBook::new(2, ReleaseGrid::aligned(10), 10, 10_000_000);
        book.set_far(&[1]);
        let near = Setpoint {
            uav: 0,
            kind: SetpointKind::Inner as u32,
            state_publish_ns: 1_000_000,
            release_ns: 1_060_000,
            publish_ns: 1_100_000,
            ..Default::default()
        };
        let skew = 5_000_000_000;
        let far = Setpoint {
            uav: 1,
            release_ns: skew + 3_000_000,
            publish_ns: skew + 3_040_000,
            ..near
        };
        assert_eq!(book.on_setpoint(&near, 1_150_000), Some(100_000));
        assert_eq!(
            book.on_setpoint(&far, 7_000_000),
            Some(6_000_000),
            "a round trip"
        );
        let t = book.summary();
        let (n, f) = (&t.agents[0], &t.agents[1]);
        assert!(!n.far && f.far);
        let close = |a: u64, b: u64| (a as f64 - b as f64).abs() <= b as f64 * 0.01;
        assert!(close(n.round_trip.p50_ns, 150_000), "{:?}", n.round_trip);
        assert!(close(n.transport.p50_ns, 110_000), "{:?}", n.transport);
        assert!(close(f.round_trip.p50_ns, 6_000_000), "{:?}", f.round_trip);
        assert!(close(f.transport.p50_ns, 5_960_000), "{:?}", f.transport);
        assert!(close(f.inner.response.p50_ns, 6_000_000));
    }

    #[test]
    fn a_removed_uav_accumulates_no_misses_while_removed() {
        // One agent, 10 ticks per control period, D = 10 ticks. It answers every tick until it
        // dies after tick 29 (its newest setpoint stays that of tick 29). The plant removes it at
        // tick 60 and it rejoins (answering again) from tick 100.
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        for j in 0..=150u64 {
            let mut s = if j == 0 {
                state(0, &[(NO_SETPOINT, NO_SETPOINT)])
            } else if (31..=100).contains(&j) {
                state(j, &[(29, 20)])
            } else {
                state(j, &[(j - 1, ((j - 1) / 10) * 10)])
            };
            if (60..100).contains(&j) {
                s.uavs[0].flags |= flags::REMOVED | flags::FAILSAFE;
            } else if (50..60).contains(&j) {
                s.uavs[0].flags |= flags::FAILSAFE;
            }
            book.on_state(&s, |_| {});
        }
        let t = book.summary();
        let a = &t.agents[0];
        // Inner releases 30..=59 were made while it was in the formation: all missed. Releases
        // 60..=99 (removed) are not counted; release 100 is answered by tick 101.
        assert_eq!(a.inner.misses, 30, "{:?}", a.inner.first_misses);
        assert_eq!(a.inner.first_misses[0], 30);
        assert_eq!(a.inner.releases, 150 - 40);
        // MPC releases 30, 40, 50 missed; none opened at 60..=90.
        assert_eq!(a.mpc.misses, 3, "{:?}", a.mpc.first_misses);
        assert_eq!(a.mpc.first_misses, vec![30, 40, 50]);
        assert_eq!(a.removed_ticks, 40);
    }

    #[test]
    fn a_skip_is_not_a_response_and_drops_are_counted_across_plant_restarts() {
        let mut book = DeadlineBook::new(1, ReleaseGrid::aligned(10), 10, 10_000_000);
        let skip = Setpoint {
            kind: SetpointKind::Skip as u32,
            state_publish_ns: 1_000,
            publish_ns: 51_000,
            ..Default::default()
        };
        assert_eq!(book.on_setpoint(&skip, 61_000), None);
        for (j, dropped) in [(0u64, 0u32), (1, 2), (2, 5), (3, 5), (10, 1), (11, 3)] {
            let mut s = state(j, &[(j.saturating_sub(1), 0)]);
            s.uavs[0].dropped_setpoints = dropped;
            book.on_state(&s, |_| {});
        }
        let t = book.summary();
        assert_eq!(t.agents[0].inner.response.count, 0);
        assert_eq!(t.agents[0].skips, 1);
        // 5 before the plant restarted (its count went back to 1), then 3 more.
        assert_eq!(t.agents[0].dropped_setpoints, 8);
        assert_eq!(t.dropped_setpoints, 8);
    }

    #[test]
    fn plant_lateness_and_overruns() {
        let mut book = DeadlineBook::new(0, ReleaseGrid::aligned(10), 10, 10_000_000);
        for (j, late) in [(0u64, 100_000u64), (1, 20_000_000)] {
            let mut s = state(j, &[]);
            s.ideal_ns = 1_000_000_000;
            s.wake_ns = s.ideal_ns + late;
            book.on_state(&s, |_| {});
        }
        let t = book.summary();
        assert_eq!(t.plant.overruns, 1);
        assert_eq!(t.plant.lateness.max_ns, 20_000_000);
    }
}
