//! `encircle bench`: benchmarks that print figures against a baseline measured in the same run.
//! Speed is measured here, never asserted in tests.

use std::process::ExitCode;
use std::time::Instant;

use encircle_agents::agent::lmpc_params;
use encircle_agents::geometry::{polar, Ring};
use encircle_agents::lmpc::{feedback_linearise, Lmpc, LmpcInput};
use encircle_plant::plant::Vehicles;
use encircle_runtime::msg::{Setpoint, SwarmState, MAX_UAVS};
use encircle_runtime::timing::{LatencyHistogram, LatencySummary};

use crate::common::load_scenario;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// LMPC solve time: the solver built once and updated in place, against a fresh solver per
    /// release, on the same QPs of the paper case flown in closed loop (no IPC).
    Lmpc {
        /// Scenario file (default: the built-in paper case).
        scenario: Option<std::path::PathBuf>,
        /// Simulated seconds to fly.
        #[arg(long, default_value_t = 240.0)]
        seconds: f64,
    },
    /// NMPC solve time on the paper's NMPC case flown in closed loop (no IPC): the real-time
    /// iteration flies, and a full SQP under its budget solves the same releases alongside.
    Nmpc {
        /// Scenario file (default: scenarios/paper-nmpc.toml).
        scenario: Option<std::path::PathBuf>,
        /// Simulated seconds to fly.
        #[arg(long, default_value_t = 240.0)]
        seconds: f64,
    },
    /// What the monitor costs the loops: realtime runs of the paper case with and without a
    /// monitor, alternated in one benchmark run, compared by the response time the plant itself
    /// measures (state publish → setpoint publish).
    Monitor {
        /// Realtime seconds per run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Pairs of runs (with, without).
        #[arg(long, default_value_t = 2)]
        rounds: usize,
    },
    /// State delivery to P reader processes at 100 Hz: iceoryx2 zero-copy against a Unix-socket
    /// baseline, and the readers' wake-up strategies (WaitSet, sleep + yield-poll), in one run.
    Delivery(crate::bench_delivery::Args),
    /// CPU time per control period of whole realtime runs as N grows, the fitted slope, and the
    /// largest N that met every MPC deadline.
    Scaling(crate::bench_scaling::Args),
    /// What the Zenoh link costs: round trips of agents across it against one beside the plant,
    /// in the same realtime runs.
    Link(crate::bench_link::Args),
    /// One reader process of `bench delivery` (started by it).
    #[command(hide = true)]
    DeliveryReader(crate::bench_delivery::ReaderArgs),
}

pub fn main(args: Args) -> ExitCode {
    match args.what {
        What::Lmpc { scenario, seconds } => bench_lmpc(scenario, seconds),
        What::Monitor { seconds, rounds } => bench_monitor(seconds, rounds),
        What::Nmpc { scenario, seconds } => bench_nmpc(scenario, seconds),
        What::Delivery(a) => crate::bench_delivery::main(a),
        What::Scaling(a) => crate::bench_scaling::main(a),
        What::Link(a) => crate::bench_link::main(a),
        What::DeliveryReader(a) => crate::bench_delivery::reader_main(a),
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn bench_monitor(seconds: f64, rounds: usize) -> ExitCode {
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let dir = std::env::temp_dir().join(format!("encircle-bench-monitor-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let (mut with, mut without) = (Vec::new(), Vec::new());
    println!("monitor overhead: paper case, realtime, {seconds} s per run, {rounds} rounds");
    println!(
        "{:<16} {:>6} {:>12} {:>12}",
        "run", "round", "p50 µs", "p99 µs"
    );
    for round in 0..rounds {
        for monitored in [true, false] {
            let record = dir.join(format!("r{round}-{monitored}.mcap"));
            let mut cmd = std::process::Command::new(&exe);
            cmd.args([
                "run",
                "--mode",
                "realtime",
                "--duration",
                &seconds.to_string(),
                "--record",
            ])
            .arg(&record);
            cmd.args([
                "--run-id",
                &format!("bench-mon-{}-{round}-{monitored}", std::process::id()),
            ]);
            if !monitored {
                cmd.arg("--no-monitor");
            }
            let ok = cmd
                .stdout(std::process::Stdio::null())
                .env("RUST_LOG", "warn")
                .status()
                .is_ok_and(|s| s.success());
            let report: Option<serde_json::Value> =
                std::fs::read(record.with_extension("plant.json"))
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok());
            let Some(r) = report.filter(|_| ok) else {
                eprintln!("error: run {round} (monitor: {monitored}) failed");
                return ExitCode::FAILURE;
            };
            let p50 = r["response"]["p50_ns"].as_f64().unwrap_or(f64::NAN) / 1e3;
            let p99 = r["response"]["p99_ns"].as_f64().unwrap_or(f64::NAN) / 1e3;
            println!(
                "{:<16} {:>6} {:>12.1} {:>12.1}",
                if monitored { "with monitor" } else { "without" },
                round,
                p50,
                p99
            );
            if monitored {
                with.push(p50)
            } else {
                without.push(p50)
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (a, b) = (median(&mut with), median(&mut without));
    println!(
        "median response p50: with {a:.1} µs, without {b:.1} µs; ratio with / without {:.2}",
        a / b
    );
    ExitCode::SUCCESS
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

fn bench_lmpc(path: Option<std::path::PathBuf>, seconds: f64) -> ExitCode {
    let scenario = match load_scenario(path.as_ref(), &[format!("timing.duration={seconds}")]) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let n = scenario.swarm.n;
    let (mut in_place, mut fresh) = match (
        Lmpc::new(lmpc_params(&scenario)),
        Lmpc::new(lmpc_params(&scenario)),
    ) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let model = scenario.controller.model;
    let mut vehicles = Vehicles::new(&scenario);
    let mut state = Box::new(SwarmState::default());
    let mut ring = Ring::with_capacity(MAX_UAVS);
    let mut held = vec![[0.0f64; 2]; n];
    let (mut h_in, mut h_fresh) = (
        LatencyHistogram::new(1_000_000_000),
        LatencyHistogram::new(1_000_000_000),
    );
    let mut max_dv = 0.0f64;
    let tpc = scenario.ticks_per_control();
    let mut releases = 0u64;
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
                let input = LmpcInput {
                    own: polar(u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy),
                    d_lead: nb.d_lead,
                    d_lag: nb.d_lag,
                };
                // Alternate which runs first, so that cache effects do not favour either.
                let (a, b) = if releases.is_multiple_of(2) {
                    let t0 = Instant::now();
                    let a = in_place.solve(&input);
                    let t1 = Instant::now();
                    let b = fresh.solve_fresh(&input);
                    h_in.record((t1 - t0).as_nanos() as u64);
                    h_fresh.record(t1.elapsed().as_nanos() as u64);
                    (a, b)
                } else {
                    let t0 = Instant::now();
                    let b = fresh.solve_fresh(&input);
                    let t1 = Instant::now();
                    let a = in_place.solve(&input);
                    h_fresh.record((t1 - t0).as_nanos() as u64);
                    h_in.record(t1.elapsed().as_nanos() as u64);
                    (a, b)
                };
                releases += 1;
                max_dv = max_dv
                    .max((a.v[0] - b.v[0]).abs())
                    .max((a.v[1] - b.v[1]).abs());
                held[i] = a.v;
            }
        }
        let target = t;
        for (i, u) in state.uavs[..n].iter().enumerate() {
            let cmd = feedback_linearise(&model, [u.x, u.y, u.vx, u.vy], &target, held[i]);
            vehicles.accept(&Setpoint {
                uav: i as u32,
                tick: k,
                seq: k,
                cmd,
                ..Default::default()
            });
        }
        vehicles.step(k);
    }
    let (a, b) = (h_in.summary(), h_fresh.summary());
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

fn bench_nmpc(path: Option<std::path::PathBuf>, seconds: f64) -> ExitCode {
    let path = path.unwrap_or_else(|| {
        std::path::PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/paper-nmpc.toml"
        ))
    });
    let scenario = match load_scenario(Some(&path), &[format!("timing.duration={seconds}")]) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let n = scenario.swarm.n;
    let rti_params = encircle_agents::agent::nmpc_params(&scenario);
    let full_params = encircle_agents::nmpc::NmpcParams {
        mode: encircle_agents::nmpc::SqpMode::Full {
            max_iterations: scenario.controller.nmpc.max_iterations,
        },
        ..rti_params
    };
    let make = |p| encircle_agents::nmpc::Nmpc::new(p);
    let mut rti: Vec<_> = match (0..n)
        .map(|_| make(rti_params))
        .collect::<Result<Vec<_>, _>>()
    {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut full: Vec<_> = match (0..n)
        .map(|_| make(full_params))
        .collect::<Result<Vec<_>, _>>()
    {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut vehicles = Vehicles::new(&scenario);
    let mut state = Box::new(SwarmState::default());
    let mut ring = Ring::with_capacity(MAX_UAVS);
    let mut held = vec![[0.0f64; 2]; n];
    let (mut h_rti, mut h_full) = (
        LatencyHistogram::new(1_000_000_000),
        LatencyHistogram::new(1_000_000_000),
    );
    let mut out_of_time = 0u64;
    let tpc = scenario.ticks_per_control();
    for k in 0..scenario.total_ticks() {
        vehicles.write(&mut state);
        state.tick = k;
        let t = state.target;
        if k % tpc == 0 {
            let uavs = &state.uavs[..n];
            ring.rebuild(
                uavs.iter()
                    .enumerate()
                    .map(|(i, u)| (i, (u.y - t.y).atan2(u.x - t.x))),
            );
            for (i, u) in uavs.iter().enumerate() {
                let nb = ring.neighbours(i).expect("every UAV is in the ring");
                let input = encircle_agents::nmpc::NmpcInput {
                    p: [u.x, u.y, u.theta, u.speed],
                    target: t,
                    d_lead: nb.d_lead,
                    d_lag: nb.d_lag,
                };
                let t0 = Instant::now();
                let a = rti[i].solve(&input);
                let t1 = Instant::now();
                let b = full[i].solve(&input);
                h_rti.record((t1 - t0).as_nanos() as u64);
                h_full.record(t1.elapsed().as_nanos() as u64);
                out_of_time += u64::from(b.status == encircle_agents::lmpc::SolveStatus::MaxTime);
                held[i] = a.u;
            }
        }
        for (i, cmd) in held.iter().enumerate() {
            vehicles.accept(&Setpoint {
                uav: i as u32,
                tick: k,
                seq: k,
                cmd: *cmd,
                ..Default::default()
            });
        }
        vehicles.step(k);
    }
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
