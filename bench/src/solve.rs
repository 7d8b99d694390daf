//! `encircle-bench lmpc` and `encircle-bench nmpc`: solve times of the controllers on the paper
//! cases flown in closed loop, without IPC, each against a baseline solving the same releases.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use encircle_agents::agent::{lmpc_params, nmpc_params};
use encircle_agents::geometry::{polar, Neighbours, Ring};
use encircle_agents::lmpc::{
    feedback_linearise, Lmpc, LmpcError, LmpcInput, LmpcOutput, LmpcParams, Refusal, SolveStatus,
};
use encircle_agents::nmpc::{Nmpc, NmpcError, NmpcInput, NmpcOutput, NmpcParams, SqpMode};
use encircle_agents::separation::{gather_near, Near};
use encircle_plant::plant::Vehicles;
use encircle_runtime::msg::{Setpoint, SwarmState, TargetState, UavState, MAX_UAVS};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::timing::{LatencyHistogram, LatencySummary};

/// The LMPC as the agents solve it (built once and updated in place; the solver with separation
/// rows at the releases with a UAV near, the one without otherwise; the fast path first) against
/// the same choice with clarabel alone, the solver with rows at every release, a fresh solver per
/// release, and no separation at all (`d_min = 0`), on the same releases; all but the agents'
/// call clarabel at every release. The order of each pair of solves alternates, so that cache
/// effects favour neither.
pub fn lmpc(path: Option<PathBuf>, seconds: f64) -> ExitCode {
    let scenario = match load(path, seconds) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let ([mut rows, mut fresh, mut plain], mut agent, mut clarabel) = match lmpc_solvers(&scenario)
    {
        Ok(s) => s,
        Err(e) => return bad_input(e),
    };
    let model = scenario.controller.model;
    let mut run = LmpcRun::default();
    let release = |_: usize, u: &UavState, t: &TargetState, nb: &Neighbours, near: &Near| {
        let input = LmpcInput {
            own: polar(u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy),
            d_lead: nb.d_lead,
            d_lag: nb.d_lag,
            respace: 0.0,
        };
        let [h_rows, h_fresh, h_plain] = &mut run.h.0;
        let odd = !run.releases.is_multiple_of(2);
        let ((a, ta), (b, tb)) = alternate(
            odd,
            || rows.solve_with(&input, near),
            || fresh.solve_fresh_with(&input, near),
        );
        h_rows.record(ta);
        h_fresh.record(tb);
        time_one(|| plain.solve(&input), h_plain);
        let flown = run.fast.add(
            odd,
            || agent.solve(&input, near),
            || clarabel.solve(&input, near),
        );
        if !flown.fast {
            run.fast.refused(agent.refusal(near));
        }
        run.releases += 1;
        run.sep.add(near, a.slack);
        let dv = (a.v[0] - b.v[0]).abs().max((a.v[1] - b.v[1]).abs());
        run.max_dv = run.max_dv.max(dv);
        flown.v
    };
    fly(&scenario, release, |u, t, held| {
        feedback_linearise(&model, [u.x, u.y, u.vx, u.vy], t, held)
    });
    run.print(&scenario, seconds);
    ExitCode::SUCCESS
}

/// The LMPCs of `encircle-bench lmpc`: clarabel alone with rows at every release, fresh, and
/// without separation; the agents' choice with the fast path and with clarabel alone.
fn lmpc_solvers(scenario: &Scenario) -> Result<([Lmpc; 3], AgentLmpc, AgentLmpc), LmpcError> {
    let with = lmpc_params(scenario);
    let without = LmpcParams { d_min: 0.0, ..with };
    let clarabel = [Lmpc::new(with)?, Lmpc::new(with)?, Lmpc::new(without)?].map(|mut l| {
        l.set_fast_path(false);
        l
    });
    Ok((
        clarabel,
        AgentLmpc::new(with, without, true)?,
        AgentLmpc::new(with, without, false)?,
    ))
}

/// What `encircle-bench lmpc` measures.
#[derive(Default)]
struct LmpcRun {
    /// Rows at every release, fresh per release, no separation.
    h: Histograms<3>,
    fast: FastCount,
    sep: SeparationCount,
    releases: u64,
    /// The largest |Δv| between rows at every release in place and fresh.
    max_dv: f64,
}

impl LmpcRun {
    fn print(&self, scenario: &Scenario, seconds: f64) {
        let [rows, fresh, none] = self.h.summaries();
        let [agent, clarabel, taken] = self.fast.summaries();
        let (n, releases) = (scenario.swarm.n, self.releases);
        table(
            &format!(
                "LMPC solve time, {} ({n} UAVs, {seconds} s, {releases} releases, d_min = {} m), µs:",
                scenario.name,
                scenario.d_min()
            ),
            &[
                ("as the agents solve", &agent),
                ("same, clarabel alone", &clarabel),
                ("rows at every release", &rows),
                ("fresh per release", &fresh),
                ("no separation", &none),
            ],
        );
        println!(
            "ratio fresh / in place (rows at every release): p50 {:.2}×, p99 {:.2}×; largest |Δv| between the two: {:.1e}",
            ratio(fresh.p50_ns, rows.p50_ns),
            ratio(fresh.p99_ns, rows.p99_ns),
            self.max_dv
        );
        self.fast.print(releases, &taken, &clarabel, &agent);
        let agents = ("as the agents solve, clarabel alone", &clarabel);
        self.sep.print(releases, agents, &rows, &none);
    }
}

/// The agents' choice of LMPC (agents/src/agent.rs, `Pair`): rows only with a UAV near.
struct AgentLmpc {
    rows: Lmpc,
    plain: Lmpc,
}

impl AgentLmpc {
    fn new(with: LmpcParams, without: LmpcParams, fast: bool) -> Result<Self, LmpcError> {
        let (mut rows, mut plain) = (Lmpc::new(with)?, Lmpc::new(without)?);
        rows.set_fast_path(fast);
        plain.set_fast_path(fast);
        Ok(Self { rows, plain })
    }

    fn solve(&mut self, input: &LmpcInput, near: &Near) -> LmpcOutput {
        if near.is_empty() {
            self.plain.solve(input)
        } else {
            self.rows.solve_with(input, near)
        }
    }

    /// Why the fast path refused the last release solved with `near`.
    fn refusal(&self, near: &Near) -> Option<Refusal> {
        match near.is_empty() {
            true => self.plain.fast_refusal(),
            false => self.rows.fast_refusal(),
        }
    }
}

/// What [`FastCount`] reads of a solve: whether the fast path took it, and the command.
trait Flown {
    fn fast(&self) -> bool;
    fn command(&self) -> [f64; 2];
}

impl Flown for LmpcOutput {
    fn fast(&self) -> bool {
        self.fast
    }
    fn command(&self) -> [f64; 2] {
        self.v
    }
}

impl Flown for NmpcOutput {
    fn fast(&self) -> bool {
        self.fast
    }
    fn command(&self) -> [f64; 2] {
        self.u
    }
}

/// The agents' controller with its fast path (combined) against clarabel alone on the same
/// releases, and the releases the fast path took.
#[derive(Default)]
struct FastCount {
    /// Combined, clarabel alone, and the combined solves the fast path took.
    h: Histograms<3>,
    taken: u64,
    /// Releases the fast path refused, by [`Refusal::ALL`] index.
    refused: [u64; Refusal::ALL.len()],
    /// The largest |Δv| between the combined solver and clarabel.
    max_dv: f64,
}

impl FastCount {
    /// Times both (clarabel first when `odd`); returns the combined solver's output.
    fn add<O: Flown>(
        &mut self,
        odd: bool,
        combined: impl FnOnce() -> O,
        clarabel: impl FnOnce() -> O,
    ) -> O {
        let ((a, ta), (b, tb)) = alternate(odd, combined, clarabel);
        let [h_combined, h_clarabel, h_taken] = &mut self.h.0;
        h_combined.record(ta);
        h_clarabel.record(tb);
        if a.fast() {
            self.taken += 1;
            h_taken.record(ta);
        }
        let (va, vb) = (a.command(), b.command());
        let dv = (va[0] - vb[0]).abs().max((va[1] - vb[1]).abs());
        self.max_dv = self.max_dv.max(dv);
        a
    }

    /// Counts a release the fast path gave to clarabel, by why (none: invalid input).
    fn refused(&mut self, why: Option<Refusal>) {
        if let Some(i) = why.and_then(|w| Refusal::ALL.iter().position(|&r| r == w)) {
            self.refused[i] += 1;
        }
    }

    /// Combined, clarabel alone, fast path taken.
    fn summaries(&self) -> [LatencySummary; 3] {
        self.h.summaries()
    }

    fn print(
        &self,
        releases: u64,
        taken: &LatencySummary,
        clarabel: &LatencySummary,
        combined: &LatencySummary,
    ) {
        let us = |ns: u64| ns as f64 / 1e3;
        println!(
            "fast path: taken at {} of {releases} releases ({:.1} %); p50/p99 µs: fast path {:.2}/{:.2}, clarabel alone {:.1}/{:.1}, combined {:.2}/{:.1}",
            self.taken,
            100.0 * self.taken as f64 / releases.max(1) as f64,
            us(taken.p50_ns),
            us(taken.p99_ns),
            us(clarabel.p50_ns),
            us(clarabel.p99_ns),
            us(combined.p50_ns),
            us(combined.p99_ns)
        );
        println!(
            "  clarabel alone / combined: p50 {:.1}×, p99 {:.1}×; largest |Δv| between the two: {:.1e}",
            ratio(clarabel.p50_ns, combined.p50_ns),
            ratio(clarabel.p99_ns, combined.p99_ns),
            self.max_dv
        );
        let why: Vec<String> = Refusal::ALL
            .iter()
            .zip(self.refused)
            .filter(|&(_, n)| n > 0)
            .map(|(r, n)| format!("{} {n}", r.name()))
            .collect();
        if !why.is_empty() {
            println!("  refused: {}", why.join(", "));
        }
    }
}

/// The NMPC's real-time iteration as the agents solve it flies; the real-time iteration with
/// separation rows at every release, a full SQP under its budget, and the real-time iteration
/// without separation (`d_min = 0`) solve the same releases alongside.
pub fn nmpc(path: Option<PathBuf>, seconds: f64) -> ExitCode {
    let path = path.unwrap_or_else(|| {
        encircle_tools::shipped_scenario("paper-nmpc.toml")
            .unwrap_or_else(|| PathBuf::from("scenarios/paper-nmpc.toml"))
    });
    let scenario = match load(Some(path), seconds) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let [mut rti, mut full, plain, sep_rows, mut none, plain_c, sep_rows_c] =
        match nmpc_solvers(&scenario) {
            Ok(s) => s,
            Err(e) => return bad_input(e),
        };
    let mut agent = AgentNmpc::new(plain, sep_rows);
    let mut twin = AgentNmpc::new(plain_c, sep_rows_c);
    let mut run = NmpcRun::default();
    let release = |i: usize, u: &UavState, t: &TargetState, nb: &Neighbours, near: &Near| {
        let input = NmpcInput {
            p: [u.x, u.y, u.theta, u.speed],
            target: *t,
            d_lead: nb.d_lead,
            d_lag: nb.d_lag,
            respace: 0.0,
        };
        let NmpcRun {
            h: Histograms([h_rti, h_full, h_none]),
            fast,
            sep,
            out_of_time,
            releases,
        } = &mut run;
        // `none` flies alongside on its own plan: the NMPC without separation; so does the
        // agents' choice with clarabel alone.
        time_one(|| none[i].solve(&input), h_none);
        let (a, b) = time_both(
            || rti[i].solve_with(&input, near),
            || full[i].solve_with(&input, near),
            [h_rti, h_full],
        );
        let odd = !releases.is_multiple_of(2);
        let flown = fast.add(
            odd,
            || agent.solve(i, &input, near),
            || twin.solve(i, &input, near),
        );
        if !flown.fast {
            fast.refused(agent.refusal(i, near));
        }
        *out_of_time += u64::from(b.status == SolveStatus::MaxTime);
        *releases += 1;
        sep.add(near, a.slack);
        flown.u
    };
    fly(&scenario, release, |_, _, held| held);
    run.print(&scenario, seconds);
    ExitCode::SUCCESS
}

/// What `encircle-bench nmpc` measures.
#[derive(Default)]
struct NmpcRun {
    /// The real-time iteration with rows at every release, the full SQP, no separation.
    h: Histograms<3>,
    /// The agents' choice against the same with clarabel alone.
    fast: FastCount,
    sep: SeparationCount,
    /// Full SQP releases that ran out of their budget.
    out_of_time: u64,
    releases: u64,
}

impl NmpcRun {
    fn print(&self, scenario: &Scenario, seconds: f64) {
        let [rti, full, no_sep] = self.h.summaries();
        let [agent, clarabel, taken] = self.fast.summaries();
        let n = scenario.swarm.n;
        table(
            &format!(
                "NMPC solve time, {} ({n} UAVs, {seconds} s, d_min = {} m), µs:",
                scenario.name,
                scenario.d_min()
            ),
            &[
                ("RTI as the agents solve", &agent),
                ("same, clarabel alone", &clarabel),
                ("RTI, rows every release", &rti),
                ("full SQP (budget)", &full),
                ("RTI, no separation", &no_sep),
            ],
        );
        println!(
            "full SQP / RTI: p50 {:.2}×, p99 {:.2}×; full SQP ran out of its {} ms budget {} times",
            ratio(full.p50_ns, rti.p50_ns),
            ratio(full.p99_ns, rti.p99_ns),
            scenario.controller.nmpc.budget * 1e3,
            self.out_of_time
        );
        self.fast.print(self.releases, &taken, &clarabel, &agent);
        let agents = ("RTI as the agents solve", &agent);
        self.sep.print(self.releases, agents, &rti, &no_sep);
    }
}

/// One NMPC per UAV for each of: the real-time iteration, the full SQP, the real-time
/// iteration without separation rows (for the agents' choice), with them (likewise), without
/// them again (flown alongside, never handed a plan), and the agents' pair once more. All but the
/// agents' first pair solve with clarabel alone.
fn nmpc_solvers(scenario: &Scenario) -> Result<[Vec<Nmpc>; 7], NmpcError> {
    let rti = nmpc_params(scenario);
    let full = NmpcParams {
        mode: SqpMode::Full {
            max_iterations: scenario.controller.nmpc.max_iterations,
        },
        ..rti
    };
    let plain = NmpcParams { d_min: 0.0, ..rti };
    let n = scenario.swarm.n;
    let solvers = |p: NmpcParams, fast: bool| {
        (0..n)
            .map(|_| {
                let mut s = Nmpc::new(p)?;
                s.set_fast_path(fast);
                Ok(s)
            })
            .collect::<Result<Vec<_>, NmpcError>>()
    };
    Ok([
        solvers(rti, false)?,
        solvers(full, false)?,
        solvers(plain, true)?,
        solvers(rti, true)?,
        solvers(plain, false)?,
        solvers(plain, false)?,
        solvers(rti, false)?,
    ])
}

/// The agents' choice (agents/src/agent.rs, `Pair`): separation rows only at a release with a
/// UAV near, the plan handed over at a switch.
struct AgentNmpc {
    plain: Vec<Nmpc>,
    rows: Vec<Nmpc>,
    last_plain: Vec<bool>,
}

impl AgentNmpc {
    fn new(plain: Vec<Nmpc>, rows: Vec<Nmpc>) -> Self {
        let n = plain.len();
        Self {
            plain,
            rows,
            last_plain: vec![false; n],
        }
    }

    fn solve(&mut self, i: usize, input: &NmpcInput, near: &Near) -> NmpcOutput {
        let use_plain = near.is_empty();
        if use_plain != self.last_plain[i] {
            if use_plain {
                self.plain[i].adopt_plan(&self.rows[i]);
            } else {
                self.rows[i].adopt_plan(&self.plain[i]);
            }
            self.last_plain[i] = use_plain;
        }
        if use_plain {
            self.plain[i].solve(input)
        } else {
            self.rows[i].solve_with(input, near)
        }
    }

    /// Why the fast path refused UAV `i`'s last QP solved with `near`.
    fn refusal(&self, i: usize, near: &Near) -> Option<Refusal> {
        match near.is_empty() {
            true => self.plain[i].fast_refusal(),
            false => self.rows[i].fast_refusal(),
        }
    }
}

/// How often the separation constraint had UAVs to keep apart from, and how often it bound.
#[derive(Default)]
struct SeparationCount {
    with_near: u64,
    slack: u64,
}

impl SeparationCount {
    fn add(&mut self, near: &Near, slack: f64) {
        self.with_near += u64::from(!near.is_empty());
        self.slack += u64::from(slack > 1e-6);
    }

    /// The share of releases with near UAVs, and what separation costs: the agents' choice of
    /// solver (`agent`, named) and with rows at every release, against no separation.
    fn print(
        &self,
        releases: u64,
        (name, agent): (&str, &LatencySummary),
        rows: &LatencySummary,
        none: &LatencySummary,
    ) {
        self.share(releases);
        println!(
            "  {name} / no separation: p50 {:.2}×, p99 {:.2}×; rows at every release / no separation: p50 {:.2}×, p99 {:.2}×",
            ratio(agent.p50_ns, none.p50_ns),
            ratio(agent.p99_ns, none.p99_ns),
            ratio(rows.p50_ns, none.p50_ns),
            ratio(rows.p99_ns, none.p99_ns)
        );
    }

    fn share(&self, releases: u64) {
        println!(
            "separation: {} of {releases} releases had a UAV near ({:.1} %), {} needed slack",
            self.with_near,
            100.0 * self.with_near as f64 / releases.max(1) as f64,
            self.slack
        );
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    a as f64 / b.max(1) as f64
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

/// K latency histograms of [`histogram`]'s range, for the benches' `Default` runs.
struct Histograms<const K: usize>([LatencyHistogram; K]);

impl<const K: usize> Default for Histograms<K> {
    fn default() -> Self {
        Self([(); K].map(|_| histogram()))
    }
}

impl<const K: usize> Histograms<K> {
    fn summaries(&self) -> [LatencySummary; K] {
        std::array::from_fn(|i| self.0[i].summary())
    }
}

fn histogram() -> LatencyHistogram {
    LatencyHistogram::new(1_000_000_000)
}

/// Runs `f` and records its wall time.
fn time_one<A>(f: impl FnOnce() -> A, into: &mut LatencyHistogram) -> A {
    let t0 = Instant::now();
    let a = f();
    into.record(t0.elapsed().as_nanos() as u64);
    a
}

/// Runs `a` and `b` (`b` first when `b_first`) and gives each output with its wall time, ns.
fn alternate<A, B>(
    b_first: bool,
    a: impl FnOnce() -> A,
    b: impl FnOnce() -> B,
) -> ((A, u64), (B, u64)) {
    if b_first {
        let b = timed(b);
        (timed(a), b)
    } else {
        let a = timed(a);
        (a, timed(b))
    }
}

/// Runs `f` and gives its output with its wall time, ns.
fn timed<A>(f: impl FnOnce() -> A) -> (A, u64) {
    let t0 = Instant::now();
    let a = f();
    (a, t0.elapsed().as_nanos() as u64)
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
/// release, `release(i, uav, target, neighbours, near)` gives UAV i's new held input (the UAVs
/// sorted by angle once per release; `near` the UAVs to keep `d_min` from, as an agent gathers
/// them); every tick, `command(uav, target, held)` turns the held input
/// into the command the plant applies.
fn fly(
    scenario: &Scenario,
    mut release: impl FnMut(usize, &UavState, &TargetState, &Neighbours, &Near) -> [f64; 2],
    command: impl Fn(&UavState, &TargetState, [f64; 2]) -> [f64; 2],
) {
    let n = scenario.swarm.n;
    let mut vehicles = Vehicles::new(scenario);
    let mut state = Box::new(SwarmState::default());
    let mut ring = Ring::with_capacity(MAX_UAVS);
    let mut held = vec![[0.0f64; 2]; n];
    let tpc = scenario.ticks_per_control();
    let d_min = scenario.d_min();
    let horizon_s = scenario.controller.horizon as f64 * scenario.controller.dt;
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
                let near = gather_near(&ring, &[], uavs, &t, i, d_min, horizon_s);
                held[i] = release(i, u, &t, &nb, &near);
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
