//! The agent side: a bench's own controller in one UAV's seat. The library opens the seat's
//! ports in the order the plant counts on (setpoint publisher, then state subscriber), connects
//! on the plant's announcement, applies the accept rules to every state sample, and fills each
//! answer's bookkeeping (sequence, the tick it answers, the release it holds, the stamps the
//! monitor measures the response time from), so that the bench supplies only a command.

use std::ffi::c_char;
use std::time::Duration;

use encircle_runtime::accept::{accept_state, Rejections};
use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{
    setpoint_flags, Setpoint, SetpointKind, StateHeader, UavState, NO_UAV,
};
use encircle_runtime::scenario::{Mode, Scenario, Vehicle};
use encircle_runtime::service::{
    termination_requested, Domain, RunNode, SetpointTx, StateRx, StateSample, AGENT_BUFFER,
};
use encircle_runtime::timing::ReleaseGrid;

use crate::error::{fail, guard, hand_out, transport, EncircleStatus};
use crate::plant::{c_str, init_logging, run_scenario, EncircleVehicle};

/// A UAV's seat in a run, from [`encircle_agent_open`] to [`encircle_agent_close`].
pub struct EncircleAgent {
    info: EncircleAgentInfo,
    grid: ReleaseGrid,
    tick_ns: u64,
    // Field order is drop order: the ports before their node.
    /// The sample handed out by the last wait, until the next.
    held: Option<StateSample>,
    setpoint_tx: SetpointTx,
    state_rx: StateRx,
    _node: RunNode,
    /// The newest accepted state tick, and whether it was answered.
    accepted_tick: Option<u64>,
    answered: bool,
    /// When the wait returned the held sample (the release of its computation).
    release_ns: u64,
    /// The tick of the newest release, and whether the held sample is one.
    last_release: Option<u64>,
    release: bool,
    seq: u64,
    hostile: Rejections,
}

/// What a controller needs of the run's scenario.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EncircleAgentInfo {
    pub n: u32,
    pub uav: u32,
    pub lockstep: u32,
    pub vehicle: EncircleVehicle,
    pub tick_s: f64,
    pub mpc_every: u64,
    pub r_d: f64,
    pub phi_d: f64,
    pub gamma: f64,
    pub v1_max: f64,
    pub v2_max: f64,
    pub model_kx: f64,
    pub model_cx: f64,
    pub model_bx: f64,
    pub model_ky: f64,
    pub model_cy: f64,
    pub model_by: f64,
    pub setpoint_timeout_s: f64,
}

/// One state sample as the agent sees it; the pointers are into the held sample.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EncircleView {
    pub header: *const StateHeader,
    pub uavs: *const UavState,
    pub n: u32,
    pub release: u32,
    pub mpc_tick: u64,
}

fn info(s: &Scenario, uav: usize) -> EncircleAgentInfo {
    let (c, m) = (&s.controller, &s.controller.model);
    EncircleAgentInfo {
        n: s.swarm.n as u32,
        uav: uav as u32,
        lockstep: u32::from(s.timing.mode == Mode::Lockstep),
        vehicle: match s.plant.vehicle {
            Vehicle::Qball => EncircleVehicle::Qball,
            Vehicle::Unicycle => EncircleVehicle::Unicycle,
        },
        tick_s: s.tick_s(),
        mpc_every: s.ticks_per_control(),
        r_d: s.swarm.r_d,
        phi_d: s.swarm.phi_d,
        gamma: s.swarm.gamma,
        v1_max: c.v1_max,
        v2_max: c.v2_max,
        model_kx: m.kx,
        model_cx: m.cx,
        model_bx: m.bx,
        model_ky: m.ky,
        model_cy: m.cy,
        model_by: m.by,
        setpoint_timeout_s: s.timing.setpoint_timeout,
    }
}

fn open(run_id: &str, uav: usize) -> Result<EncircleAgent, EncircleStatus> {
    init_logging();
    let scenario = run_scenario(run_id, None)?;
    let n = scenario.swarm.n;
    if uav >= n {
        return Err(fail(
            EncircleStatus::InvalidArgument,
            format!("UAV {uav} is not one of the run's: it has UAVs 0..{n}"),
        ));
    }
    let domain = Domain::of_scenario(run_id, &scenario, None).map_err(|e| transport(&e))?;
    let shape = domain.shape();
    let group = shape.setpoint_group_of(uav);
    if shape.setpoint_uavs(group) != (uav..uav + 1) {
        return Err(fail(
            EncircleStatus::InvalidArgument,
            format!(
                "the run carries the setpoints of UAVs {:?} in one service \
                 (swarm.agents_per_process > 1): one seat is one UAV, so run it with \
                 swarm.agents_per_process = 1",
                shape.setpoint_uavs(group)
            ),
        ));
    }
    let node = domain
        .join(&format!("agent-{uav}"))
        .map_err(|e| transport(&e))?;
    let setpoint_tx = domain
        .setpoint_tx(&node, group)
        .map_err(|e| transport(&e))?;
    // Last: the plant starts on counting this subscriber.
    let state_rx = domain
        .state_rx(&node, AGENT_BUFFER)
        .map_err(|e| transport(&e))?;
    Ok(EncircleAgent {
        info: info(&scenario, uav),
        grid: scenario.release_grid(),
        tick_ns: scenario.tick_ns(),
        held: None,
        setpoint_tx,
        state_rx,
        _node: node,
        accepted_tick: None,
        answered: true,
        release_ns: 0,
        last_release: None,
        release: false,
        seq: 0,
        hostile: Rejections::default(),
    })
}

impl EncircleAgent {
    /// Takes the newest sample if it passes the accept rules: whether one was taken.
    fn take(&mut self) -> Result<bool, EncircleStatus> {
        let Some(sample) = self.state_rx.latest().map_err(|e| transport(&e))? else {
            if self.accepted_tick.is_none() {
                // The plant's announcement before the first sample: connect now, not inside
                // the first deadline.
                let _ = self.setpoint_tx.connect();
            }
            return Ok(false);
        };
        let (head, n) = (sample.user_header(), self.info.n as usize);
        let verdict = accept_state(
            self.accepted_tick,
            head,
            sample.payload().len(),
            n,
            self.tick_ns,
        );
        if let Err(r) = verdict {
            if self.hostile.count(r) {
                let (uav, tick) = (self.info.uav, head.tick);
                tracing::warn!(
                    uav,
                    tick,
                    reason = r.name(),
                    "rejected a state sample from the transport (further ones are only counted)"
                );
            }
            return Ok(false);
        }
        let k = head.tick;
        self.accepted_tick = Some(k);
        let uav = self.info.uav as usize;
        self.release = !head.is_waiting()
            && !head.is_end()
            && self.grid.releases_at(uav, k, self.last_release);
        if self.release {
            self.last_release = Some(k);
        }
        self.answered = head.is_end();
        self.held = Some(sample);
        Ok(true)
    }

    fn wait(&mut self, timeout: Duration) -> Result<EncircleView, EncircleStatus> {
        self.held = None;
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        loop {
            if self.take()? {
                break;
            }
            let now = monotonic_ns();
            if termination_requested() {
                return Err(fail(
                    EncircleStatus::Ended,
                    "SIGINT or SIGTERM: the agent ends",
                ));
            }
            if now >= deadline {
                return Err(fail(
                    EncircleStatus::Timeout,
                    "no state sample within the timeout: is the run's plant up (encircle run \
                     --external-agent UAV), and has it started (it waits for every subscriber)?",
                ));
            }
            let left = Duration::from_nanos(deadline - now);
            let _ = (self.state_rx.listener()).timed_wait(|_| {}, left);
        }
        self.release_ns = monotonic_ns();
        let sample = self
            .held
            .as_ref()
            .expect("take() holds the sample it accepted");
        if sample.user_header().is_end() {
            return Err(fail(EncircleStatus::Ended, "the run is over (END sample)"));
        }
        Ok(EncircleView {
            header: sample.user_header(),
            uavs: sample.payload().as_ptr(),
            n: sample.payload().len() as u32,
            release: u32::from(self.release),
            mpc_tick: self.last_release.unwrap_or(0),
        })
    }

    fn answer(&mut self, cmd: Option<[f64; 2]>) -> EncircleStatus {
        let Some(sample) = self.held.as_ref().filter(|_| !self.answered) else {
            return fail(
                EncircleStatus::Sequence,
                "no state to answer: call encircle_agent_wait first (one answer per state)",
            );
        };
        let head = sample.user_header();
        let kind = match cmd {
            None => SetpointKind::Skip,
            Some(_) if self.release => SetpointKind::Mpc,
            Some(_) => SetpointKind::Inner,
        };
        let flags = if head.is_waiting() {
            setpoint_flags::WAITING
        } else {
            0
        };
        let sp = Setpoint {
            uav: self.info.uav,
            kind: kind as u32,
            reply_tick: head.tick,
            seq: self.seq,
            tick: head.tick,
            mpc_tick: self.last_release.unwrap_or(0),
            state_publish_ns: head.publish_ns,
            release_ns: self.release_ns,
            finish_ns: monotonic_ns(),
            cmd: cmd.unwrap_or_default(),
            lead: NO_UAV,
            lag: NO_UAV,
            flags,
            ..Default::default()
        };
        if let Err(e) = self.setpoint_tx.publish(&[sp]) {
            return transport(&e);
        }
        self.seq += 1;
        self.answered = true;
        EncircleStatus::Ok
    }
}

/// Opens UAV `uav`'s seat of run `run_id`.
///
/// # Safety
/// `run_id` is a NUL-terminated string; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_open(
    run_id: *const c_char,
    uav: u32,
    out: *mut *mut EncircleAgent,
) -> EncircleStatus {
    guard(|| {
        if out.is_null() {
            return fail(EncircleStatus::InvalidArgument, "out is NULL");
        }
        let id = match c_str(run_id, "run_id") {
            Ok(s) => s,
            Err(e) => return e,
        };
        // SAFETY: `out` was checked non-null above; writable (the caller's contract).
        unsafe { hand_out(out, open(id, uav as usize)) }
    })
}

/// The run's scenario as a controller needs it.
///
/// # Safety
/// `agent` is a live handle; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_info(
    agent: *const EncircleAgent,
    out: *mut EncircleAgentInfo,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL, a writable `out` or NULL (the caller's contract).
        let (Some(a), Some(out)) = (unsafe { agent.as_ref() }, unsafe { out.as_mut() }) else {
            return fail(EncircleStatus::InvalidArgument, "agent or out is NULL");
        };
        *out = a.info;
        EncircleStatus::Ok
    })
}

/// Waits up to `timeout_s` for the next state sample and fills `*view`.
///
/// # Safety
/// `agent` is a live handle used by this thread only; `view` is writable. The view's pointers
/// are valid until the next wait or close of this agent.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_wait(
    agent: *mut EncircleAgent,
    timeout_s: f64,
    view: *mut EncircleView,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL, a writable `view` or NULL (the caller's contract).
        let (Some(a), Some(view)) = (unsafe { agent.as_mut() }, unsafe { view.as_mut() }) else {
            return fail(EncircleStatus::InvalidArgument, "agent or view is NULL");
        };
        if !(timeout_s.is_finite() && timeout_s >= 0.0) {
            return fail(
                EncircleStatus::InvalidArgument,
                format!("timeout_s = {timeout_s}: give a finite number of seconds ≥ 0"),
            );
        }
        match a.wait(Duration::from_secs_f64(timeout_s)) {
            Ok(v) => {
                *view = v;
                EncircleStatus::Ok
            }
            Err(e) => e,
        }
    })
}

/// Answers the viewed state with the command `cmd[0..2]`.
///
/// # Safety
/// `agent` is a live handle; `cmd` points to 2 doubles.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_publish(
    agent: *mut EncircleAgent,
    cmd: *const f64,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL (the caller's contract).
        let Some(a) = (unsafe { agent.as_mut() }) else {
            return fail(EncircleStatus::InvalidArgument, "agent is NULL");
        };
        if cmd.is_null() {
            return fail(EncircleStatus::InvalidArgument, "cmd is NULL");
        }
        // SAFETY: non-null, 2 readable doubles (the caller's contract).
        let c = unsafe { [*cmd, *cmd.add(1)] };
        a.answer(Some(c))
    })
}

/// Answers the viewed state without a command.
///
/// # Safety
/// `agent` is a live handle.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_skip(agent: *mut EncircleAgent) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL (the caller's contract).
        match unsafe { agent.as_mut() } {
            Some(a) => a.answer(None),
            None => fail(EncircleStatus::InvalidArgument, "agent is NULL"),
        }
    })
}

/// Frees a handle (NULL: nothing).
///
/// # Safety
/// `agent` is NULL or a handle of [`encircle_agent_open`] not yet closed; it is invalid after.
#[no_mangle]
pub unsafe extern "C" fn encircle_agent_close(agent: *mut EncircleAgent) {
    if !agent.is_null() {
        // SAFETY: a handle of encircle_agent_open, closed once (the caller's contract).
        drop(unsafe { Box::from_raw(agent) });
    }
}
