//! `encircle conform`: a bench tests itself against the protocol (docs/PROTOCOL.md §6). Pure
//! here: the fixed cases and their scenarios, how the bench's command learns a run, and the
//! verdict's words; `cli/conform.rs` runs the processes.
//!
//! Every case is a lockstep run of a few simulated seconds whose record is fixed by the
//! scenario alone, whichever plant flies it: a start at a sim time, a STOP and a START at sim
//! times (`timing.commands`), an agent that goes silent by a timeline fault, a flood and an
//! invalid command sent by an agent process that answers in lockstep. Both plants' records
//! are then compared bit for bit by replay's divergence finder.

use encircle_record::SetpointMsg;
use encircle_runtime::msg::setpoint_flags;
use encircle_runtime::scenario::{Scenario, ScenarioError, ScenarioSource, PAPER_LMPC_TOML};

use crate::replay::compare::Trace;

/// The vehicle a case flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vehicle {
    Qball,
    Unicycle,
}

/// An agent of the case that is not Encircle's plain one: `encircle agent` of that UAV with
/// `--misbehave`, in place of the launcher's (an external agent of the run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hostile {
    pub uav: usize,
    /// The `--misbehave` argument.
    pub misbehave: &'static str,
}

/// One conformance case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Case {
    pub name: &'static str,
    /// What it shows, for the listing.
    pub what: &'static str,
    pub vehicle: Vehicle,
    /// Scenario overrides (`section.key=value`), after the case's base scenario.
    pub sets: &'static [&'static str],
    /// `[[fault]]` tables added to the base scenario.
    pub faults: &'static str,
    pub hostile: Option<Hostile>,
}

/// The cases of `encircle conform plant`, in order; the unicycle's only with `--unicycle`.
pub const PLANT_CASES: &[Case] = &[
    Case {
        name: "paper-lmpc",
        what: "the paper's LMPC case: RK4 of the Qball-X4, the zero-order hold, the target",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=3"],
        faults: "",
        hostile: None,
    },
    Case {
        name: "start-at",
        what: "timing.start = \"at 1.0\": WAITING up to 1 s, the agents' hover, then the tactic",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=2.5", "timing.start=\"at 1.0\""],
        faults: "",
        hostile: None,
    },
    Case {
        name: "start-stop",
        what: "STOP at 1.0 s and START at 1.5 s on the plant's own schedule (timing.commands)",
        vehicle: Vehicle::Qball,
        sets: &[
            "timing.duration=2.5",
            "timing.commands=[{ at = 1.0, command = \"stop\" }, { at = 1.5, command = \"start\" }]",
        ],
        faults: "",
        hostile: None,
    },
    Case {
        name: "stale-agent",
        what: "UAV 1's agent answers with skips for 1.5 s (state_drop): failsafe after \
               timing.setpoint_timeout, removal after timing.removal_timeout, rejoin",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=3"],
        faults: "[[fault]]\nat = 0.5\nduration = 1.5\nuav = 1\nkind = \"state_drop\"\n\
                 probability = 1.0\n",
        hostile: None,
    },
    Case {
        name: "agent-crash",
        what: "UAV 2's agent is killed at 0.5 s: the plant stops waiting for it after \
               timing.lockstep_timeout; failsafe, removal, the landing and the vehicle down",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=3", "timing.lockstep_timeout=0.3"],
        faults: "[[fault]]\nat = 0.5\nuav = 2\nkind = \"agent_crash\"\n",
        hostile: None,
    },
    Case {
        name: "flood",
        what: "UAV 1's agent sends 20 setpoints per tick from 0.5 s to 1.5 s, the last 4 with \
               another command: only the first 16 of a tick are taken",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=2"],
        faults: "",
        hostile: Some(Hostile {
            uav: 1,
            misbehave: "flood",
        }),
    },
    Case {
        name: "invalid-command",
        what: "UAV 0's agent sends a NaN command from 0.5 s to 1.5 s, and one above \
               plant.max_command: INVALID_SETPOINT, the held command flown, then failsafe",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=2"],
        faults: "",
        hostile: Some(Hostile {
            uav: 0,
            misbehave: "invalid",
        }),
    },
    Case {
        name: "paper-nmpc",
        what: "the paper's NMPC case: the unicycle's RK4 and its bounds",
        vehicle: Vehicle::Unicycle,
        sets: &["timing.duration=3"],
        faults: "",
        hostile: None,
    },
];

/// The cases of `encircle conform agent` (the bench's agent flies `uav`; ours do the rest).
pub const AGENT_CASES: &[Case] = &[
    Case {
        name: "paper-lmpc",
        what: "the paper's LMPC case: one answer per sample, releases on the grid, deadlines",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=5"],
        faults: "",
        hostile: None,
    },
    Case {
        name: "start-at",
        what: "timing.start = \"at 1.0\": answers while WAITING, then the tactic",
        vehicle: Vehicle::Qball,
        sets: &["timing.duration=3", "timing.start=\"at 1.0\""],
        faults: "",
        hostile: None,
    },
];

impl Case {
    /// The case's resolved scenario: the paper case of its vehicle with its faults and
    /// overrides, in lockstep.
    pub fn scenario_toml(&self) -> Result<String, ScenarioError> {
        let base = match self.vehicle {
            Vehicle::Qball => PAPER_LMPC_TOML,
            Vehicle::Unicycle => include_str!("../../../scenarios/paper-nmpc.toml"),
        };
        let origin = format!("<conform case {}>", self.name);
        let mut source = ScenarioSource::from_str(&origin, &format!("{base}\n{}", self.faults))?;
        source.set("timing.mode=lockstep")?;
        for s in self.sets {
            source.set(s)?;
        }
        Ok(ScenarioSource::resolved_toml(&source.load()?))
    }
}

/// The names of the bits of `value`, a state's (`uav`) or a setpoint's (`setpoint`) flags, as
/// `ACTIVE|FAILSAFE` (`-` for none): a flags divergence says which bits differ.
pub fn flag_names(group: &str, value: u64) -> String {
    let groups = encircle_runtime::contract::flag_groups();
    let Some(g) = groups.iter().find(|g| g.key == group) else {
        return value.to_string();
    };
    let names: Vec<&str> = (g.values.iter())
        .filter(|(_, bit)| value & bit != 0)
        .map(|(name, _)| *name)
        .collect();
    if names.is_empty() {
        "-".into()
    } else {
        names.join("|")
    }
}

/// What a bench's command is told of the run it joins, as placeholders in its arguments and
/// as environment variables (docs/PROTOCOL.md §6).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFacts {
    /// `{run_id}`, `ENCIRCLE_RUN_ID`.
    pub run_id: String,
    /// `{scenario}`, `ENCIRCLE_SCENARIO`: the resolved scenario file.
    pub scenario: String,
    /// `{run_dir}`, `ENCIRCLE_RUN_DIR`: the run's directory (it holds `scenario.toml` and
    /// `expect_subscribers` too).
    pub run_dir: String,
    /// `{subscribers}`, `ENCIRCLE_EXPECT_SUBSCRIBERS`: the state subscribers a plant waits for.
    pub subscribers: usize,
    /// `{uav}`, `ENCIRCLE_UAV`: the UAV of a bench's agent.
    pub uav: Option<usize>,
}

impl RunFacts {
    /// (placeholder, environment variable, value), in order.
    pub fn pairs(&self) -> Vec<(&'static str, &'static str, String)> {
        let mut v = vec![
            ("{run_id}", "ENCIRCLE_RUN_ID", self.run_id.clone()),
            ("{scenario}", "ENCIRCLE_SCENARIO", self.scenario.clone()),
            ("{run_dir}", "ENCIRCLE_RUN_DIR", self.run_dir.clone()),
            (
                "{subscribers}",
                "ENCIRCLE_EXPECT_SUBSCRIBERS",
                self.subscribers.to_string(),
            ),
        ];
        if let Some(i) = self.uav {
            v.push(("{uav}", "ENCIRCLE_UAV", i.to_string()));
        }
        v
    }

    /// The bench's command line with every placeholder replaced.
    pub fn substitute(&self, argv: &[String]) -> Vec<String> {
        let pairs = self.pairs();
        argv.iter()
            .map(|a| pairs.iter().fold(a.clone(), |a, (p, _, v)| a.replace(p, v)))
            .collect()
    }
}

/// The cases to run: all of `cases` (the unicycle's only if `unicycle`), or those named.
pub fn select<'a>(
    cases: &'a [Case],
    names: &[String],
    unicycle: bool,
) -> Result<Vec<&'a Case>, String> {
    if names.is_empty() {
        return Ok(cases
            .iter()
            .filter(|c| unicycle || c.vehicle == Vehicle::Qball)
            .collect());
    }
    names
        .iter()
        .map(|n| {
            cases.iter().find(|c| c.name == n).ok_or_else(|| {
                let all: Vec<&str> = cases.iter().map(|c| c.name).collect();
                format!("--case {n}: no such case; the cases are {}", all.join(", "))
            })
        })
        .collect()
}

/// Whether UAV `uav`'s setpoints in `trace` keep the answer rules (docs/PROTOCOL.md §4): one
/// answer per published sample but the last (END), answering that sample (`tick` and
/// `reply_tick`), `seq` rising, and an MPC release (or a skip) on every tick of the UAV's grid
/// while the tactic runs. A summary of what it checked, or the first breach.
pub fn answer_rules(trace: &Trace, s: &Scenario, uav: usize) -> Result<String, String> {
    let grid = s.release_grid();
    let Some(&end) = trace.states.keys().max() else {
        return Err("the record has no state".into());
    };
    let (mut last_seq, mut releases, mut answered) = (None::<u64>, 0u64, 0u64);
    for &k in trace.states.keys().filter(|&&k| k < end) {
        let answers: Vec<&SetpointMsg> = (trace.setpoints)
            .range((k, uav, 0)..=(k, uav, u64::MAX))
            .map(|(_, sp)| sp)
            .collect();
        let sp = match answers.as_slice() {
            [one] => *one,
            [] => return Err(format!("tick {k}: UAV {uav} did not answer the sample")),
            many => {
                return Err(format!(
                    "tick {k}: UAV {uav} answered the sample {} times (seq {:?}); the rule is once",
                    many.len(),
                    many.iter().map(|sp| sp.seq).collect::<Vec<_>>()
                ))
            }
        };
        if sp.reply_tick != k {
            return Err(format!(
                "tick {k}: UAV {uav}'s answer has reply_tick {}, not the sample's tick",
                sp.reply_tick
            ));
        }
        if last_seq.is_some_and(|q| sp.seq <= q) {
            return Err(format!(
                "tick {k}: UAV {uav}'s seq {} does not rise (the last was {})",
                sp.seq,
                last_seq.unwrap_or(0)
            ));
        }
        last_seq = Some(sp.seq);
        answered += 1;
        let waiting = sp.flags & setpoint_flags::WAITING != 0;
        if grid.on_grid(uav, k) && !waiting {
            if !matches!(sp.kind.as_ref(), "mpc" | "skip") {
                return Err(format!(
                    "tick {k} is a release of UAV {uav} (every {} ticks, phase {}) but its \
                     answer is {:?}, not \"mpc\"",
                    grid.per(),
                    grid.phase(uav),
                    sp.kind
                ));
            }
            releases += 1;
        }
    }
    Ok(format!(
        "{answered} samples answered once each, {releases} releases on the grid, deadlines met"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Scenario {
        ScenarioSource::from_str("t", text).unwrap().load().unwrap()
    }

    #[test]
    fn every_case_is_a_short_valid_lockstep_scenario() {
        for c in PLANT_CASES.iter().chain(AGENT_CASES) {
            let s = load(
                &c.scenario_toml()
                    .unwrap_or_else(|e| panic!("{}: {e}", c.name)),
            );
            assert_eq!(s.timing.mode, encircle_runtime::scenario::Mode::Lockstep);
            assert!(s.timing.duration <= 5.0, "{}: keep CI short", c.name);
            let unicycle = s.plant.vehicle == encircle_runtime::scenario::Vehicle::Unicycle;
            assert_eq!(unicycle, c.vehicle == Vehicle::Unicycle, "{}", c.name);
        }
    }

    #[test]
    fn placeholders_and_names_are_replaced_and_unknown_cases_named() {
        let f = RunFacts {
            run_id: "c1".into(),
            scenario: "/r/s.toml".into(),
            run_dir: "/r".into(),
            subscribers: 4,
            uav: None,
        };
        let argv: Vec<String> = [
            "plant",
            "--run-id={run_id}",
            "{scenario}",
            "-n",
            "{subscribers}",
        ]
        .map(String::from)
        .into();
        assert_eq!(
            f.substitute(&argv),
            ["plant", "--run-id=c1", "/r/s.toml", "-n", "4"]
        );
        assert_eq!(f.pairs().len(), 4);
        assert_eq!(flag_names("uav", 7), "ACTIVE|FAILSAFE|STALE_SETPOINT");
        assert_eq!(flag_names("setpoint", 0), "-");
        let all = select(PLANT_CASES, &[], false).unwrap();
        assert!(all.iter().all(|c| c.vehicle == Vehicle::Qball));
        assert_eq!(
            select(PLANT_CASES, &[], true).unwrap().len(),
            PLANT_CASES.len()
        );
        let e = select(PLANT_CASES, &["nope".into()], false).unwrap_err();
        assert!(e.contains("nope") && e.contains("paper-lmpc"), "{e}");
    }
}
