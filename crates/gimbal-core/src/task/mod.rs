//! The tracking task on top of the physics: scenarios, rate references, the prescribed
//! performance envelope, rewards and cost, the observation layout, the gyro and amplifier
//! models and the batched environment. Nothing here knows about controllers.

pub(crate) mod action;
pub mod env;
pub mod envelope;
mod episode;
mod finish;
pub mod gains;
pub mod observation;
mod outputs;
mod overrides;
pub mod reference;
pub mod reward;
pub mod scenario;
pub mod sensor;
pub mod step_copy;
mod streams;
