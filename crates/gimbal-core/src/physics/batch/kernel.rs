//! The step of a contiguous range of axes: gathered into blocks of plain arrays so that
//! the quiet-period pass runs as SIMD (AVX-512 or AVX2 where the CPU has them), with the
//! exact event path for the axes whose period holds a friction event.

use super::storage::AxisSlices;
use super::AXES;
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::integrator::{quiet_period, AxisModel, AxisState, PeriodSamples};
use crate::physics::plant::AxisCoefficients;
use crate::physics::simd::{self, lane_loop, Selected, SimdPath};

/// Rotors are re-synchronized with sin_cos every this many steps, so rounding in the
/// rotations never accumulates over long runs.
const ROTOR_RESYNC_STEPS: u64 = 4096;

/// Read-only inputs of one step, shared by all workers.
pub(super) struct StepKernel<'a> {
    pub(super) dt: f64,
    pub(super) limit: f64,
    pub(super) coefficients: &'a [AxisCoefficients],
    pub(super) friction: [Stribeck; AXES],
    pub(super) substeps: &'a [u32],
    pub(super) stride: usize,
    pub(super) amplitude: &'a [f64],
    pub(super) omega: &'a [f64],
    pub(super) phase: &'a [f64],
    pub(super) half_turn: &'a [[f64; 2]],
    pub(super) voltage: &'a [f64],
    pub(super) active: Option<&'a [bool]>,
}

/// Axes per block of [`StepKernel::run`]: enough for full SIMD registers, small enough that
/// a block's scratch arrays stay in L1.
const BLOCK: usize = 64;

/// Where a block lies: axes `start + j0 ..` of the batch, `n` of them (`j0` counts from
/// the chunk's first axis `start`).
#[derive(Clone, Copy)]
struct Block {
    start: usize,
    j0: usize,
    n: usize,
}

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
    pub(super) fn run(&self, start: usize, mut state: AxisSlices<'_>) {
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
        let selected = simd::selected();
        let mut passes = [0; 3];
        let len = state.rate.len();
        let mut j = 0;
        while j < len {
            let n = BLOCK.min(len - j);
            let block = Block { start, j0: j, n };
            self.run_block(
                block,
                selected,
                &mut passes,
                &mut state,
                &mut inputs,
                &mut out,
            );
            j += n;
        }
        simd::record(&passes);
    }

    /// Axes `start + j0 ..` (`n` of them): rotors turned and inputs gathered per axis, then
    /// one branch-free pass computes every axis's quiet period, then the axes whose period
    /// holds a friction event (or needs stability substeps) take the exact path.
    fn run_block(
        &self,
        block: Block,
        selected: Selected,
        passes: &mut [u64; 3],
        state: &mut AxisSlices<'_>,
        inputs: &mut BlockInputs,
        out: &mut BlockOutputs,
    ) {
        let Block { start, j0, n } = block;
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
        passes[quiet_block(selected, inputs, self.dt, n, out) as usize] += 1;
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
/// compiler runs several axes per instruction.
fn quiet_block(
    selected: Selected,
    b: &BlockInputs,
    h: f64,
    n: usize,
    out: &mut BlockOutputs,
) -> SimdPath {
    lane_loop!(
        selected, n, width BLOCK,
        (b: &BlockInputs = b, h: f64 = h, out: &mut BlockOutputs = out),
        |l| {
            let (c, f, p) = b.lane(l, h);
            let (r, step) = quiet_period(&c, &f, &p, b.v[l], b.x2[l], b.sign[l], b.u[l]);
            out.quiet[l] = r.is_some();
            (out.v[l], out.x2[l]) = r.unwrap_or((0.0, 0.0));
            for q in 0..3 {
                out.step[q][l] = step[q];
            }
        }
    )
}
