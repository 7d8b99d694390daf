//! The faults of a run: the scenario's timeline, the live injections and the `lifecycle` events
//! (process exits and restarts, link and side events), each recorded once, and the recovery of each (docs/ARCHITECTURE.md §5).

use std::collections::BTreeMap;
use std::path::PathBuf;

use encircle_record::metrics::{RecoveryBook, MAX_TRACKED_FAULTS};
use encircle_record::{
    EventClass, EventKind, EventSource, FaultEvent, FaultReport, Reaction, UavRef,
    SUMMARY_REACTIONS,
};
use encircle_runtime::msg::{
    fault_source, FaultCommand, FaultKind, Lifecycle, LifecycleKind, ProcessEnd, NO_UAV, PLANT,
};
use encircle_runtime::scenario::Fault;

/// How long after an injected crash the launcher's report of that process's exit is taken as
/// its consequence rather than a fault of its own, sim ns.
const CRASH_EXPLAINS_NS: u64 = 10_000_000_000;

/// How far ahead of the monitor's sim time a timeline crash may explain a reported exit, ns:
/// the crashed process acted on a sample the monitor has not read yet.
const CRASH_AHEAD_NS: u64 = 1_000_000_000;

/// One fault of the run.
struct FaultEntry {
    /// The injected kind; `None` for a process exit that no injection explains.
    kind: Option<FaultKind>,
    cmd: FaultCommand,
    source: EventSource,
    track: Option<usize>,
    /// False for a plant-side kind the plant does not apply.
    applied: bool,
}

/// The faults of the run: the scenario's timeline, released as sim time reaches each onset, the
/// live ones from the `fault` service, the events of the `lifecycle` service, and what they led
/// to.
pub(crate) struct Faults {
    /// The timeline still to come, by onset.
    timeline: Vec<(FaultKind, FaultCommand)>,
    next: usize,
    /// The scenario's own timeline, to recognise a copy of it sent on the `fault` service.
    scenario: Vec<FaultCommand>,
    entries: Vec<FaultEntry>,
    pub(crate) recovery: RecoveryBook,
    /// Process events and reactions, for the summary (the first SUMMARY_REACTIONS).
    pub(crate) reactions: Vec<FaultEvent>,
    pub(crate) counts: BTreeMap<String, u64>,
    /// Events for the record, with their log time, until the loop takes them.
    pub(crate) out: Vec<(FaultEvent, u64)>,
    /// The hosts (by their first UAV) whose `side_ready` was recorded (each host's launcher
    /// repeats it).
    side_ready: Vec<u32>,
    /// A run over hosts: the host (an index in `deploy.host`) of each UAV's agent; empty for
    /// one host. A host's faults (its crash, a cut of its link) act on all its UAVs.
    host_of: Vec<usize>,
    /// Per UAV: its failsafe entries and exits, for the summary's hosts.
    pub(crate) failsafe: Vec<[u64; 2]>,
    /// The plant's declaration of the plant-side kinds it applies (docs/PROTOCOL.md §3.8): its
    /// file, read once at the first plant-side fault; `None` (tests): every kind is applied.
    declaration: Option<PathBuf>,
    applies: Option<Vec<FaultKind>>,
}

/// Which count of [`Faults::failsafe`] a `kind` moves: entries (0) or exits (1).
fn failsafe_side(kind: EventKind) -> Option<usize> {
    match kind {
        EventKind::Reaction(Reaction::FailsafeEntered) => Some(0),
        EventKind::Reaction(Reaction::FailsafeLeft) => Some(1),
        _ => None,
    }
}

/// Whether faults of `kind` can make an agent miss a deadline by themselves (an exhaustive
/// match: a new kind must be placed here).
fn delays_or_stops(kind: FaultKind) -> bool {
    use FaultKind::*;
    match kind {
        AgentCrash | AgentStall | SetpointDrop | StateDrop | SetpointDelay | StateDelay
        | Garbage | PlantCrash | LinkCut | HostCrash => true,
        SensorNoise | SensorBias | SensorStuck | WindGust => false,
    }
}

fn same_fault(a: &FaultCommand, b: &FaultCommand) -> bool {
    (a.kind, a.uav, a.at_ns, a.duration_ns, a.seed)
        == (b.kind, b.uav, b.at_ns, b.duration_ns, b.seed)
}

impl Faults {
    pub(crate) fn new(timeline: &[Fault]) -> Self {
        let mut cmds: Vec<(FaultKind, FaultCommand)> =
            timeline.iter().map(|f| (f.kind(), f.command())).collect();
        cmds.sort_by_key(|(_, c)| c.at_ns);
        Self {
            scenario: cmds.iter().map(|(_, c)| *c).collect(),
            timeline: cmds,
            next: 0,
            entries: Vec::with_capacity(MAX_TRACKED_FAULTS),
            recovery: RecoveryBook::new(),
            reactions: Vec::new(),
            counts: BTreeMap::new(),
            side_ready: Vec::new(),
            out: Vec::with_capacity(64),
            declaration: None,
            applies: None,
            host_of: Vec::new(),
            failsafe: Vec::new(),
        }
    }

    /// Reads the plant's declaration from `path` (at the first plant-side fault).
    pub(crate) fn declared_in(&mut self, path: PathBuf) {
        self.declaration = Some(path);
    }

    /// Whether the run's plant applies faults of `kind`: every kind that is not plant-side;
    /// a plant-side one if the plant's declaration names it (none when it wrote none).
    fn applied(&mut self, kind: FaultKind) -> bool {
        if !kind.is_plant_side() {
            return true;
        }
        let Some(path) = &self.declaration else {
            return true;
        };
        let applies = self.applies.get_or_insert_with(|| {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            FaultKind::ALL
                .into_iter()
                .filter(|k| text.lines().any(|l| l.trim() == k.name()))
                .collect()
        });
        applies.contains(&kind)
    }

    /// The run's hosts (the host of each of its `n` UAVs' agents), and room for the per-UAV
    /// counts.
    pub(crate) fn with_hosts(mut self, host_of: Vec<usize>, n: usize) -> Self {
        self.host_of = host_of;
        self.failsafe = vec![[0; 2]; n];
        self
    }

    /// Whether fault `c` of `kind` acts on UAV `uav`: a fault of every UAV (or of the plant), of
    /// `uav` itself, or a host's fault of `uav`'s host.
    fn acts_on(&self, kind: FaultKind, c: &FaultCommand, uav: usize) -> bool {
        let host = |u: usize| self.host_of.get(u).copied();
        let whole_host = matches!(kind, FaultKind::HostCrash | FaultKind::LinkCut);
        c.uav == NO_UAV
            || c.uav == PLANT
            || c.uav as usize == uav
            || whole_host && host(c.uav as usize).is_some() && host(c.uav as usize) == host(uav)
    }

    /// Queues `e` for the record (logged at sim time `log_ns`), and keeps a process event or a
    /// reaction for the summary.
    pub(crate) fn emit(&mut self, e: FaultEvent, log_ns: u64) {
        if let (UavRef::One(u), Some(side)) = (e.uav, failsafe_side(e.kind)) {
            if let Some(c) = self.failsafe.get_mut(u as usize) {
                c[side] += 1;
            }
        }
        self.out.push((e.clone(), log_ns));
        if !e.is_injection() {
            match self.counts.get_mut(e.kind.as_ref()) {
                Some(c) => *c += 1,
                None => {
                    self.counts.insert(e.kind.to_string(), 1);
                }
            }
            if self.reactions.len() < SUMMARY_REACTIONS {
                self.reactions.push(e);
            }
        }
    }

    /// A fault starts: into the record, and its recovery window opens.
    fn inject(&mut self, kind: FaultKind, cmd: FaultCommand, source: EventSource, now_ns: u64) {
        let at = cmd.at_ns as f64 / 1e9;
        let mut e = FaultEvent::new(
            now_ns.max(cmd.at_ns) as f64 / 1e9,
            EventClass::Injection,
            kind,
            UavRef::of(cmd.uav),
            source,
        );
        e.at = Some(at);
        e.duration = Some(cmd.duration_ns as f64 / 1e9);
        e.params = Some(cmd.params);
        e.seed = Some(cmd.seed);
        let applied = self.applied(kind);
        if !applied {
            e.applied = Some(false);
        }
        self.emit(e, cmd.at_ns.max(now_ns));
        if applied {
            self.track(Some(kind), cmd, source);
        } else if self.entries.len() < MAX_TRACKED_FAULTS {
            // Listed, without a recovery: it had no effect to recover from.
            self.entries.push(FaultEntry {
                kind: Some(kind),
                cmd,
                source,
                track: None,
                applied: false,
            });
        }
    }

    fn track(&mut self, kind: Option<FaultKind>, cmd: FaultCommand, source: EventSource) {
        if self.entries.len() < MAX_TRACKED_FAULTS {
            let track = self
                .recovery
                .onset(cmd.at_ns as f64 / 1e9, cmd.duration_ns as f64 / 1e9);
            self.entries.push(FaultEntry {
                kind,
                cmd,
                source,
                track,
                applied: true,
            });
        }
    }

    /// Releases the timeline's faults whose onset sim time `t_ns` has reached.
    pub(crate) fn due(&mut self, t_ns: u64) {
        while let Some(&(kind, cmd)) = self
            .timeline
            .get(self.next)
            .filter(|(_, c)| c.at_ns <= t_ns)
        {
            self.next += 1;
            self.inject(kind, cmd, EventSource::Timeline, cmd.at_ns);
        }
    }

    /// A command of `kind` from the `fault` service, received at sim time `now_ns`.
    pub(crate) fn received(&mut self, kind: FaultKind, cmd: &FaultCommand, now_ns: u64) {
        let mut cmd = *cmd;
        if cmd.source == fault_source::TIMELINE {
            if self.scenario.iter().any(|c| same_fault(c, &cmd)) {
                // The launcher's copy of our own timeline.
                return;
            }
            if cmd.at_ns > now_ns {
                let at = self.timeline[self.next..].partition_point(|(_, c)| c.at_ns <= cmd.at_ns);
                self.timeline.insert(self.next + at, (kind, cmd));
                return;
            }
            return self.inject(kind, cmd, EventSource::Timeline, now_ns);
        }
        // A live injection starts now: re-base it to this monitor's sim time.
        cmd.at_ns = now_ns;
        self.inject(kind, cmd, EventSource::Inject, now_ns);
    }

    /// An event of the `lifecycle` service (a launcher's or a tunnel's), received at sim time
    /// `now_ns`.
    pub(crate) fn lifecycle(&mut self, event: Lifecycle, now_ns: u64) {
        let (at_ns, source) = match event {
            Lifecycle::LinkDown { at_ns, .. } | Lifecycle::LinkUp { at_ns, .. } => {
                (at_ns, EventSource::Link)
            }
            Lifecycle::PeerRefused { .. } => (0, EventSource::Link),
            // Repeated by each host's launcher until the plant starts: its first one is the news.
            Lifecycle::SideReady { uav, .. } if self.side_ready.contains(&uav) => return,
            Lifecycle::SideReady { uav, .. } => {
                self.side_ready.push(uav);
                (0, EventSource::Launcher)
            }
            _ => (0, EventSource::Launcher),
        };
        let t_ns = if at_ns > 0 { at_ns } else { now_ns };
        let mut e = FaultEvent::new(
            t_ns as f64 / 1e9,
            EventClass::Process,
            event.kind(),
            UavRef::of(event.uav()),
            source,
        );
        match event {
            Lifecycle::ProcessExit { pid, end, .. } => {
                match end {
                    ProcessEnd::Signal(sig) => e.signal = Some(sig as i32),
                    ProcessEnd::Exit(code) => e.exit_code = Some(code),
                }
                e.pid = Some(pid).filter(|p| *p > 0);
            }
            Lifecycle::ProcessRestart { pid, .. } => e.pid = Some(pid).filter(|p| *p > 0),
            _ => {}
        }
        self.emit(e, t_ns);
        if let Lifecycle::ProcessExit { uav, pid, end } = event {
            self.exited(uav, pid, end, t_ns);
        }
    }

    /// A process of `uav` (or [`PLANT`]) ended at sim time `t_ns`: unless it exited cleanly or an
    /// injected crash explains it, it is a fault of its own.
    fn exited(&mut self, uav: u32, pid: u32, end: ProcessEnd, t_ns: u64) {
        let crash = if uav == PLANT {
            FaultKind::PlantCrash
        } else {
            FaultKind::AgentCrash
        };
        let released = self.entries.iter().filter_map(|f| Some((f.kind?, &f.cmd)));
        // The crash's sample may not have reached this monitor yet when the launcher reports.
        let coming = self.timeline[self.next..]
            .iter()
            .take_while(|(_, c)| c.at_ns <= t_ns + CRASH_AHEAD_NS)
            .map(|(k, c)| (*k, c));
        let host = |u: u32| self.host_of.get(u as usize).copied();
        let explained = released.chain(coming).any(|(kind, c)| {
            let whose = (kind == crash && c.uav == uav)
                || (kind == FaultKind::HostCrash
                    && host(c.uav).is_some()
                    && host(c.uav) == host(uav));
            whose
                && c.at_ns <= t_ns + CRASH_AHEAD_NS
                && t_ns.saturating_sub(c.at_ns) <= CRASH_EXPLAINS_NS
        });
        // The record's params of an exit: the signal (or −exit status) and the pid.
        let code = match end {
            ProcessEnd::Signal(sig) => f64::from(sig),
            ProcessEnd::Exit(code) => -f64::from(code),
        };
        if code != 0.0 && !explained {
            let cmd = FaultCommand {
                uav,
                at_ns: t_ns,
                params: [code, f64::from(pid), 0.0, 0.0],
                ..FaultCommand::default()
            };
            self.track(None, cmd, EventSource::Launcher);
        }
    }

    /// Every fault with its recovery.
    /// The first fault known so far that delays or drops messages or stops an agent (not one
    /// that moves a vehicle or its sensors) and acts on UAV `uav` at sim time `t_ns`: its window
    /// is `[at, at + duration]`, or from `at` on for one without a duration (a crash).
    pub(crate) fn timing_fault(&self, uav: usize, t_ns: u64) -> Option<FaultKind> {
        self.entries.iter().find_map(|e| {
            let kind = e.kind.filter(|k| delays_or_stops(*k))?;
            let c = &e.cmd;
            let on_uav = self.acts_on(kind, c, uav);
            let end = match c.duration_ns {
                0 => u64::MAX,
                d => c.at_ns.saturating_add(d),
            };
            (on_uav && (c.at_ns..=end).contains(&t_ns)).then_some(kind)
        })
    }

    pub(crate) fn reports(&self) -> Vec<FaultReport> {
        let rec = self.recovery.results();
        self.entries
            .iter()
            .map(|f| FaultReport {
                source: f.source.as_str().into(),
                kind: f
                    .kind
                    .map_or(LifecycleKind::ProcessExit.name(), FaultKind::name)
                    .into(),
                uav: UavRef::of(f.cmd.uav),
                at: f.cmd.at_ns as f64 / 1e9,
                duration: f.cmd.duration_ns as f64 / 1e9,
                params: f.cmd.params,
                seed: f.cmd.seed,
                applied: f.applied,
                recovery: f
                    .track
                    .and_then(|k| rec.get(k).copied())
                    .unwrap_or_default(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;

    #[test]
    fn timeline_live_and_process_faults_are_recorded_once_and_tracked() {
        let text = "[swarm]\nn = 3\n\n[[fault]]\nat = 30.0\nduration = 10.0\nkind = \"setpoint_drop\"\nprobability = 0.2\n\n\
                    [[fault]]\nat = 5.0\nuav = 1\nkind = \"agent_crash\"\n";
        let s = ScenarioSource::from_str("f.toml", text)
            .unwrap()
            .load()
            .unwrap();
        let mut f = Faults::new(&s.fault);
        let s_ns = 1_000_000_000u64;
        // The launcher's copy of the timeline is not recorded twice.
        f.received(s.fault[0].kind(), &s.fault[0].command(), 0);
        f.due(4 * s_ns);
        assert!(f.entries.is_empty());
        // Agent 1's exit reported a little before this monitor reads the crash's sample.
        let early = Lifecycle::ProcessExit {
            uav: 1,
            pid: 4241,
            end: ProcessEnd::Signal(9),
        };
        f.lifecycle(early, 4 * s_ns + 990_000_000);
        assert!(f.entries.is_empty(), "explained by the crash to come");
        f.due(5 * s_ns);
        assert_eq!(f.entries.len(), 1);
        // The crashed agent's exit, SIGKILL: explained by the injected crash.
        let exit = |uav| Lifecycle::ProcessExit {
            uav,
            pid: 4242,
            end: ProcessEnd::Signal(9),
        };
        f.lifecycle(exit(1), 5 * s_ns + 10_000_000);
        assert_eq!(f.entries.len(), 1, "explained by the crash");
        // An exit of agent 2 that nothing explains is a fault of its own.
        f.lifecycle(exit(2), 12 * s_ns);
        assert_eq!(f.entries.len(), 2);
        // A live injection starts at the monitor's sim time.
        let live = FaultCommand {
            kind: FaultKind::WindGust.code(),
            uav: 0,
            duration_ns: 2 * s_ns,
            params: [1.0, 0.0, 0.0, 0.0],
            source: fault_source::INJECT,
            ..Default::default()
        };
        f.received(FaultKind::WindGust, &live, 17 * s_ns);
        f.due(31 * s_ns);
        let reports = f.reports();
        let got: Vec<_> = reports
            .iter()
            .map(|r| (r.kind.as_str(), r.uav.to_string(), r.at, r.source.as_str()))
            .collect();
        assert_eq!(
            got,
            vec![
                ("agent_crash", "1".into(), 5.0, "timeline"),
                ("process_exit", "2".into(), 12.0, "launcher"),
                ("wind_gust", "0".into(), 17.0, "inject"),
                ("setpoint_drop", "all".into(), 30.0, "timeline"),
            ]
        );
        // The process events are kept for the summary, with their signal and pid.
        assert_eq!(f.counts.get("process_exit"), Some(&3));
        assert_eq!(f.reactions[1].signal, Some(9));
        assert_eq!(f.reactions[1].pid, Some(4242));
        // Every recovery window closes at the next onset.
        assert_eq!(reports[0].recovery.window_end_s, 12.0);
        assert_eq!(reports[2].recovery.window_end_s, 30.0);
    }

    #[test]
    fn link_and_side_events_are_recorded_as_process_events() {
        let mut f = Faults::new(&[]);
        let s_ns = 1_000_000_000u64;
        for _ in 0..3 {
            f.lifecycle(
                Lifecycle::SideReady {
                    uav: 1,
                    far_agents: 2,
                },
                0,
            );
        }
        f.lifecycle(Lifecycle::PeerRefused { uav: NO_UAV }, 5 * s_ns);
        let down = Lifecycle::LinkDown {
            uav: NO_UAV,
            at_ns: 20 * s_ns,
            duration_ns: s_ns,
        };
        f.lifecycle(down, 21 * s_ns);
        let restart = Lifecycle::ProcessRestart { uav: 1, pid: 77 };
        f.lifecycle(restart, 22 * s_ns);
        let got: Vec<_> = f
            .reactions
            .iter()
            .map(|e| (e.t, e.kind.as_ref(), e.uav, e.source.as_ref(), e.pid))
            .collect();
        assert_eq!(
            got,
            vec![
                (0.0, "side_ready", UavRef::One(1), "launcher", None),
                (5.0, "peer_refused", UavRef::All, "link", None),
                (20.0, "link_down", UavRef::All, "link", None),
                (
                    22.0,
                    "process_restart",
                    UavRef::One(1),
                    "launcher",
                    Some(77)
                ),
            ]
        );
        assert!(f.entries.is_empty(), "no event here is a fault of its own");
    }
}
