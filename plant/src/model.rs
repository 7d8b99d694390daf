//! The seam between the plant's rules and its vehicles: [`VehicleModel`].
//!
//! The plant loop ([`crate::plant`]) owns every rule of the contract: which setpoint is held, the
//! zero-order hold, failsafe, removal, rejoin, landing, the faults a plant applies, the answer
//! rule and the deadlines. A vehicle model owns only its vehicles: it steps each one over a tick
//! of `h` seconds with the command the rules hold, and says what its sensors measure. The
//! built-in Qball-X4 and unicycle ([`Builtin`]) are one implementation; a bench's own vehicles,
//! through the C library (`ffi/`), are another, and a model that steps by T with a held input
//! (an FMU) fits the same calls.

use encircle_runtime::scenario::{Scenario, Vehicle};

use crate::dynamics::{Qball, Unicycle};

/// What a vehicle's sensors measure at a tick, and the command it applies over the next step.
/// `#[repr(C)]`: the C library hands it to a bench as it is.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C)]
pub struct Measured {
    /// Position, m.
    pub x: f64,
    pub y: f64,
    /// Velocity, m/s.
    pub vx: f64,
    pub vy: f64,
    /// Heading (of the velocity, for a vehicle without one of its own), rad.
    pub theta: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// The command as the vehicle applies it (after its own bounds).
    pub applied: [f64; 2],
}

/// A plant's vehicles, as the rules see them. Vehicle indices are `0..n` of the scenario; every
/// call is outside any transport call, between two samples. The model owns its vehicles' states
/// (they are the bench's, or its simulator's); the rules own the commands.
pub trait VehicleModel {
    /// The command vehicle `i` holds before its first setpoint (at its initial state).
    fn initial_command(&self, i: usize) -> [f64; 2];
    /// Steps vehicle `i` over one tick of `h` s with `cmd` held (zero-order hold) and an external
    /// acceleration `accel` (a gust's F/m plus the rotor wash, m/s²) held over the step.
    fn step(&mut self, i: usize, cmd: [f64; 2], accel: [f64; 2], h: f64);
    /// The command of vehicle `i` in failsafe, whose hover point is `hover` (its position when
    /// it entered). Asked when it enters, and before every step it takes in failsafe.
    fn failsafe_command(&self, i: usize, hover: [f64; 2], h: f64) -> [f64; 2];
    /// Vehicle `i` is on the ground: it comes to rest (it is not stepped until it takes off).
    fn land(&mut self, i: usize);
    /// Vehicle `i` takes off from where it landed.
    fn take_off(&mut self, i: usize);
    /// What vehicle `i`'s sensors measure now, holding `cmd`.
    fn measure(&self, i: usize, cmd: [f64; 2]) -> Measured;
    /// Vehicle `i`'s true position (the near-miss check, the wash, the failsafe's hover point).
    fn position(&self, i: usize) -> [f64; 2];
    /// Whether `step`'s external acceleration reaches the vehicles. A model whose vehicles take
    /// none (an FMU without acceleration inputs) does not apply a `wind_gust`: the plant
    /// declares so (docs/PROTOCOL.md §3.8) and takes no injected gust.
    fn takes_acceleration(&self) -> bool {
        true
    }
}

/// The built-in vehicles: the Qball-X4 with its autopilot (eq. 36) or the unicycle, RK4.
#[derive(Debug, Clone)]
pub struct Builtin {
    kind: Kind,
    /// `[x, y, vx, vy]` per Qball-X4, `[x, y, θ, V]` per unicycle.
    pub s: Vec<[f64; 4]>,
    /// The unicycle's drift velocity under a gust or the wash (it has no lateral dynamics of its
    /// own).
    pub drift: Vec<[f64; 2]>,
}

/// Time constant of the unicycle's gust drift, s.
const DRIFT_TAU: f64 = 1.0;

#[derive(Debug, Clone, Copy)]
enum Kind {
    Qball(Qball),
    Unicycle(Unicycle),
}

impl Builtin {
    /// The scenario's vehicles at their initial state: a Qball-X4 hovering, a unicycle at its
    /// initial speed and heading.
    pub fn new(scenario: &Scenario) -> Self {
        let pl = &scenario.plant;
        let kind = match pl.vehicle {
            Vehicle::Qball => Kind::Qball(Qball::new(pl.qball)),
            Vehicle::Unicycle => Kind::Unicycle(Unicycle::new(pl.unicycle)),
        };
        let s: Vec<[f64; 4]> = (pl.initial.iter())
            .map(|p| match kind {
                Kind::Qball(_) => [p[0], p[1], 0.0, 0.0],
                Kind::Unicycle(_) => [
                    p[0],
                    p[1],
                    pl.unicycle.initial_heading,
                    pl.unicycle.initial_speed,
                ],
            })
            .collect();
        let drift = vec![[0.0; 2]; s.len()];
        Self { kind, s, drift }
    }

    /// The Qball-X4 model, if these are Qball-X4s.
    pub fn qball(&self) -> Option<Qball> {
        match self.kind {
            Kind::Qball(q) => Some(q),
            Kind::Unicycle(_) => None,
        }
    }
}

impl VehicleModel for Builtin {
    fn initial_command(&self, i: usize) -> [f64; 2] {
        match &self.kind {
            Kind::Qball(q) => q.hover_command(self.s[i][0], self.s[i][1]),
            Kind::Unicycle(_) => [0.0, 0.0],
        }
    }

    fn step(&mut self, i: usize, cmd: [f64; 2], a: [f64; 2], h: f64) {
        match &self.kind {
            Kind::Qball(q) => q.rk4_step_disturbed(&mut self.s[i], cmd, a, h),
            Kind::Unicycle(u) => {
                u.rk4_step(&mut self.s[i], cmd, h);
                if a != [0.0; 2] || self.drift[i] != [0.0; 2] {
                    // A gust or the wash pushes the vehicle sideways: a drift velocity that
                    // decays.
                    let d = &mut self.drift[i];
                    d[0] += h * (a[0] - d[0] / DRIFT_TAU);
                    d[1] += h * (a[1] - d[1] / DRIFT_TAU);
                    if d[0].abs() < 1e-9 && d[1].abs() < 1e-9 {
                        *d = [0.0; 2];
                    }
                    self.s[i][0] += h * d[0];
                    self.s[i][1] += h * d[1];
                }
            }
        }
    }

    fn failsafe_command(&self, i: usize, hover: [f64; 2], h: f64) -> [f64; 2] {
        match &self.kind {
            Kind::Qball(q) => q.hover_command(hover[0], hover[1]),
            Kind::Unicycle(u) => u.loiter_command(&self.s[i], h),
        }
    }

    fn land(&mut self, i: usize) {
        self.drift[i] = [0.0; 2];
        match &self.kind {
            Kind::Qball(_) => (self.s[i][2], self.s[i][3]) = (0.0, 0.0),
            Kind::Unicycle(_) => self.s[i][3] = 0.0,
        }
    }

    fn take_off(&mut self, i: usize) {
        // A unicycle at rest starts at its least speed; the climb is not modelled.
        if let Kind::Unicycle(u) = &self.kind {
            self.s[i][3] = self.s[i][3].max(u.c.v_min);
        }
    }

    fn measure(&self, i: usize, cmd: [f64; 2]) -> Measured {
        let s = &self.s[i];
        let (vx, vy, speed, theta, applied) = match &self.kind {
            Kind::Qball(_) => (s[2], s[3], s[2].hypot(s[3]), s[3].atan2(s[2]), cmd),
            Kind::Unicycle(m) => (
                s[3] * s[2].cos() + self.drift[i][0],
                s[3] * s[2].sin() + self.drift[i][1],
                s[3],
                s[2],
                // What the vehicle applies: the plant enforces the bounds.
                m.clamp(cmd),
            ),
        };
        Measured {
            x: s[0],
            y: s[1],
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
