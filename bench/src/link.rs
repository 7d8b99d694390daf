//! `encircle-bench link`: what the Zenoh link costs, against shared memory, in the same run.
//!
//! Each round runs the paper case in realtime over a link with UAV 0's agent on the near side
//! (beside the plant, over shared memory) and UAVs 1 and 2's on the far side (across the two
//! tunnels): `encircle run scenarios/link-paper.toml --set deploy.far_agents=[1,2]`, as a user
//! would. From its summary it takes, per agent, the round trip (state publish → the monitor's
//! receipt of the setpoint, both on the plant host's clock) and the inner-loop misses, and prints
//! the far agents against the near one, per round and as medians over the rounds.

use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};

use crate::encircle::{binary, median};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Realtime seconds per run.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Runs.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// The scenario (default: scenarios/link-paper.toml).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
}

/// One agent's figures of one run, µs and counts.
#[derive(Debug, Clone, Copy)]
struct Agent {
    rt_p50: f64,
    rt_p99: f64,
    tr_p50: f64,
    inner_misses: u64,
    inner_releases: u64,
}

fn free_port() -> Option<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").ok()?;
    Some(l.local_addr().ok()?.port())
}

fn run_one(
    exe: &std::path::Path,
    scenario: &std::path::Path,
    seconds: f64,
) -> Result<Vec<Agent>, String> {
    let port = free_port().ok_or("no free loopback port")?;
    let record =
        std::env::temp_dir().join(format!("encircle-bench-link-{}.mcap", std::process::id()));
    let out = Command::new(exe)
        .arg("run")
        .arg(scenario)
        .args(["--set", "deploy.far_agents=[1,2]"])
        .args(["--set", &format!("deploy.listen=\"tcp/127.0.0.1:{port}\"")])
        .args([
            "--duration",
            &seconds.to_string(),
            "--json",
            "--quiet",
            "--record",
        ])
        .arg(&record)
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run encircle: {e}"))?;
    for ext in ["mcap", "toml", "plant.json", "far.toml"] {
        let _ = std::fs::remove_file(record.with_extension(ext));
    }
    if !out.status.success() {
        return Err(format!(
            "the run failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let s: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("its summary: {e}"))?;
    let us = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN) / 1e3;
    Ok(s["timing"]["agents"]
        .as_array()
        .ok_or("no timing in the summary")?
        .iter()
        .map(|a| Agent {
            rt_p50: us(&a["round_trip"]["p50_ns"]),
            rt_p99: us(&a["round_trip"]["p99_ns"]),
            tr_p50: us(&a["transport"]["p50_ns"]),
            inner_misses: a["inner"]["misses"].as_u64().unwrap_or(0),
            inner_releases: a["inner"]["releases"].as_u64().unwrap_or(0),
        })
        .collect())
}

pub fn main(a: Args) -> ExitCode {
    let Some(scenario) = a
        .scenario
        .clone()
        .or_else(|| encircle_tools::shipped_scenario("link-paper.toml"))
    else {
        eprintln!("error: scenarios/link-paper.toml not found: give --scenario");
        return ExitCode::from(2);
    };
    let exe = match binary() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "bench link: {} rounds of {} s, realtime, paper case; UAV 0 near (shared memory), UAVs 1, 2 far (Zenoh link over loopback TCP)",
        a.rounds, a.seconds
    );
    println!(
        "{:>5} {:>6} {:>12} {:>12} {:>14} {:>14}",
        "round", "agent", "rt p50 µs", "rt p99 µs", "transport p50", "inner misses"
    );
    let mut rounds = Rounds::default();
    for r in 0..a.rounds {
        let agents = match run_one(&exe, &scenario, a.seconds) {
            Ok(v) if v.len() >= 3 => v,
            Ok(_) => {
                eprintln!("error: round {r}: fewer than three agents in the summary");
                return ExitCode::FAILURE;
            }
            Err(e) => {
                eprintln!("error: round {r}: {e}");
                return ExitCode::FAILURE;
            }
        };
        print_round(r, &agents);
        rounds.push(agents[0], [agents[1], agents[2]]);
    }
    rounds.print_medians();
    ExitCode::SUCCESS
}

fn print_round(r: usize, agents: &[Agent]) {
    for (i, g) in agents.iter().enumerate() {
        println!(
            "{r:>5} {:>6} {:>12.1} {:>12.1} {:>14.1} {:>9} / {}",
            format!("{i} {}", if i == 0 { "near" } else { "far" }),
            g.rt_p50,
            g.rt_p99,
            g.tr_p50,
            g.inner_misses,
            g.inner_releases
        );
    }
}

/// The round trips of every round, µs: the near agent's, the mean of the far ones', and their
/// ratio, at p50 and p99.
#[derive(Default)]
struct Rounds {
    near: [Vec<f64>; 2],
    far: [Vec<f64>; 2],
    ratio: [Vec<f64>; 2],
}

impl Rounds {
    fn push(&mut self, near: Agent, far: [Agent; 2]) {
        let near = [near.rt_p50, near.rt_p99];
        let far = [
            (far[0].rt_p50 + far[1].rt_p50) / 2.0,
            (far[0].rt_p99 + far[1].rt_p99) / 2.0,
        ];
        for q in 0..2 {
            self.near[q].push(near[q]);
            self.far[q].push(far[q]);
            self.ratio[q].push(far[q] / near[q]);
        }
    }

    fn print_medians(mut self) {
        let m = |v: &mut [Vec<f64>; 2]| [median(&mut v[0]), median(&mut v[1])];
        let (near, far, ratio) = (m(&mut self.near), m(&mut self.far), m(&mut self.ratio));
        println!(
            "median over {} rounds: round trip near p50 {:.1} µs p99 {:.1} µs; far p50 {:.1} µs p99 {:.1} µs; far/near {:.2}× at p50, {:.2}× at p99",
            self.near[0].len(),
            near[0],
            near[1],
            far[0],
            far[1],
            ratio[0],
            ratio[1]
        );
    }
}
