//! The launcher's events: the process and side-ready events it publishes on the `lifecycle`
//! service, what it hears there (the far side's readiness) and on the `fault` service (injected
//! crashes). Every encoding of those events in the launcher is in this file.

use std::time::{Duration, Instant};

use encircle_runtime::msg::{self, fault_source, FaultCommand, FaultKind, Lifecycle, ProcessEnd};

use super::exit::Status;
use super::plan::{KillTarget, Role};

/// The contract's `uav` of a process event about a child of `role`: the UAV, an agent host's
/// first UAV, the first UAV of another host (`first`, its launcher), or `PLANT`; none for the
/// recorder and the tunnel (the record has no code for them).
fn uav_code(role: Role, first: usize) -> Option<u32> {
    match role {
        Role::Monitor | Role::Tunnel => None,
        Role::Agent(i) | Role::Host(i, _) => Some(i as u32),
        Role::FarHost(_) => Some(first as u32),
        Role::Plant => Some(msg::PLANT),
    }
}

/// How a child ended, as the `lifecycle` service carries it.
fn process_end(status: Status) -> ProcessEnd {
    match status {
        Status::Signal(sig) => ProcessEnd::Signal(sig.unsigned_abs()),
        Status::Code(code) => ProcessEnd::Exit(code),
        Status::Unknown => ProcessEnd::Exit(0),
    }
}

/// The exit of a child of `role` whose first UAV is `first` (none for a child the record has no
/// code for).
pub fn process_exit(role: Role, first: usize, status: Status, pid: u32) -> Option<Lifecycle> {
    let uav = uav_code(role, first)?;
    let end = process_end(status);
    Some(Lifecycle::ProcessExit { uav, pid, end })
}

/// The restart of a child of `role` (`uav` = `NO_UAV` if it has no code), with its new pid.
pub fn process_restart(role: Role, first: usize, pid: u32) -> Lifecycle {
    let uav = uav_code(role, first).unwrap_or(msg::NO_UAV);
    Lifecycle::ProcessRestart { uav, pid }
}

/// From another host, named by its first UAV `uav`: its agents and its tunnel are subscribed.
pub fn side_ready(uav: u32, far_agents: usize) -> Lifecycle {
    Lifecycle::SideReady {
        uav,
        far_agents: far_agents as u32,
    }
}

/// The host (by its first UAV) that a `lifecycle` event says is up, if it does.
pub fn side_ready_of(e: &Lifecycle) -> Option<u32> {
    match e {
        Lifecycle::SideReady { uav, .. } => Some(*uav),
        _ => None,
    }
}

/// `encircle inject` announces a crash on the `fault` service before it sends the SIGKILL (or,
/// for a host, before the host's launcher kills itself on hearing it), so that the death it
/// causes is planned: the child it is meant for. `host_of` maps a UAV to its host's index.
pub fn injected_kill(
    kind: FaultKind,
    c: &FaultCommand,
    host_of: impl Fn(usize) -> usize,
) -> Option<KillTarget> {
    match (kind, c.source) {
        (FaultKind::AgentCrash, fault_source::INJECT) => Some(KillTarget::Uav(c.uav as usize)),
        (FaultKind::PlantCrash, fault_source::INJECT) => Some(KillTarget::Plant),
        (FaultKind::HostCrash, fault_source::INJECT) => {
            Some(KillTarget::Host(host_of(c.uav as usize)))
        }
        _ => None,
    }
}

/// The far side's view of the near side: when its states last arrived, and when `SIDE_READY` was
/// last announced. The far side announces every 200 ms, once its agents and tunnel are
/// subscribed, until the first state arrives: a near side that starts late still hears it.
#[derive(Debug, Clone, Copy)]
pub struct NearWatch {
    pub last_state: Instant,
    pub seen_state: bool,
    last_announced: Option<Instant>,
}

/// How often the far side repeats `SIDE_READY`.
pub const ANNOUNCE_EVERY: Duration = Duration::from_millis(200);

impl NearWatch {
    pub fn new(now: Instant) -> Self {
        Self {
            last_state: now,
            seen_state: false,
            last_announced: None,
        }
    }

    /// A state from the near side arrived at `now`.
    pub fn on_state(&mut self, now: Instant) {
        self.seen_state = true;
        self.last_state = now;
    }

    /// Whether to announce `SIDE_READY` now, given whether this side is `subscribed`; if so,
    /// it counts as announced.
    pub fn announce(&mut self, subscribed: bool, now: Instant) -> bool {
        let due = self
            .last_announced
            .is_none_or(|t| now.duration_since(t) > ANNOUNCE_EVERY);
        let announce = !self.seen_state && subscribed && due;
        if announce {
            self.last_announced = Some(now);
        }
        announce
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_events_carry_the_status_and_the_pid() {
        let e = process_exit(Role::Plant, 0, Status::Signal(9), 42).unwrap();
        assert_eq!(
            e,
            Lifecycle::ProcessExit {
                uav: msg::PLANT,
                pid: 42,
                end: ProcessEnd::Signal(9)
            }
        );
        let e = process_exit(Role::Agent(1), 1, Status::Code(3), 7).unwrap();
        assert!(matches!(
            e,
            Lifecycle::ProcessExit {
                uav: 1,
                end: ProcessEnd::Exit(3),
                ..
            }
        ));
        assert_eq!(process_exit(Role::Monitor, 0, Status::Signal(9), 7), None);
        let host = process_exit(Role::FarHost(2), 4, Status::Signal(9), 8).unwrap();
        assert_eq!(host.uav(), 4, "a host is named by its first UAV");
        let r = process_restart(Role::Agent(2), 2, 99);
        assert_eq!(r, Lifecycle::ProcessRestart { uav: 2, pid: 99 });
        assert_eq!(
            process_restart(Role::Tunnel, 0, 5),
            Lifecycle::ProcessRestart {
                uav: msg::NO_UAV,
                pid: 5
            }
        );
        assert_eq!(uav_code(Role::Host(4, 6), 4), Some(4));
        assert_eq!(uav_code(Role::Monitor, 0), None);
    }

    #[test]
    fn the_launcher_hears_readiness_and_injected_crashes_only() {
        assert_eq!(side_ready_of(&side_ready(3, 2)), Some(3));
        assert_eq!(side_ready_of(&process_restart(Role::Plant, 0, 1)), None);
        let inject = |uav| FaultCommand {
            uav,
            source: fault_source::INJECT,
            ..FaultCommand::default()
        };
        let host_of = |u: usize| u / 2;
        assert_eq!(
            injected_kill(FaultKind::AgentCrash, &inject(3), host_of),
            Some(KillTarget::Uav(3))
        );
        assert_eq!(
            injected_kill(FaultKind::PlantCrash, &inject(msg::NO_UAV), host_of),
            Some(KillTarget::Plant)
        );
        assert_eq!(
            injected_kill(FaultKind::HostCrash, &inject(3), host_of),
            Some(KillTarget::Host(1))
        );
        assert_eq!(
            injected_kill(FaultKind::AgentStall, &inject(3), host_of),
            None
        );
        // The timeline's own crashes are planned already, from the scenario.
        let timeline = FaultCommand {
            source: fault_source::TIMELINE,
            ..inject(1)
        };
        assert_eq!(
            injected_kill(FaultKind::AgentCrash, &timeline, host_of),
            None
        );
    }

    #[test]
    fn the_far_side_announces_every_200_ms_once_subscribed_until_a_state_arrives() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        let mut w = NearWatch::new(t0);
        assert!(
            !w.announce(false, t0),
            "not before its agents are subscribed"
        );
        assert!(w.announce(true, ms(10)));
        assert!(!w.announce(true, ms(100)));
        assert!(!w.announce(true, ms(210)));
        assert!(w.announce(true, ms(211)));
        w.on_state(ms(300));
        assert_eq!((w.last_state, w.seen_state), (ms(300), true));
        assert!(
            !w.announce(true, ms(600)),
            "the near side is heard: no more"
        );
    }
}
