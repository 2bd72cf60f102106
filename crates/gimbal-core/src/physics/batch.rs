//! The struct-of-arrays batch of two-axis gimbals, stepped in parallel.
//!
//! Every per-axis array has `2 * num_envs` entries in row-major `(env, axis)` order, so it
//! is exactly the memory of a C-contiguous `(num_envs, 2)` numpy array. All storage is
//! allocated at construction (disturbance storage when its component count changes); a
//! step allocates nothing.

use rayon::prelude::*;

use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::parallel::Parallelism;
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::integrator::{quiet_period, AxisModel, AxisState, PeriodSamples};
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
}

impl Batch {
    /// `num_envs` gimbals with the nominal plant on both axes, zero state, no disturbance
    /// and no voltage limit. `dt` is the control period in seconds (the paper's 1e-3).
    pub fn new(num_envs: usize, dt: f64, parallelism: Parallelism) -> Result<Self> {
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
        self.step_then(voltage, active, |_| {})
    }

    /// [`Batch::step_active`], then `after` on each stepped chunk of instances, by the
    /// worker that stepped it (so the task's post-step pass needs no second dispatch).
    pub(crate) fn step_then(
        &mut self,
        voltage: &[f64],
        active: Option<&[bool]>,
        after: impl Fn(ChunkView<'_>) + Sync,
    ) -> Result<()> {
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
        let chunk_envs = self.parallelism.chunk_len(self.num_envs);
        let chunk = AXES * chunk_envs;
        let kernel = StepKernel {
            dt: self.dt,
            limit: self.voltage_limit.unwrap_or(f64::INFINITY),
            coefficients: &self.coefficients,
            friction: self.params.each_ref().map(Stribeck::from),
            substeps: &self.substeps,
            stride: self.stride,
            amplitude: &self.amplitude,
            omega: &self.omega,
            phase: &self.phase,
            half_turn: &self.half_turn,
            voltage,
            active,
        };
        let finish = |env0: usize, state: AxisSlices<'_>| {
            let AxisSlices {
                rate,
                torque,
                relative_rate,
                steps,
                time,
                ..
            } = state;
            for (e, (k, t)) in steps.iter_mut().zip(time.iter_mut()).enumerate() {
                if active.is_none_or(|m| m[env0 + e]) {
                    *k += 1;
                    *t = *k as f64 * kernel.dt;
                }
            }
            after(ChunkView {
                env0,
                rate,
                torque,
                relative_rate,
                time,
                steps,
            });
        };
        let stride = self.stride;
        let mut state = AxisSlices {
            rate: &mut self.rate,
            torque: &mut self.torque,
            relative_rate: &mut self.relative_rate,
            mode: &mut self.mode,
            rotor: &mut self.rotor,
            steps: &mut self.steps,
            time: &mut self.time,
        };
        // One chunk gains nothing from the pool and would pay its dispatch latency.
        if self.parallelism.threads() == 1 || chunk >= state.rate.len() {
            kernel.run(0, state.reborrow());
            finish(0, state);
        } else {
            self.parallelism.install(|| {
                state
                    .rate
                    .par_chunks_mut(chunk)
                    .zip(state.torque.par_chunks_mut(chunk))
                    .zip(state.relative_rate.par_chunks_mut(chunk))
                    .zip(state.mode.par_chunks_mut(chunk))
                    .zip(state.rotor.par_chunks_mut(chunk * stride))
                    .zip(state.steps.par_chunks_mut(chunk_envs))
                    .zip(state.time.par_chunks_mut(chunk_envs))
                    .enumerate()
                    .for_each(
                        |(c, ((((((rate, torque), relative_rate), mode), rotor), steps), time))| {
                            let mut chunk_state = AxisSlices {
                                rate,
                                torque,
                                relative_rate,
                                mode,
                                rotor,
                                steps,
                                time,
                            };
                            kernel.run(c * chunk, chunk_state.reborrow());
                            finish(c * chunk_envs, chunk_state);
                        },
                    );
            });
        }
        Ok(())
    }

    /// The whole batch as one chunk.
    pub(crate) fn view(&self) -> ChunkView<'_> {
        ChunkView {
            env0: 0,
            rate: &self.rate,
            torque: &self.torque,
            relative_rate: &self.relative_rate,
            time: &self.time,
            steps: &self.steps,
        }
    }

    /// Sets the rotors of axis `i` to the exact phase at its instance's clock.
    fn sync_rotor(&mut self, i: usize) {
        let t = self.time[i / AXES];
        for g in i * self.stride..(i + 1) * self.stride {
            let (s, c) = (self.omega[g] * t + self.phase[g]).sin_cos();
            self.rotor[g] = [s, c];
            let (hs, hc) = (0.5 * self.omega[g] * self.dt).sin_cos();
            self.half_turn[g] = [hc, hs];
        }
    }

    fn model(&self, i: usize) -> AxisModel<'_> {
        let k = self.stride;
        let r = i * k..(i + 1) * k;
        AxisModel {
            coefficients: self.coefficients[i],
            friction: Stribeck::from(&self.params[i % AXES]),
            disturbance: Disturbance {
                amplitude: &self.amplitude[r.clone()],
                omega: &self.omega[r.clone()],
                phase: &self.phase[r],
            },
            period: None,
        }
    }

    fn store(&mut self, i: usize, s: AxisState) {
        self.relative_rate[i] = s.relative_rate;
        self.torque[i] = s.torque;
        self.mode[i] = s.mode as i8;
    }

    fn update_coefficients(&mut self, i: usize) {
        let [sj, se, sr] = [0, 1, 2].map(|w| self.scales[w][i]);
        self.coefficients[i] = AxisCoefficients::new(&self.params[i % AXES], sj, se, sr);
        self.substeps[i] = self.model(i).substeps(self.dt) as u32;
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

/// A vector of `n` copies of `value`, or an error (not an abort) if memory runs out.
pub(crate) fn filled<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| too_many(n))?;
    v.resize(n, value);
    Ok(v)
}

fn too_many(n: usize) -> GimbalError {
    GimbalError::OutOfRange {
        name: "num_envs".into(),
        message: format!("cannot allocate storage for {n} instances"),
    }
}

/// Rotors are re-synchronized with sin_cos every this many steps, so rounding in the
/// rotations never accumulates over long runs.
const ROTOR_RESYNC_STEPS: u64 = 4096;

/// The mutable state of a contiguous range of instances: per axis, and (`steps`, `time`)
/// per instance.
struct AxisSlices<'a> {
    rate: &'a mut [f64],
    torque: &'a mut [f64],
    relative_rate: &'a mut [f64],
    mode: &'a mut [i8],
    rotor: &'a mut [[f64; 2]],
    steps: &'a mut [u64],
    time: &'a mut [f64],
}

impl AxisSlices<'_> {
    fn reborrow(&mut self) -> AxisSlices<'_> {
        AxisSlices {
            rate: self.rate,
            torque: self.torque,
            relative_rate: self.relative_rate,
            mode: self.mode,
            rotor: self.rotor,
            steps: self.steps,
            time: self.time,
        }
    }
}

/// The state of instances `env0..env0 + time.len()` after a step: per-axis slices
/// (`2 * len` entries, `(env, axis)` order) and per-instance clocks.
pub(crate) struct ChunkView<'a> {
    /// First instance of the chunk.
    pub env0: usize,
    /// Inertial rate x1, rad/s.
    pub rate: &'a [f64],
    /// Motor torque x2, N·m.
    pub torque: &'a [f64],
    /// Relative rate v = x1 + w, rad/s.
    pub relative_rate: &'a [f64],
    /// Episode clocks, s.
    pub time: &'a [f64],
    /// Control periods since reset.
    pub steps: &'a [u64],
}

/// Read-only inputs of one step, shared by all workers.
struct StepKernel<'a> {
    dt: f64,
    limit: f64,
    coefficients: &'a [AxisCoefficients],
    friction: [Stribeck; AXES],
    substeps: &'a [u32],
    stride: usize,
    amplitude: &'a [f64],
    omega: &'a [f64],
    phase: &'a [f64],
    half_turn: &'a [[f64; 2]],
    voltage: &'a [f64],
    active: Option<&'a [bool]>,
}

/// Axes per block of [`StepKernel::run`]: enough for full SIMD registers, small enough that
/// a block's scratch arrays stay in L1.
const BLOCK: usize = 64;

/// Per-axis inputs of one block as plain arrays, so that the quiet-period pass vectorizes.
struct BlockInputs {
    inv_inertia: [f64; BLOCK],
    inertia: [f64; BLOCK],
    back_emf: [f64; BLOCK],
    resistance: [f64; BLOCK],
    input_gain: [f64; BLOCK],
    coulomb: [f64; BLOCK],
    stiction: [f64; BLOCK],
    viscous: [f64; BLOCK],
    stribeck_velocity: [f64; BLOCK],
    inv_stribeck_velocity: [f64; BLOCK],
    t0: [f64; BLOCK],
    accel: [[f64; BLOCK]; 3],
    v: [f64; BLOCK],
    x2: [f64; BLOCK],
    sign: [f64; BLOCK],
    u: [f64; BLOCK],
}

impl BlockInputs {
    /// Lane `l` as the integrator's types.
    #[inline(always)]
    fn lane(&self, l: usize, h: f64) -> (AxisCoefficients, Stribeck, PeriodSamples) {
        (
            AxisCoefficients {
                inv_inertia: self.inv_inertia[l],
                inertia: self.inertia[l],
                back_emf: self.back_emf[l],
                resistance: self.resistance[l],
                input_gain: self.input_gain[l],
            },
            Stribeck {
                coulomb: self.coulomb[l],
                stiction: self.stiction[l],
                viscous: self.viscous[l],
                stribeck_velocity: self.stribeck_velocity[l],
                inv_stribeck_velocity: self.inv_stribeck_velocity[l],
            },
            PeriodSamples {
                t0: self.t0[l],
                h,
                accel: [self.accel[0][l], self.accel[1][l], self.accel[2][l]],
            },
        )
    }

    /// Stores the inputs of lane `l`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn set(
        &mut self,
        l: usize,
        c: &AxisCoefficients,
        f: &Stribeck,
        p: &PeriodSamples,
        v: f64,
        x2: f64,
        sign: f64,
        u: f64,
    ) {
        self.inv_inertia[l] = c.inv_inertia;
        self.inertia[l] = c.inertia;
        self.back_emf[l] = c.back_emf;
        self.resistance[l] = c.resistance;
        self.input_gain[l] = c.input_gain;
        self.coulomb[l] = f.coulomb;
        self.stiction[l] = f.stiction;
        self.viscous[l] = f.viscous;
        self.stribeck_velocity[l] = f.stribeck_velocity;
        self.inv_stribeck_velocity[l] = f.inv_stribeck_velocity;
        self.t0[l] = p.t0;
        for (q, a) in p.accel.iter().enumerate() {
            self.accel[q][l] = *a;
        }
        (self.v[l], self.x2[l], self.sign[l], self.u[l]) = (v, x2, sign, u);
    }
}

/// The quiet-period results of a block: new `(v, x2)`, whether the lane was quiet, and
/// the lane's whole-period RK4 step ([`quiet_period`]).
struct BlockOutputs {
    v: [f64; BLOCK],
    x2: [f64; BLOCK],
    quiet: [bool; BLOCK],
    step: [[f64; BLOCK]; 3],
}

impl StepKernel<'_> {
    /// Advances the axes `start..start + state.rate.len()`, in blocks of [`BLOCK`].
    fn run(&self, start: usize, mut state: AxisSlices<'_>) {
        // Lanes past a block's end and inactive lanes compute on whatever finite inputs they
        // last held (zeros at first); their results are never read.
        let mut inputs = BlockInputs {
            inv_inertia: [0.0; BLOCK],
            inertia: [0.0; BLOCK],
            back_emf: [0.0; BLOCK],
            resistance: [0.0; BLOCK],
            input_gain: [0.0; BLOCK],
            coulomb: [0.0; BLOCK],
            stiction: [0.0; BLOCK],
            viscous: [0.0; BLOCK],
            stribeck_velocity: [0.0; BLOCK],
            inv_stribeck_velocity: [0.0; BLOCK],
            t0: [0.0; BLOCK],
            accel: [[0.0; BLOCK]; 3],
            v: [0.0; BLOCK],
            x2: [0.0; BLOCK],
            sign: [0.0; BLOCK],
            u: [0.0; BLOCK],
        };
        let mut out = BlockOutputs {
            v: [0.0; BLOCK],
            x2: [0.0; BLOCK],
            quiet: [false; BLOCK],
            step: [[0.0; BLOCK]; 3],
        };
        let len = state.rate.len();
        let mut j = 0;
        while j < len {
            let n = BLOCK.min(len - j);
            self.run_block(start, j, n, &mut state, &mut inputs, &mut out);
            j += n;
        }
    }

    /// Axes `start + j0 ..` (`n` of them): rotors turned and inputs gathered per axis, then
    /// one branch-free pass computes every axis's quiet period, then the axes whose period
    /// holds a friction event (or needs stability substeps) take the exact path.
    fn run_block(
        &self,
        start: usize,
        j0: usize,
        n: usize,
        state: &mut AxisSlices<'_>,
        inputs: &mut BlockInputs,
        out: &mut BlockOutputs,
    ) {
        let k = self.stride;
        let mut carrier = [0.0; BLOCK];
        let mut moving = [false; BLOCK];
        for l in 0..n {
            let (j, i) = (j0 + l, start + j0 + l);
            let env = i / AXES;
            moving[l] = self.active.is_none_or(|m| m[env]);
            if !moving[l] {
                continue;
            }
            let steps = state.steps[j / AXES];
            let t0 = steps as f64 * self.dt;
            let resync = (steps + 1).is_multiple_of(ROTOR_RESYNC_STEPS);
            let rotor = &mut state.rotor[j * k..(j + 1) * k];
            let (accel, carrier_end) = self.advance_rotors(i * k, rotor, t0, resync);
            carrier[l] = carrier_end;
            let samples = PeriodSamples {
                t0,
                h: self.dt,
                accel,
            };
            inputs.set(
                l,
                &self.coefficients[i],
                &self.friction[i % AXES],
                &samples,
                state.relative_rate[j],
                state.torque[j],
                FrictionMode::from_i8(state.mode[j]).sign(),
                self.voltage[i].clamp(-self.limit, self.limit),
            );
        }
        quiet_block(inputs, self.dt, n, out);
        for l in 0..n {
            if !moving[l] {
                continue;
            }
            let (j, i) = (j0 + l, start + j0 + l);
            let substeps = self.substeps[i] as usize;
            let (v, x2) = if out.quiet[l] && substeps <= 1 {
                (out.v[l], out.x2[l])
            } else {
                let (coefficients, friction, p) = inputs.lane(l, self.dt);
                let r = i * k..(i + 1) * k;
                let model = AxisModel {
                    coefficients,
                    friction,
                    disturbance: Disturbance {
                        amplitude: &self.amplitude[r.clone()],
                        omega: &self.omega[r.clone()],
                        phase: &self.phase[r],
                    },
                    period: None,
                };
                let mut s = AxisState {
                    relative_rate: inputs.v[l],
                    torque: inputs.x2[l],
                    mode: FrictionMode::from_i8(state.mode[j]),
                };
                let step = out.step.map(|q| q[l]);
                let (u, accel) = (inputs.u[l], Some(p.accel));
                model.advance_period(&mut s, u, p.t0, p.h, accel, substeps, Some(step));
                state.mode[j] = s.mode as i8;
                (s.relative_rate, s.torque)
            };
            state.relative_rate[j] = v;
            state.torque[j] = x2;
            state.rate[j] = v - carrier[l];
        }
    }

    /// Turns the rotors of one axis (components from flat index `g0`) through one period,
    /// returning dw/dt at t0, t0 + dt/2, t0 + dt and w(t0 + dt): no trigonometric calls.
    #[inline(always)]
    fn advance_rotors(
        &self,
        g0: usize,
        rotor: &mut [[f64; 2]],
        t0: f64,
        resync: bool,
    ) -> ([f64; 3], f64) {
        let mut accel = [0.0; 3];
        let mut carrier = 0.0;
        for (q, slot) in rotor.iter_mut().enumerate() {
            let g = g0 + q;
            let (a, w) = (self.amplitude[g], self.omega[g]);
            let [hc, hs] = self.half_turn[g];
            let [mut sn, mut cs] = *slot;
            accel[0] += a * w * cs;
            (sn, cs) = (sn * hc + cs * hs, cs * hc - sn * hs);
            accel[1] += a * w * cs;
            (sn, cs) = (sn * hc + cs * hs, cs * hc - sn * hs);
            if resync {
                (sn, cs) = (w * (t0 + self.dt) + self.phase[g]).sin_cos();
            }
            accel[2] += a * w * cs;
            carrier += a * sn;
            *slot = [sn, cs];
        }
        (accel, carrier)
    }
}

/// [`quiet_period`] of every lane of a block: straight-line code over arrays, so that the
/// compiler runs several axes per instruction (AVX-512 or AVX2 where the CPU has them).
fn quiet_block(b: &BlockInputs, h: f64, n: usize, out: &mut BlockOutputs) {
    // The loop is written out in each feature-enabled function: LLVM vectorizes it only
    // there, not when inlined from a shared helper.
    macro_rules! lanes {
        ($b:expr, $h:expr, $out:expr, $n:expr) => {
            for l in 0..$n {
                let (c, f, p) = $b.lane(l, $h);
                let (r, step) = quiet_period(&c, &f, &p, $b.v[l], $b.x2[l], $b.sign[l], $b.u[l]);
                $out.quiet[l] = r.is_some();
                ($out.v[l], $out.x2[l]) = r.unwrap_or((0.0, 0.0));
                for q in 0..3 {
                    $out.step[q][l] = step[q];
                }
            }
        };
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512dq")]
        unsafe fn avx512(b: &BlockInputs, h: f64, out: &mut BlockOutputs) {
            lanes!(b, h, out, BLOCK);
        }
        #[target_feature(enable = "avx2")]
        unsafe fn avx2(b: &BlockInputs, h: f64, out: &mut BlockOutputs) {
            lanes!(b, h, out, BLOCK);
        }
        // SAFETY: each is called only when the CPU reports the features it was compiled
        // for. The features change instruction selection, never results: the code uses
        // no fused multiply-add, and IEEE arithmetic is exact to the bit at any width.
        // A nearly empty block (small batches) is cheaper lane by lane.
        if n >= SIMD_MIN_LANES && std::arch::is_x86_feature_detected!("avx512dq") {
            return unsafe { avx512(b, h, out) };
        }
        if n >= SIMD_MIN_LANES && std::arch::is_x86_feature_detected!("avx2") {
            return unsafe { avx2(b, h, out) };
        }
    }
    lanes!(b, h, out, n);
}

/// Below this many lanes a block is computed lane by lane.
const SIMD_MIN_LANES: usize = 16;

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
