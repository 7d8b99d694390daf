//! `encircle-bench lmpc` and `encircle-bench nmpc`: solve times of the controllers on the paper
//! cases flown in closed loop, without IPC, each against a baseline solving the same releases.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use encircle_agents::agent::{lmpc_params, nmpc_params};
use encircle_agents::geometry::{polar, Neighbours, Ring};
use encircle_agents::lmpc::{feedback_linearise, Lmpc, LmpcInput, SolveStatus};
use encircle_agents::nmpc::{Nmpc, NmpcInput, NmpcParams, SqpMode};
use encircle_plant::plant::Vehicles;
use encircle_runtime::msg::{Setpoint, SwarmState, TargetState, UavState, MAX_UAVS};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::timing::{LatencyHistogram, LatencySummary};

/// The LMPC built once and updated in place, against a fresh solver per release, on the same
/// QPs; which runs first alternates, so that cache effects favour neither.
pub fn lmpc(path: Option<PathBuf>, seconds: f64) -> ExitCode {
    let scenario = match load(path, seconds) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let (mut in_place, mut fresh) = match (
        Lmpc::new(lmpc_params(&scenario)),
        Lmpc::new(lmpc_params(&scenario)),
    ) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => return bad_input(e),
    };
    let model = scenario.controller.model;
    let (mut h_in, mut h_fresh) = (histogram(), histogram());
    let (mut releases, mut max_dv) = (0u64, 0.0f64);
    let release = |_: usize, u: &UavState, t: &TargetState, nb: &Neighbours| {
        let input = LmpcInput {
            own: polar(u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy),
            d_lead: nb.d_lead,
            d_lag: nb.d_lag,
        };
        let (a, b) = if releases.is_multiple_of(2) {
            time_both(
                || in_place.solve(&input),
                || fresh.solve_fresh(&input),
                [&mut h_in, &mut h_fresh],
            )
        } else {
            let (b, a) = time_both(
                || fresh.solve_fresh(&input),
                || in_place.solve(&input),
                [&mut h_fresh, &mut h_in],
            );
            (a, b)
        };
        releases += 1;
        max_dv = max_dv
            .max((a.v[0] - b.v[0]).abs())
            .max((a.v[1] - b.v[1]).abs());
        a.v
    };
    fly(&scenario, release, |u, t, held| {
        feedback_linearise(&model, [u.x, u.y, u.vx, u.vy], t, held)
    });
    let (a, b) = (h_in.summary(), h_fresh.summary());
    let n = scenario.swarm.n;
    table(
        &format!(
            "LMPC solve time, {} ({n} UAVs, {seconds} s, {releases} releases), µs:",
            scenario.name
        ),
        &[("in place (update_q/b)", &a), ("fresh per release", &b)],
    );
    println!(
        "ratio fresh / in place: p50 {:.2}×, p99 {:.2}×; largest |Δv| between the two: {max_dv:.1e}",
        b.p50_ns as f64 / a.p50_ns.max(1) as f64,
        b.p99_ns as f64 / a.p99_ns.max(1) as f64
    );
    ExitCode::SUCCESS
}

/// The NMPC's real-time iteration flies; a full SQP under its budget solves the same releases
/// alongside.
pub fn nmpc(path: Option<PathBuf>, seconds: f64) -> ExitCode {
    let path = path.unwrap_or_else(|| {
        encircle_tools::shipped_scenario("paper-nmpc.toml")
            .unwrap_or_else(|| PathBuf::from("scenarios/paper-nmpc.toml"))
    });
    let scenario = match load(Some(path), seconds) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let rti_params = nmpc_params(&scenario);
    let full_params = NmpcParams {
        mode: SqpMode::Full {
            max_iterations: scenario.controller.nmpc.max_iterations,
        },
        ..rti_params
    };
    let n = scenario.swarm.n;
    let solvers = |p: NmpcParams| (0..n).map(|_| Nmpc::new(p)).collect::<Result<Vec<_>, _>>();
    let (mut rti, mut full) = match (solvers(rti_params), solvers(full_params)) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => return bad_input(e),
    };
    let (mut h_rti, mut h_full) = (histogram(), histogram());
    let mut out_of_time = 0u64;
    let release = |i: usize, u: &UavState, t: &TargetState, nb: &Neighbours| {
        let input = NmpcInput {
            p: [u.x, u.y, u.theta, u.speed],
            target: *t,
            d_lead: nb.d_lead,
            d_lag: nb.d_lag,
        };
        let (a, b) = time_both(
            || rti[i].solve(&input),
            || full[i].solve(&input),
            [&mut h_rti, &mut h_full],
        );
        out_of_time += u64::from(b.status == SolveStatus::MaxTime);
        a.u
    };
    fly(&scenario, release, |_, _, held| held);
    let (a, b) = (h_rti.summary(), h_full.summary());
    table(
        &format!(
            "NMPC solve time, {} ({n} UAVs, {seconds} s), µs:",
            scenario.name
        ),
        &[("real-time iteration", &a), ("full SQP (budget)", &b)],
    );
    println!(
        "full SQP / RTI: p50 {:.2}×, p99 {:.2}×; full SQP ran out of its {} ms budget {out_of_time} times",
        b.p50_ns as f64 / a.p50_ns.max(1) as f64,
        b.p99_ns as f64 / a.p99_ns.max(1) as f64,
        scenario.controller.nmpc.budget * 1e3
    );
    ExitCode::SUCCESS
}

/// The scenario at `path` (default: the built-in paper case), to fly for `seconds`.
fn load(path: Option<PathBuf>, seconds: f64) -> Result<Scenario, ExitCode> {
    encircle_tools::load_scenario(path.as_ref(), &[format!("timing.duration={seconds}")])
        .map_err(bad_input)
}

/// Prints bad input and gives its exit status, 2.
fn bad_input(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(2)
}

fn histogram() -> LatencyHistogram {
    LatencyHistogram::new(1_000_000_000)
}

/// Runs `first`, then `second`, and records the wall time of each into its histogram.
fn time_both<A, B>(
    first: impl FnOnce() -> A,
    second: impl FnOnce() -> B,
    into: [&mut LatencyHistogram; 2],
) -> (A, B) {
    let t0 = Instant::now();
    let a = first();
    let t1 = Instant::now();
    let b = second();
    let t2 = Instant::now();
    let [ha, hb] = into;
    ha.record((t1 - t0).as_nanos() as u64);
    hb.record((t2 - t1).as_nanos() as u64);
    (a, b)
}

/// Flies `scenario` in closed loop on the plant's vehicle models, with no IPC: at every control
/// release, `release(i, uav, target, neighbours)` gives UAV i's new held input (the UAVs sorted
/// by angle once per release); every tick, `command(uav, target, held)` turns the held input
/// into the command the plant applies.
fn fly(
    scenario: &Scenario,
    mut release: impl FnMut(usize, &UavState, &TargetState, &Neighbours) -> [f64; 2],
    command: impl Fn(&UavState, &TargetState, [f64; 2]) -> [f64; 2],
) {
    let n = scenario.swarm.n;
    let mut vehicles = Vehicles::new(scenario);
    let mut state = Box::new(SwarmState::default());
    let mut ring = Ring::with_capacity(MAX_UAVS);
    let mut held = vec![[0.0f64; 2]; n];
    let tpc = scenario.ticks_per_control();
    for k in 0..scenario.total_ticks() {
        vehicles.write(&mut state);
        state.tick = k;
        let t = state.target;
        let uavs = &state.uavs[..n];
        if k % tpc == 0 {
            ring.rebuild(
                uavs.iter()
                    .enumerate()
                    .map(|(i, u)| (i, (u.y - t.y).atan2(u.x - t.x))),
            );
            for (i, u) in uavs.iter().enumerate() {
                let nb = ring.neighbours(i).expect("every UAV is in the ring");
                held[i] = release(i, u, &t, &nb);
            }
        }
        for (i, u) in uavs.iter().enumerate() {
            vehicles.accept(&Setpoint {
                uav: i as u32,
                tick: k,
                seq: k,
                cmd: command(u, &t, held[i]),
                ..Default::default()
            });
        }
        vehicles.step(k);
    }
}

/// A solve-time table: a title, then one row per solver, µs.
fn table(title: &str, rows: &[(&str, &LatencySummary)]) {
    println!("{title}");
    println!(
        "{:<24} {:>8} {:>10} {:>10} {:>10} {:>10}",
        "solver", "count", "min", "p50", "p99", "max"
    );
    for (name, s) in rows {
        line(name, s);
    }
}

fn line(name: &str, s: &LatencySummary) {
    let us = |ns: u64| ns as f64 / 1e3;
    println!(
        "{name:<24} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
        s.count,
        us(s.min_ns),
        us(s.p50_ns),
        us(s.p99_ns),
        us(s.max_ns)
    );
}
