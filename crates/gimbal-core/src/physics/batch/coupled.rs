//! The batch in coupled-gimbal mode: the same per-axis arrays (the rate is then the
//! line-of-sight rate each gyro measures, the relative rate the bearing rate θ̇ or ψ̇),
//! plus the [`GimbalStore`] of angles and carrier motion.

use super::{Batch, AXES};
use crate::error::{GimbalError, Result};
use crate::physics::coupled::store::{GimbalStore, BODY_AXES};
use crate::physics::coupled::GimbalInertia;
use crate::physics::disturbance::Sinusoid;
use crate::physics::friction::Stribeck;
use crate::physics::params::ParamScale;

impl Batch {
    /// Switches every instance to the coupled two-axis gimbal with `inertia`
    /// (`Some`), or back to two independent axes (`None`), and resets them all. In
    /// coupled mode [`Batch::rate`] holds the line-of-sight rates `[ω_Ey, ω_Ez]` that the
    /// gyros measure, [`Batch::relative_rate`] the bearing rates `[θ̇, ψ̇]`, and the carrier
    /// moves by [`Batch::set_carrier`] instead of the per-axis disturbance.
    pub fn set_coupling(&mut self, inertia: Option<GimbalInertia>) -> Result<()> {
        self.gimbal = inertia
            .map(|i| GimbalStore::new(self.num_envs, i, self.dt))
            .transpose()?;
        self.reset(None)
    }

    /// The coupled gimbals' storage (angles, carrier), if the batch is in coupled mode.
    pub fn gimbal(&self) -> Option<&GimbalStore> {
        self.gimbal.as_ref()
    }

    fn gimbal_mut(&mut self) -> Result<&mut GimbalStore> {
        self.gimbal.as_mut().ok_or_else(|| {
            GimbalError::Scenario(
                "the carrier's body rates and the gimbal angles exist in coupled mode only \
                 (coupling = \"gimbal\")"
                    .into(),
            )
        })
    }

    /// Sets the carrier's body-rate components (p, q, r) of instance `env` (coupled mode);
    /// takes effect at its next reset.
    pub fn set_carrier(&mut self, env: usize, body_rates: [&[Sinusoid]; BODY_AXES]) -> Result<()> {
        self.check_env(env)?;
        self.gimbal_mut()?.set_carrier(env, body_rates)
    }

    /// Sets the angles `[θ, ψ]` (rad) that instance `env` resets to (coupled mode).
    pub fn set_initial_angle(&mut self, env: usize, angle: [f64; 2]) -> Result<()> {
        self.check_env(env)?;
        self.gimbal_mut()?.set_initial_angle(env, angle)
    }

    /// An error for the per-axis disturbance setters in coupled mode, where they would
    /// silently do nothing.
    pub(super) fn refuse_in_coupled_mode(&self) -> Result<()> {
        if self.gimbal.is_some() {
            return Err(GimbalError::Scenario(
                "the per-axis disturbance drives the decoupled axes only; in coupled mode \
                 the carrier moves by set_carrier"
                    .into(),
            ));
        }
        Ok(())
    }

    fn friction(&self) -> [Stribeck; AXES] {
        self.params.each_ref().map(Stribeck::from)
    }

    /// Puts coupled instance `env` at its reset state (clock already zero).
    pub(super) fn reset_coupled(&mut self, env: usize) {
        let friction = self.friction();
        let Some(g) = self.gimbal.as_mut() else {
            return;
        };
        let s_j = &self.scales[ParamScale::InvInertia as usize];
        let (los, rate, mode) = g.reset_state(env, &self.coefficients, s_j, friction);
        for axis in 0..AXES {
            let i = env * AXES + axis;
            self.rate[i] = los[axis];
            self.torque[i] = 0.0;
            self.relative_rate[i] = rate[axis];
            self.mode[i] = mode[axis] as i8;
        }
    }
}
