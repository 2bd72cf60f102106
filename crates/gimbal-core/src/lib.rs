//! gimbal-core: a batched simulator of the two-axis optronic stabilized platform of
//! Wang et al., "Prescribed Performance Control for Two-axis Optronic Stabilized
//! Platform": DC-motor-driven gimbal axes with Stribeck friction, shaken by the angular
//! rate of their carrier.
//!
//! The crate has no Python dependency; `gimbal-py` wraps it.
#![warn(missing_docs)]

pub mod batch;
pub mod disturbance;
pub mod env;
pub mod envelope;
pub mod error;
pub mod exp;
pub mod friction;
pub mod integrator;
pub mod metrics;
pub mod observation;
pub mod parallel;
pub mod params;
pub mod perturbation;
pub mod pid;
pub mod plant;
pub mod policy;
pub mod ppc;
pub mod reference;
pub mod reward;
pub mod rollout;
pub mod scenario;
pub mod validation;

pub use batch::{Batch, AXES};
pub use error::{GimbalError, Result};
pub use parallel::Parallelism;
pub use params::{ParamScale, PlantParams};
