//! [`FmuVehicles`]: the plant's [`VehicleModel`] over one co-simulation instance per UAV. The
//! FMU is the dynamics only: the hover (initial) command and the failsafe's command are the
//! vehicle kind's built-in formulas ([`Qball::hover_command`], [`Unicycle::loiter_command`]),
//! from what the FMU outputs; landing and take-off are the importer's (a landed vehicle is not
//! stepped and measures zero velocity; on take-off its instance is reset and initialised again
//! at the landed pose).

use std::fmt;
use std::path::Path;

use encircle_plant::dynamics::{Qball, Unicycle};
use encircle_plant::{Measured, VehicleModel};
use encircle_runtime::scenario::{Scenario, Vehicle};

use crate::archive::Fmu;
use crate::binding::Binding;
use crate::error::{InstanceError, MapError, OpenError, StepFailure};
use crate::instance::Instance;

/// Why the FMU's vehicles could not be made ([`FmuVehicles::new`]); nothing has started.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The scenario has no `[plant] fmu`.
    #[error("the scenario has no [plant] fmu")]
    NoFmu,
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    Instance(#[from] InstanceError),
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Qball(Qball),
    Unicycle(Unicycle),
}

/// What an instance gives after a step: `[x, y, vx, vy, θ, V]` (θ and V only from an FMU with a
/// heading; a Qball-X4's are its velocity's).
type Outputs = [f64; 6];

/// The scenario's `swarm.n` vehicles, one FMU instance each. Every buffer is allocated in
/// [`FmuVehicles::new`]; a step sets the inputs, calls doStep and reads the outputs with value
/// references resolved there.
pub struct FmuVehicles {
    // Declared first, so dropped first: the instances free before the extracted archive goes.
    instances: Vec<Instance>,
    fmu: Fmu,
    binding: Binding,
    kind: Kind,
    out: Vec<Outputs>,
    /// Steps each instance has taken: its communication time is `steps · h`.
    steps: Vec<u64>,
    h: f64,
    /// The first failed FMI call of each vehicle: it is not stepped after it and keeps its last
    /// outputs. Reported when the model is dropped (after the run's loop).
    failed: Vec<Option<StepFailure>>,
}

impl fmt::Debug for FmuVehicles {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FmuVehicles")
            .field("fmu", &self.fmu.path())
            .field("n", &self.instances.len())
            .finish()
    }
}

impl FmuVehicles {
    /// Opens the scenario's FMU, checks its map and parameters, and makes one initialised
    /// instance per UAV at its initial pose (`plant.initial`, and the unicycle's
    /// `initial_heading`, `initial_speed`).
    pub fn new(scenario: &Scenario) -> Result<Self, LoadError> {
        Self::with_count(scenario, scenario.swarm.n)
    }

    /// [`FmuVehicles::new`] with only the first `n` vehicles instantiated (a check before a
    /// run: `n = 1` proves the FMU takes the scenario's parameters).
    pub fn with_count(scenario: &Scenario, n: usize) -> Result<Self, LoadError> {
        let p = &scenario.plant;
        let path = p.fmu.as_deref().ok_or(LoadError::NoFmu)?;
        let fmu = Fmu::open(path)?;
        let binding = Binding::new(&fmu, p)?;
        let kind = match p.vehicle {
            Vehicle::Qball => Kind::Qball(Qball::new(p.qball)),
            Vehicle::Unicycle => Kind::Unicycle(Unicycle::new(p.unicycle)),
        };
        let mut v = Self {
            instances: Vec::with_capacity(n),
            fmu,
            binding,
            kind,
            out: vec![[0.0; 6]; n],
            steps: vec![0; n],
            h: scenario.tick_s(),
            failed: vec![None; n],
        };
        for i in 0..n {
            let inst = Instance::new(&v.fmu, &format!("uav{i}"))?;
            v.instances.push(inst);
            let [x, y] = p.initial[i];
            let pose = [x, y, p.unicycle.initial_heading, p.unicycle.initial_speed];
            v.start(i, pose)?;
        }
        Ok(v)
    }

    /// The FMU's file.
    pub fn path(&self) -> &Path {
        self.fmu.path()
    }

    /// The first failed FMI call of vehicle `i`, if any.
    pub fn failure(&self, i: usize) -> Option<StepFailure> {
        self.failed[i]
    }

    /// Sets vehicle `i`'s parameters and its pose `[x, y, θ, V]` (as many as the map's
    /// `initial` names), initialises it at its communication time and reads its outputs.
    fn start(&mut self, i: usize, pose: [f64; 4]) -> Result<(), InstanceError> {
        let b = &self.binding;
        let t = self.steps[i] as f64 * self.h;
        let inst = &mut self.instances[i];
        let path = self.fmu.path();
        let failed = |inst: &Instance, call, status| InstanceError::Call {
            path: path.to_path_buf(),
            instance: inst.name().to_string(),
            call,
            status,
        };
        (inst.set_reals(&b.parameter_refs, &b.parameter_values))
            .map_err(|status| failed(inst, "set parameters", status))?;
        (inst.set_reals(&b.initial, &pose[..b.initial.len()]))
            .map_err(|status| failed(inst, "set the initial pose", status))?;
        inst.initialise(t)?;
        let n = b.outputs.len();
        (inst.get_reals(&b.outputs, &mut self.out[i][..n]))
            .map_err(|status| failed(inst, "get outputs", status))
    }

    fn fail(&mut self, i: usize, call: &'static str, status: &'static str) {
        if self.failed[i].is_none() {
            self.failed[i] = Some(StepFailure {
                call,
                status,
                t: self.steps[i] as f64 * self.h,
            });
        }
    }

    /// Vehicle `i`'s state `[x, y, θ, V]` for the unicycle's loiter.
    fn unicycle_state(&self, i: usize) -> [f64; 4] {
        let o = &self.out[i];
        [o[0], o[1], o[4], o[5]]
    }
}

impl VehicleModel for FmuVehicles {
    fn initial_command(&self, i: usize) -> [f64; 2] {
        match &self.kind {
            Kind::Qball(q) => q.hover_command(self.out[i][0], self.out[i][1]),
            Kind::Unicycle(_) => [0.0, 0.0],
        }
    }

    fn step(&mut self, i: usize, cmd: [f64; 2], a: [f64; 2], h: f64) {
        if self.failed[i].is_some() {
            return;
        }
        let inputs = [cmd[0], cmd[1], a[0], a[1]];
        let t = self.steps[i] as f64 * h;
        let (ni, no) = (self.binding.inputs.len(), self.binding.outputs.len());
        let inst = &mut self.instances[i];
        let result = inst
            .set_reals(&self.binding.inputs, &inputs[..ni])
            .map_err(|s| ("set inputs", s))
            .and_then(|()| inst.do_step(t, h).map_err(|s| ("doStep", s)))
            .and_then(|()| {
                let mut o = self.out[i];
                inst.get_reals(&self.binding.outputs, &mut o[..no])
                    .map(|()| o)
                    .map_err(|s| ("get outputs", s))
            });
        match result {
            Ok(o) => {
                self.out[i] = o;
                self.steps[i] += 1;
            }
            Err((call, status)) => self.fail(i, call, status),
        }
    }

    fn failsafe_command(&self, i: usize, hover: [f64; 2], h: f64) -> [f64; 2] {
        match &self.kind {
            Kind::Qball(q) => q.hover_command(hover[0], hover[1]),
            Kind::Unicycle(u) => u.loiter_command(&self.unicycle_state(i), h),
        }
    }

    fn land(&mut self, i: usize) {
        let o = &mut self.out[i];
        (o[2], o[3]) = (0.0, 0.0);
        if let Kind::Unicycle(_) = self.kind {
            o[5] = 0.0;
        }
    }

    fn take_off(&mut self, i: usize) {
        if self.failed[i].is_some() {
            return;
        }
        let o = self.out[i];
        let v = match &self.kind {
            // A unicycle at rest starts at its least speed; the climb is not modelled.
            Kind::Unicycle(u) => o[5].max(u.c.v_min),
            Kind::Qball(_) => 0.0,
        };
        let pose = [o[0], o[1], o[4], v];
        if let Err(s) = self.instances[i].reset() {
            return self.fail(i, "reset", s);
        }
        if let Err(e) = self.start(i, pose) {
            let status = match e {
                InstanceError::Call { status, .. } => status,
                InstanceError::Instantiate { .. } => "Error",
            };
            self.fail(i, "initialise", status);
        }
    }

    fn measure(&self, i: usize, cmd: [f64; 2]) -> Measured {
        let o = &self.out[i];
        let (theta, speed, applied) = match &self.kind {
            Kind::Qball(_) if !self.binding.has_heading() => {
                (o[3].atan2(o[2]), o[2].hypot(o[3]), cmd)
            }
            Kind::Qball(_) => (o[4], o[5], cmd),
            // What the vehicle applies: the plant enforces the bounds.
            Kind::Unicycle(u) => (o[4], o[5], u.clamp(cmd)),
        };
        Measured {
            x: o[0],
            y: o[1],
            vx: o[2],
            vy: o[3],
            theta,
            speed,
            applied,
        }
    }

    fn position(&self, i: usize) -> [f64; 2] {
        [self.out[i][0], self.out[i][1]]
    }

    fn takes_acceleration(&self) -> bool {
        self.binding.takes_acceleration()
    }
}

impl Drop for FmuVehicles {
    /// Says, after the run, which vehicles' FMU calls failed (the loop does not log).
    fn drop(&mut self) {
        for (i, f) in self.failed.iter().enumerate() {
            if let Some(f) = f {
                tracing::error!(
                    fmu = %self.fmu.path().display(),
                    uav = i,
                    "the FMU's {} returned {} at t = {} s: the vehicle was held at its last \
                     outputs from then on",
                    f.call,
                    f.status,
                    f.t
                );
            }
        }
    }
}
