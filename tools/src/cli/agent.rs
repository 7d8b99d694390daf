//! `encircle agent --uav I`: controls one UAV. `encircle agent --uavs A..B`: an agent host, the
//! controllers of UAVs A..B (B excluded) in one process on `--threads` workers.

use std::process::ExitCode;

use encircle_tools::join::RunArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The UAV to control (0-based).
    #[arg(long, required_unless_present = "uavs", conflicts_with = "uavs")]
    pub uav: Option<usize>,
    /// An agent host: the UAVs A..B (B excluded), in one process.
    #[arg(long, value_parser = parse_range)]
    pub uavs: Option<std::ops::Range<usize>>,
    /// Worker threads of an agent host (default: swarm.agent_threads).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
    /// `encircle conform` only: send the controller's answers wrongly between
    /// `--misbehave-from` and `--misbehave-until` (sim s).
    #[arg(long, value_enum, hide = true)]
    pub misbehave: Option<Misbehave>,
    #[arg(long, default_value_t = 0.0, hide = true)]
    pub misbehave_from: f64,
    #[arg(long, default_value_t = f64::INFINITY, hide = true)]
    pub misbehave_until: f64,
}

/// `--misbehave`: see `encircle_agents::misbehave`.
#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum Misbehave {
    /// More setpoints per tick than a plant takes, the extra ones with another command.
    Flood,
    /// NaN and out-of-range commands.
    Invalid,
}

fn parse_range(s: &str) -> Result<std::ops::Range<usize>, String> {
    let bad = || format!("{s:?} is not a range A..B of UAV indices (B excluded, A < B)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b): (usize, usize) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
    if a < b {
        Ok(a..b)
    } else {
        Err(bad())
    }
}

pub fn main(args: Args) -> ExitCode {
    let (scenario, domain) = match args.run.open() {
        Ok(v) => v,
        Err(code) => return code,
    };
    let team = match (&args.uavs, args.uav) {
        (Some(r), _) => encircle_agents::Team::Host(r.clone()),
        (None, Some(i)) => encircle_agents::Team::One(i),
        (None, None) => unreachable!("clap requires --uav or --uavs"),
    };
    let threads = args.threads.unwrap_or(scenario.swarm.agent_threads);
    let misbehave = args
        .misbehave
        .map(|k| encircle_agents::misbehave::Misbehave {
            kind: match k {
                Misbehave::Flood => encircle_agents::misbehave::MisbehaveKind::Flood,
                Misbehave::Invalid => encircle_agents::misbehave::MisbehaveKind::Invalid,
            },
            from_ns: (args.misbehave_from * 1e9).round() as u64,
            until_ns: (args.misbehave_until.min(1e9) * 1e9).round() as u64,
            max_command: scenario.plant.max_command,
            tick_ns: scenario.tick_ns(),
        });
    let result =
        encircle_agents::task::run_misbehaving(&scenario, &domain, &team, threads, misbehave);
    let who = team.to_string();
    match result {
        Ok(r) => {
            tracing::debug!(
                who,
                setpoints = r.setpoints,
                releases = r.releases,
                state_gaps = r.state_gaps,
                dropped_states = r.dropped_states,
                delayed_states = r.delayed_states,
                stale_discarded = r.stale_discarded,
                rejected_states = r.rejected_states,
                polled_states = r.polled_states,
                poll_misses = r.poll_misses,
                "agent done"
            );
            if r.send_errors > 0 {
                tracing::warn!(
                    who,
                    send_errors = r.send_errors,
                    "some setpoints could not be sent"
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {who}: {e}");
            // A duplicate agent is bad input, like a bad --uav.
            if e.is_bad_input() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
