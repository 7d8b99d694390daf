//! # encircle-plant
//!
//! The simulated vehicles of an Encircle run: pure models in [`dynamics`], and the plant loop in
//! [`plant`] (newest setpoints → failsafe → RK4 step → publish).

pub mod dynamics;
pub mod plant;

pub use plant::{run, PlantError, PlantOptions, PlantReport};
