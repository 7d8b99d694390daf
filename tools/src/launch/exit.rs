//! What a child's end means: its exit status, classified by its role and by the kills the run
//! planned. Pure.

use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;

use super::plan::Role;

/// How a process ended, as the supervisor reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Code(i32),
    Signal(i32),
    Unknown,
}

impl From<ExitStatus> for Status {
    fn from(s: ExitStatus) -> Self {
        match (s.code(), s.signal()) {
            (Some(c), _) => Self::Code(c),
            (None, Some(sig)) => Self::Signal(sig),
            _ => Self::Unknown,
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Code(c) => write!(f, "exit status {c}"),
            Self::Signal(sig) => write!(f, "signal {sig}"),
            Self::Unknown => write!(f, "unknown status"),
        }
    }
}

impl Status {
    pub fn success(self) -> bool {
        self == Self::Code(0)
    }
}

/// A child's end, classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Exit status 0: it did its part.
    Finished,
    /// The recorder's exit status for a timing contract that did not hold: it did its job, and
    /// the launcher reports the contract, not a crash.
    ContractBroken,
    /// A SIGKILL the fault timeline or an injection announced: a death, but no failure of the run.
    PlannedKill,
    /// Any other end.
    Crashed(Status),
}

impl Exit {
    /// Whether the process died (as opposed to ending of its own accord): reported, published as
    /// a process event, and considered for a restart.
    pub fn died(self) -> bool {
        matches!(self, Self::PlannedKill | Self::Crashed(_))
    }

    /// Whether this end fails the run.
    pub fn fails_run(self) -> bool {
        matches!(self, Self::Crashed(_))
    }
}

/// Classifies the end of a child of `role`, with `kills_expected` planned SIGKILLs of it not yet
/// seen. `contract_broken` is the recorder's exit code for a broken timing contract.
pub fn classify(role: Role, status: Status, kills_expected: u32, contract_broken: u8) -> Exit {
    match status {
        s if s.success() => Exit::Finished,
        Status::Code(c) if role == Role::Monitor && c == i32::from(contract_broken) => {
            Exit::ContractBroken
        }
        Status::Signal(libc::SIGKILL) if kills_expected > 0 => Exit::PlannedKill,
        s => Exit::Crashed(s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BROKEN: u8 = 4;

    #[test]
    fn exit_0_is_finished_for_every_role() {
        for role in [Role::Monitor, Role::Agent(1), Role::Plant, Role::Tunnel] {
            assert_eq!(classify(role, Status::Code(0), 0, BROKEN), Exit::Finished);
            assert_eq!(classify(role, Status::Code(0), 2, BROKEN), Exit::Finished);
        }
    }

    #[test]
    fn only_the_recorder_reports_a_broken_contract() {
        let four = Status::Code(4);
        assert_eq!(
            classify(Role::Monitor, four, 0, BROKEN),
            Exit::ContractBroken
        );
        assert_eq!(classify(Role::Plant, four, 0, BROKEN), Exit::Crashed(four));
        assert_eq!(
            classify(Role::Monitor, Status::Code(1), 0, BROKEN),
            Exit::Crashed(Status::Code(1))
        );
        assert!(!Exit::ContractBroken.died() && !Exit::ContractBroken.fails_run());
    }

    #[test]
    fn a_sigkill_is_planned_only_while_a_kill_is_expected() {
        let kill = Status::Signal(libc::SIGKILL);
        assert_eq!(classify(Role::Agent(1), kill, 1, BROKEN), Exit::PlannedKill);
        assert_eq!(classify(Role::Plant, kill, 2, BROKEN), Exit::PlannedKill);
        assert_eq!(
            classify(Role::Agent(1), kill, 0, BROKEN),
            Exit::Crashed(kill)
        );
        // Any other signal is a crash, planned kill or not.
        let segv = Status::Signal(libc::SIGSEGV);
        assert_eq!(
            classify(Role::Agent(1), segv, 1, BROKEN),
            Exit::Crashed(segv)
        );
        assert!(Exit::PlannedKill.died() && !Exit::PlannedKill.fails_run());
        assert!(Exit::Crashed(kill).died() && Exit::Crashed(kill).fails_run());
    }

    #[test]
    fn statuses_read_and_print_as_the_log_and_the_record_expect() {
        assert_eq!(Status::Signal(9).to_string(), "signal 9");
        assert_eq!(Status::Code(3).to_string(), "exit status 3");
        assert_eq!(
            Status::from(ExitStatus::from_raw(libc::SIGKILL)),
            Status::Signal(9)
        );
        assert_eq!(Status::from(ExitStatus::from_raw(3 << 8)), Status::Code(3));
    }
}
