//! An agent host (DESIGN §8): the controllers of UAVs `A..B` in one process, on a small pool of
//! worker threads.
//!
//! The main thread owns every port (iceoryx2's `ipc::Service` ports are `!Send`). For each state
//! sample it reads the sample in place, sorts the live UAVs by angle once into a shared [`Ring`]
//! (one sort per sample for all of its UAVs, not one per UAV), and hands the sample, the ring and
//! a reusable output buffer to each of `threads − 1` workers over a crossbeam channel. Every
//! thread, the main one included, owns a contiguous share of the controllers and steps it; the
//! workers hand their buffers back, and the main thread publishes the setpoints. Nothing
//! allocates per sample: the buffers travel back and forth.
//!
//! Process faults hit the host as a whole, as they would on a bench: a timeline `agent_crash` or
//! `agent_stall` of any of its UAVs crashes or stalls the process, and so all of its UAVs. The
//! per-agent data faults `state_drop` and `state_delay` need one process per UAV.

use core::time::Duration;
use std::ops::Range;

use crossbeam::channel::{bounded, Receiver, Sender};

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::fault::FaultSet;
use encircle_runtime::msg::{fault_kind, Setpoint, SwarmState, MAX_UAVS};
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_runtime::service::{Domain, Flow, ReactEnd, Source, AGENT_BUFFER};

use crate::agent::{rebuild_ring, serve_states, AgentError, AgentReport, Controller, StateView};
use crate::geometry::Ring;

/// One sample's work for one worker.
struct Job {
    /// The sample and the ring, valid until the worker hands `out` back (the main thread waits
    /// for every worker before it releases either).
    shared: SharedPtr,
    absent: u32,
    release_ns: u64,
    out: Vec<Setpoint>,
}

#[derive(Clone, Copy)]
struct SharedPtr(*const SwarmState, *const Ring);

// SAFETY: the pointees outlive every use (see `Job::shared`) and are only read while shared.
unsafe impl Send for SharedPtr {}

/// Runs the controllers of `uavs` on `threads` workers, until the plant's last sample or a
/// shutdown.
pub fn run_host(
    scenario: &Scenario,
    domain: &Domain,
    uavs: Range<usize>,
    threads: usize,
) -> Result<AgentReport, AgentError> {
    let n = scenario.swarm.n;
    if uavs.is_empty() || uavs.end > n {
        return Err(AgentError::NoSuchUav {
            uav: uavs.end.saturating_sub(1),
            n,
        });
    }
    let mut controllers = uavs
        .clone()
        .map(|i| Controller::new(scenario, i))
        .collect::<Result<Vec<_>, _>>()?;
    if scenario.timing.mode == Mode::Realtime {
        let who = format!("agents {}..{}", uavs.start, uavs.end);
        encircle_runtime::rt::apply_or_warn(&who, &scenario.timing.realtime);
    }
    let faults = FaultSet::new(&scenario.fault);
    let node = domain.node(&format!("agents-{}-{}", uavs.start, uavs.end))?;
    let setpoint_tx = uavs
        .clone()
        .map(|i| domain.setpoint_tx(&node, i))
        .collect::<Result<Vec<_>, _>>()?;
    let control_rx = domain.control_rx(&node)?;
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain.state_rx(&node, AGENT_BUFFER)?;
    let lockstep = domain.is_lockstep();
    let ticks_per_control = scenario.ticks_per_control();

    let threads = threads.clamp(1, controllers.len());
    let chunk = controllers.len().div_ceil(threads);
    let mut report = AgentReport::default();
    let mut error = None;
    let end = crossbeam::scope(|scope| {
        // One job channel and one result channel per worker, each holding one message.
        let mut to_workers: Vec<Sender<Job>> = Vec::with_capacity(threads);
        let mut from_workers: Vec<Receiver<Job>> = Vec::with_capacity(threads);
        // The main thread steps the first share itself: one hand-off (and one wake-up) fewer.
        let mut shares = controllers.chunks_mut(chunk);
        let own = shares.next().unwrap_or_default();
        let mut own_out: Vec<Setpoint> = Vec::with_capacity(chunk);
        for share in shares {
            let (job_tx, job_rx) = bounded::<Job>(1);
            let (done_tx, done_rx) = bounded::<Job>(1);
            scope.spawn(move |_| worker(share, job_rx, done_tx));
            to_workers.push(job_tx);
            from_workers.push(done_rx);
        }
        let mut buffers: Vec<Vec<Setpoint>> = (0..to_workers.len())
            .map(|_| Vec::with_capacity(chunk))
            .collect();
        let mut ring = Ring::with_capacity(MAX_UAVS);
        let mut absent = 0;
        let mut last_tick: Option<u64> = None;
        let mut prev_t_ns: Option<u64> = None;

        let sources = [
            Source {
                listener: state_rx.listener(),
                deadline: Some(Duration::from_secs_f64(scenario.timing.setpoint_timeout)),
            },
            Source {
                listener: control_rx.listener(),
                deadline: None,
            },
        ];
        let handle = |report: &mut AgentReport| -> Option<Flow> {
            let release_ns = monotonic_ns();
            let sample = match state_rx.latest() {
                Ok(Some(s)) => s,
                Ok(None) => {
                    if prev_t_ns.is_none() {
                        // Before the first sample (the plant's announcement): connect now, not
                        // inside the first deadline. A failure shows on the first publish.
                        for tx in &setpoint_tx {
                            let _ = tx.connect();
                        }
                    }
                    return None;
                }
                Err(e) => {
                    error = Some(AgentError::Transport(e));
                    return Some(Flow::Stop);
                }
            };
            let state = sample.payload();
            if state.is_end() {
                return Some(Flow::Stop);
            }
            let (k, t) = (state.tick, state.t_ns);
            if let Some(prev) = prev_t_ns.replace(t) {
                for i in uavs.clone() {
                    if faults
                        .crossed(fault_kind::AGENT_CRASH, i, prev, t)
                        .is_some()
                    {
                        tracing::warn!(uav = i, "fault: agent_crash (SIGKILL of the host)");
                        encircle_runtime::fault::kill_self();
                    }
                    if let Some(a) = faults.crossed(fault_kind::AGENT_STALL, i, prev, t) {
                        std::thread::sleep(Duration::from_nanos(a.cmd.duration_ns));
                        return Some(Flow::Continue);
                    }
                }
            }
            // One sort per sample, when a release may need it: on the control grid, or when a
            // grid tick was skipped (the controllers then release at once).
            let grid = |k: u64| k / ticks_per_control;
            if last_tick.is_none_or(|l| k.is_multiple_of(ticks_per_control) || grid(k) > grid(l)) {
                absent = rebuild_ring(&mut ring, &StateView::from(state), None);
            }
            last_tick = Some(k);
            let shared = SharedPtr(state, &ring);
            for (tx, out) in to_workers.iter().zip(buffers.drain(..)) {
                let job = Job {
                    shared,
                    absent,
                    release_ns,
                    out,
                };
                if tx.send(job).is_err() {
                    error = Some(AgentError::WorkerLost);
                    return Some(Flow::Stop);
                }
            }
            own_out.clear();
            let view = StateView::from(state);
            for c in own.iter_mut() {
                if let Some(sp) = c.step_shared(&view, &ring, absent, release_ns) {
                    own_out.push(sp);
                }
            }
            for sp in &own_out {
                report.setpoints += 1;
                report.releases += sp.is_mpc() as u64;
                if setpoint_tx[sp.uav as usize - uavs.start]
                    .publish(sp)
                    .is_err()
                {
                    report.send_errors += 1;
                }
            }
            for rx in &from_workers {
                match rx.recv() {
                    Ok(job) => {
                        for sp in &job.out {
                            report.setpoints += 1;
                            report.releases += sp.is_mpc() as u64;
                            let j = sp.uav as usize - uavs.start;
                            if setpoint_tx[j].publish(sp).is_err() {
                                report.send_errors += 1;
                            }
                        }
                        buffers.push(job.out);
                    }
                    Err(_) => {
                        error = Some(AgentError::WorkerLost);
                        return Some(Flow::Stop);
                    }
                }
            }
            // Every worker is done with the sample and the ring: both may go now.
            drop(sample);
            Some(Flow::Continue)
        };
        let end = serve_states(&sources, lockstep, &mut report, handle);
        // Dropping the job senders ends the workers.
        drop(to_workers);
        end
    })
    .map_err(|_| AgentError::WorkerLost)?
    .map_err(AgentError::Transport)?;
    if let Some(e) = error {
        return Err(e);
    }
    if end == ReactEnd::TerminationRequest {
        tracing::info!(?uavs, "termination requested");
    }
    Ok(report)
}

/// A worker: steps its share of the controllers on every job, until the main thread hangs up.
fn worker(controllers: &mut [Controller], jobs: Receiver<Job>, done: Sender<Job>) {
    while let Ok(mut job) = jobs.recv() {
        // SAFETY: see `Job::shared`: the main thread keeps both alive until `done` is received.
        let (state, ring) = unsafe { (&*job.shared.0, &*job.shared.1) };
        let view = StateView::from(state);
        job.out.clear();
        for c in controllers.iter_mut() {
            if let Some(sp) = c.step_shared(&view, ring, job.absent, job.release_ns) {
                job.out.push(sp);
            }
        }
        if done.send(job).is_err() {
            return;
        }
    }
}
