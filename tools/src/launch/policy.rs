//! The supervision policy: what to do about a child that ended, given what the plan expects of it,
//! the scenario's `[supervisor]` settings, its restarts so far and the time. Pure.

use std::path::Path;
use std::time::{Duration, Instant};

use encircle_runtime::scenario::Supervisor;

use super::exit::Exit;
use super::plan::{ChildPlan, EndsRun, NoRestart, Restart, Role};

/// What the supervisor does next about a child that ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Nothing: it ended of its own accord and the run goes on (agents and the recorder end on
    /// the plant's last sample).
    Ended,
    /// Start it again at `at`, as restart `n` of `max`.
    Restart { at: Instant, n: u32, max: u32 },
    /// Leave it down; the run goes on.
    StayDown(Reason),
    /// End the run.
    EndRun(Reason),
}

/// Why a child stays down or ends the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The plant finished: the run is complete.
    Completed,
    /// It is never restarted (see [`NoRestart`]).
    Never(NoRestart),
    /// `[supervisor] restart = true`, and it has used all its restarts.
    OutOfRestarts,
    /// Restarts are off (`[supervisor] restart = false`).
    RestartsOff,
}

/// Decides about `child`, which ended with `exit` after `restarts` restarts, at `now`.
pub fn decide(
    child: &ChildPlan,
    exit: Exit,
    config: &Supervisor,
    restarts: u32,
    now: Instant,
) -> Decision {
    let down = |reason| match child.ends_run {
        EndsRun::Never => Decision::StayDown(reason),
        EndsRun::WhenDown | EndsRun::WhenEnded => Decision::EndRun(reason),
    };
    if !exit.died() {
        return match child.ends_run {
            EndsRun::WhenEnded => Decision::EndRun(Reason::Completed),
            EndsRun::Never | EndsRun::WhenDown => Decision::Ended,
        };
    }
    match child.restart {
        Restart::Never(why) => down(Reason::Never(why)),
        _ if config.restart && restarts < config.max_restarts => Decision::Restart {
            at: now + Duration::from_secs_f64(config.restart_delay),
            n: restarts + 1,
            max: config.max_restarts,
        },
        _ if config.restart => down(Reason::OutOfRestarts),
        _ => down(Reason::RestartsOff),
    }
}

/// The launcher's line about a decision for `role` (none for a plain end, or an agent that stays
/// down because restarts are off). `record` is named when the recorder is gone.
pub fn explain(decision: Decision, role: Role, delay: f64, record: &Path) -> Option<String> {
    let reason = match decision {
        Decision::Ended => return None,
        Decision::Restart { n, max, .. } => {
            return Some(format!(
                "restarting {role} in {delay} s (restart {n} of {max})"
            ))
        }
        Decision::StayDown(r) | Decision::EndRun(r) => r,
    };
    let line = match (reason, role) {
        (Reason::Completed, _) => return None,
        (Reason::Never(NoRestart::Recorder), _) => format!(
            "the record {} stops here; the swarm flies on without a recorder",
            record.display()
        ),
        (Reason::Never(NoRestart::LockstepPlant), _) => {
            "a lockstep run cannot go on without its plant: the run ends".into()
        }
        (_, Role::Tunnel) => "this side's end of the link is gone: the run ends".into(),
        (Reason::OutOfRestarts, Role::FarHost(_)) => {
            format!("{role} has used all its restarts: its UAVs stay in failsafe, then removed")
        }
        (Reason::RestartsOff, Role::FarHost(_)) => format!(
            "{role} is gone, and its agents with it: its UAVs go to failsafe, then are removed \
             ([supervisor] restart = true starts it again)"
        ),
        (Reason::OutOfRestarts, Role::Plant) => {
            "the plant has used all its restarts: the run ends".into()
        }
        (Reason::RestartsOff, Role::Plant) => {
            "the run ends without its plant ([supervisor] restart = true restarts it)".into()
        }
        (Reason::OutOfRestarts, _) => format!("{role} has used all its restarts: it stays down"),
        (Reason::RestartsOff, _) => return None,
    };
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::exit::Status;
    use crate::launch::plan::{Program, Start};

    fn child(role: Role, ends_run: EndsRun, restart: Restart) -> ChildPlan {
        ChildPlan {
            role,
            program: Program::Encircle,
            args: Vec::new(),
            join: Vec::new(),
            start: Start::AtOnce,
            ends_run,
            restart,
            uavs: 0..0,
            planned_kills: 0,
        }
    }

    fn agent() -> ChildPlan {
        child(Role::Agent(1), EndsRun::Never, Restart::OnCrash)
    }

    fn plant() -> ChildPlan {
        child(Role::Plant, EndsRun::WhenEnded, Restart::Resuming)
    }

    fn restarts(on: bool, max: u32) -> Supervisor {
        Supervisor {
            restart: on,
            restart_delay: 2.5,
            max_restarts: max,
        }
    }

    const CRASH: Exit = Exit::Crashed(Status::Signal(11));

    #[test]
    fn a_crashed_agent_restarts_after_the_delay_while_it_has_restarts_left() {
        let now = Instant::now();
        let d = decide(&agent(), CRASH, &restarts(true, 2), 1, now);
        let at = now + Duration::from_millis(2500);
        assert_eq!(d, Decision::Restart { at, n: 2, max: 2 });
        // A planned kill restarts as well.
        let d = decide(&agent(), Exit::PlannedKill, &restarts(true, 2), 0, now);
        assert!(matches!(d, Decision::Restart { n: 1, .. }));
        assert_eq!(
            explain(d, Role::Agent(1), 2.5, Path::new("r.mcap")).unwrap(),
            "restarting agent 1 in 2.5 s (restart 1 of 2)"
        );
    }

    #[test]
    fn an_agent_out_of_restarts_or_without_them_stays_down() {
        let now = Instant::now();
        let d = decide(&agent(), CRASH, &restarts(true, 2), 2, now);
        assert_eq!(d, Decision::StayDown(Reason::OutOfRestarts));
        assert_eq!(
            explain(d, Role::Agent(1), 2.5, Path::new("r.mcap")).unwrap(),
            "agent 1 has used all its restarts: it stays down"
        );
        let d = decide(&agent(), CRASH, &restarts(false, 2), 0, now);
        assert_eq!(d, Decision::StayDown(Reason::RestartsOff));
        assert_eq!(explain(d, Role::Agent(1), 2.5, Path::new("r.mcap")), None);
    }

    #[test]
    fn an_essential_child_that_stays_down_ends_the_run() {
        let now = Instant::now();
        let d = decide(&plant(), CRASH, &restarts(false, 1), 0, now);
        assert_eq!(d, Decision::EndRun(Reason::RestartsOff));
        assert!(explain(d, Role::Plant, 1.0, Path::new("r"))
            .unwrap()
            .contains("restart = true restarts it"));
        let d = decide(&plant(), CRASH, &restarts(true, 1), 1, now);
        assert_eq!(d, Decision::EndRun(Reason::OutOfRestarts));
        // A tunnel restarts like an agent, and ends the run once it cannot.
        let tunnel = child(Role::Tunnel, EndsRun::WhenDown, Restart::OnCrash);
        let d = decide(&tunnel, CRASH, &restarts(true, 1), 0, now);
        assert!(matches!(d, Decision::Restart { .. }));
        let d = decide(&tunnel, CRASH, &restarts(false, 1), 0, now);
        assert_eq!(d, Decision::EndRun(Reason::RestartsOff));
        assert_eq!(
            explain(d, Role::Tunnel, 1.0, Path::new("r")).unwrap(),
            "this side's end of the link is gone: the run ends"
        );
    }

    #[test]
    fn children_that_are_never_restarted_say_why() {
        let now = Instant::now();
        let on = restarts(true, 5);
        let lockstep = child(
            Role::Plant,
            EndsRun::WhenEnded,
            Restart::Never(NoRestart::LockstepPlant),
        );
        let d = decide(&lockstep, Exit::PlannedKill, &on, 0, now);
        assert_eq!(d, Decision::EndRun(Reason::Never(NoRestart::LockstepPlant)));
        let monitor = child(
            Role::Monitor,
            EndsRun::Never,
            Restart::Never(NoRestart::Recorder),
        );
        let d = decide(&monitor, CRASH, &on, 0, now);
        assert_eq!(d, Decision::StayDown(Reason::Never(NoRestart::Recorder)));
        assert_eq!(
            explain(d, Role::Monitor, 1.0, Path::new("runs/x.mcap")).unwrap(),
            "the record runs/x.mcap stops here; the swarm flies on without a recorder"
        );
        // Another host's launcher: the run goes on without it, and it comes back with restarts.
        let far = child(Role::FarHost(1), EndsRun::Never, Restart::OnCrash);
        let d = decide(&far, Exit::PlannedKill, &on, 0, now);
        assert!(matches!(d, Decision::Restart { n: 1, .. }));
        let d = decide(&far, CRASH, &restarts(false, 1), 0, now);
        assert_eq!(d, Decision::StayDown(Reason::RestartsOff));
        assert!(explain(d, Role::FarHost(1), 1.0, Path::new("r"))
            .unwrap()
            .starts_with("host 1 is gone"));
    }

    #[test]
    fn a_finished_plant_completes_the_run_and_other_ends_are_no_news() {
        let now = Instant::now();
        let on = restarts(true, 5);
        let d = decide(&plant(), Exit::Finished, &on, 0, now);
        assert_eq!(d, Decision::EndRun(Reason::Completed));
        assert_eq!(explain(d, Role::Plant, 1.0, Path::new("r")), None);
        assert_eq!(
            decide(&agent(), Exit::Finished, &on, 0, now),
            Decision::Ended
        );
        let monitor = child(
            Role::Monitor,
            EndsRun::Never,
            Restart::Never(NoRestart::Recorder),
        );
        let d = decide(&monitor, Exit::ContractBroken, &on, 0, now);
        assert_eq!(d, Decision::Ended);
        let tunnel = child(Role::Tunnel, EndsRun::WhenDown, Restart::OnCrash);
        assert_eq!(
            decide(&tunnel, Exit::Finished, &on, 0, now),
            Decision::Ended
        );
    }
}
