//! The supervisor's loop: it observes the children and the `fault` service, lets the pure
//! decisions ([`classify`], [`decide`], [`Phase::step`]) say what that means, and carries it out.

use std::path::Path;
use std::process::Child;
use std::time::Instant;

use encircle_runtime::msg::{control, fault_source, FaultKind};
use encircle_runtime::scenario::Supervisor;
use encircle_runtime::service::{termination_requested, Domain};

use super::events::{self, NearWatch};
use super::exit::{classify, Exit, Status};
use super::foreign::{self, PlantEvent, PlantWatch};
use super::phase::{Action, Failure, Phase, Seen, Stage};
use super::plan::{ChildPlan, KillTarget, Role, Side};
use super::policy::{decide, explain, Decision};
use super::spawn::{terminate, Spawner};
use super::Ports;

/// A child of the run, as it is now.
struct Proc {
    plan: ChildPlan,
    child: Child,
    /// Its end, once seen (cleared by a restart).
    status: Option<Status>,
    exit: Option<Exit>,
    restarts: u32,
    /// When a restart is due.
    restart_at: Option<Instant>,
    /// SIGKILLs of it that the timeline or an injection announced, not yet seen.
    kills_expected: u32,
}

impl Proc {
    fn role(&self) -> Role {
        self.plan.role
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its status, if it has just ended.
    fn poll(&mut self) -> Option<Status> {
        if self.status.is_some() {
            return None;
        }
        let status = Status::from(self.child.try_wait().ok()??);
        self.status = Some(status);
        Some(status)
    }

    fn running(&self) -> bool {
        self.status.is_none()
    }

    fn down_for_good(&self) -> bool {
        self.status.is_some() && self.restart_at.is_none()
    }
}

/// What the supervision concluded about the run.
pub struct Accounts {
    /// Every process ended cleanly, or by a crash the run planned.
    pub clean: bool,
    pub interrupted: bool,
    pub monitor_died: bool,
}

/// The supervisor of one side's children.
pub struct Supervision<'a> {
    pub side: &'a Side,
    pub domain: &'a Domain,
    pub ports: &'a Ports,
    pub spawner: Spawner,
    pub config: &'a Supervisor,
    pub record: &'a Path,
    /// The recorder's exit code for a broken timing contract.
    pub contract_broken: u8,
    /// An external plant, and how long to wait for it (`timing.startup_timeout`).
    pub external_plant: Option<std::time::Duration>,
    /// The host (an index in `deploy.host`) of each UAV's agent.
    pub host_of: Vec<usize>,
    /// Another host: the crashes of this host that the timeline plans.
    pub crashes: HostCrashes,
}

/// The `host_crash`es of another host: when the timeline plans them (sim ns, by onset), and
/// which UAVs of an injection name this host. Its launcher SIGKILLs itself when one is due, and
/// every process it started dies with it.
#[derive(Debug, Clone, Default)]
pub struct HostCrashes {
    pub at_ns: Vec<u64>,
    pub own: Vec<u32>,
    pub tick_ns: u64,
}

/// The loop's state between two steps.
struct Run {
    procs: Vec<Proc>,
    /// Children that start when the far side is ready.
    deferred: Vec<ChildPlan>,
    accounts: Accounts,
    run_over: bool,
    /// The other hosts that said they are ready (bit i: host i).
    hosts_ready: u64,
    near: NearWatch,
    /// Another host: the sim time of the first state it saw (a restarted launcher does not
    /// crash again on a timeline crash that is past).
    first_sim_ns: Option<u64>,
    /// The external plant, if the plant is the bench's.
    plant: Option<PlantWatch>,
    /// When the node list was last read for it.
    plant_checked: Option<Instant>,
}

/// How often the launcher reads the node list for an external plant.
const PLANT_CHECK_EVERY: std::time::Duration = std::time::Duration::from_millis(50);

impl Supervision<'_> {
    /// Starts the plan's children, supervises them through the phases until every one has
    /// ended, and says how the run went. `started_line` is printed once the children are up,
    /// with their count.
    pub fn run(&self, plan: Vec<ChildPlan>, started_line: impl Fn(usize) -> String) -> Accounts {
        let mut run = Run {
            procs: Vec::new(),
            deferred: Vec::new(),
            accounts: Accounts {
                clean: true,
                interrupted: false,
                monitor_died: false,
            },
            run_over: false,
            hosts_ready: 0,
            near: NearWatch::new(Instant::now()),
            first_sim_ns: None,
            plant: (self.external_plant).map(|t| PlantWatch::new(Instant::now(), t)),
            plant_checked: None,
        };
        let started = self.start_all(&mut run, plan);
        eprintln!("{}", started_line(run.procs.len()));
        // The far side's silence is counted from here.
        run.near = NearWatch::new(Instant::now());
        let mut seen = Seen::default();
        if let Err(e) = started {
            eprintln!("error: {e}");
            run.accounts.clean = false;
            seen.start_failed = true;
        }
        let mut phase = Phase::Starting;
        loop {
            let (next, actions) = phase.step(self.side, &seen, Instant::now());
            for a in actions {
                self.act(&mut run, a);
            }
            if next == Phase::Done {
                break;
            }
            if next == phase {
                std::thread::sleep(phase.poll_period());
            }
            phase = next;
            seen = self.observe(&mut run, phase, Instant::now());
        }
        let crashed = run
            .procs
            .iter()
            .any(|p| p.exit.is_some_and(Exit::fails_run));
        run.accounts.clean &= !crashed && !run.accounts.interrupted;
        run.accounts
    }

    fn start_all(&self, run: &mut Run, plan: Vec<ChildPlan>) -> Result<(), String> {
        for c in plan {
            match c.start {
                super::plan::Start::WhenFarSideReady => run.deferred.push(c),
                super::plan::Start::AtOnce => run.procs.push(self.start(c)?),
            }
        }
        Ok(())
    }

    fn start(&self, plan: ChildPlan) -> Result<Proc, String> {
        Ok(Proc {
            child: self.spawner.spawn(&plan, false)?,
            kills_expected: plan.planned_kills,
            plan,
            status: None,
            exit: None,
            restarts: 0,
            restart_at: None,
        })
    }

    /// What happened since the last step.
    fn observe(&self, run: &mut Run, phase: Phase, now: Instant) -> Seen {
        match phase {
            Phase::Draining(d) => Seen {
                stage_done: self.reap(run, d.stage),
                ..Seen::default()
            },
            Phase::Starting | Phase::Done => Seen::default(),
            Phase::WaitingForFarSide { .. } | Phase::Running => self.supervise(run, now),
        }
    }

    /// One round of supervision: the children's ends first, then the `fault` service (an
    /// injection announces a crash before it signals it, so the deaths just seen are covered),
    /// then what they mean, then the restarts that are due and the near side's states.
    fn supervise(&self, run: &mut Run, now: Instant) -> Seen {
        if termination_requested() {
            // The children get the terminal's Ctrl-C too: their ends are no crashes.
            for p in run.procs.iter_mut().filter(|p| p.role() == Role::Plant) {
                p.poll();
            }
            return Seen {
                interrupted: true,
                plant_failed: plant_failed(&run.procs),
                ..Seen::default()
            };
        }
        let ended: Vec<(usize, Status)> = (run.procs.iter_mut().enumerate())
            .filter_map(|(i, p)| Some((i, p.poll()?)))
            .collect();
        self.read_faults(run);
        self.on_ends(run, &ended, now);
        self.restart_due(run, now);
        let agents_down = self.watch_near_side(run, now);
        self.watch_external_plant(run, now);
        let external_failed = run.plant.as_ref().is_some_and(PlantWatch::failed);
        let hosts = self.side.link().map_or(&[][..], |l| &l.hosts[..]);
        let all_ready = hosts.iter().all(|h| run.hosts_ready & (1 << h.index) != 0);
        let far_host_down = (run.procs.iter()).any(|p| match p.role() {
            Role::FarHost(i) => p.down_for_good() && run.hosts_ready & (1 << i) == 0,
            _ => false,
        });
        Seen {
            run_over: run.run_over,
            far_side_ready: all_ready,
            hosts_ready: run.hosts_ready,
            far_host_down: far_host_down && !run.deferred.is_empty(),
            agents_down,
            near_state: Some((run.near.last_state, run.near.seen_state)),
            plant_failed: plant_failed(&run.procs) || external_failed,
            ..Seen::default()
        }
    }

    /// An external plant: follows it through the node list (every [`PLANT_CHECK_EVERY`]), says
    /// what changed, and ends the run when it is gone or never came, or when every child has
    /// ended (they end on its END flag, whether or not it stays up).
    fn watch_external_plant(&self, run: &mut Run, now: Instant) {
        let Some(watch) = &run.plant else {
            return;
        };
        if run
            .plant_checked
            .is_some_and(|t| now.duration_since(t) < PLANT_CHECK_EVERY)
        {
            return;
        }
        run.plant_checked = Some(now);
        let Some(state) = &self.ports.state_watch else {
            return;
        };
        let publisher = match state.publisher() {
            Ok(p) => p,
            Err(e) => {
                eprintln!("encircle: cannot read the node list for the external plant: {e}");
                return;
            }
        };
        let ended = run.procs.iter().filter(|p| !p.running()).count();
        let clean = run
            .procs
            .iter()
            .filter(|p| p.status.is_some_and(|s| s.success()));
        let (next, event) = watch.step(publisher.as_ref(), ended, clean.count(), now);
        if let Some(event) = &event {
            let service = format!("{}state", self.domain.service_prefix());
            match (event, self.foreign_nodes(run)) {
                (PlantEvent::NeverCame { waited }, foreign) if !foreign.is_empty() => {
                    let id = self.domain.run_id();
                    eprintln!(
                        "{}",
                        foreign::never_came_but(&service, id, *waited, &foreign)
                    );
                }
                _ => eprintln!("{}", event.line(&service)),
            }
            if matches!(event, PlantEvent::Crashed { .. }) {
                // Its ports go now, so that no lockstep publisher waits on its buffers.
                self.domain.remove_dead_nodes(&self.ports.node);
            }
        }
        run.accounts.clean &= !next.failed();
        run.run_over |= next.is_over() || run.procs.iter().all(Proc::down_for_good);
        run.plant = Some(next);
    }

    /// The live nodes of the run's domain that are neither the launcher's nor its children's.
    fn foreign_nodes(&self, run: &Run) -> Vec<encircle_runtime::service::Peer> {
        let ours: Vec<u32> = (run.procs.iter().map(Proc::pid))
            .chain([std::process::id()])
            .collect();
        let live = self.domain.live_nodes("").unwrap_or_default();
        live.into_iter()
            .filter(|p| !ours.contains(&p.pid))
            .collect()
    }

    fn read_faults(&self, run: &mut Run) {
        let host_of = |u: usize| self.host_of.get(u).copied().unwrap_or(0);
        let mut crash = false;
        let _ = self.ports.fault_rx.poll(|kind, c| {
            if let Some(target) = events::injected_kill(kind, c, host_of) {
                note_kill(&mut run.procs, target);
            }
            crash |= kind == FaultKind::HostCrash
                && c.source == fault_source::INJECT
                && self.crashes.own.contains(&c.uav);
        });
        if crash {
            crash_this_host("injected");
        }
        let hosts = self.side.link().map_or(&[][..], |l| &l.hosts[..]);
        let _ = (self.ports.lifecycle_rx).poll(|e| {
            let ready = events::side_ready_of(&e);
            if let Some(h) = hosts.iter().find(|h| Some(h.uav) == ready) {
                run.hosts_ready |= 1 << h.index;
            }
        });
    }

    /// Classifies each end, reports the deaths, and applies the policy.
    fn on_ends(&self, run: &mut Run, ended: &[(usize, Status)], now: Instant) {
        let exits: Vec<(usize, Status, Exit)> = ended
            .iter()
            .map(|&(i, s)| {
                let p = &run.procs[i];
                (
                    i,
                    s,
                    classify(p.role(), s, p.kills_expected, self.contract_broken),
                )
            })
            .collect();
        if exits.iter().any(|(_, _, e)| e.died()) {
            // The dead one's ports go now, so that no lockstep publisher waits on its buffers.
            self.domain.remove_dead_nodes(&self.ports.node);
        }
        for (i, status, exit) in exits {
            let p = &mut run.procs[i];
            p.exit = Some(exit);
            if exit.died() {
                self.report_death(p, status, exit);
                run.accounts.clean &= !exit.fails_run();
                run.accounts.monitor_died |= p.role() == Role::Monitor;
            }
            let decision = decide(&p.plan, exit, self.config, p.restarts, now);
            let delay = self.config.restart_delay;
            if let Some(line) = explain(decision, p.role(), delay, self.record) {
                eprintln!("encircle: {line}");
            }
            match decision {
                Decision::Restart { at, .. } => p.restart_at = Some(at),
                Decision::EndRun(_) => run.run_over = true,
                Decision::Ended | Decision::StayDown(_) => {}
            }
        }
    }

    /// Says that `p` died, in the log and on the `lifecycle` service for the record.
    fn report_death(&self, p: &mut Proc, status: Status, exit: Exit) {
        let planned = exit == Exit::PlannedKill;
        p.kills_expected -= u32::from(planned);
        eprintln!(
            "encircle: {} (pid {}) died: {status}{}",
            p.role(),
            p.pid(),
            if planned { " (a planned fault)" } else { "" }
        );
        if let Some(event) = events::process_exit(p.role(), p.plan.uavs.start, status, p.pid()) {
            if let Err(e) = self.ports.lifecycle_tx.send(&event) {
                eprintln!("encircle: cannot publish the death of {}: {e}", p.role());
            }
        }
    }

    /// Restarts every child whose restart is due, unless the run is over. A plant that cannot be
    /// restarted ends the run.
    fn restart_due(&self, run: &mut Run, now: Instant) {
        for p in run.procs.iter_mut() {
            if run.run_over || p.restart_at.is_none_or(|at| now < at) {
                continue;
            }
            if let Err(e) = self.restart(p) {
                eprintln!("error: {e}");
                run.accounts.clean = false;
                run.run_over |= p.role() == Role::Plant;
            }
        }
    }

    /// Starts `p` again with its arguments (a plant with `--resume`), and reports it.
    fn restart(&self, p: &mut Proc) -> Result<(), String> {
        p.restart_at = None;
        p.restarts += 1;
        p.child = self.spawner.spawn(&p.plan, true)?;
        (p.status, p.exit) = (None, None);
        eprintln!("encircle: {} restarted (pid {})", p.role(), p.pid());
        let event = events::process_restart(p.role(), p.plan.uavs.start, p.pid());
        if let Err(e) = self.ports.lifecycle_tx.send(&event) {
            eprintln!("encircle: cannot publish the restart of {}: {e}", p.role());
        }
        Ok(())
    }

    /// Another host: notes the plant's states, crashes this host when the timeline says so,
    /// announces `SIDE_READY` until the first state arrives (once its agents are subscribed and
    /// its tunnel has bridged every service), and says whether every agent of this host is down
    /// for good.
    fn watch_near_side(&self, run: &mut Run, now: Instant) -> bool {
        let (Side::Far(link), Some(rx)) = (self.side, &self.ports.far_states) else {
            return false;
        };
        if let Ok(Some(s)) = rx.latest() {
            run.near.on_state(now);
            let sim = s.user_header().tick * self.crashes.tick_ns;
            let first = *run.first_sim_ns.get_or_insert(sim);
            if (self.crashes.at_ns.iter()).any(|&at| at > first && at <= sim) {
                crash_this_host("the timeline's");
            }
        }
        // Its agents, the launcher's reader and the tunnel's two.
        let subscribed = self.domain.state_subscribers(&self.ports.node).unwrap_or(0);
        let bridged = self.domain.run_dir().tunnel_ready().exists();
        let ready = bridged && subscribed > link.agents + super::plan::TUNNEL_STATE_READERS;
        if run.near.announce(ready, now) {
            let _ = (self.ports.lifecycle_tx).send(&events::side_ready(link.uav, link.agents));
        }
        (run.procs.iter())
            .filter(|p| matches!(p.role(), Role::Agent(_) | Role::Host(..)))
            .all(Proc::down_for_good)
    }

    /// Notes the ends of the children `stage` waits for; true once they have all ended.
    fn reap(&self, run: &mut Run, stage: Stage) -> bool {
        let mut all = true;
        for p in run.procs.iter_mut().filter(|p| stage.waits_for(p.role())) {
            match p.poll() {
                Some(status) => {
                    let exit = classify(p.role(), status, 0, self.contract_broken);
                    p.exit = Some(exit);
                    if exit.died() {
                        eprintln!(
                            "encircle: {} (pid {}) ended with {status}",
                            p.role(),
                            p.pid()
                        );
                    }
                }
                None => all &= !p.running(),
            }
        }
        all
    }

    fn act(&self, run: &mut Run, action: Action) {
        match action {
            Action::StartDeferred => self.start_deferred(run),
            Action::Shutdown => {
                let _ = self.ports.control_tx.send(control::SHUTDOWN);
            }
            Action::TerminateTunnel => running(&mut run.procs)
                .filter(|p| p.role() == Role::Tunnel)
                .for_each(|p| terminate(&p.child)),
            Action::TerminateStragglers => running(&mut run.procs).for_each(|p| {
                eprintln!(
                    "encircle: {} (pid {}) did not end; sending SIGTERM",
                    p.role(),
                    p.pid()
                );
                terminate(&p.child);
            }),
            Action::KillStragglers => running(&mut run.procs).for_each(|p| {
                eprintln!("encircle: {} (pid {}) killed", p.role(), p.pid());
                let _ = p.child.kill();
                let _ = p.child.wait();
            }),
            Action::Fail(why) => {
                run.accounts.clean = false;
                run.accounts.interrupted |= why == Failure::Interrupted;
                if let Some(line) = why.line() {
                    eprintln!("{line}");
                }
            }
        }
    }

    /// The plant host's plant, once every other host is up.
    fn start_deferred(&self, run: &mut Run) {
        for c in std::mem::take(&mut run.deferred) {
            match self.start(c) {
                Ok(p) => {
                    eprintln!("encircle: every host is up across the link; plant started");
                    run.procs.push(p);
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    run.accounts.clean = false;
                    run.run_over = true;
                }
            }
        }
    }
}

/// The children still running (not yet reaped, so their pids are still theirs).
fn running(procs: &mut [Proc]) -> impl Iterator<Item = &mut Proc> {
    procs.iter_mut().filter(|p| p.running())
}

/// Whether the plant has ended unsuccessfully (a planned kill included: its agents then wait on
/// a last sample that never comes).
fn plant_failed(procs: &[Proc]) -> bool {
    procs
        .iter()
        .any(|p| p.role() == Role::Plant && p.status.is_some_and(|s| !s.success()))
}

/// This host's crash (`host_crash`): its launcher SIGKILLs itself, and every process it started
/// dies with it (they were started with PR_SET_PDEATHSIG).
fn crash_this_host(which: &str) -> ! {
    eprintln!("encircle: fault: host_crash ({which}): SIGKILL of this host's launcher");
    encircle_runtime::fault::kill_self();
}

/// Counts an injected crash as planned for the child it hits.
fn note_kill(procs: &mut [Proc], target: KillTarget) {
    if let Some(p) = procs.iter_mut().find(|p| p.plan.hit_by(target)) {
        p.kills_expected += 1;
    }
}
