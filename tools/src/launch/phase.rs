//! The phases of a run, and the pure transition between them. The launcher's loop observes its
//! children and the `fault` service, hands what it saw to [`Phase::step`] with the time, and
//! carries out the actions it gets back.

use std::time::{Duration, Instant};

use super::plan::{Role, Side};

/// Where a run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The children that start at once are being started.
    Starting,
    /// The near side of a link: every child but the plant runs; the plant starts once the far
    /// side is up, or the run gives up after `connect_timeout` from `since`.
    WaitingForFarSide {
        since: Instant,
    },
    /// Everything runs, under supervision.
    Running,
    /// The run is over; its children are given until `until` to end at `stage`.
    Draining(Drain),
    Done,
}

/// A drain in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Drain {
    pub stage: Stage,
    pub until: Instant,
    /// How long this side's and the far side's stages may take.
    pub grace: Duration,
    /// Some stage ran out of time: stragglers are terminated at the end, and the run fails.
    pub overdue: bool,
}

/// The stages of a drain, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// This side's plant, agents and recorder end on the plant's last sample.
    ThisSide,
    /// Then the other hosts this one started (their end crosses the link, so the tunnel must
    /// still run).
    FarSide,
    /// Then the tunnel, sent SIGTERM.
    Tunnel,
    /// Whatever is left after a stage ran out of time, sent SIGTERM.
    Stragglers,
}

impl Stage {
    /// Whether this stage waits for a child of `role` to end.
    pub fn waits_for(self, role: Role) -> bool {
        match self {
            Self::ThisSide => !matches!(role, Role::Tunnel | Role::FarHost(_)),
            Self::FarSide => role != Role::Tunnel,
            Self::Tunnel | Self::Stragglers => true,
        }
    }
}

/// How long the tunnel, and then the stragglers, have to end after their SIGTERM.
pub const TERM_GRACE: Duration = Duration::from_secs(3);
/// How long each side has to end on the plant's last sample.
pub const GRACE: Duration = Duration::from_secs(10);
/// The same, after a Ctrl-C.
pub const INTERRUPTED_GRACE: Duration = Duration::from_secs(3);

/// What the loop saw since the last step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Seen {
    /// Ctrl-C or SIGTERM.
    pub interrupted: bool,
    /// Some child that starts at once could not be started.
    pub start_failed: bool,
    /// The supervisor ended the run: the plant finished, an essential child is down for good, or
    /// a plant could not be restarted.
    pub run_over: bool,
    /// Every other host said it is ready (the plant's host).
    pub far_side_ready: bool,
    /// The hosts that said so, by their index in `deploy.host` (bit i: host i).
    pub hosts_ready: u64,
    /// A host this one started ended before it said it was ready (the plant's host).
    pub far_host_down: bool,
    /// Every agent of this side is down for good (far side).
    pub agents_down: bool,
    /// When the near side's state last arrived, and whether one ever did (far side).
    pub near_state: Option<(Instant, bool)>,
    /// The plant ended with a failure (or was killed).
    pub plant_failed: bool,
    /// Every child the current drain stage waits for has ended.
    pub stage_done: bool,
}

/// What the loop does on a transition.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start the children deferred to the far side's readiness (the near side's plant).
    StartDeferred,
    /// Publish `SHUTDOWN` on the control service: every process of the run ends cleanly.
    Shutdown,
    /// SIGTERM the tunnel.
    TerminateTunnel,
    /// SIGTERM every child still running, naming each.
    TerminateStragglers,
    /// SIGKILL every child still running, naming each.
    KillStragglers,
    /// The run fails, for this reason (printed, if it has a line).
    Fail(Failure),
}

/// Why a run fails, from the phases' point of view.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    Interrupted,
    /// The plant's host gave up on the other hosts: those not ready.
    FarSideNeverReady {
        timeout: Duration,
        listen: String,
        missing: Vec<String>,
    },
    /// A host the plant's host started ended before it was ready (its error is above).
    FarHostDown,
    /// The far side heard no state from the near side for `timeout`.
    NearSideSilent {
        timeout: Duration,
        seen: bool,
    },
    /// Some drain stage ran out of time.
    Overdue,
}

impl Failure {
    /// The launcher's line for it (on stderr).
    pub fn line(&self) -> Option<String> {
        Some(match self {
            Self::Interrupted => "encircle: interrupted; ending every process of the run".into(),
            Self::FarSideNeverReady {
                timeout,
                listen,
                missing,
            } => format!(
                "error: host {} did not come up across the link within {} s (deploy.connect_timeout): \
                 is each started (encircle run --host NAME, or deploy.start_far), and does it reach {listen}?",
                missing.join(", "),
                timeout.as_secs_f64()
            ),
            Self::FarHostDown => {
                "error: a host ended before it came up across the link: the run cannot start".into()
            }
            Self::NearSideSilent { timeout, seen } => format!(
                "error: no state from the near side for {} s (deploy.connect_timeout): {}",
                timeout.as_secs_f64(),
                if *seen {
                    "the link or the near side is gone; ending the far side"
                } else {
                    "is the near side up, and does deploy.connect reach it?"
                }
            ),
            Self::Overdue => return None,
        })
    }
}

impl Phase {
    /// The loop's poll period in this phase.
    pub fn poll_period(self) -> Duration {
        match self {
            Self::Draining(_) => Duration::from_millis(5),
            _ => Duration::from_millis(10),
        }
    }

    /// The next phase from this one, given what was `seen` at `now`, and what to do on the way.
    pub fn step(self, side: &Side, seen: &Seen, now: Instant) -> (Phase, Vec<Action>) {
        match self {
            Self::Starting if seen.start_failed => drain(seen, now, Vec::new()),
            Self::Starting => match side {
                Side::Near(_) => (Self::WaitingForFarSide { since: now }, Vec::new()),
                _ => (Self::Running, Vec::new()),
            },
            Self::WaitingForFarSide { .. } | Self::Running if seen.interrupted => {
                drain(seen, now, vec![Action::Fail(Failure::Interrupted)])
            }
            _ if seen.run_over && self.supervising() => drain(seen, now, Vec::new()),
            Self::WaitingForFarSide { since } => wait_for_far_side(side, since, seen, now),
            Self::Running => running(side, seen, now),
            Self::Draining(d) => d.step(side, seen, now),
            Self::Done => (Self::Done, Vec::new()),
        }
    }

    /// Whether children are supervised (their deaths reported, restarts made).
    pub fn supervising(self) -> bool {
        matches!(self, Self::WaitingForFarSide { .. } | Self::Running)
    }
}

fn wait_for_far_side(
    side: &Side,
    since: Instant,
    seen: &Seen,
    now: Instant,
) -> (Phase, Vec<Action>) {
    let Some(link) = side.link() else {
        return (Phase::Running, Vec::new());
    };
    if seen.far_side_ready {
        (Phase::Running, vec![Action::StartDeferred])
    } else if seen.far_host_down {
        drain(seen, now, vec![Action::Fail(Failure::FarHostDown)])
    } else if now.duration_since(since) > link.connect_timeout {
        let why = Failure::FarSideNeverReady {
            timeout: link.connect_timeout,
            listen: link.listen.clone(),
            missing: (link.hosts.iter())
                .filter(|h| seen.hosts_ready & (1 << h.index) == 0)
                .map(|h| h.name.clone())
                .collect(),
        };
        drain(seen, now, vec![Action::Fail(why)])
    } else {
        (Phase::WaitingForFarSide { since }, Vec::new())
    }
}

/// The far side ends once its agents are down, or when the near side has been silent for
/// `connect_timeout` (then with a `SHUTDOWN` to its own processes).
fn running(side: &Side, seen: &Seen, now: Instant) -> (Phase, Vec<Action>) {
    let Side::Far(link) = side else {
        return (Phase::Running, Vec::new());
    };
    if seen.agents_down {
        return drain(seen, now, Vec::new());
    }
    match seen.near_state {
        Some((last, seen_one)) if now.duration_since(last) > link.connect_timeout => {
            let why = Failure::NearSideSilent {
                timeout: link.connect_timeout,
                seen: seen_one,
            };
            drain(seen, now, vec![Action::Fail(why), Action::Shutdown])
        }
        _ => (Phase::Running, Vec::new()),
    }
}

/// Enters the drain after `actions`: a `SHUTDOWN` first if the run was interrupted or the plant
/// failed (agents and recorder would otherwise wait for its last sample).
fn drain(seen: &Seen, now: Instant, mut actions: Vec<Action>) -> (Phase, Vec<Action>) {
    if seen.interrupted || seen.plant_failed {
        actions.push(Action::Shutdown);
    }
    let grace = if seen.interrupted {
        INTERRUPTED_GRACE
    } else {
        GRACE
    };
    let d = Drain {
        stage: Stage::ThisSide,
        until: now + grace,
        grace,
        overdue: false,
    };
    (Phase::Draining(d), actions)
}

impl Drain {
    fn step(self, side: &Side, seen: &Seen, now: Instant) -> (Phase, Vec<Action>) {
        if !seen.stage_done && now <= self.until {
            return (Phase::Draining(self), Vec::new());
        }
        let overdue = self.overdue || !seen.stage_done;
        let next = |stage, limit| {
            Phase::Draining(Drain {
                stage,
                until: now + limit,
                overdue,
                ..self
            })
        };
        match self.stage {
            // The near side's SHUTDOWN crosses the link: should the link have lost the plant's
            // last sample, it still ends the far agents.
            Stage::ThisSide => {
                let actions = match side {
                    Side::Near(_) => vec![Action::Shutdown],
                    _ => Vec::new(),
                };
                (next(Stage::FarSide, self.grace), actions)
            }
            Stage::FarSide => (
                next(Stage::Tunnel, TERM_GRACE),
                vec![Action::TerminateTunnel],
            ),
            Stage::Tunnel if overdue => (
                next(Stage::Stragglers, TERM_GRACE),
                vec![
                    Action::Shutdown,
                    Action::TerminateStragglers,
                    Action::Fail(Failure::Overdue),
                ],
            ),
            Stage::Tunnel => (Phase::Done, Vec::new()),
            Stage::Stragglers if seen.stage_done => (Phase::Done, Vec::new()),
            Stage::Stragglers => (Phase::Done, vec![Action::KillStragglers]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::plan::{FarHost, Link};

    fn link(timeout: f64) -> Link {
        Link {
            connect_timeout: Duration::from_secs_f64(timeout),
            listen: "tcp/127.0.0.1:7447".into(),
            connect: "tcp/127.0.0.1:7447".into(),
            host: 0,
            name: "near".into(),
            hosts: vec![
                FarHost {
                    index: 1,
                    name: "u1".into(),
                    uav: 1,
                },
                FarHost {
                    index: 2,
                    name: "u2".into(),
                    uav: 2,
                },
            ],
            start_hosts: true,
            agents: 1,
            uav: encircle_runtime::msg::NO_UAV,
        }
    }

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    fn draining(p: Phase) -> Drain {
        match p {
            Phase::Draining(d) => d,
            other => panic!("not draining: {other:?}"),
        }
    }

    #[test]
    fn a_single_host_runs_once_started_and_drains_when_the_run_is_over() {
        let t0 = Instant::now();
        let side = Side::Single;
        let (p, a) = Phase::Starting.step(&side, &Seen::default(), t0);
        assert_eq!((p, a), (Phase::Running, vec![]));
        let (p, a) = p.step(&side, &Seen::default(), t0 + secs(5.0));
        assert_eq!((p, a), (Phase::Running, vec![]));
        let over = Seen {
            run_over: true,
            ..Seen::default()
        };
        let (p, a) = p.step(&side, &over, t0 + secs(6.0));
        let d = draining(p);
        assert_eq!(
            (d.stage, d.until, d.overdue),
            (Stage::ThisSide, t0 + secs(16.0), false)
        );
        assert!(a.is_empty(), "a plant that finished ends its agents itself");
    }

    #[test]
    fn a_failed_plant_or_a_ctrl_c_drains_with_a_shutdown() {
        let t0 = Instant::now();
        let side = Side::Single;
        let failed = Seen {
            run_over: true,
            plant_failed: true,
            ..Seen::default()
        };
        let (p, a) = Phase::Running.step(&side, &failed, t0);
        assert_eq!(a, [Action::Shutdown]);
        assert_eq!(draining(p).grace, GRACE);
        let int = Seen {
            interrupted: true,
            ..Seen::default()
        };
        let (p, a) = Phase::Running.step(&side, &int, t0);
        assert_eq!(a, [Action::Fail(Failure::Interrupted), Action::Shutdown]);
        assert_eq!(draining(p).until, t0 + INTERRUPTED_GRACE);
        // A start that failed drains at once, on the full grace.
        let bad = Seen {
            start_failed: true,
            ..Seen::default()
        };
        let (p, a) = Phase::Starting.step(&side, &bad, t0);
        assert!(a.is_empty());
        assert_eq!(draining(p).until, t0 + GRACE);
    }

    #[test]
    fn the_near_side_starts_its_plant_when_the_far_side_is_ready() {
        let t0 = Instant::now();
        let side = Side::Near(link(2.0));
        let (p, _) = Phase::Starting.step(&side, &Seen::default(), t0);
        assert_eq!(p, Phase::WaitingForFarSide { since: t0 });
        let (p, a) = p.step(&side, &Seen::default(), t0 + secs(1.9));
        assert_eq!((p, a), (Phase::WaitingForFarSide { since: t0 }, vec![]));
        let ready = Seen {
            far_side_ready: true,
            ..Seen::default()
        };
        let (p, a) = p.step(&side, &ready, t0 + secs(2.5));
        assert_eq!((p, a), (Phase::Running, vec![Action::StartDeferred]));
    }

    #[test]
    fn a_far_side_that_never_comes_up_is_given_up_after_connect_timeout() {
        let t0 = Instant::now();
        let side = Side::Near(link(2.0));
        let waiting = Phase::WaitingForFarSide { since: t0 };
        let (p, _) = waiting.step(&side, &Seen::default(), t0 + secs(2.0));
        assert_eq!(p, waiting, "exactly the timeout is not past it");
        let (p, a) = waiting.step(&side, &Seen::default(), t0 + secs(2.01));
        assert_eq!(draining(p).stage, Stage::ThisSide);
        let [Action::Fail(why)] = &a[..] else {
            panic!("{a:?}")
        };
        assert_eq!(
            why.line().unwrap(),
            "error: host u1, u2 did not come up across the link within 2 s (deploy.connect_timeout): \
             is each started (encircle run --host NAME, or deploy.start_far), and does it reach \
             tcp/127.0.0.1:7447?"
        );
        // Only those not heard from are named.
        let one = Seen {
            hosts_ready: 1 << 1,
            ..Seen::default()
        };
        let (_, a) = waiting.step(&side, &one, t0 + secs(2.01));
        assert!(
            matches!(&a[0], Action::Fail(Failure::FarSideNeverReady { missing, .. }) if missing == &["u2"])
        );
        // A host that ended before it came up ends the wait at once.
        let down = Seen {
            far_host_down: true,
            ..Seen::default()
        };
        let (p, a) = waiting.step(&side, &down, t0 + secs(0.5));
        assert!(matches!(p, Phase::Draining(_)));
        assert_eq!(a, [Action::Fail(Failure::FarHostDown)]);
        // An essential child lost while waiting ends the run at once, without the message.
        let over = Seen {
            run_over: true,
            ..Seen::default()
        };
        let (p, a) = waiting.step(&side, &over, t0 + secs(0.5));
        assert!(matches!(p, Phase::Draining(_)) && a.is_empty());
    }

    #[test]
    fn the_far_side_ends_with_its_agents_or_when_the_near_side_falls_silent() {
        let t0 = Instant::now();
        let side = Side::Far(link(30.0));
        let (p, _) = Phase::Starting.step(&side, &Seen::default(), t0);
        assert_eq!(p, Phase::Running);
        let hearing = Seen {
            near_state: Some((t0 + secs(10.0), true)),
            ..Seen::default()
        };
        let (p, a) = p.step(&side, &hearing, t0 + secs(39.0));
        assert_eq!((p, a), (Phase::Running, vec![]));
        let (p, a) = Phase::Running.step(&side, &hearing, t0 + secs(40.5));
        assert!(matches!(p, Phase::Draining(_)));
        assert_eq!(
            a,
            [
                Action::Fail(Failure::NearSideSilent {
                    timeout: secs(30.0),
                    seen: true
                }),
                Action::Shutdown
            ]
        );
        let never = Failure::NearSideSilent {
            timeout: secs(30.0),
            seen: false,
        };
        assert!(never
            .line()
            .unwrap()
            .ends_with("does deploy.connect reach it?"));
        let done = Seen {
            agents_down: true,
            ..hearing
        };
        let (p, a) = Phase::Running.step(&side, &done, t0 + secs(50.0));
        assert!(matches!(p, Phase::Draining(_)) && a.is_empty());
    }

    #[test]
    fn a_drain_goes_through_its_stages_and_only_the_near_side_sends_shutdown_across() {
        let t0 = Instant::now();
        let done = Seen {
            stage_done: true,
            ..Seen::default()
        };
        for (side, across) in [
            (Side::Single, vec![]),
            (Side::Near(link(2.0)), vec![Action::Shutdown]),
            (Side::Far(link(2.0)), vec![]),
        ] {
            let (p, _) = drain(&Seen::default(), t0, Vec::new());
            let (p, a) = p.step(&side, &done, t0 + secs(1.0));
            assert_eq!(draining(p).stage, Stage::FarSide);
            assert_eq!(draining(p).until, t0 + secs(11.0));
            assert_eq!(a, across);
            let (p, a) = p.step(&side, &done, t0 + secs(2.0));
            assert_eq!(draining(p).stage, Stage::Tunnel);
            assert_eq!(draining(p).until, t0 + secs(5.0));
            assert_eq!(a, [Action::TerminateTunnel]);
            let (p, a) = p.step(&side, &done, t0 + secs(3.0));
            assert_eq!((p, a), (Phase::Done, vec![]));
        }
    }

    #[test]
    fn a_stage_that_runs_out_of_time_ends_in_sigterm_then_sigkill_and_fails_the_run() {
        let t0 = Instant::now();
        let side = Side::Single;
        let waiting = Seen::default();
        let done = Seen {
            stage_done: true,
            ..Seen::default()
        };
        let (p, _) = drain(&waiting, t0, Vec::new());
        let (p, a) = p.step(&side, &waiting, t0 + secs(10.0));
        assert_eq!(
            (draining(p).stage, a.len()),
            (Stage::ThisSide, 0),
            "not yet"
        );
        let (p, _) = p.step(&side, &waiting, t0 + secs(10.01));
        assert!(draining(p).overdue && draining(p).stage == Stage::FarSide);
        // The later stages end in time, but the run is overdue: the stragglers get SIGTERM.
        let (p, _) = p.step(&side, &done, t0 + secs(10.02));
        let (p, a) = p.step(&side, &done, t0 + secs(10.03));
        assert_eq!(draining(p).stage, Stage::Stragglers);
        assert_eq!(
            a,
            [
                Action::Shutdown,
                Action::TerminateStragglers,
                Action::Fail(Failure::Overdue)
            ]
        );
        // Those that ignore it are killed after 3 s.
        let (q, a) = p.step(&side, &waiting, t0 + secs(13.1));
        assert_eq!((q, a), (Phase::Done, vec![Action::KillStragglers]));
        let (q, a) = p.step(&side, &done, t0 + secs(11.0));
        assert_eq!((q, a), (Phase::Done, vec![]));
    }

    #[test]
    fn each_stage_waits_for_its_own_children() {
        use Role::*;
        let here = [Monitor, Agent(0), Host(0, 2), Plant];
        assert!(here.iter().all(|&r| Stage::ThisSide.waits_for(r)));
        assert!(!Stage::ThisSide.waits_for(Tunnel) && !Stage::ThisSide.waits_for(FarHost(1)));
        assert!(Stage::FarSide.waits_for(FarHost(1)) && !Stage::FarSide.waits_for(Tunnel));
        assert!(Stage::Tunnel.waits_for(Tunnel) && Stage::Stragglers.waits_for(Plant));
    }
}
