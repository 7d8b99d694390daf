//! The run's `[[expect]]` rules judged from its record (docs/ARCHITECTURE.md §7.1): the
//! scenario's own, from `/run`'s resolved scenario, and any extra ones (`report --expect`),
//! through the same evaluator the monitor feeds live.

use encircle_record::expect::{ExpectResult, Expectations};
use encircle_record::metrics::FormationMetrics;
use encircle_runtime::msg::{run_flags, SwarmState, MAX_UAVS};
use encircle_runtime::scenario::{Expect, Scenario, ScenarioSource};

use super::{fill, RunData, Tactic};

/// The scenario of the record (`None` if `/run`'s text no longer loads).
pub fn scenario_of(data: &RunData) -> Option<Scenario> {
    ScenarioSource::from_str("run", &data.info.scenario)
        .and_then(|s| s.load())
        .ok()
}

/// Each rule's result: the scenario's rules, then `data.extra_rules`.
pub fn expectations(data: &RunData) -> Vec<ExpectResult> {
    let mut rules = scenario_of(data).map(|s| s.expect).unwrap_or_default();
    rules.extend(data.extra_rules.iter().cloned());
    if rules.is_empty() {
        return Vec::new();
    }
    let mut x = Expectations::new(&rules);
    // Triggers and windows first: an answer counts from its trigger's time, whatever the order.
    for e in &data.faults {
        x.on_event(e);
    }
    let info = &data.info;
    let tactic = Tactic::of(data);
    let mut m = FormationMetrics::new(info.n, info.r_d, info.phi_d);
    let mut state = Box::new(SwarmState::default());
    state.head.n = info.n.min(MAX_UAVS) as u32;
    for tick in &data.ticks {
        fill(&mut state, tick);
        if tactic.waiting_at(tick.t) {
            state.head.run_flags |= run_flags::WAITING;
        }
        let f = m.observe(&state);
        x.on_state(&state, &f);
    }
    for (uav, t) in mpc_misses(data) {
        x.on_mpc_miss(uav, t);
    }
    x.finish(data.sim_time_s())
}

/// Each MPC miss, (UAV, release time s): the summary's first miss ticks (exact), and past
/// those the `/timing/mpc/<i>` message that first counted it (its time, once a sim second).
fn mpc_misses(data: &RunData) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    for uav in 0..data.info.n {
        let exact: Vec<f64> = data
            .summary
            .as_ref()
            .and_then(|s| s.timing.agents.get(uav))
            .map(|a| {
                let ticks = &a.mpc.first_misses;
                ticks.iter().map(|k| *k as f64 * data.info.tick_s).collect()
            })
            .unwrap_or_default();
        let mut counted = exact.len() as u64;
        out.extend(exact.into_iter().map(|t| (uav, t)));
        for &(i, t, misses) in &data.mpc_misses {
            while i == uav && counted < misses {
                out.push((uav, t));
                counted += 1;
            }
        }
    }
    out
}

/// The report's lines for `results`.
pub fn expect_lines(results: &[ExpectResult]) -> Vec<String> {
    if results.is_empty() {
        return Vec::new();
    }
    let mut lines = vec!["expectations:".to_string()];
    for r in results {
        lines.push(format!(
            "  {:<9} {}: {} ({} checked)",
            r.status, r.name, r.rule, r.checked
        ));
        lines.extend(r.violations.iter().map(|v| format!("    {v}")));
    }
    lines
}

/// Extra rules from `text` (a file of `[[expect]]` entries named `origin`), against the run's
/// scenario.
pub fn extra_rules(data: &RunData, origin: &str, text: &str) -> Result<Vec<Expect>, String> {
    let scenario = scenario_of(data).unwrap_or_default();
    let mut rules = ScenarioSource::from_str(origin, text)
        .and_then(|s| s.load_expect(&scenario))
        .map_err(|e| e.to_string())?;
    // Named by their place in their own file, not after the scenario's.
    for (i, r) in rules.iter_mut().enumerate() {
        if r.name.is_empty() {
            r.name = format!("{origin} expect[{i}]");
        }
    }
    Ok(rules)
}
