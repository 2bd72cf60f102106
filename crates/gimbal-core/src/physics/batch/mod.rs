//! The struct-of-arrays batch of two-axis gimbals, stepped in parallel.
//!
//! Every per-axis array has `2 * num_envs` entries in row-major `(env, axis)` order, so it
//! is exactly the memory of a C-contiguous `(num_envs, 2)` numpy array. All storage is
//! allocated at construction (disturbance storage when its component count changes); a
//! step allocates nothing.
//!
//! [`Batch`] and its public interface are here; `storage` keeps the arrays consistent
//! and splits them into the chunks the worker pool steps; `kernel` steps one chunk, in
//! blocks whose passes run as SIMD.

mod coupled;
mod kernel;
mod storage;

pub(crate) use crate::physics::allocation::filled;
use crate::physics::allocation::too_many;
pub(crate) use storage::ChunkView;

use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::parallel::Parallelism;
use crate::physics::friction::FrictionMode;
use crate::physics::params::{ParamScale, PlantParams};
use crate::physics::perturbation;
use crate::physics::plant::AxisCoefficients;

/// Number of axes per instance: pitch (0) and yaw (1).
pub const AXES: usize = 2;

/// Thousands of independent two-axis gimbals advanced together.
#[derive(Debug)]
pub struct Batch {
    num_envs: usize,
    dt: f64,
    parallelism: Parallelism,
    params: [PlantParams; AXES],
    voltage_limit: Option<f64>,
    // Per axis (len 2N).
    rate: Vec<f64>,
    torque: Vec<f64>,
    relative_rate: Vec<f64>,
    mode: Vec<i8>,
    scales: [Vec<f64>; 3],
    coefficients: Vec<AxisCoefficients>,
    /// Stability substeps of each axis at `dt` ([`AxisModel::substeps`]).
    substeps: Vec<u32>,
    // Per axis and component (len 2N·K).
    components: usize,
    /// Stored components per axis: `components`, or 1 (of zero amplitude) when that is 0,
    /// so every axis owns a slot.
    stride: usize,
    amplitude: Vec<f64>,
    omega: Vec<f64>,
    phase: Vec<f64>,
    /// (sin, cos) of ω t + φ at each instance's current time, advanced by rotations.
    rotor: Vec<[f64; 2]>,
    /// (cos, sin) of ω dt / 2: the half-period rotation.
    half_turn: Vec<[f64; 2]>,
    // Per instance (len N).
    steps: Vec<u64>,
    time: Vec<f64>,
    /// The coupled gimbals' extra state, in coupled mode ([`Batch::set_coupling`]).
    gimbal: Option<crate::physics::coupled::store::GimbalStore>,
}

impl Batch {
    /// `num_envs` gimbals with the nominal plant on both axes, zero state, no disturbance
    /// and no voltage limit. `dt` is the control period in seconds (the paper's 1e-3).
    /// Fails if [`simd::ENV_VAR`](crate::physics::simd::ENV_VAR) asks for a SIMD path
    /// that is unknown or that this CPU lacks.
    pub fn new(num_envs: usize, dt: f64, parallelism: Parallelism) -> Result<Self> {
        crate::physics::simd::check_request()?;
        if num_envs == 0 {
            return Err(GimbalError::OutOfRange {
                name: "num_envs".into(),
                message: "must be >= 1, got 0".into(),
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(GimbalError::OutOfRange {
                name: "dt".into(),
                message: format!("must be a finite number of seconds > 0, got {dt}"),
            });
        }
        let n = num_envs
            .checked_mul(AXES)
            .ok_or_else(|| too_many(num_envs))?;
        let params = [PlantParams::default(); AXES];
        let nominal = AxisCoefficients::new(&params[0], 1.0, 1.0, 1.0);
        let mut batch = Self {
            num_envs,
            dt,
            parallelism,
            params,
            voltage_limit: None,
            rate: filled(n, 0.0)?,
            torque: filled(n, 0.0)?,
            relative_rate: filled(n, 0.0)?,
            mode: filled(n, FrictionMode::Stick as i8)?,
            scales: [filled(n, 1.0)?, filled(n, 1.0)?, filled(n, 1.0)?],
            coefficients: filled(n, nominal)?,
            substeps: filled(n, 1)?,
            components: 0,
            stride: 1,
            amplitude: filled(n, 0.0)?,
            omega: filled(n, 0.0)?,
            phase: filled(n, 0.0)?,
            rotor: filled(n, [0.0, 1.0])?,
            half_turn: filled(n, [1.0, 0.0])?,
            steps: filled(num_envs, 0)?,
            time: filled(num_envs, 0.0)?,
            gimbal: None,
        };
        for i in 0..n {
            batch.update_coefficients(i);
        }
        Ok(batch)
    }

    /// Number of instances.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Control period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Worker threads used by [`Batch::step`].
    pub fn num_threads(&self) -> usize {
        self.parallelism.threads()
    }

    /// Inertial rate x1 per `(env, axis)`, rad/s.
    pub fn rate(&self) -> &[f64] {
        &self.rate
    }

    /// Motor torque x2 per `(env, axis)`, N·m.
    pub fn torque(&self) -> &[f64] {
        &self.torque
    }

    /// Relative rate v = x1 + w per `(env, axis)`, rad/s.
    pub fn relative_rate(&self) -> &[f64] {
        &self.relative_rate
    }

    /// Friction mode per `(env, axis)`: -1 or +1 slipping, 0 stuck.
    pub fn friction_mode(&self) -> &[i8] {
        &self.mode
    }

    /// Seconds since each instance's last reset (its episode clock).
    pub fn time(&self) -> &[f64] {
        &self.time
    }

    /// Control periods since each instance's last reset.
    pub fn steps(&self) -> &[u64] {
        &self.steps
    }

    /// Current multipliers of one coefficient per `(env, axis)`.
    pub fn param_scale(&self, which: ParamScale) -> &[f64] {
        &self.scales[which as usize]
    }

    /// Nominal plant parameters of `axis` (0 pitch, 1 yaw).
    pub fn plant_params(&self, axis: usize) -> Result<PlantParams> {
        Self::check_axis(axis)?;
        Ok(self.params[axis])
    }

    /// The voltage limit, if any, V.
    pub fn voltage_limit(&self) -> Option<f64> {
        self.voltage_limit
    }

    /// Number of sinusoidal components per axis of the disturbance.
    pub fn disturbance_components(&self) -> usize {
        self.components
    }

    /// Limits |u| to `limit` volts in every step; `None` runs unlimited (the default).
    pub fn set_voltage_limit(&mut self, limit: Option<f64>) -> Result<()> {
        if let Some(l) = limit {
            if !(l.is_finite() && l > 0.0) {
                return Err(GimbalError::OutOfRange {
                    name: "u_max".into(),
                    message: format!("must be a finite voltage > 0, got {l}"),
                });
            }
        }
        self.voltage_limit = limit;
        Ok(())
    }

    /// Replaces the nominal parameters of `axis` (0 pitch, 1 yaw) for every instance.
    pub fn set_plant_params(&mut self, axis: usize, params: PlantParams) -> Result<()> {
        Self::check_axis(axis)?;
        params.validate()?;
        self.params[axis] = params;
        for i in (axis..self.coefficients.len()).step_by(AXES) {
            self.update_coefficients(i);
        }
        Ok(())
    }

    /// Sets one multiplier for every `(env, axis)`; `values` has `2 * num_envs` entries,
    /// each finite and > 0.
    pub fn set_param_scale(&mut self, which: ParamScale, values: &[f64]) -> Result<()> {
        let name = which.name();
        ensure_len(name, values, &[self.num_envs, AXES])?;
        ensure_finite(name, values)?;
        if let Some(i) = values.iter().position(|&v| v <= 0.0) {
            return Err(GimbalError::OutOfRange {
                name: name.into(),
                message: format!(
                    "multipliers must be > 0, got {} at flat index {i}",
                    values[i]
                ),
            });
        }
        self.scales[which as usize].copy_from_slice(values);
        for i in 0..self.coefficients.len() {
            self.update_coefficients(i);
        }
        Ok(())
    }

    /// Draws all three multipliers from U[1 - p, 1 + p] for the instances where `mask` is
    /// true (all if `None`), keyed by `seed`, the instance index and `episodes[env]`
    /// (see [`perturbation::scales`]).
    pub fn perturb(
        &mut self,
        perturbation: f64,
        seed: u64,
        episodes: &[u64],
        mask: Option<&[bool]>,
    ) -> Result<()> {
        perturbation::validate(perturbation)?;
        if episodes.len() != self.num_envs {
            return Err(self.env_shape_error("episodes", episodes.len()));
        }
        self.check_mask(mask)?;
        for env in 0..self.num_envs {
            if mask.is_some_and(|m| !m[env]) {
                continue;
            }
            let draw = perturbation::scales(seed, perturbation, env as u64, episodes[env]);
            for (axis, coefs) in draw.iter().enumerate() {
                let i = env * AXES + axis;
                for (which, &s) in coefs.iter().enumerate() {
                    self.scales[which][i] = s;
                }
                self.update_coefficients(i);
            }
        }
        Ok(())
    }

    /// Sets the carrier-rate disturbance w = Σ_k A sin(ω t + φ) with `components` terms per
    /// axis; each slice has `2 * num_envs * components` entries in `(env, axis, k)` order.
    /// The inertial rate is continuous across the change, so the relative rate follows.
    pub fn set_disturbance(
        &mut self,
        amplitude: &[f64],
        omega: &[f64],
        phase: &[f64],
        components: usize,
    ) -> Result<()> {
        self.refuse_in_coupled_mode()?;
        for (name, v) in [("amplitude", amplitude), ("omega", omega), ("phase", phase)] {
            ensure_len(name, v, &[self.num_envs, AXES, components])?;
            ensure_finite(name, v)?;
        }
        self.components = components;
        self.stride = components.max(1);
        let stored = self.rate.len() * self.stride;
        for (dst, src) in [
            (&mut self.amplitude, amplitude),
            (&mut self.omega, omega),
            (&mut self.phase, phase),
        ] {
            dst.clear();
            dst.extend_from_slice(src);
            dst.resize(stored, 0.0);
        }
        self.rotor.resize(stored, [0.0, 1.0]);
        self.half_turn.resize(stored, [1.0, 0.0]);
        for i in 0..self.rate.len() {
            self.sync_rotor(i);
            self.update_substeps(i);
            let t = self.time[i / AXES];
            let s = self.model(i).state_at(self.rate[i], self.torque[i], t);
            self.store(i, s);
        }
        Ok(())
    }

    /// Zeroes state and clock of every instance, or of those where `mask` is true.
    pub fn reset(&mut self, mask: Option<&[bool]>) -> Result<()> {
        self.check_mask(mask)?;
        for env in 0..self.num_envs {
            if mask.is_none_or(|m| m[env]) {
                self.reset_env(env);
            }
        }
        Ok(())
    }

    /// Zeroes state and clock of instance `env` (which must be < `num_envs`).
    pub fn reset_env(&mut self, env: usize) {
        self.steps[env] = 0;
        self.time[env] = 0.0;
        if self.gimbal.is_some() {
            return self.reset_coupled(env);
        }
        for i in env * AXES..(env + 1) * AXES {
            self.rate[i] = 0.0;
            self.sync_rotor(i);
            let s = self.model(i).state_at(0.0, 0.0, 0.0);
            self.store(i, s);
        }
    }

    /// Sets the multipliers `[axis][s_J, s_E, s_R]` of instance `env`; each finite and > 0.
    pub fn set_env_scales(&mut self, env: usize, scales: [[f64; 3]; AXES]) -> Result<()> {
        self.check_env(env)?;
        for (which, s) in scales.iter().flatten().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(GimbalError::OutOfRange {
                    name: ParamScale::ALL[which % 3].name().into(),
                    message: format!("multipliers must be finite and > 0, got {s}"),
                });
            }
        }
        for (axis, coefs) in scales.iter().enumerate() {
            let i = env * AXES + axis;
            for (which, &s) in coefs.iter().enumerate() {
                self.scales[which][i] = s;
            }
            self.update_coefficients(i);
        }
        Ok(())
    }

    /// Sets the disturbance components of one axis of instance `env`; `components` must
    /// have [`Batch::disturbance_components`] entries with finite values.
    pub fn set_axis_disturbance(
        &mut self,
        env: usize,
        axis: usize,
        components: &[crate::physics::disturbance::Sinusoid],
    ) -> Result<()> {
        self.check_env(env)?;
        self.refuse_in_coupled_mode()?;
        let k = self.components;
        if axis >= AXES || components.len() != k {
            return Err(GimbalError::Shape {
                name: "disturbance".into(),
                expected: format!("axis < {AXES} and {k} components"),
                got: format!("axis {axis}, {} components", components.len()),
            });
        }
        for c in components {
            ensure_finite("disturbance", &[c.amplitude, c.omega, c.phase])?;
        }
        let i = env * AXES + axis;
        for (j, c) in components.iter().enumerate() {
            self.amplitude[i * k + j] = c.amplitude;
            self.omega[i * k + j] = c.omega;
            self.phase[i * k + j] = c.phase;
        }
        self.sync_rotor(i);
        self.update_substeps(i);
        let s = self
            .model(i)
            .state_at(self.rate[i], self.torque[i], self.time[env]);
        self.store(i, s);
        Ok(())
    }

    /// Carrier rate w = v - x1 of flat axis index `i` at its instance's current time, rad/s.
    pub fn carrier_rate(&self, i: usize) -> f64 {
        self.relative_rate[i] - self.rate[i]
    }

    /// Advances every instance by one control period with `voltage` (V, `2 * num_envs`
    /// entries, held constant over the period). Non-finite voltages are rejected before
    /// anything moves.
    pub fn step(&mut self, voltage: &[f64]) -> Result<()> {
        self.step_active(voltage, None)
    }

    /// [`Batch::step`] for the instances where `active` is true (all if `None`); the others
    /// keep their state and clock, and their voltages are ignored (not even checked).
    pub fn step_active(&mut self, voltage: &[f64], active: Option<&[bool]>) -> Result<()> {
        ensure_len("voltage", voltage, &[self.num_envs, AXES])?;
        self.check_mask(active)?;
        match active {
            None => ensure_finite("voltage", voltage)?,
            Some(m) => {
                for (env, u) in voltage.chunks_exact(AXES).enumerate() {
                    if m[env] {
                        ensure_finite("voltage", u).map_err(|e| match e {
                            GimbalError::NonFinite { name, index, value } => {
                                GimbalError::NonFinite {
                                    name,
                                    index: index + env * AXES,
                                    value,
                                }
                            }
                            other => other,
                        })?;
                    }
                }
            }
        }
        self.step_chunks(|chunk| {
            let envs = chunk.envs();
            let u = &voltage[AXES * envs.start..AXES * envs.end];
            chunk.step(u, active.map(|m| &m[envs]));
        });
        Ok(())
    }

    fn env_shape_error(&self, name: &str, got: usize) -> GimbalError {
        GimbalError::Shape {
            name: name.into(),
            expected: format!("({},) = {} values", self.num_envs, self.num_envs),
            got: format!("{got} values"),
        }
    }

    fn check_axis(axis: usize) -> Result<()> {
        if axis < AXES {
            Ok(())
        } else {
            Err(GimbalError::OutOfRange {
                name: "axis".into(),
                message: format!("must be 0 (pitch) or 1 (yaw), got {axis}"),
            })
        }
    }

    fn check_env(&self, env: usize) -> Result<()> {
        if env < self.num_envs {
            Ok(())
        } else {
            Err(GimbalError::OutOfRange {
                name: "env".into(),
                message: format!("must be < num_envs = {}, got {env}", self.num_envs),
            })
        }
    }

    fn check_mask(&self, mask: Option<&[bool]>) -> Result<()> {
        match mask {
            Some(m) if m.len() != self.num_envs => Err(self.env_shape_error("mask", m.len())),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(n: usize, threads: usize) -> Batch {
        Batch::new(n, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap()
    }

    #[test]
    fn rejects_bad_construction() {
        assert!(Batch::new(0, 1e-3, Parallelism::sequential()).is_err());
        assert!(Batch::new(usize::MAX / 4, 1e-3, Parallelism::sequential()).is_err());
        assert!(batch(1, 1).plant_params(2).is_err());
        for dt in [0.0, -1e-3, f64::NAN] {
            assert!(Batch::new(4, dt, Parallelism::sequential()).is_err());
        }
    }

    #[test]
    fn bad_step_leaves_state_unchanged() {
        let mut b = batch(3, 1);
        b.step(&[1.0; 6]).unwrap();
        let before = (b.rate().to_vec(), b.torque().to_vec(), b.time().to_vec());
        assert!(b.step(&[1.0; 5]).is_err());
        let mut v = [1.0; 6];
        v[4] = f64::NAN;
        let err = b.step(&v).unwrap_err().to_string();
        assert!(err.contains("index 4"), "{err}");
        assert_eq!(
            before,
            (b.rate().to_vec(), b.torque().to_vec(), b.time().to_vec())
        );
    }

    #[test]
    fn clock_and_masked_reset() {
        let mut b = batch(2, 1);
        for _ in 0..3 {
            b.step(&[2.0; 4]).unwrap();
        }
        assert_eq!(b.time(), &[0.003, 0.003]);
        b.reset(Some(&[false, true])).unwrap();
        assert_eq!(b.time(), &[0.003, 0.0]);
        assert_eq!(&b.torque()[2..], &[0.0, 0.0]);
        assert!(b.torque()[0] > 0.0);
        assert!(b.reset(Some(&[true])).is_err());
    }

    #[test]
    fn voltage_limit_clamps() {
        let mut a = batch(1, 1);
        let mut b = batch(1, 1);
        b.set_voltage_limit(Some(1.0)).unwrap();
        a.step(&[1.0, -1.0]).unwrap();
        b.step(&[50.0, -50.0]).unwrap();
        assert_eq!(a.torque(), b.torque());
        assert!(b.set_voltage_limit(Some(0.0)).is_err());
    }

    #[test]
    fn scales_are_validated_and_change_only_their_instance() {
        let mut b = batch(2, 1);
        assert!(b
            .set_param_scale(ParamScale::InvInertia, &[1.0, 1.0, 0.0, 1.0])
            .is_err());
        assert!(b.set_param_scale(ParamScale::BackEmf, &[1.0; 3]).is_err());
        b.set_param_scale(ParamScale::InvInertia, &[1.0, 1.0, 1.5, 1.0])
            .unwrap();
        for _ in 0..50 {
            b.step(&[3.0; 4]).unwrap();
        }
        let r = b.rate();
        assert_eq!(r[0], r[1]);
        assert_eq!(r[0], r[3]);
        assert_ne!(r[0], r[2]);
    }

    #[test]
    fn disturbance_moves_stuck_axis_with_carrier() {
        // With no drive the axis sticks to the carrier: x1 = -w exactly.
        let mut b = batch(1, 1);
        let k = 1;
        b.set_disturbance(&[0.1, 0.0], &[3.0, 0.0], &[0.0, 0.0], k)
            .unwrap();
        for _ in 0..100 {
            b.step(&[0.0; 2]).unwrap();
        }
        let t = b.time()[0];
        assert!((b.rate()[0] + 0.1 * (3.0 * t).sin()).abs() < 1e-15);
        assert_eq!(b.rate()[1], 0.0);
    }

    #[test]
    fn rotated_disturbance_stays_on_the_exact_sinusoid() {
        let mut b = batch(1, 1);
        b.set_disturbance(
            &[0.7, 0.2, 0.1, 0.0],
            &[3.0, 30.0, 7.0, 0.0],
            &[-0.5, 1.0, 0.2, 0.0],
            2,
        )
        .unwrap();
        // 10 000 steps cross two rotor re-synchronizations.
        for _ in 0..10_000 {
            b.step(&[4.0, -4.0]).unwrap();
            let t = b.time()[0];
            let exact = 0.7 * (3.0 * t - 0.5).sin() + 0.2 * (30.0 * t + 1.0).sin();
            assert!((b.carrier_rate(0) - exact).abs() < 1e-11, "t = {t}");
        }
    }

    #[test]
    fn perturb_draws_per_episode_and_respects_mask() {
        let mut b = batch(3, 1);
        b.perturb(0.5, 9, &[0, 0, 0], Some(&[true, false, true]))
            .unwrap();
        let sj = b.param_scale(ParamScale::InvInertia).to_vec();
        assert_eq!(&sj[2..4], &[1.0, 1.0]);
        assert!(sj[0] != 1.0 && sj[4] != 1.0);
        assert!(b.perturb(1.0, 9, &[0; 3], None).is_err());
        assert!(b.perturb(0.5, 9, &[0; 2], None).is_err());
    }

    #[test]
    fn inactive_instances_keep_state_and_clock() {
        let mut b = batch(2, 2);
        b.step(&[2.0; 4]).unwrap();
        let r = b.rate().to_vec();
        b.step_active(&[2.0, 2.0, f64::NAN, 0.0], Some(&[true, false]))
            .unwrap();
        assert_eq!(b.time(), &[0.002, 0.001]);
        assert_eq!(&b.rate()[2..], &r[2..]);
        assert!(b
            .step_active(&[f64::NAN, 0.0, 0.0, 0.0], Some(&[true, false]))
            .is_err());
    }

    #[test]
    fn thread_count_does_not_change_results() {
        let n = 1500;
        let run = |threads| {
            let mut b = batch(n, threads);
            b.perturb(0.5, 3, &vec![0; n], None).unwrap();
            let amp: Vec<f64> = (0..2 * n).map(|i| 0.5 + (i % 7) as f64 * 0.1).collect();
            b.set_disturbance(&amp, &vec![3.0; 2 * n], &vec![-0.5; 2 * n], 1)
                .unwrap();
            let mut out = Vec::new();
            for k in 0..300 {
                let u: Vec<f64> = (0..2 * n).map(|i| ((i + k) % 5) as f64 - 2.0).collect();
                b.step(&u).unwrap();
                out.extend_from_slice(b.rate());
                out.extend_from_slice(b.torque());
            }
            out
        };
        let one = run(1);
        for threads in [2, 3] {
            let other = run(threads);
            assert!(one
                .iter()
                .zip(&other)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }
}
