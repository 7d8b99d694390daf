//! The plant side: a bench's own vehicles under our plant's rules ([`encircle_plant::run_with`]).
//!
//! The bench gives its vehicles as an [`EncircleVehicleModel`] (a table of callbacks over its
//! own state); the library does the rest: the run's services, the subscriber wait and the
//! announcement, the accept rules, the zero-order hold, failsafe, removal, rejoin, landing, the
//! faults a plant applies, the sensor faults on what the bench measures, lockstep's answer rule
//! or realtime's absolute deadlines, START/STOP/SHUTDOWN and the END sample.

use std::ffi::{c_char, c_void, CStr};
use std::path::PathBuf;

use encircle_plant::plant::{PlantEnd, PlantError};
use encircle_plant::{Measured, PlantOptions, VehicleModel};
use encircle_runtime::paths::{NoRun, RunDir};
use encircle_runtime::scenario::{Mode, Scenario, ScenarioSource, Vehicle};
use encircle_runtime::service::Domain;

use crate::error::{fail, guard, hand_out, transport, EncircleStatus};

/// A plant's seat in a run, from [`encircle_plant_open`] to [`encircle_plant_close`].
pub struct EncirclePlant {
    scenario: Scenario,
    domain: Domain,
    expect_subscribers: usize,
}

/// The vehicle kind of a run (`plant.vehicle`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncircleVehicle {
    /// The Qball-X4 with its autopilot: state x, y, vx, vy; command Xd, Yd.
    Qball = 0,
    /// The unicycle: state x, y, θ, V; command ω, a.
    Unicycle = 1,
}

/// What a bench's model needs of the run's scenario.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EncirclePlantInfo {
    /// Vehicles: indices 0..n.
    pub n: u32,
    pub vehicle: EncircleVehicle,
    /// 1 in lockstep mode, 0 in realtime.
    pub lockstep: u32,
    pub _reserved: u32,
    /// The plant's period T, s (the step length h the model is given).
    pub tick_s: f64,
    /// Ticks the run lasts (`timing.duration` / T).
    pub total_ticks: u64,
    /// `plant.qball`: x″ = −kx·x − cx·x′ + bx·u per axis (eq. 36).
    pub qball_kx: f64,
    pub qball_cx: f64,
    pub qball_bx: f64,
    pub qball_ky: f64,
    pub qball_cy: f64,
    pub qball_by: f64,
    /// `plant.unicycle`: the bounds the vehicle enforces, and its initial speed and heading.
    pub unicycle_v_min: f64,
    pub unicycle_v_max: f64,
    pub unicycle_a_max: f64,
    pub unicycle_w_max: f64,
    pub unicycle_initial_speed: f64,
    pub unicycle_initial_heading: f64,
}

/// A bench's vehicles, as callbacks over its own state (`user`). Every callback is called on
/// the thread that called [`encircle_plant_run`], between two samples, never concurrently; the
/// array pointers are valid only for the call. Vehicle indices are 0..n. `land` and `take_off`
/// may be NULL (nothing happens); the others are required.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct EncircleVehicleModel {
    /// Passed to every callback; the library never reads it.
    pub user: *mut c_void,
    /// The command vehicle `i` holds before its first setpoint: write it to `cmd[0..2]`.
    pub initial_command: Option<unsafe extern "C" fn(*mut c_void, u32, *mut f64)>,
    /// Steps vehicle `i` over `h` s with `cmd[0..2]` held and the external acceleration
    /// `accel[0..2]` (a gust's F/m plus the rotor wash, m/s²) held over the step.
    pub step: Option<unsafe extern "C" fn(*mut c_void, u32, *const f64, *const f64, f64)>,
    /// Vehicle `i`'s failsafe command, its hover point `hover[0..2]`: write it to `cmd[0..2]`.
    pub failsafe_command: Option<unsafe extern "C" fn(*mut c_void, u32, *const f64, f64, *mut f64)>,
    /// Vehicle `i` is on the ground: it comes to rest.
    pub land: Option<unsafe extern "C" fn(*mut c_void, u32)>,
    /// Vehicle `i` takes off from where it landed.
    pub take_off: Option<unsafe extern "C" fn(*mut c_void, u32)>,
    /// What vehicle `i`'s sensors measure now, holding `cmd[0..2]`: write it to `*out`.
    pub measure: Option<unsafe extern "C" fn(*mut c_void, u32, *const f64, *mut Measured)>,
}

/// How a plant's run ended, and what it saw.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct EncirclePlantReport {
    /// 1 if every tick of the scenario was simulated, 0 after a SHUTDOWN, SIGINT or SIGTERM.
    pub completed: u32,
    pub _reserved: u32,
    pub ticks: u64,
    pub failsafe_entries: u64,
    pub rejected_setpoints: u64,
    pub dropped_setpoints: u64,
    pub delayed_setpoints: u64,
    pub removals: u64,
    pub rejoins: u64,
    pub landings: u64,
    pub lockstep_timeouts: u64,
    /// Realtime: ticks whose wake-up came more than one period late.
    pub overruns: u64,
    /// Response times (state publish → setpoint publish) of the setpoints taken, ns.
    pub response_count: u64,
    pub response_p50_ns: u64,
    pub response_p99_ns: u64,
    pub response_max_ns: u64,
}

/// The bench's callbacks as a [`VehicleModel`]; every callback checked non-null at the start.
struct Callbacks {
    m: EncircleVehicleModel,
    initial_command: unsafe extern "C" fn(*mut c_void, u32, *mut f64),
    step: unsafe extern "C" fn(*mut c_void, u32, *const f64, *const f64, f64),
    failsafe_command: unsafe extern "C" fn(*mut c_void, u32, *const f64, f64, *mut f64),
    measure: unsafe extern "C" fn(*mut c_void, u32, *const f64, *mut Measured),
}

impl Callbacks {
    fn new(m: EncircleVehicleModel) -> Option<Self> {
        Some(Self {
            initial_command: m.initial_command?,
            step: m.step?,
            failsafe_command: m.failsafe_command?,
            measure: m.measure?,
            m,
        })
    }
}

// SAFETY (every call below): the header documents the contract: the callbacks are the bench's
// functions of these signatures, given `user` unchanged; each array argument points to a live
// local of this frame of the stated length, valid for the call, and no callback runs
// concurrently with another (the plant loop is one thread). Indices are < n by the rules' loops.
impl VehicleModel for Callbacks {
    fn initial_command(&self, i: usize) -> [f64; 2] {
        let mut cmd = [0.0; 2];
        unsafe { (self.initial_command)(self.m.user, i as u32, cmd.as_mut_ptr()) };
        cmd
    }

    fn step(&mut self, i: usize, cmd: [f64; 2], accel: [f64; 2], h: f64) {
        unsafe { (self.step)(self.m.user, i as u32, cmd.as_ptr(), accel.as_ptr(), h) };
    }

    fn failsafe_command(&self, i: usize, hover: [f64; 2], h: f64) -> [f64; 2] {
        let mut cmd = [0.0; 2];
        let f = self.failsafe_command;
        unsafe { f(self.m.user, i as u32, hover.as_ptr(), h, cmd.as_mut_ptr()) };
        cmd
    }

    fn land(&mut self, i: usize) {
        if let Some(f) = self.m.land {
            unsafe { f(self.m.user, i as u32) };
        }
    }

    fn take_off(&mut self, i: usize) {
        if let Some(f) = self.m.take_off {
            unsafe { f(self.m.user, i as u32) };
        }
    }

    fn measure(&self, i: usize, cmd: [f64; 2]) -> Measured {
        let mut out = Measured::default();
        unsafe { (self.measure)(self.m.user, i as u32, cmd.as_ptr(), &mut out) };
        out
    }

    fn position(&self, i: usize) -> [f64; 2] {
        let m = self.measure(i, [0.0; 2]);
        [m.x, m.y]
    }
}

/// The bench's callbacks as the [`VehicleModel`] the plant's rules fly, as
/// [`encircle_plant_run`] builds it (for a benchmark of the ABI's cost); `None` if a required
/// callback is NULL.
///
/// # Safety
/// The callbacks and `user` of `model` must stay valid, and callable as the header documents,
/// for as long as the returned model is used.
pub unsafe fn vehicle_model(model: EncircleVehicleModel) -> Option<impl VehicleModel> {
    Callbacks::new(model)
}

/// A C string argument, or the status of a bad one.
pub(crate) fn c_str<'a>(p: *const c_char, what: &str) -> Result<&'a str, EncircleStatus> {
    if p.is_null() {
        return Err(fail(
            EncircleStatus::InvalidArgument,
            format!("{what} is NULL"),
        ));
    }
    // SAFETY: non-null, and the caller passes a NUL-terminated string that lives for the call
    // (the header's contract); it is copied before the call returns.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str().map_err(|_| {
        fail(
            EncircleStatus::InvalidArgument,
            format!("{what} is not UTF-8"),
        )
    })
}

/// The scenario of run `run_id`: the file at `path`, else the one the launcher left in the
/// run's directory.
pub(crate) fn run_scenario(run_id: &str, path: Option<&str>) -> Result<Scenario, EncircleStatus> {
    let dir = RunDir::new(run_id);
    let file = match path {
        Some(p) => PathBuf::from(p),
        None if !dir.exists() => {
            return Err(fail(EncircleStatus::NoRun, NoRun::find(run_id)));
        }
        None => dir.scenario(),
    };
    let source = ScenarioSource::from_file(&file).map_err(|e| {
        fail(
            EncircleStatus::Scenario,
            format!("{e} (the run's scenario)"),
        )
    })?;
    source.load().map_err(|e| fail(EncircleStatus::Scenario, e))
}

/// Logs the library's warnings (a rejected setpoint, a lockstep timeout) to stderr, `RUST_LOG`
/// style (default `warn`), once per process; iceoryx2's own only from errors up (its
/// `IOX2_LOG_LEVEL` overrides).
pub(crate) fn init_logging() {
    encircle_runtime::service::quiet_iceoryx2_warnings();
    static GUARD: std::sync::OnceLock<tracing_appender::non_blocking::WorkerGuard> =
        std::sync::OnceLock::new();
    GUARD.get_or_init(|| {
        use tracing_subscriber::EnvFilter;
        let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
        let (writer, guard) = tracing_appender::non_blocking(std::io::stderr());
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(writer)
            .with_target(false)
            .try_init();
        guard
    });
}

fn open(run_id: &str, path: Option<&str>) -> Result<EncirclePlant, EncircleStatus> {
    init_logging();
    let scenario = run_scenario(run_id, path)?;
    let domain = Domain::of_scenario(run_id, &scenario, None).map_err(|e| transport(&e))?;
    let from_launcher = std::fs::read_to_string(domain.run_dir().expected_subscribers())
        .ok()
        .and_then(|t| t.trim().parse().ok());
    Ok(EncirclePlant {
        expect_subscribers: from_launcher.unwrap_or(scenario.swarm.n),
        scenario,
        domain,
    })
}

/// Opens the plant's seat of run `run_id` (as `encircle run --external-plant --run-id ID`
/// printed it). `scenario` is a resolved scenario file, or NULL for the one the run's launcher
/// left in its directory. Nothing is created on the transport until [`encircle_plant_run`].
/// On success `*out` is a handle to free with [`encircle_plant_close`].
///
/// # Safety
/// `run_id` (and `scenario` unless NULL) are NUL-terminated strings; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn encircle_plant_open(
    run_id: *const c_char,
    scenario: *const c_char,
    out: *mut *mut EncirclePlant,
) -> EncircleStatus {
    guard(|| {
        if out.is_null() {
            return fail(EncircleStatus::InvalidArgument, "out is NULL");
        }
        let id = match c_str(run_id, "run_id") {
            Ok(s) => s,
            Err(e) => return e,
        };
        let path = match scenario.is_null() {
            true => None,
            false => match c_str(scenario, "scenario") {
                Ok(s) => Some(s),
                Err(e) => return e,
            },
        };
        // SAFETY: `out` was checked non-null above; writable (the caller's contract).
        unsafe { hand_out(out, open(id, path)) }
    })
}

/// The run's scenario as a model needs it.
///
/// # Safety
/// `plant` is a live handle of [`encircle_plant_open`]; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn encircle_plant_info(
    plant: *const EncirclePlant,
    out: *mut EncirclePlantInfo,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL, and a writable `out` or NULL (the caller's contract).
        let (Some(p), Some(out)) = (unsafe { plant.as_ref() }, unsafe { out.as_mut() }) else {
            return fail(EncircleStatus::InvalidArgument, "plant or out is NULL");
        };
        *out = info(&p.scenario);
        EncircleStatus::Ok
    })
}

fn info(s: &Scenario) -> EncirclePlantInfo {
    let (q, u) = (&s.plant.qball, &s.plant.unicycle);
    EncirclePlantInfo {
        n: s.swarm.n as u32,
        vehicle: match s.plant.vehicle {
            Vehicle::Qball => EncircleVehicle::Qball,
            Vehicle::Unicycle => EncircleVehicle::Unicycle,
        },
        lockstep: u32::from(s.timing.mode == Mode::Lockstep),
        _reserved: 0,
        tick_s: s.tick_s(),
        total_ticks: s.total_ticks(),
        qball_kx: q.kx,
        qball_cx: q.cx,
        qball_bx: q.bx,
        qball_ky: q.ky,
        qball_cy: q.cy,
        qball_by: q.by,
        unicycle_v_min: u.v_min,
        unicycle_v_max: u.v_max,
        unicycle_a_max: u.a_max,
        unicycle_w_max: u.w_max,
        unicycle_initial_speed: u.initial_speed,
        unicycle_initial_heading: u.initial_heading,
    }
}

/// Vehicle `i`'s initial position (`plant.initial`), into `xy[0..2]`.
///
/// # Safety
/// `plant` is a live handle; `xy` points to 2 writable doubles.
#[no_mangle]
pub unsafe extern "C" fn encircle_plant_initial(
    plant: *const EncirclePlant,
    i: u32,
    xy: *mut f64,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle or NULL (the caller's contract).
        let Some(p) = (unsafe { plant.as_ref() }) else {
            return fail(EncircleStatus::InvalidArgument, "plant is NULL");
        };
        let Some(at) = p.scenario.plant.initial.get(i as usize) else {
            let n = p.scenario.swarm.n;
            return fail(
                EncircleStatus::InvalidArgument,
                format!("vehicle {i} is not one of the run's: it has 0..{n}"),
            );
        };
        if xy.is_null() {
            return fail(EncircleStatus::InvalidArgument, "xy is NULL");
        }
        // SAFETY: non-null, and 2 writable doubles (the caller's contract).
        unsafe { std::ptr::copy_nonoverlapping(at.as_ptr(), xy, 2) };
        EncircleStatus::Ok
    })
}

/// Flies the run with the bench's vehicles until its end (every tick, a SHUTDOWN, SIGINT or
/// SIGTERM): blocks. `report` may be NULL; otherwise it is written on `ENCIRCLE_OK`. The plant's
/// node is `plant`, as `encircle start`/`stop` find it.
///
/// # Safety
/// `plant` is a live handle; `model` points to a filled [`EncircleVehicleModel`] whose callbacks
/// and `user` stay valid for the call; `report` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn encircle_plant_run(
    plant: *mut EncirclePlant,
    model: *const EncircleVehicleModel,
    report: *mut EncirclePlantReport,
) -> EncircleStatus {
    guard(|| {
        // SAFETY: a live handle and model, or NULL (the caller's contract).
        let (Some(p), Some(model)) = (unsafe { plant.as_ref() }, unsafe { model.as_ref() }) else {
            return fail(EncircleStatus::InvalidArgument, "plant or model is NULL");
        };
        let Some(callbacks) = Callbacks::new(*model) else {
            return fail(
                EncircleStatus::InvalidArgument,
                "the model lacks a callback: initial_command, step, failsafe_command and \
                 measure are required (land and take_off may be NULL)",
            );
        };
        let opts = PlantOptions {
            expect_subscribers: p.expect_subscribers,
            resume: false,
        };
        let r = match encircle_plant::run_with(&p.scenario, &p.domain, &opts, callbacks) {
            Ok(r) => r,
            Err(e) => return plant_error(&e),
        };
        // SAFETY: NULL or writable (the caller's contract).
        if let Some(out) = unsafe { report.as_mut() } {
            *out = EncirclePlantReport {
                completed: u32::from(r.end == PlantEnd::Completed),
                _reserved: 0,
                ticks: r.ticks,
                failsafe_entries: r.failsafe_entries,
                rejected_setpoints: r.rejected_setpoints,
                dropped_setpoints: r.dropped_setpoints,
                delayed_setpoints: r.delayed_setpoints,
                removals: r.removals,
                rejoins: r.rejoins,
                landings: r.landings,
                lockstep_timeouts: r.lockstep_timeouts,
                overruns: r.overruns,
                response_count: r.response.count,
                response_p50_ns: r.response.p50_ns,
                response_p99_ns: r.response.p99_ns,
                response_max_ns: r.response.max_ns,
            };
        }
        EncircleStatus::Ok
    })
}

fn plant_error(e: &PlantError) -> EncircleStatus {
    match e {
        PlantError::Transport(t) => transport(t),
        PlantError::StartupTimeout { .. } => fail(EncircleStatus::StartupTimeout, e),
        PlantError::CannotResume { .. } => fail(EncircleStatus::InvalidArgument, e),
    }
}

/// Frees a handle of [`encircle_plant_open`] (NULL: nothing).
///
/// # Safety
/// `plant` is NULL or a handle of [`encircle_plant_open`] not yet closed; it is invalid after.
#[no_mangle]
pub unsafe extern "C" fn encircle_plant_close(plant: *mut EncirclePlant) {
    if !plant.is_null() {
        // SAFETY: a handle of encircle_plant_open, closed once (the caller's contract). Dropping
        // the scenario and the domain does not unwind.
        drop(unsafe { Box::from_raw(plant) });
    }
}
