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
            ExitCode::FAILURE
        }
    }
}
