//! The judge of a run's `[[expect]]` rules (docs/ARCHITECTURE.md §7.1): one pure state machine,
//! fed the messages the record holds (fault events, state samples with their formation figures,
//! MPC misses) in sim time, which yields each rule's result at the end. The monitor feeds it
//! live; `encircle report` feeds it from a record. No I/O, no clock; memory grows only with
//! events (triggers and forbidden occurrences), never per state sample.

use encircle_runtime::expect::{fault_kind, Edge, Expect, Forbidden, Response, Rule, UavMatch};
use encircle_runtime::msg::SwarmState;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::metrics::FormationSample;
use crate::{FaultEvent, UavRef};

/// Sim-time slack of a comparison, s: times come from whole ns.
const EPS: f64 = 1e-6;
/// How long the formation must stay within its tolerances to count as formed, s: a moment's
/// fit (one live UAV is always "in formation" while the others are removed) is not re-forming.
pub const FORMATION_HOLD_S: f64 = 1.0;
/// Occurrences a `never` rule keeps to re-judge at the end (more are counted as broken).
const KEPT_OCCURRENCES: usize = 256;

/// How one rule fared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ExpectResult {
    /// `name`, or `expect[i]`.
    pub name: String,
    /// The rule in words.
    pub rule: String,
    /// `held`, `broken`, or `undecided` (the run ended before an obligation's deadline).
    pub status: String,
    /// What the rule was judged on: triggers (after), samples (always), occurrences (never).
    pub checked: u64,
    /// Each violation: the rule's name, the time and the values.
    pub violations: Vec<String>,
}

/// A trigger waiting for its response.
#[derive(Debug, Clone, Copy)]
struct Obligation {
    /// The trigger's time (its window's end for `edge = "end"`), s.
    from: f64,
    uav: UavRef,
    /// The earliest answer at or after `from`, s.
    first: Option<f64>,
}

#[derive(Debug, Clone)]
enum Progress {
    After(Vec<Obligation>),
    RMin {
        samples: u64,
        below: u64,
        /// (t, uav, r) of the first sample below, and of the least r below.
        first: Option<(f64, usize, f64)>,
        least: Option<(f64, usize, f64)>,
    },
    Never {
        /// Occurrences outside the windows known when they came, re-judged at the end.
        kept: Vec<(f64, UavRef)>,
        /// Occurrences beyond [`KEPT_OCCURRENCES`], outside the windows known then.
        overflow: u64,
        seen: u64,
    },
}

#[derive(Debug, Clone)]
struct Judged {
    name: String,
    rule: Rule,
    progress: Progress,
}

/// A fault's window, s; `end` infinite for a crash until its process restarts.
#[derive(Debug, Clone, Copy)]
struct Window {
    start: f64,
    end: f64,
    uav: UavRef,
    /// A crash: closed by the restart of its process.
    crash: bool,
}

/// The rules of a run and what has been seen of them.
#[derive(Debug, Clone)]
pub struct Expectations {
    rules: Vec<Judged>,
    windows: Vec<Window>,
    last_t: f64,
    /// Since when the formation has been within its tolerances, s.
    formed_since: Option<f64>,
}

impl Expectations {
    /// The judge of `rules` (validated with their scenario).
    pub fn new(rules: &[Expect]) -> Self {
        let rules = rules
            .iter()
            .enumerate()
            .filter_map(|(i, e)| {
                let rule = e.rule()?;
                let progress = match &rule {
                    Rule::After { .. } => Progress::After(Vec::with_capacity(16)),
                    Rule::RMin { .. } => Progress::RMin {
                        samples: 0,
                        below: 0,
                        first: None,
                        least: None,
                    },
                    Rule::Never { .. } => Progress::Never {
                        kept: Vec::with_capacity(16),
                        overflow: 0,
                        seen: 0,
                    },
                };
                Some(Judged {
                    name: e.label(i),
                    rule,
                    progress,
                })
            })
            .collect();
        Self {
            rules,
            windows: Vec::with_capacity(16),
            last_t: 0.0,
            formed_since: None,
        }
    }

    /// Whether there is anything to judge.
    pub fn is_empty(&self) -> bool {
        self.rules.is_empty()
    }

    /// A `/fault` message: a fault's window, a trigger, an answer, or a forbidden occurrence.
    pub fn on_event(&mut self, e: &FaultEvent) {
        let injection = e.is_injection();
        self.window(e, injection);
        // A fault kind's occurrence is its injection; a reaction or process event is itself.
        let occurs = |name: &str| e.kind == name && (injection || fault_kind(name).is_none());
        let windows = &self.windows;
        for j in &mut self.rules {
            match (&j.rule, &mut j.progress) {
                (
                    Rule::After {
                        trigger,
                        uav,
                        edge,
                        response,
                        ..
                    },
                    Progress::After(open),
                ) => {
                    if let Response::Event(r) = response {
                        if occurs(r) {
                            answer(open, e.t, e.uav, *uav);
                        }
                    }
                    if occurs(trigger) {
                        let start = e.at.unwrap_or(e.t);
                        let from = match edge {
                            Edge::Start => start,
                            Edge::End => start + e.duration.unwrap_or(0.0),
                        };
                        open.push(Obligation {
                            from,
                            uav: e.uav,
                            first: None,
                        });
                    }
                }
                (
                    Rule::Never {
                        what: Forbidden::Event(name),
                        outside_faults,
                    },
                    Progress::Never {
                        kept,
                        overflow,
                        seen,
                    },
                ) if occurs(name) => {
                    *seen += 1;
                    keep(windows, *outside_faults, kept, overflow, e.t, e.uav);
                }
                _ => {}
            }
        }
    }

    /// A fault's window opens at its injection; a crash's closes at its process's restart.
    fn window(&mut self, e: &FaultEvent, injection: bool) {
        if injection {
            let start = e.at.unwrap_or(e.t);
            let duration = e.duration.unwrap_or(0.0);
            self.windows.push(Window {
                start,
                end: if duration > 0.0 {
                    start + duration
                } else {
                    f64::INFINITY
                },
                uav: e.uav,
                crash: duration <= 0.0,
            });
        } else if e.kind == "process_restart" {
            let open = self
                .windows
                .iter_mut()
                .filter(|w| w.crash && w.end.is_infinite());
            for w in open.filter(|w| w.uav == e.uav) {
                w.end = e.t;
            }
        }
    }

    /// A state sample, with its formation figures (`FormationMetrics::observe`).
    pub fn on_state(&mut self, s: &SwarmState, formation: &FormationSample) {
        let t = s.t_ns as f64 / 1e9;
        self.last_t = self.last_t.max(t);
        self.formed_since = if formation.ok {
            Some(self.formed_since.unwrap_or(t))
        } else {
            None
        };
        let since = self.formed_since;
        for j in &mut self.rules {
            match (&j.rule, &mut j.progress) {
                (
                    Rule::After {
                        response: Response::Formation,
                        ..
                    },
                    Progress::After(open),
                ) => {
                    if let Some(since) = since {
                        formed(open, since, t);
                    }
                }
                (
                    Rule::RMin { at_least },
                    Progress::RMin {
                        samples,
                        below,
                        first,
                        least,
                    },
                ) => {
                    *samples += 1;
                    let Some((uav, r)) = r_min(s) else {
                        continue;
                    };
                    if r < *at_least {
                        *below += 1;
                        first.get_or_insert((t, uav, r));
                        if least.is_none_or(|l| r < l.2) {
                            *least = Some((t, uav, r));
                        }
                    }
                }
                _ => {}
            }
        }
    }

    /// An MPC release of `uav` at sim time `t` (s) whose setpoint missed its deadline.
    pub fn on_mpc_miss(&mut self, uav: usize, t: f64) {
        let windows = &self.windows;
        for j in &mut self.rules {
            if let (
                Rule::Never {
                    what: Forbidden::MpcMiss,
                    outside_faults,
                },
                Progress::Never {
                    kept,
                    overflow,
                    seen,
                },
            ) = (&j.rule, &mut j.progress)
            {
                *seen += 1;
                keep(
                    windows,
                    *outside_faults,
                    kept,
                    overflow,
                    t,
                    UavRef::One(uav as u32),
                );
            }
        }
    }

    /// Each rule's result, for a run that reached sim time `end` (s).
    pub fn finish(&self, end: f64) -> Vec<ExpectResult> {
        let end = end.max(self.last_t);
        self.rules.iter().map(|j| self.judge(j, end)).collect()
    }

    fn judge(&self, j: &Judged, end: f64) -> ExpectResult {
        let (checked, violations, undecided) = match (&j.rule, &j.progress) {
            (rule @ Rule::After { .. }, Progress::After(open)) => {
                judge_after(&j.name, rule, open, end)
            }
            (Rule::RMin { at_least }, p @ Progress::RMin { .. }) => {
                judge_r_min(&j.name, *at_least, p)
            }
            (
                Rule::Never {
                    what,
                    outside_faults,
                },
                p @ Progress::Never { .. },
            ) => self.judge_never(&j.name, what, *outside_faults, p),
            _ => (0, Vec::new(), false),
        };
        let status = if !violations.is_empty() {
            "broken"
        } else if undecided {
            "undecided"
        } else {
            "held"
        };
        ExpectResult {
            name: j.name.clone(),
            rule: describe(&j.rule),
            status: status.into(),
            checked,
            violations,
        }
    }
}

impl Expectations {
    fn judge_never(
        &self,
        name: &str,
        what: &Forbidden,
        outside_faults: Option<f64>,
        p: &Progress,
    ) -> Verdict {
        let Progress::Never {
            kept,
            overflow,
            seen,
        } = p
        else {
            return (0, Vec::new(), false);
        };
        let what = match what {
            Forbidden::MpcMiss => "mpc_miss",
            Forbidden::Event(e) => e.as_str(),
        };
        let outside: Vec<&(f64, UavRef)> = kept
            .iter()
            .filter(|(t, u)| !in_window(&self.windows, outside_faults, *t, *u))
            .collect();
        let count = outside.len() as u64 + overflow;
        let where_ = if outside_faults.is_some() {
            " outside every fault window"
        } else {
            ""
        };
        let v = outside.first().map_or(Vec::new(), |(t, u)| {
            vec![format!(
                "expect {name}: {what} of {} at t={t:.2} s{where_} ({count} in all)",
                uav_name(*u)
            )]
        });
        (*seen, v, false)
    }
}

/// What a rule was judged on, its violations, and whether an obligation is still open.
type Verdict = (u64, Vec<String>, bool);

fn judge_r_min(name: &str, at_least: f64, p: &Progress) -> Verdict {
    let Progress::RMin {
        samples,
        below,
        first: Some(f),
        least: Some(l),
    } = p
    else {
        let samples = match p {
            Progress::RMin { samples, .. } => *samples,
            _ => 0,
        };
        return (samples, Vec::new(), false);
    };
    let v = format!(
        "expect {name}: r_min ≥ {at_least:.2} m broken at t={:.2} s: UAV {} at r = {:.3} m \
         (least {:.3} m, UAV {} at t={:.2} s; {below} samples below)",
        f.0, f.1, f.2, l.2, l.1, l.0
    );
    (*samples, vec![v], false)
}

/// An answer at `t` of `uav` to every open obligation it matches.
fn answer(open: &mut [Obligation], t: f64, uav: UavRef, how: UavMatch) {
    for o in open.iter_mut() {
        let matches = how == UavMatch::Any
            || matches!(o.uav, UavRef::All | UavRef::Plant)
            || uav == UavRef::All
            || uav == o.uav;
        if matches && t >= o.from - EPS && o.first.is_none_or(|f| t < f) {
            o.first = Some(t);
        }
    }
}

/// The formation has held from `since` to `t`: an obligation is answered at the first time
/// from its start on that the formation then held for [`FORMATION_HOLD_S`].
fn formed(open: &mut [Obligation], since: f64, t: f64) {
    for o in open.iter_mut().filter(|o| o.first.is_none()) {
        let from = since.max(o.from);
        if t - from >= FORMATION_HOLD_S - EPS {
            o.first = Some(from);
        }
    }
}

/// Keeps an occurrence at `t` unless it falls in a window known now.
fn keep(
    windows: &[Window],
    outside_faults: Option<f64>,
    kept: &mut Vec<(f64, UavRef)>,
    overflow: &mut u64,
    t: f64,
    uav: UavRef,
) {
    if in_window(windows, outside_faults, t, uav) {
        return;
    }
    if kept.len() < KEPT_OCCURRENCES {
        kept.push((t, uav));
    } else {
        *overflow += 1;
    }
}

/// Whether `t` is exempt: `outside_faults` is set and `t` lies in a fault's window (extended
/// by the grace). Any fault's window counts, whichever UAV it hits: a fault disturbs the swarm.
fn in_window(windows: &[Window], outside_faults: Option<f64>, t: f64, _uav: UavRef) -> bool {
    let Some(grace) = outside_faults else {
        return false;
    };
    windows
        .iter()
        .any(|w| t >= w.start - EPS && t <= w.end + grace + EPS)
}

/// The live UAV nearest the target and its distance.
fn r_min(s: &SwarmState) -> Option<(usize, f64)> {
    let tg = &s.target;
    s.active()
        .iter()
        .enumerate()
        .filter(|(_, u)| u.is_live(s.tick))
        .map(|(i, u)| (i, (u.x - tg.x).hypot(u.y - tg.y)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn judge_after(name: &str, rule: &Rule, open: &[Obligation], end: f64) -> (u64, Vec<String>, bool) {
    let Rule::After {
        trigger,
        edge,
        response,
        within,
        ..
    } = rule
    else {
        return (0, Vec::new(), false);
    };
    let what = match response {
        Response::Event(e) => e.as_str(),
        Response::Formation => "formation",
    };
    let when = match edge {
        Edge::Start => "",
        Edge::End => " ended",
    };
    let mut violations = Vec::new();
    let mut undecided = false;
    for o in open {
        let deadline = o.from + within;
        let late = match o.first {
            Some(f) if f <= deadline + EPS => continue,
            Some(f) => format!("first at {f:.2} s"),
            None if end + EPS < deadline => {
                undecided = true;
                continue;
            }
            None => format!("not seen by the end, t={end:.2} s"),
        };
        violations.push(format!(
            "expect {name}: after {trigger} of {}{when} at t={:.2} s: {what} not seen within {within:.2} s ({late})",
            uav_name(o.uav),
            o.from
        ));
    }
    (open.len() as u64, violations, undecided)
}

fn uav_name(u: UavRef) -> String {
    match u {
        UavRef::One(i) => format!("UAV {i}"),
        UavRef::All => "all UAVs".into(),
        UavRef::Plant => "the plant".into(),
    }
}

/// The rule in words.
fn describe(rule: &Rule) -> String {
    match rule {
        Rule::After {
            trigger,
            uav,
            edge,
            response,
            within,
        } => {
            let what = match response {
                Response::Event(e) => e.as_str(),
                Response::Formation => "formation",
            };
            let edge = match edge {
                Edge::Start => "",
                Edge::End => " ends",
            };
            let of = match (response, uav) {
                (Response::Formation, _) => "",
                (_, UavMatch::Same) => " (same UAV)",
                (_, UavMatch::Any) => " (any UAV)",
            };
            format!("after {trigger}{edge}: {what}{of} within {within} s")
        }
        Rule::RMin { at_least } => format!("r_min ≥ {at_least} m always"),
        Rule::Never {
            what,
            outside_faults,
        } => {
            let name = match what {
                Forbidden::MpcMiss => "mpc_miss",
                Forbidden::Event(e) => e.as_str(),
            };
            match outside_faults {
                Some(g) => format!("never {name} outside a fault window (+{g} s)"),
                None => format!("never {name}"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EventClass, EventKind, EventSource};
    use encircle_runtime::expect::Outside;
    use encircle_runtime::msg::{flags, UavState};

    fn event(t: f64, kind: &'static str, uav: UavRef) -> FaultEvent {
        let injection = fault_kind(kind).is_some();
        let what = if injection {
            EventClass::Injection
        } else {
            EventClass::Reaction
        };
        let kind = EventKind::from_name(kind).expect("a name /fault records");
        let mut e = FaultEvent::new(t, what, kind, uav, EventSource::Monitor);
        e.at = injection.then_some(t);
        e
    }

    fn after(trigger: &str, expect: &str, within: f64) -> Expect {
        Expect {
            name: "r".into(),
            after: Some(trigger.into()),
            expect: Some(expect.into()),
            within: Some(within),
            ..Expect::default()
        }
    }

    /// A sample at `t` of UAVs at distances `r` from the target at the origin.
    fn state(t: f64, r: &[f64]) -> SwarmState {
        let mut s = SwarmState::default();
        s.head.n = r.len() as u32;
        s.head.tick = (t * 100.0).round() as u64;
        s.head.t_ns = (t * 1e9).round() as u64;
        for (u, r) in s.uavs.iter_mut().zip(r) {
            *u = UavState {
                x: *r,
                flags: flags::ACTIVE,
                stamp_tick: s.head.tick,
                ..UavState::default()
            };
        }
        s
    }

    fn sample(t: f64, ok: bool) -> FormationSample {
        FormationSample {
            t,
            n_live: 3,
            worst: [0.0; 3],
            ok,
        }
    }

    #[test]
    fn an_answer_in_time_holds_and_a_late_one_is_named_with_its_time() {
        let rules = [after("agent_crash", "failsafe_entered", 0.3)];
        let mut x = Expectations::new(&rules);
        x.on_event(&event(20.0, "agent_crash", UavRef::One(1)));
        // Another UAV's failsafe does not answer UAV 1's crash.
        x.on_event(&event(20.1, "failsafe_entered", UavRef::One(2)));
        x.on_event(&event(20.41, "failsafe_entered", UavRef::One(1)));
        let r = &x.finish(30.0)[0];
        assert_eq!(r.status, "broken");
        assert_eq!(
            r.violations,
            vec![
                "expect r: after agent_crash of UAV 1 at t=20.00 s: failsafe_entered not seen \
                  within 0.30 s (first at 20.41 s)"
            ]
        );

        let mut x = Expectations::new(&rules);
        x.on_event(&event(20.0, "agent_crash", UavRef::One(1)));
        x.on_event(&event(20.21, "failsafe_entered", UavRef::One(1)));
        let r = &x.finish(30.0)[0];
        assert_eq!((r.status.as_str(), r.checked), ("held", 1), "{r:?}");

        // uav = "any": another UAV's answer counts.
        let mut any = rules[0].clone();
        any.uav = Some(UavMatch::Any);
        let mut x = Expectations::new(&[any]);
        x.on_event(&event(20.0, "agent_crash", UavRef::One(1)));
        x.on_event(&event(20.1, "failsafe_entered", UavRef::One(2)));
        assert_eq!(x.finish(30.0)[0].status, "held");
    }

    #[test]
    fn no_answer_is_broken_at_the_end_or_undecided_before_the_deadline() {
        let rules = [after("agent_crash", "failsafe_entered", 0.3)];
        let mut x = Expectations::new(&rules);
        x.on_event(&event(20.0, "agent_crash", UavRef::One(1)));
        assert_eq!(x.finish(20.1)[0].status, "undecided");
        let r = &x.finish(25.0)[0];
        assert_eq!(r.status, "broken");
        assert!(
            r.violations[0].contains("not seen by the end, t=25.00 s"),
            "{r:?}"
        );
        // No trigger: nothing to break.
        let r = &Expectations::new(&rules).finish(25.0)[0];
        assert_eq!((r.status.as_str(), r.checked), ("held", 0));
    }

    #[test]
    fn the_formation_after_a_windows_end_counts_from_the_end() {
        let mut rule = after("link_cut", "formation", 30.0);
        rule.edge = Some(Edge::End);
        let cut = |x: &mut Expectations| {
            let mut e = event(10.0, "link_cut", UavRef::All);
            e.duration = Some(5.0);
            x.on_event(&e);
        };
        let mut x = Expectations::new(std::slice::from_ref(&rule));
        cut(&mut x);
        // Within tolerance during the cut: not the re-forming the rule waits for; nor a fit
        // shorter than the hold.
        let at =
            |x: &mut Expectations, t: f64, ok: bool| x.on_state(&state(t, &[1.5]), &sample(t, ok));
        at(&mut x, 12.0, true);
        at(&mut x, 20.0, false);
        at(&mut x, 21.0, true);
        at(&mut x, 21.5, true);
        at(&mut x, 21.6, false);
        at(&mut x, 46.0, true);
        at(&mut x, 46.5, true);
        let r = &x.finish(60.0)[0];
        assert!(
            r.violations[0].ends_with("(not seen by the end, t=60.00 s)"),
            "{r:?}"
        );
        at(&mut x, 47.0, true);
        let r = &x.finish(60.0)[0];
        assert_eq!(r.status, "broken");
        assert_eq!(
            r.violations[0],
            "expect r: after link_cut of all UAVs ended at t=15.00 s: formation not seen within \
             30.00 s (first at 46.00 s)"
        );
        // Formed before the window's end and still formed a hold later: formed at the end.
        let mut x = Expectations::new(&[rule]);
        cut(&mut x);
        at(&mut x, 14.0, true);
        at(&mut x, 16.0, true);
        assert_eq!(x.finish(60.0)[0].status, "held");
    }

    #[test]
    fn r_min_names_the_first_and_the_least_breach() {
        let rule = Expect {
            name: "r-safe".into(),
            always: Some("r_min".into()),
            at_least: Some(0.5),
            ..Expect::default()
        };
        let mut x = Expectations::new(std::slice::from_ref(&rule));
        let f = sample(0.0, false);
        x.on_state(&state(1.0, &[1.5, 0.9]), &f);
        x.on_state(&state(2.0, &[1.5, 0.45]), &f);
        x.on_state(&state(3.0, &[0.4, 0.45]), &f);
        // A UAV that is not live does not count.
        let mut dead = state(4.0, &[1.5, 0.1]);
        dead.uavs[1].flags |= flags::REMOVED;
        x.on_state(&dead, &f);
        let r = &x.finish(4.0)[0];
        assert_eq!(r.checked, 4);
        assert_eq!(
            r.violations,
            vec![
                "expect r-safe: r_min ≥ 0.50 m broken at t=2.00 s: UAV 1 at r = 0.450 m \
                  (least 0.400 m, UAV 0 at t=3.00 s; 2 samples below)"
            ]
        );
        let mut x = Expectations::new(&[rule]);
        x.on_state(&state(1.0, &[1.5, 0.9]), &f);
        x.on_state(&dead, &f);
        assert_eq!(x.finish(4.0)[0].status, "held");
    }

    #[test]
    fn misses_in_a_fault_window_are_exempt_and_others_are_named() {
        let rule = Expect {
            name: "no-miss".into(),
            never: Some("mpc_miss".into()),
            outside: Some(Outside::Fault),
            grace: Some(1.0),
            ..Expect::default()
        };
        let mut x = Expectations::new(std::slice::from_ref(&rule));
        let mut stall = event(5.0, "agent_stall", UavRef::One(0));
        stall.duration = Some(2.0);
        x.on_event(&stall);
        x.on_mpc_miss(0, 5.5);
        x.on_mpc_miss(0, 7.9); // in the grace
        x.on_mpc_miss(2, 9.3);
        x.on_mpc_miss(2, 9.4);
        let r = &x.finish(10.0)[0];
        assert_eq!(r.checked, 4);
        assert_eq!(
            r.violations,
            vec!["expect no-miss: mpc_miss of UAV 2 at t=9.30 s outside every fault window (2 in all)"]
        );
        // A miss decided before its window's injection is known is re-judged at the end.
        let mut x = Expectations::new(std::slice::from_ref(&rule));
        x.on_mpc_miss(0, 5.5);
        x.on_event(&stall);
        assert_eq!(x.finish(10.0)[0].status, "held");
        // A crash's window lasts until its process restarts.
        let mut x = Expectations::new(&[rule]);
        x.on_event(&event(5.0, "agent_crash", UavRef::One(1)));
        x.on_mpc_miss(1, 6.0);
        let mut restart = event(8.0, "process_restart", UavRef::One(1));
        restart.event = EventClass::Process;
        x.on_event(&restart);
        x.on_mpc_miss(1, 8.5);
        x.on_mpc_miss(1, 9.5);
        let r = &x.finish(10.0)[0];
        assert!(r.violations[0].contains("at t=9.50 s"), "{r:?}");
    }

    #[test]
    fn a_forbidden_event_is_named() {
        let rule = Expect {
            never: Some("near_miss".into()),
            ..Expect::default()
        };
        let mut x = Expectations::new(&[rule]);
        assert_eq!(x.finish(1.0)[0].status, "held");
        x.on_event(&event(3.0, "near_miss", UavRef::One(2)));
        let r = &x.finish(4.0)[0];
        assert_eq!(r.name, "expect[0]");
        assert_eq!(
            r.violations,
            vec!["expect expect[0]: near_miss of UAV 2 at t=3.00 s (1 in all)"]
        );
    }
}
