//! # encircle-plant
//!
//! The simulated vehicles of an Encircle run: pure models in [`dynamics`], and the plant loop in
//! [`plant`] (newest setpoints → failsafe → RK4 step → publish). [`grid`] finds the pairs of
//! vehicles within a distance in O(N), which [`separation`] uses for the near-miss check and the
//! rotor wash (and the monitor and the record for their separation figures).

pub mod dynamics;
pub mod model;
pub mod plant;
pub mod separation;

pub use model::{Builtin, Measured, VehicleModel};
pub use plant::{run, run_with, PlantError, PlantOptions, PlantReport};
