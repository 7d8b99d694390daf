//! A bench's own plant in Rust: its own simulator of the Qball-X4 (the paper's eq. 36, stepped at
//! 1 kHz by semi-implicit Euler) under Encircle's plant rules, flying the unchanged agents.
//!
//!     encircle run --external-plant --run-id bench1 &
//!     example-plant bench1
//!
//! `encircle_plant::run_with` does the protocol and the rules (which setpoint is held, failsafe,
//! removal, landing, the faults a plant applies, lockstep or realtime); a bench supplies only
//! its vehicles, as a `VehicleModel`. A real one puts its rig or its simulator behind it.

use std::error::Error;
use std::process::ExitCode;

use encircle_plant::{Measured, PlantOptions, PlantReport, VehicleModel};
use encircle_runtime::paths::{NoRun, RunDir};
use encircle_runtime::scenario::{ScenarioSource, Vehicle};
use encircle_runtime::service::Domain;

/// Euler steps per plant tick (10 ms at 100 Hz: 1 ms each).
const SUBSTEPS: usize = 10;

/// Per axis x″ = −k·x − c·x′ + b·u + a; each vehicle's state is x, y, vx, vy.
struct Rig {
    k: [f64; 2],
    c: [f64; 2],
    b: [f64; 2],
    s: Vec<[f64; 4]>,
}

impl Rig {
    /// The command that holds a vehicle still at `p`.
    fn hover(&self, p: [f64; 2]) -> [f64; 2] {
        [self.k[0] * p[0] / self.b[0], self.k[1] * p[1] / self.b[1]]
    }
}

impl VehicleModel for Rig {
    fn initial_command(&self, i: usize) -> [f64; 2] {
        self.hover(self.position(i))
    }
    fn step(&mut self, i: usize, u: [f64; 2], a: [f64; 2], h: f64) {
        let (dt, s) = (h / SUBSTEPS as f64, &mut self.s[i]);
        for _ in 0..SUBSTEPS {
            for j in 0..2 {
                s[j + 2] +=
                    dt * (-self.k[j] * s[j] - self.c[j] * s[j + 2] + self.b[j] * u[j] + a[j]);
                s[j] += dt * s[j + 2];
            }
        }
    }
    fn failsafe_command(&self, _: usize, hover: [f64; 2], _: f64) -> [f64; 2] {
        self.hover(hover)
    }
    fn land(&mut self, i: usize) {
        (self.s[i][2], self.s[i][3]) = (0.0, 0.0);
    }
    fn take_off(&mut self, _: usize) {}
    fn measure(&self, i: usize, applied: [f64; 2]) -> Measured {
        let [x, y, vx, vy] = self.s[i];
        let (theta, speed) = (vy.atan2(vx), vx.hypot(vy));
        Measured {
            x,
            y,
            vx,
            vy,
            theta,
            speed,
            applied,
        }
    }
    fn position(&self, i: usize) -> [f64; 2] {
        [self.s[i][0], self.s[i][1]]
    }
}

/// Flies run `run_id` with the rig, from the scenario its launcher left, to the run's end.
fn fly(run_id: &str) -> Result<PlantReport, Box<dyn Error>> {
    let dir = RunDir::new(run_id);
    if !dir.exists() {
        return Err(NoRun::find(run_id).to_string().into());
    }
    let sc = ScenarioSource::from_file(&dir.scenario())?.load()?;
    if sc.plant.vehicle != Vehicle::Qball {
        return Err("this rig is a Qball-X4: the run must have plant.vehicle = \"qball\"".into());
    }
    let q = &sc.plant.qball;
    let s = sc.plant.initial.iter().map(|p| [p[0], p[1], 0.0, 0.0]);
    let rig = Rig {
        k: [q.kx, q.ky],
        c: [q.cx, q.cy],
        b: [q.bx, q.by],
        s: s.collect(),
    };
    let waits_for = std::fs::read_to_string(dir.expected_subscribers());
    let opts = PlantOptions {
        expect_subscribers: waits_for
            .ok()
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or(sc.swarm.n),
        resume: false,
    };
    let domain = Domain::of_scenario(run_id, &sc, None)?;
    Ok(encircle_plant::run_with(&sc, &domain, &opts, rig)?)
}

fn main() -> ExitCode {
    let Some(run_id) = std::env::args().nth(1) else {
        eprintln!("usage: example-plant RUN_ID");
        return ExitCode::from(2);
    };
    let said = fly(&run_id).map(|r| {
        format!(
            "{} ticks, {} failsafe entries ({:?})",
            r.ticks, r.failsafe_entries, r.end
        )
    });
    let text = said.as_ref().map_or_else(|e| e.to_string(), String::clone);
    eprintln!("plant: {text}");
    ExitCode::from(u8::from(said.is_err()))
}
