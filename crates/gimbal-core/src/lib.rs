//! gimbal-core: a batched simulator of the two-axis optronic stabilized platform of
//! Wang et al., "Prescribed Performance Control for Two-axis Optronic Stabilized
//! Platform": DC-motor-driven gimbal axes with Stribeck friction, shaken by the angular
//! rate of their carrier.
//!
//! The modules are layered; each layer uses only the ones above it in this list:
//! - [`physics`]: the plant, its parameters and disturbance, the integrator and the batch;
//! - [`law`]: discrete control laws on plain numbers (the PID), which the task's residual
//!   mode and the reference policies share;
//! - [`task`]: what the gimbals must do (scenarios, references, envelope, reward,
//!   observation) and the batched environment built on the physics;
//! - [`control`]: the reference policies that act on the task's observations;
//! - [`eval`]: closed-loop rollouts, their metrics and the integrator's validation.
//!
//! [`error`] and [`parallel`] serve every layer. The crate has no Python dependency;
//! `gimbal-py` wraps it.
#![warn(missing_docs)]

pub mod control;
pub mod error;
pub mod eval;
pub mod law;
mod named_params;
pub mod parallel;
pub mod physics;
pub mod task;

pub use error::{GimbalError, Result};
pub use parallel::Parallelism;
pub use physics::batch::{Batch, AXES};
pub use physics::params::{ParamScale, PlantParams};
