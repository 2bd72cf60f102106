//! The batched reference policies, which act on the task's observations: the paper's
//! prescribed performance controller, a PID, and two classical controllers that
//! compensate friction, linear ADRC and PID with Stribeck feed-forward, the three
//! stateful ones on one batched policy ([`stateful`]).

pub mod adrc;
pub mod mlp;
pub mod pid;
pub mod pid_ff;
pub mod policy;
pub mod ppc;
pub mod stateful;
