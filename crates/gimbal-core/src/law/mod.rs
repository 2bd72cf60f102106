//! Discrete control laws on plain numbers (an error in, a voltage out, their own state),
//! below the task: the task's residual mode runs them under an agent, and the reference
//! policies of [`crate::control`] run them on observations. Nothing here knows about
//! observations or tasks.

pub mod adrc;
pub mod pid;
