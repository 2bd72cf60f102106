//! The plant: parameters, friction, the equations of motion, the carrier disturbance, the
//! integrator of one control period and the struct-of-arrays batch that steps many gimbals.
//! Nothing here knows about tasks or controllers.

pub mod batch;
pub mod coupled;
pub mod disturbance;
pub mod exp;
pub mod friction;
pub mod integrator;
pub mod params;
pub mod perturbation;
pub mod plant;
