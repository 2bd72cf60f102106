//! The batch in coupled-gimbal mode: the same per-axis arrays (the rate is then the
//! line-of-sight rate each gyro measures, the relative rate the bearing rate θ̇ or ψ̇),
//! plus the [`GimbalStore`] of angles and carrier motion.

use super::{Batch, ChunkView, AXES};
use crate::error::{GimbalError, Result};
use crate::parallel::DisjointMut;
use crate::physics::coupled::store::{CoupledChunk, CoupledInputs, GimbalStore, BODY_AXES};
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
            .map(|i| GimbalStore::new(self.num_envs, i))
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

    /// The coupled counterpart of the decoupled kernel in `step_then`: the same chunks,
    /// the same clocks and the same `after` pass per chunk.
    pub(super) fn step_coupled(
        &mut self,
        voltage: &[f64],
        active: Option<&[bool]>,
        after: impl Fn(ChunkView<'_>) + Sync,
    ) {
        let friction = self.friction();
        let Some(g) = self.gimbal.as_mut() else {
            return;
        };
        // The angles are stepped in place; everything else the store holds is read-only.
        let mut angle = std::mem::take(g.angle_mut());
        let g: &GimbalStore = g;
        let inputs = CoupledInputs {
            dt: self.dt,
            limit: self.voltage_limit.unwrap_or(f64::INFINITY),
            coefficients: &self.coefficients,
            inertia_scale: &self.scales[ParamScale::InvInertia as usize],
            friction,
            voltage,
            active,
        };
        let dt = self.dt;
        let chunk_envs = self.parallelism.chunk_len(self.num_envs);
        let chunk = AXES * chunk_envs;
        let run = |c: usize,
                   rate: &mut [f64],
                   torque: &mut [f64],
                   relative_rate: &mut [f64],
                   mode: &mut [i8],
                   angle: &mut [f64],
                   steps: &mut [u64],
                   time: &mut [f64]| {
            let env0 = c * chunk_envs;
            g.step_chunk(
                env0,
                CoupledChunk {
                    rate,
                    torque,
                    relative_rate,
                    mode,
                    angle,
                    steps,
                },
                &inputs,
            );
            for (e, (k, t)) in steps.iter_mut().zip(time.iter_mut()).enumerate() {
                if active.is_none_or(|m| m[env0 + e]) {
                    *k += 1;
                    *t = *k as f64 * dt;
                }
            }
            after(ChunkView {
                env0,
                rate,
                torque,
                relative_rate,
                angle,
                time,
                steps,
            });
        };
        if self.parallelism.threads() == 1 || chunk >= self.rate.len() {
            run(
                0,
                &mut self.rate,
                &mut self.torque,
                &mut self.relative_rate,
                &mut self.mode,
                &mut angle,
                &mut self.steps,
                &mut self.time,
            );
        } else {
            let rate = DisjointMut::new(&mut self.rate);
            let torque = DisjointMut::new(&mut self.torque);
            let relative_rate = DisjointMut::new(&mut self.relative_rate);
            let mode = DisjointMut::new(&mut self.mode);
            let angle = DisjointMut::new(&mut angle);
            let steps = DisjointMut::new(&mut self.steps);
            let time = DisjointMut::new(&mut self.time);
            let chunks = self.num_envs.div_ceil(chunk_envs);
            self.parallelism.for_each_chunk(chunks, |c| {
                let envs = c * chunk_envs..((c + 1) * chunk_envs).min(time.len());
                let axes = AXES * envs.start..AXES * envs.end;
                // SAFETY: every chunk index is handed out once, so the ranges are disjoint.
                unsafe {
                    run(
                        c,
                        rate.range(axes.clone()),
                        torque.range(axes.clone()),
                        relative_rate.range(axes.clone()),
                        mode.range(axes.clone()),
                        angle.range(axes),
                        steps.range(envs.clone()),
                        time.range(envs),
                    )
                }
            });
        }
        if let Some(g) = self.gimbal.as_mut() {
            *g.angle_mut() = angle;
        }
    }
}
