pub mod agent;
pub mod geometry;
pub mod lmpc;
pub mod nmpc;
