//! Sending one fault into a running swarm: on its `fault` service, and for the process faults
//! as a real signal to the process that the node list of the run's domain names.

use std::time::{Duration, Instant};

use encircle_runtime::msg::fault_source;
use encircle_runtime::paths::RunDir;
use encircle_runtime::scenario::{Fault, FaultKind, Scenario};
use encircle_runtime::service::{termination_requested, Domain};

use super::{describe, Args};

/// How long the injector keeps its publisher after sending: iceoryx2 drops the samples of a
/// publisher that is gone before a reader connected to it, and readers connect when they next
/// poll (every plant tick).
const LINGER: Duration = Duration::from_millis(500);

/// The process a signal goes to: its pid, and what to call it.
struct Target {
    pid: u32,
    what: String,
}

/// Publishes `fault` into the run, then signals its process for the crashes and the stall.
pub(super) fn inject(args: &Args, scenario: &Scenario, fault: &Fault) -> Result<(), String> {
    let id = &args.run.domain;
    let domain = args.run.domain(scenario).map_err(|e| e.to_string())?;
    let node = domain.join("inject").map_err(|e| e.to_string())?;
    let target = target_of(&domain, id, fault.kind(), args.uav.unwrap_or(0))?;
    let tx = domain.fault_tx(&node).map_err(|e| e.to_string())?;
    if tx.readers() == 0 {
        return Err(format!("no process of run {id} reads faults: nothing sent"));
    }
    let mut cmd = fault.command();
    (cmd.source, cmd.at_ns) = (fault_source::INJECT, 0);
    tx.send(&cmd).map_err(|e| e.to_string())?;
    let name = fault.kind().name();
    let root = RunDir::new(id);
    let Some(target) = target else {
        println!("injected {name} into run {id}: {}", describe(args, fault));
        linger((tx, node), &root);
        return Ok(());
    };
    let Target { pid, what } = &target;
    if fault.kind() != FaultKind::AgentStall {
        signal(&target, libc::SIGKILL)?;
        println!("injected {name} into run {id}: SIGKILL to the {what} (pid {pid})");
    } else {
        signal(&target, libc::SIGSTOP)?;
        println!(
            "injected {name} into run {id}: SIGSTOP to the {what} (pid {pid}), SIGCONT in {} s",
            fault.duration
        );
        stall(&target, Duration::from_secs_f64(fault.duration));
        signal(&target, libc::SIGCONT)?;
    }
    linger((tx, node), &root);
    Ok(())
}

/// The live process that a crash or a stall signals (`None` for the other kinds), or an error
/// if there is none.
fn target_of(
    domain: &Domain,
    id: &str,
    kind: FaultKind,
    uav: usize,
) -> Result<Option<Target>, String> {
    match kind {
        FaultKind::AgentCrash | FaultKind::AgentStall => {
            match domain.agent_node(uav).map_err(|e| e.to_string())? {
                Some((pid, name)) => Ok(Some(Target {
                    pid,
                    what: agent_what(uav, &name),
                })),
                None => Err(format!("no live agent for UAV {uav} in run {id}")),
            }
        }
        FaultKind::PlantCrash => match domain.node_pid("plant").map_err(|e| e.to_string())? {
            Some(pid) => Ok(Some(Target {
                pid,
                what: "plant".to_string(),
            })),
            None => Err(format!("no live plant in run {id}")),
        },
        _ => Ok(None),
    }
}

/// What a signal to the agent process `node` of UAV `uav` stops: its agent, or the agent host
/// that holds it with its whole range (`agents-<a>-<b>`).
fn agent_what(uav: usize, node: &str) -> String {
    match node.strip_prefix("agents-").and_then(|r| r.split_once('-')) {
        Some((a, b)) => {
            format!("agent host of UAVs {a}..{b} (UAV {uav} and every other UAV it controls)")
        }
        None => format!("agent for UAV {uav}"),
    }
}

fn signal(target: &Target, sig: i32) -> Result<(), String> {
    // SAFETY: plain kill(2), which touches no memory of this process; the pid is a live node of
    // this run.
    if unsafe { libc::kill(target.pid as i32, sig) } != 0 {
        let e = std::io::Error::last_os_error();
        let Target { pid, what } = target;
        return Err(format!("cannot signal the {what} (pid {pid}): {e}"));
    }
    Ok(())
}

/// Waits out a stall of `stall`, or less on Ctrl-C (then says so).
fn stall(target: &Target, stall: Duration) {
    let start = Instant::now();
    while start.elapsed() < stall {
        // (Reading the flag clears it.)
        if termination_requested() {
            let t = start.elapsed().as_secs_f64();
            let Target { pid, what } = target;
            eprintln!("interrupted: SIGCONT to the {what} (pid {pid}) after {t:.3} s");
            break;
        }
        std::thread::sleep(Duration::from_millis(10).min(stall.saturating_sub(start.elapsed())));
    }
}

/// Keeps `ports` (the publisher and its node) for [`LINGER`], then drops them; if the run ends
/// meanwhile, its launcher has removed the domain's files, these ports' too, and they are
/// forgotten instead: nothing is left to clean up, and trying to would only log warnings.
fn linger<T>(ports: T, root: &RunDir) {
    let start = Instant::now();
    while start.elapsed() < LINGER {
        if !root.exists() {
            std::mem::forget(ports);
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
