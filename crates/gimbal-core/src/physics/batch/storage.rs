//! The batch's storage: allocation, the derived arrays kept consistent with parameters
//! and state (coefficients, rotors, friction modes), the mutable per-chunk slices and
//! read-only views of a step, and the dispatch of chunks to the worker pool.

use super::kernel::StepKernel;
use super::{Batch, AXES};
use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::parallel::DisjointMut;
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::Stribeck;
use crate::physics::integrator::{AxisModel, AxisState};
use crate::physics::plant::AxisCoefficients;

impl Batch {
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
        if self.gimbal.is_some() {
            self.step_coupled(voltage, active, after);
            return Ok(());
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
                angle: &[],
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
            let chunks = state.rate.len().div_ceil(chunk);
            let shared = SharedAxisSlices::new(state);
            self.parallelism.for_each_chunk(chunks, |c| {
                // SAFETY: every chunk index is handed out once, so the ranges are disjoint.
                let mut chunk_state = unsafe { shared.chunk(c, chunk_envs, stride) };
                kernel.run(c * chunk, chunk_state.reborrow());
                finish(c * chunk_envs, chunk_state);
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
            angle: self.gimbal.as_ref().map_or(&[], |g| g.angle()),
            time: &self.time,
            steps: &self.steps,
        }
    }

    /// Sets the rotors of axis `i` to the exact phase at its instance's clock.
    pub(super) fn sync_rotor(&mut self, i: usize) {
        let t = self.time[i / AXES];
        for g in i * self.stride..(i + 1) * self.stride {
            let (s, c) = (self.omega[g] * t + self.phase[g]).sin_cos();
            self.rotor[g] = [s, c];
            let (hs, hc) = (0.5 * self.omega[g] * self.dt).sin_cos();
            self.half_turn[g] = [hc, hs];
        }
    }

    pub(super) fn model(&self, i: usize) -> AxisModel<'_> {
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

    pub(super) fn store(&mut self, i: usize, s: AxisState) {
        self.relative_rate[i] = s.relative_rate;
        self.torque[i] = s.torque;
        self.mode[i] = s.mode as i8;
    }

    pub(super) fn update_coefficients(&mut self, i: usize) {
        let [sj, se, sr] = [0, 1, 2].map(|w| self.scales[w][i]);
        self.coefficients[i] = AxisCoefficients::new(&self.params[i % AXES], sj, se, sr);
        self.substeps[i] = self.model(i).substeps(self.dt) as u32;
    }
}

/// A vector of `n` copies of `value`, or an error (not an abort) if memory runs out.
pub(crate) fn filled<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| too_many(n))?;
    v.resize(n, value);
    Ok(v)
}

pub(super) fn too_many(n: usize) -> GimbalError {
    GimbalError::OutOfRange {
        name: "num_envs".into(),
        message: format!("cannot allocate storage for {n} instances"),
    }
}

/// The mutable state of a contiguous range of instances: per axis, and (`steps`, `time`)
/// per instance.
pub(super) struct AxisSlices<'a> {
    pub(super) rate: &'a mut [f64],
    pub(super) torque: &'a mut [f64],
    pub(super) relative_rate: &'a mut [f64],
    pub(super) mode: &'a mut [i8],
    pub(super) rotor: &'a mut [[f64; 2]],
    pub(super) steps: &'a mut [u64],
    pub(super) time: &'a mut [f64],
}

impl AxisSlices<'_> {
    pub(super) fn reborrow(&mut self) -> AxisSlices<'_> {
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

/// [`AxisSlices`] of the whole batch, from which each worker takes its chunk.
pub(super) struct SharedAxisSlices<'a> {
    rate: DisjointMut<'a, f64>,
    torque: DisjointMut<'a, f64>,
    relative_rate: DisjointMut<'a, f64>,
    mode: DisjointMut<'a, i8>,
    rotor: DisjointMut<'a, [f64; 2]>,
    steps: DisjointMut<'a, u64>,
    time: DisjointMut<'a, f64>,
}

impl<'a> SharedAxisSlices<'a> {
    pub(super) fn new(s: AxisSlices<'a>) -> Self {
        Self {
            rate: DisjointMut::new(s.rate),
            torque: DisjointMut::new(s.torque),
            relative_rate: DisjointMut::new(s.relative_rate),
            mode: DisjointMut::new(s.mode),
            rotor: DisjointMut::new(s.rotor),
            steps: DisjointMut::new(s.steps),
            time: DisjointMut::new(s.time),
        }
    }

    /// Chunk `c` of `chunk_envs` instances (the last one may be shorter), with `stride`
    /// rotors per axis.
    ///
    /// # Safety
    /// A chunk index must not be taken again while its slices are in use.
    pub(super) unsafe fn chunk(
        &self,
        c: usize,
        chunk_envs: usize,
        stride: usize,
    ) -> AxisSlices<'a> {
        let envs = c * chunk_envs..((c + 1) * chunk_envs).min(self.time.len());
        let axes = AXES * envs.start..AXES * envs.end;
        let rotors = stride * axes.start..stride * axes.end;
        // SAFETY: chunks of distinct indices cover disjoint ranges.
        unsafe {
            AxisSlices {
                rate: self.rate.range(axes.clone()),
                torque: self.torque.range(axes.clone()),
                relative_rate: self.relative_rate.range(axes.clone()),
                mode: self.mode.range(axes),
                rotor: self.rotor.range(rotors),
                steps: self.steps.range(envs.clone()),
                time: self.time.range(envs),
            }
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
    /// The coupled gimbal's `[θ, ψ]` per instance, rad (empty for the decoupled axes).
    pub angle: &'a [f64],
    /// Episode clocks, s.
    pub time: &'a [f64],
    /// Control periods since reset.
    pub steps: &'a [u64],
}
