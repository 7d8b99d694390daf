//! `encircle replay`: a recorded lockstep run, run again through the launcher (real processes,
//! a run id and domain of their own, a temporary record), and compared with its record tick by
//! tick ([`compare`], pure); a realtime record's states fed again to the controllers, open loop
//! ([`open_loop`]). docs/ARCHITECTURE.md §6.1.

pub mod compare;
pub mod open_loop;

use std::path::{Path, PathBuf};

use encircle_record::{read_messages, Message, RunInfo};
use encircle_runtime::scenario::{
    ControllerKind, FaultKind, Mode, NmpcMode, Scenario, ScenarioSource, Start,
};

use crate::launch::{self, Side};
use compare::Trace;

/// Why a replay could not compare.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// `--tolerance` is negative or not finite.
    #[error("--tolerance {0:?}: give a finite bound ≥ 0")]
    Tolerance(f64),
    /// The file could not be read (the message names it).
    #[error("{0}")]
    Unreadable(String),
    /// The file is not a whole MCAP record, or a message in it does not parse.
    #[error(
        "{path}: not a whole record (not an MCAP file, or damaged after {messages} readable \
         messages); `encircle report` shows what it holds"
    )]
    Damaged { path: PathBuf, messages: usize },
    /// No `/run`: nothing says what scenario ran.
    #[error("{path}: the record has no /run message, so its scenario is unknown")]
    NoRun { path: PathBuf },
    /// No `/summary`: the recorder did not finish, so the record stops short.
    #[error(
        "{path}: the record has no /summary: it is truncated (its recorder did not finish), \
         and a replay would differ where it stops"
    )]
    Truncated { path: PathBuf },
    /// The recorded scenario, with `--set`, does not load.
    #[error("{path}: the recorded scenario: {message}")]
    Scenario { path: PathBuf, message: String },
    /// The scenario cannot be run again here.
    #[error("{path}: cannot replay: {why}")]
    Unsupported { path: PathBuf, why: String },
    /// The re-run failed to start, or ended without a readable record.
    #[error("the replayed run: {0}")]
    Rerun(String),
}

/// A record, read for a replay.
pub struct Recorded {
    pub run: RunInfo,
    pub trace: Trace,
    /// The plant's last sample was seen.
    pub complete: bool,
}

/// Reads the record at `path`, refusing a file that is not a whole record with a `/run` and a
/// `/summary`.
pub fn read(path: &Path) -> Result<Recorded, ReplayError> {
    let (messages, whole) =
        read_messages(path).map_err(|e| ReplayError::Unreadable(e.to_string()))?;
    if !whole {
        return Err(ReplayError::Damaged {
            path: path.into(),
            messages: messages.len(),
        });
    }
    let mut run = None;
    let mut complete = None;
    for (_, m) in &messages {
        match m {
            Message::Run(r) => run = Some(r.clone()),
            Message::Summary(s) => complete = Some(s.complete),
            _ => {}
        }
    }
    let run = run.ok_or_else(|| ReplayError::NoRun { path: path.into() })?;
    let complete = complete.ok_or_else(|| ReplayError::Truncated { path: path.into() })?;
    let trace = Trace::of(messages.iter().map(|(_, m)| m));
    Ok(Recorded {
        run,
        trace,
        complete,
    })
}

/// The recorded scenario with the `--set` overrides on top, in order.
pub fn scenario(path: &Path, run: &RunInfo, sets: &[String]) -> Result<Scenario, ReplayError> {
    let err = |e: encircle_runtime::scenario::ScenarioError| ReplayError::Scenario {
        path: path.into(),
        message: e.to_string(),
    };
    let origin = format!("{} (/run)", path.display());
    let mut source = ScenarioSource::from_str(&origin, &run.scenario).map_err(err)?;
    for s in sets {
        source.set(s).map_err(err)?;
    }
    source.load().map_err(err)
}

/// Why `s` cannot be re-run in lockstep here: a bench's own plant or agents (they are not
/// ours to start), or a host's crash (its hosts are not set up here). `None`: it can.
pub fn unsupported(s: &Scenario) -> Option<String> {
    if s.plant.external || !s.swarm.external_agents.is_empty() {
        return Some("the run had an external plant or agents, which a replay cannot start".into());
    }
    if s.fault.iter().any(|f| f.kind() == FaultKind::HostCrash) {
        return Some(
            "the run crashed a host (host_crash), and a replay runs on one host only".into(),
        );
    }
    None
}

/// A run over hosts, to be run again on this one: its deployment dropped. A lockstep run over
/// hosts is the same run as on one host (the plant waits for every answer wherever it comes
/// from), so its replay is compared as any; a realtime one's states are fed to controllers
/// here. `None` when the run had one host.
pub fn on_one_host(s: &mut Scenario) -> Option<usize> {
    let hosts = s.deploy.host.len();
    if !s.deploy.is_split() {
        return None;
    }
    s.deploy = Default::default();
    s.fault.retain(|f| f.kind() != FaultKind::LinkCut);
    Some(hosts)
}

/// What in a lockstep scenario depends on the wall clock, so that a replay may differ from its
/// record by construction, not by a change (docs/ARCHITECTURE.md §6.1).
pub fn wall_clock_dependencies(s: &Scenario) -> Vec<String> {
    let mut why = Vec::new();
    if s.controller.nmpc.mode == NmpcMode::Sqp && s.controller.kind == ControllerKind::Nmpc {
        why.push(
            "controller.nmpc.mode = \"sqp\" stops each release at a wall-time budget \
             (controller.nmpc.budget): how many QPs fit varies from run to run"
                .into(),
        );
    }
    if s.timing.start == Start::OnCommand {
        why.push("timing.start = \"on_command\": the start came by command, at a wall time".into());
    }
    for f in &s.fault {
        if matches!(f.kind(), FaultKind::AgentCrash | FaultKind::AgentStall) {
            why.push(format!(
                "the {} fault at {} s: the plant notices a silent agent after \
                 timing.lockstep_timeout of wall time",
                f.kind().name(),
                f.at
            ));
        }
    }
    why
}

/// A re-run's record and what the launcher said of it.
pub struct Rerun {
    pub trace: Trace,
    /// Every process ended cleanly.
    pub clean: bool,
    /// Wall time of the whole re-run, with start-up, s.
    pub wall_s: f64,
}

/// Runs `scenario` again in lockstep through the launcher, on run id `run_id`, recording to
/// `record`, and reads the record back.
pub fn rerun(scenario: &Scenario, run_id: &str, record: &Path) -> Result<Rerun, ReplayError> {
    if scenario.timing.mode != Mode::Lockstep {
        return Err(ReplayError::Rerun("a re-run is lockstep only".into()));
    }
    let domain = encircle_tools::join::side_domain(run_id, scenario, None)
        .map_err(|e| ReplayError::Rerun(e.to_string()))?;
    let options = launch::Options {
        run_id: run_id.into(),
        resolved: launch::resolved_path(record),
        record: record.into(),
        contract: Vec::new(),
        quiet: true,
        no_monitor: false,
    };
    let out = launch::launch(
        scenario,
        &domain,
        &Side::Single,
        &options,
        encircle_monitor::EXIT_CONTRACT_BROKEN,
    )
    .map_err(ReplayError::Rerun)?;
    let read = read(record).map_err(|e| ReplayError::Rerun(e.to_string()))?;
    Ok(Rerun {
        trace: read.trace,
        clean: out.clean,
        wall_s: out.wall.as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Scenario {
        ScenarioSource::from_str("t", text).unwrap().load().unwrap()
    }

    #[test]
    fn the_wall_clock_dependencies_of_a_lockstep_scenario_are_named() {
        assert!(wall_clock_dependencies(&Scenario::default()).is_empty());
        let faults = load(
            "[timing]\nstart = \"on_command\"\n[[fault]]\nat = 3.0\nuav = 1\nkind = \"agent_crash\"\n\
             [[fault]]\nat = 5.0\nduration = 1.0\nkind = \"setpoint_drop\"\nprobability = 0.5\n",
        );
        let why = wall_clock_dependencies(&faults);
        assert_eq!(why.len(), 2, "{why:?}");
        assert!(
            why[0].contains("on_command") && why[1].contains("agent_crash"),
            "{why:?}"
        );
        let sqp = load(
            include_str!("../../../scenarios/paper-nmpc.toml")
                .replace("\"rti\"", "\"sqp\"")
                .as_str(),
        );
        assert!(wall_clock_dependencies(&sqp)[0].contains("budget"));
    }

    #[test]
    fn a_replay_refuses_what_it_cannot_start() {
        assert!(unsupported(&Scenario::default()).is_none());
        let bench = load("[plant]\nexternal = true\n");
        assert!(unsupported(&bench).unwrap().contains("external"));
        let run = RunInfo::of("r", &Scenario::default());
        let p = Path::new("x.mcap");
        let s = scenario(p, &run, &["controller.alpha=3".into()]).unwrap();
        assert_eq!(s.controller.alpha, 3.0);
        let e = scenario(p, &run, &["controller.nope=3".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.mcap: the recorded scenario") && e.contains("nope"),
            "{e}"
        );
    }
}
