//! The batch's storage for coupled gimbals: what the decoupled axes do not have (the two
//! gimbal angles and the carrier's three body rates), and the step of a chunk of them.

use crate::error::{ensure_finite, GimbalError, Result};
use crate::physics::allocation::filled;
use crate::physics::disturbance::{Disturbance, Sinusoid};
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::plant::AxisCoefficients;

use super::integrator::CoupledState;
use super::{
    line_of_sight_rates, Carrier, CarrierMotion, CoupledModel, GimbalInertia, StateVector,
};

/// Body axes of the carrier (p, q, r).
pub const BODY_AXES: usize = 3;

/// Per-instance coupled-gimbal storage of a batch of `N` instances, `K` carrier
/// components per body axis.
#[derive(Debug, Clone)]
pub struct GimbalStore {
    inertia: GimbalInertia,
    /// `[θ, ψ]` per instance (2N), rad.
    angle: Vec<f64>,
    /// The angles each instance resets to (2N), rad.
    initial_angle: Vec<f64>,
    components: usize,
    /// Carrier components, `(env, body axis, component)` order (3NK).
    amplitude: Vec<f64>,
    omega: Vec<f64>,
    phase: Vec<f64>,
    /// `[sin, cos]` of each component's turn in half a control period, ω dt / 2.
    half_turn: Vec<[f64; 2]>,
    /// Control period, s.
    dt: f64,
}

/// The batch's per-axis state of a contiguous range of instances, as the coupled step
/// reads and writes it.
pub(crate) struct CoupledChunk<'a> {
    /// Line-of-sight rates `[ω_Ey, ω_Ez]`, rad/s (written).
    pub rate: &'a mut [f64],
    /// Motor torques, N·m.
    pub torque: &'a mut [f64],
    /// Bearing rates `[θ̇, ψ̇]`, rad/s.
    pub relative_rate: &'a mut [f64],
    /// Friction modes.
    pub mode: &'a mut [i8],
    /// `[θ, ψ]`, rad.
    pub angle: &'a mut [f64],
    /// Control periods since reset, per instance (before this step).
    pub steps: &'a [u64],
    /// Voltages, V, two per instance.
    pub voltage: &'a [f64],
    /// The instances that step (all if `None`), one flag per instance.
    pub active: Option<&'a [bool]>,
}

/// Read-only inputs of one coupled step.
pub(crate) struct CoupledInputs<'a> {
    pub dt: f64,
    pub limit: f64,
    pub coefficients: &'a [AxisCoefficients],
    /// s_J of each axis (2N).
    pub inertia_scale: &'a [f64],
    pub friction: [Stribeck; 2],
}

impl GimbalStore {
    /// Storage for `num_envs` gimbals with `inertia` and control period `dt` (s), at
    /// θ = ψ = 0, with a still carrier.
    pub fn new(num_envs: usize, inertia: GimbalInertia, dt: f64) -> Result<Self> {
        inertia.validate()?;
        let zeros = |n| filled(n, 0.0);
        Ok(Self {
            inertia,
            angle: zeros(2 * num_envs)?,
            initial_angle: zeros(2 * num_envs)?,
            components: 1,
            amplitude: zeros(BODY_AXES * num_envs)?,
            omega: zeros(BODY_AXES * num_envs)?,
            phase: zeros(BODY_AXES * num_envs)?,
            half_turn: filled(BODY_AXES * num_envs, [0.0, 1.0])?,
            dt,
        })
    }

    /// The gimbal inertias.
    pub fn inertia(&self) -> GimbalInertia {
        self.inertia
    }

    /// `[θ, ψ]` of every instance, rad (2N).
    pub fn angle(&self) -> &[f64] {
        &self.angle
    }

    pub(crate) fn angle_mut(&mut self) -> &mut Vec<f64> {
        &mut self.angle
    }

    /// Sets the angles `[θ, ψ]` (rad) instance `env` resets to.
    pub fn set_initial_angle(&mut self, env: usize, angle: [f64; 2]) -> Result<()> {
        ensure_finite("initial angle", &angle)?;
        self.initial_angle[2 * env..2 * env + 2].copy_from_slice(&angle);
        Ok(())
    }

    /// Sets the carrier components of instance `env`, one slice per body axis (p, q, r),
    /// each of the same length; the first call fixes that length for the whole batch
    /// (the storage is reallocated when it changes, never during a step).
    pub fn set_carrier(&mut self, env: usize, body_rates: [&[Sinusoid]; BODY_AXES]) -> Result<()> {
        let k = body_rates[0].len();
        if body_rates.iter().any(|b| b.len() != k) {
            return Err(GimbalError::Shape {
                name: "carrier".into(),
                expected: format!("the same number of components on p, q and r ({k})"),
                got: format!("{:?}", body_rates.map(<[Sinusoid]>::len)),
            });
        }
        for c in body_rates.iter().flat_map(|b| b.iter()) {
            ensure_finite("carrier", &[c.amplitude, c.omega, c.phase])?;
        }
        let k = k.max(1);
        if k != self.components {
            let n = self.amplitude.len() / self.components * k;
            for v in [&mut self.amplitude, &mut self.omega, &mut self.phase] {
                *v = filled(n, 0.0)?;
            }
            self.half_turn = filled(n, [0.0, 1.0])?;
            self.components = k;
        }
        for (axis, comps) in body_rates.iter().enumerate() {
            let base = (env * BODY_AXES + axis) * k;
            for j in 0..k {
                let c = comps.get(j).copied().unwrap_or_default();
                self.amplitude[base + j] = c.amplitude;
                self.omega[base + j] = c.omega;
                self.phase[base + j] = c.phase;
                let (hs, hc) = (0.5 * c.omega * self.dt).sin_cos();
                self.half_turn[base + j] = [hs, hc];
            }
        }
        Ok(())
    }

    /// The carrier of instance `env`.
    pub fn carrier(&self, env: usize) -> Carrier<'_> {
        let k = self.components;
        Carrier {
            body_rates: std::array::from_fn(|axis| {
                let r = (env * BODY_AXES + axis) * k..(env * BODY_AXES + axis + 1) * k;
                Disturbance {
                    amplitude: &self.amplitude[r.clone()],
                    omega: &self.omega[r.clone()],
                    phase: &self.phase[r],
                }
            }),
        }
    }

    /// The carrier's motion of instance `env` at `t0`, `t0 + dt/2` and `t0 + dt`: one
    /// sin_cos per component, then two turns by the stored half-period rotation (the
    /// first sample has the bits of [`Carrier::motion`]).
    fn period_motion(&self, env: usize, t0: f64) -> [CarrierMotion; 3] {
        let k = self.components;
        let mut m = [CarrierMotion::default(); 3];
        for axis in 0..BODY_AXES {
            let base = (env * BODY_AXES + axis) * k;
            for j in base..base + k {
                let (a, w) = (self.amplitude[j], self.omega[j]);
                let [hs, hc] = self.half_turn[j];
                let (mut sn, mut cs) = (w * t0 + self.phase[j]).sin_cos();
                for (q, sample) in m.iter_mut().enumerate() {
                    if q > 0 {
                        (sn, cs) = (sn * hc + cs * hs, cs * hc - sn * hs);
                    }
                    sample.rate[axis] += a * sn;
                    sample.accel[axis] += a * w * cs;
                }
            }
        }
        m
    }

    fn model<'a>(
        &'a self,
        env: usize,
        coefficients: &[AxisCoefficients],
        inertia_scale: &[f64],
        friction: [Stribeck; 2],
    ) -> CoupledModel<'a> {
        let i = 2 * env;
        CoupledModel {
            inertia: self.inertia,
            inertia_scale: [inertia_scale[i], inertia_scale[i + 1]],
            coefficients: [coefficients[i], coefficients[i + 1]],
            friction,
            carrier: self.carrier(env),
            period: None,
        }
    }

    /// The reset state of instance `env` at t = 0: its initial angles, torques zero and
    /// the line of sight inertially still (ω_Ey = ω_Ez = 0, as the decoupled axes start
    /// at x1 = 0), so θ̇ = -ω_Ay and ψ̇ = -r - tan θ ω_Ax. Within 0.5° of θ = ±90°, where
    /// that ψ̇ grows without bound, the azimuth starts at rest relative to the carrier.
    /// Returns the line-of-sight rates, the bearing rates and the friction modes.
    pub(crate) fn reset_state(
        &mut self,
        env: usize,
        coefficients: &[AxisCoefficients],
        inertia_scale: &[f64],
        friction: [Stribeck; 2],
    ) -> ([f64; 2], [f64; 2], [FrictionMode; 2]) {
        let angle = [self.initial_angle[2 * env], self.initial_angle[2 * env + 1]];
        self.angle[2 * env..2 * env + 2].copy_from_slice(&angle);
        let m = self.model(env, coefficients, inertia_scale, friction);
        let carrier = m.carrier.motion(0.0).rate;
        let still = super::frame_rates(angle, [0.0; 2], carrier);
        let [w_ax, w_ay, _] = still.azimuth;
        let (s, c) = angle[0].sin_cos();
        let psi_dot = if c.abs() > 0.5f64.to_radians().sin() {
            -carrier[2] - s / c * w_ax
        } else {
            0.0
        };
        let rate = [-w_ay, psi_dot];
        let state = m.state_at(angle, rate, [0.0; 2], 0.0);
        let los = line_of_sight_rates(angle, rate, carrier);
        (los, rate, state.mode)
    }

    /// Advances the instances of `chunk` (instance `env0` first) by one control period.
    pub(crate) fn step_chunk(
        &self,
        env0: usize,
        chunk: CoupledChunk<'_>,
        inputs: &CoupledInputs<'_>,
    ) {
        let CoupledChunk {
            rate,
            torque,
            relative_rate,
            mode,
            angle,
            steps,
            voltage,
            active,
        } = chunk;
        for (e, &k) in steps.iter().enumerate() {
            let env = env0 + e;
            if active.is_some_and(|a| !a[e]) {
                continue;
            }
            let m = self.model(
                env,
                inputs.coefficients,
                inputs.inertia_scale,
                inputs.friction,
            );
            let (a, b) = (2 * e, 2 * e + 1);
            let mut s = CoupledState {
                y: StateVector::new(
                    angle[a],
                    angle[b],
                    relative_rate[a],
                    relative_rate[b],
                    torque[a],
                    torque[b],
                ),
                mode: [
                    FrictionMode::from_i8(mode[a]),
                    FrictionMode::from_i8(mode[b]),
                ],
            };
            let u = [a, b].map(|i| voltage[i].clamp(-inputs.limit, inputs.limit));
            let t0 = k as f64 * inputs.dt;
            let samples = self.period_motion(env, t0);
            let los = m.advance_period(
                &mut s,
                u,
                t0,
                inputs.dt,
                m.substeps(inputs.dt),
                Some(samples),
            );
            let y = &s.y;
            for (axis, i) in [a, b].into_iter().enumerate() {
                angle[i] = y[axis];
                relative_rate[i] = y[2 + axis];
                torque[i] = y[4 + axis];
                mode[i] = s.mode[axis] as i8;
                rate[i] = los[axis];
            }
        }
    }
}
