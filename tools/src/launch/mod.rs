//! The launcher: given a validated scenario, it pre-creates the run's services, starts this
//! side's children, supervises them, and ends them all. Its parts:
//!
//! - [`plan`]: scenario and options → the children, their command lines and what is expected of
//!   each (pure);
//! - [`spawn`]: the only code that starts processes;
//! - [`exit`]: a child's end, classified (pure);
//! - [`policy`]: restart, stay down or end the run (pure);
//! - [`phase`]: starting, waiting for the far side, running, draining by stages, done (pure);
//! - [`events`]: the process and side-ready events on the `fault` service;
//! - [`link`]: what a run over hosts needs before it starts (its port, its certificates);
//! - `supervise`: the loop that observes, asks the pure parts, and acts.
//!
//! Supervision (docs/ARCHITECTURE.md §5), polled every 10 ms:
//! - Every child that dies is reported ("agent 1 (pid N) died: signal 9"), and published on the
//!   `fault` service as a `PROCESS_EXIT` for the record (not for the recorder itself, nor the
//!   tunnel). The resources of dead nodes are removed at once.
//! - The run goes on when an agent dies (its UAV goes into failsafe, then is removed), and when
//!   the recorder dies: the swarm flies on, the record stops at the crash, and the end prints the
//!   plant's own report instead of the summary, with exit status 1.
//! - With `[supervisor] restart = true`, a crashed agent, host, tunnel or plant is started again
//!   with the same arguments after `restart_delay` s, at most `max_restarts` times each; a plant
//!   restarts with `--resume` and continues the run's clock. Each restart is published as a
//!   `PROCESS_RESTART`. The recorder is never restarted (it would overwrite the record), nor is a
//!   child that ended normally. A lockstep plant cannot resume: its death ends the run.
//! - A plant, a tunnel or a far side that dies and is not restarted ends the run; so does a plant
//!   that finishes. The far side ends when its agents have, or when the near side has been silent
//!   for `deploy.connect_timeout`.
//! - The run is clean only if every process ended cleanly. A SIGKILL the run planned (a timeline
//!   `agent_crash` or `plant_crash`, or an `encircle inject` crash announced on the `fault`
//!   service) is no failure; any other death is, restarted or not.

pub mod events;
pub mod exit;
pub mod foreign;
pub mod link;
pub mod phase;
pub mod plan;
pub mod policy;
pub mod spawn;
mod supervise;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use encircle_runtime::scenario::{Scenario, ScenarioSource};
use encircle_runtime::service::{
    ControlTx, Domain, FaultRx, LifecycleRx, LifecycleTx, RunNode, StateRx, StateWatch,
};

pub use plan::{plant_report_path, Options, Side};

/// What a run came to.
pub struct Outcome {
    pub wall: Duration,
    /// Every process ended cleanly, or by a crash the run planned, and no Ctrl-C came.
    pub clean: bool,
    pub monitor_died: bool,
}

/// The launcher's own ports on the run's domain, held for the whole run. (Fields drop in order:
/// the node goes last.)
pub struct Ports {
    control_tx: ControlTx,
    /// Injected crashes in, so that the deaths they cause are planned.
    fault_rx: FaultRx,
    /// Process events out; the far side's readiness in.
    lifecycle_tx: LifecycleTx,
    lifecycle_rx: LifecycleRx,
    /// The far side: a state reader, to know when the near side's plant is on the link.
    far_states: Option<StateRx>,
    /// An external plant: who publishes the state.
    state_watch: Option<StateWatch>,
    _services: Vec<Box<dyn std::any::Any>>,
    node: RunNode,
}

/// Where the children read the fully resolved scenario, next to the record, so that a run can be
/// reproduced exactly.
pub fn resolved_path(record: &Path) -> PathBuf {
    record.with_extension("toml")
}

/// Starts and supervises this side's part of the run (see the module doc), until every child
/// has ended and the domain's files are removed. `contract_broken` is the recorder's exit code
/// for a broken timing contract. An `Err` is a set-up failure, before any child started.
pub fn launch(
    scenario: &Scenario,
    domain: &Domain,
    side: &Side,
    options: &Options,
    contract_broken: u8,
) -> Result<Outcome, String> {
    let started = Instant::now();
    let spawner = spawn::Spawner::new(side.link().is_some())?;
    let prepared = link::prepare(scenario, domain, side, &spawner)?;
    let scenario = &prepared;
    write_files(scenario, options)?;
    let ports = open_ports(scenario, domain, side)?;
    let supervision = supervise::Supervision {
        side,
        domain,
        ports: &ports,
        spawner,
        config: &scenario.supervisor,
        record: &options.record,
        contract_broken,
        external_plant: (scenario.plant.external)
            .then(|| Duration::from_secs_f64(scenario.timing.startup_timeout)),
        host_of: (0..scenario.swarm.n)
            .map(|u| scenario.deploy.host_of(u))
            .collect(),
        crashes: link::host_crashes(scenario, side),
    };
    let plan = plan::plan(scenario, side, options);
    let expect = plan::expected_subscribers(scenario, side, options);
    let expect_file = domain.run_dir().expected_subscribers();
    std::fs::write(&expect_file, format!("{expect}\n"))
        .map_err(|e| format!("{}: {e}", expect_file.display()))?;
    let accounts = supervision.run(plan, |n| started_line(scenario, side, domain, n, expect));
    drop(supervision);
    drop(ports);
    remove_files_unless_used(domain);
    Ok(Outcome {
        wall: started.elapsed(),
        clean: accounts.clean,
        monitor_died: accounts.monitor_died,
    })
}

/// Removes the domain's files, unless a process the launcher did not start still uses them (an
/// external plant or agent, a monitor attached by hand): those are left to `encircle clean`
/// once it ends.
fn remove_files_unless_used(domain: &Domain) {
    match domain.live_nodes("") {
        Ok(live) if !live.is_empty() => {
            let who: Vec<String> = (live.iter())
                .map(|p| format!("{:?} (pid {})", p.name, p.pid))
                .collect();
            eprintln!(
                "encircle: leaving the run's iceoryx2 files: {} still use them \
                 (`encircle clean` removes them once they end)",
                who.join(", ")
            );
        }
        _ => {
            for left in Domain::remove_files(domain.key()).left {
                eprintln!(
                    "encircle: left alone: {} ({})",
                    left.path.display(),
                    left.why
                );
            }
        }
    }
}

/// The record's folder, and the resolved scenario beside the record.
fn write_files(scenario: &Scenario, o: &Options) -> Result<(), String> {
    if let Some(dir) = o.record.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let toml = ScenarioSource::resolved_toml(scenario);
    std::fs::write(&o.resolved, &toml).map_err(|e| format!("{}: {e}", o.resolved.display()))
}

/// Creates every service of the run, so that all exist before the first child starts its loop,
/// and the launcher's own ports. A recorder attaching to the run later finds its scenario in the
/// domain's directory.
fn open_ports(scenario: &Scenario, domain: &Domain, side: &Side) -> Result<Ports, String> {
    let e = |e: encircle_runtime::service::TransportError| e.to_string();
    let node = domain.node("launcher").map_err(e)?;
    let attach = domain.run_dir().scenario();
    std::fs::write(&attach, ScenarioSource::resolved_toml(scenario))
        .map_err(|e| format!("{}: {e}", attach.display()))?;
    let services = domain.create_all(&node).map_err(e)?;
    let far_states = match side {
        Side::Far(_) => {
            // A restarted host's tunnel says anew when it has bridged every service.
            let _ = std::fs::remove_file(domain.run_dir().tunnel_ready());
            Some(domain.state_rx(&node, 2).map_err(e)?)
        }
        _ => None,
    };
    Ok(Ports {
        control_tx: domain.control_tx(&node).map_err(e)?,
        fault_rx: domain.fault_rx(&node).map_err(e)?,
        lifecycle_tx: domain.lifecycle_tx(&node).map_err(e)?,
        lifecycle_rx: domain.lifecycle_rx(&node).map_err(e)?,
        far_states,
        state_watch: match scenario.plant.external {
            true => Some(domain.state_watch(&node).map_err(e)?),
            false => None,
        },
        _services: services,
        node,
    })
}

/// The line that says the run is up; with an external plant, what the bench must connect to.
fn started_line(
    scenario: &Scenario,
    side: &Side,
    domain: &Domain,
    processes: usize,
    expect: usize,
) -> String {
    let where_ = match side {
        Side::Single => String::new(),
        Side::Near(link) => {
            let hosts: Vec<&str> = link.hosts.iter().map(|h| h.name.as_str()).collect();
            format!(
                ", plant's host {} of a link on {} (hosts {}; far agents {:?})",
                link.name,
                link.listen,
                hosts.join(", "),
                scenario.deploy.far_uavs(scenario.swarm.n)
            )
        }
        Side::Far(link) => format!(", host {} of a link to {}", link.name, link.connect),
    };
    let mut bench = String::new();
    if scenario.plant.external {
        bench = format!(
            "\nencircle: waiting for an external plant: publish StateHeader + N UavState on {}state once {expect} \
             subscribers are connected (scenario: {}; contract: `encircle contract --run-id {}`)",
            domain.service_prefix(),
            domain.run_dir().scenario().display(),
            domain.run_id(),
        );
    }
    for i in &scenario.swarm.external_agents {
        bench += &format!(
            "\nencircle: waiting for the bench's agent of UAV {i}: publish Setpoint on {}setpoint/{i}",
            domain.service_prefix()
        );
    }
    format!(
        "encircle: run {} ({}, {} mode, N = {}, {} s){where_}: {processes} processes started",
        domain.run_id(),
        scenario.name,
        scenario.timing.mode.as_str(),
        scenario.swarm.n,
        scenario.timing.duration,
    ) + &bench
}
