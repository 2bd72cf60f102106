//! Evaluation: closed-loop rollouts of the reference policies, the metrics of a run and
//! the checks of the integrator against a converged solution.

pub mod coupled_validation;
pub mod metrics;
pub mod rollout;
pub mod validation;
