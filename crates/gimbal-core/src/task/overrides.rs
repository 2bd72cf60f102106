//! Per-instance values that replace what an episode draws (set through
//! `EnvBatch::set_disturbance` and its siblings, applied by the episode draws): the disturbance's amplitude,
//! frequency and phase per axis, the reference's frequency and phase, and the plant
//! multipliers s_J, s_E, s_R per axis (docs/design.md section 3, "Fixed draws").
//!
//! A frequency-response sweep puts one cell (frequency, amplitude, plant) on each
//! instance, and a worst-case search one candidate plant; both need the values set, not
//! drawn. Every value must lie in the scenario's own range for that key (a fixed key
//! admits only its value, the multipliers U[1 - p, 1 + p]), so a fixed draw is always a
//! draw the scenario could have made. The draws are still made, so every other stream is
//! unchanged. Values take effect at each instance's next episode start (`reset` or
//! autoreset) and hold for all its following episodes until cleared.

use crate::physics::batch::AXES;
use crate::physics::disturbance::Sinusoid;

/// The fixed draws of a batch (`None`: drawn as the scenario says).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `[amplitude (rad/s), omega (rad/s), phase (rad)]` per `(env, axis)`.
    pub(crate) disturbance: Option<Vec<[f64; 3]>>,
    /// `[frequency (Hz), phase (rad)]` per instance.
    pub(crate) reference: Option<Vec<[f64; 2]>>,
    /// `[s_J, s_E, s_R]` per `(env, axis)`.
    pub(crate) scales: Option<Vec<[f64; 3]>>,
}

impl Overrides {
    /// The disturbance of `(env, axis)` if it is fixed.
    pub(crate) fn disturbance(&self, env: usize, axis: usize) -> Option<Sinusoid> {
        self.disturbance.as_ref().map(|d| {
            let [amplitude, omega, phase] = d[env * AXES + axis];
            Sinusoid {
                amplitude,
                omega,
                phase,
            }
        })
    }

    /// The reference `[frequency, phase]` of `env` if it is fixed.
    pub(crate) fn reference(&self, env: usize) -> Option<[f64; 2]> {
        self.reference.as_ref().map(|r| r[env])
    }

    /// The multipliers `[axis][s_J, s_E, s_R]` of `env` if they are fixed.
    pub(crate) fn scales(&self, env: usize) -> Option<[[f64; 3]; AXES]> {
        self.scales
            .as_ref()
            .map(|s| std::array::from_fn(|axis| s[env * AXES + axis]))
    }
}
