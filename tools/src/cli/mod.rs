//! The `encircle` subcommands' command lines, one file each: the clap arguments and a `main`
//! that turns them into a call of the code that does the work (the launcher in
//! [`crate::launch`], the report in [`crate::report`], the plant, agent and monitor loops in
//! their crates).

pub mod agent;
pub mod campaign;
pub mod certs;
pub mod clean;
pub mod conform;
pub mod contract;
pub mod fmu;
pub mod inject;
pub mod monitor;
pub mod plant;
pub mod replay;
pub mod report;
pub mod run;
pub mod scenarios;
pub mod tactic;
