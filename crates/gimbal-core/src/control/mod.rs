//! The batched reference policies, which act on the task's observations: the paper's
//! prescribed performance controller and a PID.

pub mod pid;
pub mod policy;
pub mod ppc;
