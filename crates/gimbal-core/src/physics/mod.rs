//! The plant: parameters, friction, the equations of motion, the carrier disturbance, the
//! integrator of one control period, the struct-of-arrays batch that steps many gimbals and
//! the choice of SIMD path its kernel runs on.
//! Nothing here knows about tasks or controllers.

mod allocation;
pub mod batch;
pub mod coupled;
pub mod disturbance;
pub mod exp;
pub mod faults;
pub mod friction;
pub mod integrator;
pub mod ln;
pub mod params;
pub mod perturbation;
pub mod plant;
pub mod simd;
