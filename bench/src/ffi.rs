//! `encircle-bench ffi`: what libencircle's plant side costs per tick, at N = 3, 100 and 1000.
//! The same rules ([`Vehicles`]) fly the same Qball-X4s two ways, alternated in one benchmark
//! run: the built-in model, and the model behind the C ABI (an [`EncircleVehicleModel`] of
//! `extern "C"` callbacks, the calls a C bench's model gets, with the C example's arithmetic).
//! Per tick: every UAV's setpoint taken, the step, and the N state entries written. No IPC: the
//! transport's cost is the same for both and is measured by `encircle-bench delivery` and `hil`.

use std::ffi::c_void;
use std::process::ExitCode;
use std::time::Instant;

use encircle_plant::plant::Vehicles;
use encircle_plant::{Measured, VehicleModel};
use encircle_runtime::msg::{Setpoint, SwarmState};
use encircle_runtime::scenario::Scenario;
use libencircle::plant::{vehicle_model, EncircleVehicleModel};

use crate::encircle::median;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shipped scenarios, one per swarm size (their vehicles, initial positions and separation
    /// settings).
    #[arg(long, value_delimiter = ',', default_values_t = ["paper-lmpc.toml".to_string(), "scale-100.toml".into(), "scale-1000.toml".into()])]
    scenarios: Vec<String>,
    /// Rounds per size (each: both models, alternated); medians over them.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Vehicle-ticks per round (ticks = this / N, at least 100).
    #[arg(long, default_value_t = 300_000)]
    work: u64,
}

/// The C example's Qball-X4s, as `extern "C"` callbacks over `user`.
struct Swarm {
    s: Vec<[f64; 4]>,
    q: encircle_runtime::scenario::QballConstants,
}

fn swarm(user: *mut c_void) -> &'static mut Swarm {
    // SAFETY: `user` is the `Swarm` of `c_model`, which outlives every call (it is dropped
    // after the model that calls it), and the calls are not concurrent.
    unsafe { &mut *user.cast::<Swarm>() }
}

fn derivative(
    q: &encircle_runtime::scenario::QballConstants,
    s: &[f64; 4],
    u: &[f64],
    a: &[f64],
) -> [f64; 4] {
    [
        s[2],
        s[3],
        -q.kx * s[0] - q.cx * s[2] + q.bx * u[0] + a[0],
        -q.ky * s[1] - q.cy * s[3] + q.by * u[1] + a[1],
    ]
}

unsafe extern "C" fn initial_command(user: *mut c_void, i: u32, cmd: *mut f64) {
    let w = swarm(user);
    let s = w.s[i as usize];
    // SAFETY: `cmd` points to 2 doubles (the library's call).
    unsafe {
        *cmd = w.q.kx * s[0] / w.q.bx;
        *cmd.add(1) = w.q.ky * s[1] / w.q.by
    };
}

unsafe extern "C" fn step(user: *mut c_void, i: u32, cmd: *const f64, accel: *const f64, h: f64) {
    let w = swarm(user);
    // SAFETY: 2 doubles each (the library's call).
    let (u, a) = unsafe {
        (
            std::slice::from_raw_parts(cmd, 2),
            std::slice::from_raw_parts(accel, 2),
        )
    };
    let s = &mut w.s[i as usize];
    let add = |x: &[f64; 4], k: &[f64; 4], f: f64| {
        [
            x[0] + f * k[0],
            x[1] + f * k[1],
            x[2] + f * k[2],
            x[3] + f * k[3],
        ]
    };
    let k1 = derivative(&w.q, s, u, a);
    let k2 = derivative(&w.q, &add(s, &k1, h / 2.0), u, a);
    let k3 = derivative(&w.q, &add(s, &k2, h / 2.0), u, a);
    let k4 = derivative(&w.q, &add(s, &k3, h), u, a);
    for j in 0..4 {
        s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
}

unsafe extern "C" fn failsafe_command(
    user: *mut c_void,
    _i: u32,
    at: *const f64,
    _h: f64,
    cmd: *mut f64,
) {
    let w = swarm(user);
    // SAFETY: 2 doubles each (the library's call).
    unsafe {
        *cmd = w.q.kx * *at / w.q.bx;
        *cmd.add(1) = w.q.ky * *at.add(1) / w.q.by
    };
}

unsafe extern "C" fn measure(user: *mut c_void, i: u32, cmd: *const f64, out: *mut Measured) {
    let s = swarm(user).s[i as usize];
    // SAFETY: 2 doubles, one writable `Measured` (the library's call).
    unsafe {
        *out = Measured {
            x: s[0],
            y: s[1],
            vx: s[2],
            vy: s[3],
            theta: s[3].atan2(s[2]),
            speed: s[2].hypot(s[3]),
            applied: [*cmd, *cmd.add(1)],
        }
    };
}

/// ns per tick of the rules over `model`, for `ticks` ticks (also `encircle-bench fmu`'s).
pub(crate) fn per_tick<M: VehicleModel>(scenario: &Scenario, model: M, ticks: u64) -> f64 {
    let n = scenario.swarm.n;
    let mut v = Vehicles::with_model(scenario, model);
    let mut state = Box::new(SwarmState::default());
    v.write(&mut state);
    let cmds: Vec<[f64; 2]> = (0..n).map(|i| state.uavs[i].applied).collect();
    let started = Instant::now();
    for k in 0..ticks {
        for (i, cmd) in cmds.iter().enumerate() {
            let sp = Setpoint {
                uav: i as u32,
                tick: k,
                seq: k,
                cmd: *cmd,
                ..Default::default()
            };
            v.accept(&sp);
        }
        v.step(k);
        v.write(&mut state);
    }
    started.elapsed().as_nanos() as f64 / ticks as f64
}

pub fn main(args: Args) -> ExitCode {
    println!(
        "libencircle's plant side, ns per tick (rules + model + N entries; no IPC), {} rounds",
        args.rounds
    );
    println!(
        "{:>6} {:>7} {:>14} {:>14} {:>12} {:>10}",
        "N", "ticks", "built-in", "C ABI", "C ABI / UAV", "ratio"
    );
    for name in &args.scenarios {
        let path = encircle_tools::shipped_scenario(name);
        let scenario = match path
            .as_ref()
            .map(|p| encircle_tools::load_scenario(Some(p), &[]))
        {
            Some(Ok(s)) => s,
            Some(Err(e)) => {
                eprintln!("error: {name}: {e}");
                return ExitCode::from(2);
            }
            None => {
                eprintln!("error: {name} is not a shipped scenario (scenarios/)");
                return ExitCode::from(2);
            }
        };
        let n = scenario.swarm.n;
        let ticks = (args.work / n as u64).max(100);
        let (mut ours, mut ffi) = (Vec::new(), Vec::new());
        for _ in 0..args.rounds {
            ours.push(per_tick(
                &scenario,
                encircle_plant::Builtin::new(&scenario),
                ticks,
            ));
            let mut w = Swarm {
                s: (scenario.plant.initial.iter())
                    .map(|p| [p[0], p[1], 0.0, 0.0])
                    .collect(),
                q: scenario.plant.qball,
            };
            let table = EncircleVehicleModel {
                user: (&mut w as *mut Swarm).cast(),
                initial_command: Some(initial_command),
                step: Some(step),
                failsafe_command: Some(failsafe_command),
                land: None,
                take_off: None,
                measure: Some(measure),
            };
            // SAFETY: the callbacks above, over `w`, which outlives the model (dropped inside
            // `per_tick`).
            let model = unsafe { vehicle_model(table) }.expect("every required callback");
            ffi.push(per_tick(&scenario, model, ticks));
        }
        let (a, b) = (median(&mut ours), median(&mut ffi));
        println!(
            "{n:>6} {ticks:>7} {a:>14.0} {b:>14.0} {:>12.1} {:>10.2}",
            b / n as f64,
            b / a
        );
    }
    ExitCode::SUCCESS
}
