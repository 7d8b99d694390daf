//! `[[expect]]`: the temporal rules a run is held to (docs/ARCHITECTURE.md §7.1), typed and
//! validated with the scenario. The evaluator that judges them lives in the record crate
//! (`encircle_record::expect`), where the monitor and `encircle report` both reach it.
//!
//! A rule is one of three shapes, chosen by which of `after`, `always`, `never` it sets:
//!
//! - `after = EVENT, expect = EVENT | "formation", within = S`: every `after` event (of a
//!   `[[fault]]` kind, a process event or a reaction) is followed within S seconds by the
//!   `expect` event (of the same UAV, or of `uav = "any"`), or by a sample whose formation is
//!   within the convergence tolerances of §4.5. `edge = "end"` counts from the end of a fault's
//!   window instead of its onset.
//! - `always = "r_min", at_least = M`: every live UAV's distance to the target stays ≥ M.
//! - `never = EVENT | "mpc_miss"`: no such event (or MPC deadline miss), or with
//!   `outside = "fault"` none outside the windows of the run's faults (`grace` s longer each).

use serde::{Deserialize, Serialize};

use crate::event::Reaction;
use crate::msg::{FaultKind, LifecycleKind};

/// The reactions and process events a rule may name, besides the fault kinds
/// ([`FaultKind::name`]): what `/fault` records (docs/ARCHITECTURE.md §6), derived from
/// [`Reaction::ALL`] and [`LifecycleKind::ALL`].
pub const EVENT_NAMES: [&str; Reaction::ALL.len() + LifecycleKind::ALL.len()] = {
    let mut names = [""; Reaction::ALL.len() + LifecycleKind::ALL.len()];
    let mut i = 0;
    while i < Reaction::ALL.len() {
        names[i] = Reaction::ALL[i].as_str();
        i += 1;
    }
    let mut j = 0;
    while j < LifecycleKind::ALL.len() {
        names[i + j] = LifecycleKind::ALL[j].name();
        j += 1;
    }
    names
};

/// The pseudo-event of `expect`: the formation within the tolerances of §4.5.
pub const FORMATION: &str = "formation";
/// The pseudo-event of `never`: an MPC release whose setpoint missed its deadline.
pub const MPC_MISS: &str = "mpc_miss";
/// The quantity of `always`: the least distance of a live UAV to the target.
pub const R_MIN: &str = "r_min";

/// One `[[expect]]` entry as written. Only the keys of its shape may be set; [`Expect::rule`]
/// gives the typed rule of a validated entry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// Named in every violation; default `expect[i]`.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after: Option<String>,
    /// `"same"` (default: the trigger's UAV, or any for a trigger of all UAVs) or `"any"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uav: Option<UavMatch>,
    /// `"start"` (default) or `"end"` of the trigger's window (fault kinds only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge: Option<Edge>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expect: Option<String>,
    /// s, ≥ 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub always: Option<String>,
    /// m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_least: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub never: Option<String>,
    /// `"fault"`: only outside the fault windows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outside: Option<Outside>,
    /// s ≥ 0 added to the end of each fault window (`outside = "fault"` only); default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grace: Option<f64>,
}

/// `uav`: which UAV's event answers a trigger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UavMatch {
    Same,
    Any,
}

/// `edge`: where a fault's obligation starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Edge {
    Start,
    End,
}

/// `outside`: the windows a `never` rule exempts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outside {
    Fault,
}

/// What a `after` rule waits for.
#[derive(Debug, Clone, PartialEq)]
pub enum Response {
    Event(String),
    Formation,
}

/// What a `never` rule forbids.
#[derive(Debug, Clone, PartialEq)]
pub enum Forbidden {
    Event(String),
    MpcMiss,
}

/// A validated rule.
#[derive(Debug, Clone, PartialEq)]
pub enum Rule {
    After {
        trigger: String,
        uav: UavMatch,
        edge: Edge,
        response: Response,
        within: f64,
    },
    /// `r_min ≥ at_least`.
    RMin { at_least: f64 },
    Never {
        what: Forbidden,
        /// `Some(grace)`: exempt the fault windows, each `grace` s longer.
        outside_faults: Option<f64>,
    },
}

impl Expect {
    /// The rule's name in violations: `name`, or `expect[i]`.
    pub fn label(&self, i: usize) -> String {
        if self.name.is_empty() {
            format!("expect[{i}]")
        } else {
            self.name.clone()
        }
    }

    /// The typed rule; `None` only for an entry that [`validate`] refuses.
    pub fn rule(&self) -> Option<Rule> {
        if let Some(trigger) = &self.after {
            let response = match self.expect.as_deref()? {
                FORMATION => Response::Formation,
                e => Response::Event(e.into()),
            };
            return Some(Rule::After {
                trigger: trigger.clone(),
                uav: self.uav.unwrap_or(UavMatch::Same),
                edge: self.edge.unwrap_or(Edge::Start),
                response,
                within: self.within?,
            });
        }
        if self.always.is_some() {
            return Some(Rule::RMin {
                at_least: self.at_least?,
            });
        }
        let what = match self.never.as_deref()? {
            MPC_MISS => Forbidden::MpcMiss,
            e => Forbidden::Event(e.into()),
        };
        Some(Rule::Never {
            what,
            outside_faults: self.outside.map(|_| self.grace.unwrap_or(0.0)),
        })
    }
}

/// Whether `name` is something `/fault` records: a fault kind, a reaction or a process event.
pub fn is_event(name: &str) -> bool {
    fault_kind(name).is_some() || EVENT_NAMES.contains(&name)
}

/// The fault kind called `name`.
pub fn fault_kind(name: &str) -> Option<FaultKind> {
    FaultKind::ALL.into_iter().find(|k| k.name() == name)
}

type Invalid = (String, String);

/// Entry `i`: one shape, known names, a fault kind the timeline has, ranges. Keys are named
/// `expect[i].key`; `faults` are the kinds of the run's `[[fault]]` entries.
pub fn validate(i: usize, e: &Expect, faults: &[FaultKind]) -> Result<(), Invalid> {
    let key = |k: &str| format!("expect[{i}].{k}");
    let set = [
        ("after", e.after.is_some()),
        ("always", e.always.is_some()),
        ("never", e.never.is_some()),
    ];
    let shapes: Vec<&str> = set.iter().filter(|s| s.1).map(|s| s.0).collect();
    if shapes.len() != 1 {
        let what = if shapes.is_empty() {
            "none is set".to_string()
        } else {
            format!("{} are set", shapes.join(" and "))
        };
        return Err((
            format!("expect[{i}]"),
            format!("a rule sets exactly one of after, always, never: {what}"),
        ));
    }
    let shape = shapes[0];
    let own: &[&str] = match shape {
        "after" => &["after", "uav", "edge", "expect", "within"],
        "always" => &["always", "at_least"],
        _ => &["never", "outside", "grace"],
    };
    let given = [
        ("uav", e.uav.is_some()),
        ("edge", e.edge.is_some()),
        ("expect", e.expect.is_some()),
        ("within", e.within.is_some()),
        ("at_least", e.at_least.is_some()),
        ("outside", e.outside.is_some()),
        ("grace", e.grace.is_some()),
    ];
    if let Some((k, _)) = given.iter().find(|(k, g)| *g && !own.contains(k)) {
        return Err((key(k), format!("is not a key of a `{shape}` rule")));
    }
    match shape {
        "after" => validate_after(e, faults, &key),
        "always" => validate_always(e, &key),
        _ => validate_never(e, &key),
    }
}

fn validate_after(
    e: &Expect,
    faults: &[FaultKind],
    key: &impl Fn(&str) -> String,
) -> Result<(), Invalid> {
    let after = e.after.as_deref().unwrap_or_default();
    known_event(after, &key("after"))?;
    if let Some(kind) = fault_kind(after) {
        if !faults.contains(&kind) {
            return Err((
                key("after"),
                format!("= \"{after}\" names a fault kind the scenario has no [[fault]] of"),
            ));
        }
    } else if e.edge == Some(Edge::End) {
        return Err((
            key("edge"),
            format!("= \"end\" needs a fault kind in after: \"{after}\" has no window"),
        ));
    }
    let Some(expect) = e.expect.as_deref() else {
        return Err((
            key("expect"),
            "is missing: an event or \"formation\"".into(),
        ));
    };
    if expect != FORMATION {
        known_event(expect, &key("expect"))?;
    } else if e.uav.is_some() {
        return Err((
            key("uav"),
            "is not a key of a rule expecting \"formation\" (the whole swarm)".into(),
        ));
    }
    match e.within {
        Some(w) if w.is_finite() && w >= 0.0 => Ok(()),
        Some(w) => Err((
            key("within"),
            format!("= {w} is out of range: allowed ≥ 0 s"),
        )),
        None => Err((key("within"), "is missing: how long, s".into())),
    }
}

fn validate_always(e: &Expect, key: &impl Fn(&str) -> String) -> Result<(), Invalid> {
    let always = e.always.as_deref().unwrap_or_default();
    if always != R_MIN {
        return Err((
            key("always"),
            format!("= \"{always}\" is not a quantity a rule can bound: allowed \"{R_MIN}\""),
        ));
    }
    match e.at_least {
        Some(m) if m.is_finite() => Ok(()),
        Some(m) => Err((
            key("at_least"),
            format!("= {m} is out of range: allowed a finite number"),
        )),
        None => Err((key("at_least"), "is missing: the least r, m".into())),
    }
}

fn validate_never(e: &Expect, key: &impl Fn(&str) -> String) -> Result<(), Invalid> {
    let never = e.never.as_deref().unwrap_or_default();
    if never != MPC_MISS {
        known_event(never, &key("never"))?;
    }
    if e.grace.is_some() && e.outside.is_none() {
        return Err((key("grace"), "needs outside = \"fault\"".into()));
    }
    match e.grace {
        Some(g) if !(g.is_finite() && g >= 0.0) => Err((
            key("grace"),
            format!("= {g} is out of range: allowed ≥ 0 s"),
        )),
        _ => Ok(()),
    }
}

fn known_event(name: &str, key: &str) -> Result<(), Invalid> {
    if is_event(name) {
        return Ok(());
    }
    let kinds: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
    Err((
        key.into(),
        format!(
            "= \"{name}\" is not an event: allowed a fault kind ({}) or one of {}",
            kinds.join(", "),
            EVENT_NAMES.join(", ")
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::event::EventKind;

    #[test]
    fn every_name_the_monitor_can_write_is_a_rules_event_and_no_other() {
        // `/fault`'s kind is an EventKind: every one of them, and nothing else, is a name a rule
        // may use (besides the pseudo-events), so no rule can wait for a name never written.
        for k in EventKind::all() {
            assert!(
                is_event(k.as_str()),
                "{k} is written but no rule may name it"
            );
        }
        for name in EVENT_NAMES {
            assert!(
                EventKind::from_name(name).is_some(),
                "{name} is never written"
            );
        }
        assert_eq!(
            EVENT_NAMES.len() + FaultKind::ALL.len(),
            EventKind::all().count()
        );
        for pseudo in [FORMATION, MPC_MISS, R_MIN] {
            assert!(EventKind::from_name(pseudo).is_none(), "{pseudo}");
        }
    }

    fn after(a: &str, x: &str, w: f64) -> Expect {
        Expect {
            after: Some(a.into()),
            expect: Some(x.into()),
            within: Some(w),
            ..Expect::default()
        }
    }

    #[test]
    fn each_shape_gives_its_rule() {
        let e = after("agent_crash", "failsafe_entered", 0.3);
        assert!(validate(0, &e, &[FaultKind::AgentCrash]).is_ok());
        assert_eq!(
            e.rule(),
            Some(Rule::After {
                trigger: "agent_crash".into(),
                uav: UavMatch::Same,
                edge: Edge::Start,
                response: Response::Event("failsafe_entered".into()),
                within: 0.3
            })
        );
        let e = Expect {
            never: Some("mpc_miss".into()),
            outside: Some(Outside::Fault),
            ..Expect::default()
        };
        assert!(validate(0, &e, &[]).is_ok());
        assert_eq!(
            e.rule(),
            Some(Rule::Never {
                what: Forbidden::MpcMiss,
                outside_faults: Some(0.0)
            })
        );
    }

    #[test]
    fn bad_rules_name_the_key() {
        let err = |e: &Expect, faults: &[FaultKind]| validate(2, e, faults).unwrap_err();
        let (k, m) = err(
            &after("agent_crash", "failsafe_entered", -1.0),
            &[FaultKind::AgentCrash],
        );
        assert_eq!(k, "expect[2].within");
        assert!(m.contains("≥ 0"), "{m}");
        let (k, m) = err(
            &after("agent_crash", "failsafe_entred", 0.3),
            &[FaultKind::AgentCrash],
        );
        assert_eq!(k, "expect[2].expect");
        assert!(m.contains("failsafe_entred"), "{m}");
        let (k, m) = err(
            &after("link_cut", "formation", 30.0),
            &[FaultKind::AgentCrash],
        );
        assert_eq!(k, "expect[2].after");
        assert!(m.contains("no [[fault]]"), "{m}");
        let mut e = after("removed", "rejoined", 1.0);
        e.edge = Some(Edge::End);
        assert_eq!(err(&e, &[]).0, "expect[2].edge");
        let e = Expect {
            always: Some("r_min".into()),
            at_least: Some(0.5),
            within: Some(1.0),
            ..Expect::default()
        };
        assert_eq!(err(&e, &[]).0, "expect[2].within");
        let e = Expect {
            always: Some("speed".into()),
            ..Expect::default()
        };
        assert_eq!(err(&e, &[]).0, "expect[2].always");
        let (k, m) = err(&Expect::default(), &[]);
        assert_eq!(k, "expect[2]");
        assert!(m.contains("none is set"), "{m}");
    }
}
