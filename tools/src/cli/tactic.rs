//! `encircle start --domain RUN-ID` and `encircle stop --domain RUN-ID`: start or stop the
//! tactic of a running swarm (docs/ARCHITECTURE.md §3.7). Each publishes one event, START or
//! STOP, on the run's `control` service; the plant acts on it from its next tick (it clears or
//! sets `run_flags::WAITING`), and the agents follow the flag.
//!
//! The domain is opened as `encircle inject` opens it: the run id is checked, the run must exist
//! on this host, and its scenario is the one its launcher left in the domain's directory (or
//! `--scenario`). The plant is the process that publishes the run's state, whatever its node's
//! name (a bench's plant may name it as it likes). Exit status: 0 sent, 1 no such run or no
//! live plant in it (nothing sent), 2 bad input.

use std::process::ExitCode;

use encircle_runtime::msg::control;

use encircle_tools::join::RunArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
}

/// Which event to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Start,
    Stop,
}

impl Command {
    fn id(self) -> usize {
        match self {
            Command::Start => control::START,
            Command::Stop => control::STOP,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Command::Start => "START",
            Command::Stop => "STOP",
        }
    }
}

pub fn main(args: Args, command: Command) -> ExitCode {
    let scenario = match args.run.existing_run(": nothing sent") {
        Ok(s) => s,
        Err(code) => return code,
    };
    match send(&args, &scenario, command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Sends `command` to the plant of the run, if it has a live one.
fn send(
    args: &Args,
    scenario: &encircle_runtime::scenario::Scenario,
    command: Command,
) -> Result<(), String> {
    let id = &args.run.domain;
    let domain = args.run.domain(scenario).map_err(|e| e.to_string())?;
    // Before this process creates a node: creating one sweeps dead domains, this one included.
    let live = domain.live_nodes("").map_err(|e| e.to_string())?;
    if live.is_empty() {
        return Err(format!(
            "run {id} has no live plant (it is over, or its processes died): nothing sent"
        ));
    }
    let node = domain.join("control").map_err(|e| e.to_string())?;
    // The plant is whoever publishes the state, whatever its node is named (a bench's plant).
    let watch = domain.state_watch(&node).map_err(|e| e.to_string())?;
    match watch.publisher().map_err(|e| e.to_string())? {
        Some(p) if p.alive => {}
        _ => {
            let who: Vec<String> = (live.iter())
                .map(|p| format!("{:?} (pid {})", p.name, p.pid))
                .collect();
            return Err(format!(
                "run {id} has no live plant: no live process publishes {}state (the run's live \
                 nodes: {}): nothing sent",
                domain.service_prefix(),
                who.join(", ")
            ));
        }
    }
    let tx = domain.control_tx(&node).map_err(|e| e.to_string())?;
    tx.send(command.id()).map_err(|e| e.to_string())?;
    println!(
        "sent {} to run {id}: the plant {} from its next tick",
        command.name(),
        match command {
            Command::Start => "starts the tactic",
            Command::Stop => "holds every UAV in hover",
        }
    );
    Ok(())
}
