//! `encircle agent --uav I`: controls one UAV.

use std::process::ExitCode;

use crate::common::RunArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The UAV to control (0-based).
    #[arg(long)]
    pub uav: usize,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn main(args: Args) -> ExitCode {
    let (scenario, domain) = match args.run.open() {
        Ok(v) => v,
        Err(code) => return code,
    };
    match encircle_agents::agent::run(&scenario, &domain, args.uav) {
        Ok(r) => {
            tracing::debug!(
                uav = args.uav,
                setpoints = r.setpoints,
                releases = r.releases,
                state_gaps = r.state_gaps,
                dropped_states = r.dropped_states,
                delayed_states = r.delayed_states,
                stale_discarded = r.stale_discarded,
                "agent done"
            );
            if r.send_errors > 0 {
                tracing::warn!(
                    uav = args.uav,
                    send_errors = r.send_errors,
                    "some setpoints could not be sent"
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: agent {}: {e}", args.uav);
            match e {
                // A duplicate agent is bad input, like a bad --uav.
                encircle_agents::agent::AgentError::Transport(
                    encircle_runtime::service::TransportError::Taken { .. },
                )
                | encircle_agents::agent::AgentError::NoSuchUav { .. } => ExitCode::from(2),
                _ => ExitCode::FAILURE,
            }
        }
    }
}
