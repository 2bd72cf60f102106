//! The stream tags of the task's counter-based draws: every draw of an episode is keyed by
//! (seed, stream, episode, ...), so the streams never overlap and one seed reproduces a
//! run whatever the thread count (see [`crate::physics::perturbation::uniform`]).

pub(crate) const STREAM_SCALES: u64 = 0;
pub(crate) const STREAM_DISTURBANCE: u64 = 1;
pub(crate) const STREAM_NOISE: u64 = 2;
pub(crate) const STREAM_CARRIER: u64 = 3;
pub(crate) const STREAM_POSE: u64 = 4;
pub(crate) const STREAM_GYRO_BIAS: u64 = 5;
pub(crate) const STREAM_REFERENCE: u64 = 6;
pub(crate) const STREAM_RELATIVE_NOISE: u64 = 7;
