//! Tools to check the default integrator against a converged fine-step solution.
//!
//! The reference integrates eq. 1 and eq. 2 exactly as written (inertial rate x1, friction
//! evaluated on v = x1 + w with sgn(0) = 0) by classical RK4 with `substeps` steps per
//! control period and zero-order-held voltage. It knows nothing of stick phases; at a fine
//! enough step it converges to the Filippov solution, which is what the event integrator
//! computes directly.

use crate::parallel::Parallelism;
use crate::physics::batch::Batch;
use crate::physics::disturbance::{Disturbance, Sinusoid};
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::integrator::AxisModel;
use crate::physics::params::ParamScale;
use crate::physics::params::PlantParams;
use crate::physics::plant::AxisCoefficients;

/// An open-loop trajectory sampled at the end of each control period: `(x1, x2)`.
pub type Trajectory = Vec<[f64; 2]>;

/// Plain RK4 of eq. 1 with `substeps` steps per control period `dt`; `voltage[k]` is held
/// over period k. Returns the state at the end of each period.
pub fn fixed_step_rk4(
    model: &AxisModel<'_>,
    voltage: &[f64],
    dt: f64,
    substeps: usize,
) -> Trajectory {
    let c = &model.coefficients;
    let f = &model.friction;
    let d = &model.disturbance;
    let rhs = |t: f64, x1: f64, x2: f64, u: f64| {
        let v = x1 + d.rate(t);
        (
            c.inv_inertia * (x2 - f.torque(v)),
            -c.back_emf * v - c.resistance * x2 + c.input_gain * u,
        )
    };
    let h = dt / substeps as f64;
    let (mut x1, mut x2) = (0.0, 0.0);
    let mut out = Vec::with_capacity(voltage.len());
    for (k, &u) in voltage.iter().enumerate() {
        for j in 0..substeps {
            let t = k as f64 * dt + j as f64 * h;
            let k1 = rhs(t, x1, x2, u);
            let k2 = rhs(t + 0.5 * h, x1 + 0.5 * h * k1.0, x2 + 0.5 * h * k1.1, u);
            let k3 = rhs(t + 0.5 * h, x1 + 0.5 * h * k2.0, x2 + 0.5 * h * k2.1, u);
            let k4 = rhs(t + h, x1 + h * k3.0, x2 + h * k3.1, u);
            x1 += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            x2 += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        }
        out.push([x1, x2]);
    }
    out
}

/// One open-loop validation run of 2 s at a 1 ms control period, from rest.
#[derive(Debug, Clone)]
pub struct OpenLoopRun {
    /// Short description.
    pub name: &'static str,
    /// Multipliers (s_J, s_E, s_R).
    pub scales: [f64; 3],
    /// Carrier-rate disturbance components.
    pub disturbance: Vec<Sinusoid>,
    /// Voltage held over each period, V.
    pub voltage: Vec<f64>,
}

/// Fidelity figures of one run, each `[x1, x2]` normalized RMS against the reference.
#[derive(Debug, Clone, Copy)]
pub struct FidelityReport {
    /// The default event-resolving integrator.
    pub default: [f64; 2],
    /// Plain RK4 at the 1 ms control period.
    pub rk4: [f64; 2],
    /// Plain RK4 with 30 substeps per period.
    pub rk4_30: [f64; 2],
    /// The reference at 0.1 µs against the same at 0.05 µs: how converged it is.
    pub reference_convergence: [f64; 2],
    /// Fraction of periods that end stuck.
    pub stuck_fraction: f64,
    /// Number of friction-mode changes seen at period ends.
    pub events: usize,
}

/// Control period of the validation runs, s.
pub const RUN_DT: f64 = 1e-3;
/// Periods per run (2 s).
pub const RUN_PERIODS: usize = 2000;
/// Reference substeps per period (0.1 µs).
pub const REFERENCE_SUBSTEPS: usize = 10_000;

impl OpenLoopRun {
    /// The four fidelity runs: long stick phases under a small voltage and a
    /// carrier rate larger than the axis rate; a voltage that changes sign; a square wave;
    /// and all three coefficients perturbed by ±50 %.
    pub fn all() -> Vec<OpenLoopRun> {
        let sine = |a, w, p| Sinusoid {
            amplitude: a,
            omega: w,
            phase: p,
        };
        let periods = |f: &dyn Fn(f64) -> f64| -> Vec<f64> {
            (0..RUN_PERIODS).map(|k| f(k as f64 * RUN_DT)).collect()
        };
        let tau = std::f64::consts::TAU;
        vec![
            OpenLoopRun {
                name: "small constant voltage, carrier rate > axis rate",
                scales: [1.0; 3],
                disturbance: vec![sine(0.5, 3.0, -0.5)],
                voltage: periods(&|_| 0.5),
            },
            OpenLoopRun {
                name: "voltage changing sign",
                scales: [1.0; 3],
                disturbance: vec![sine(0.3, 5.0, 0.0)],
                voltage: periods(&|t| 2.0 * (tau * 1.5 * t).cos()),
            },
            OpenLoopRun {
                name: "square-wave voltage",
                scales: [1.0; 3],
                disturbance: vec![sine(0.2, 3.0, 0.3)],
                voltage: periods(&|t| {
                    if (t * 4.0).floor() as i64 % 2 == 0 {
                        1.5
                    } else {
                        -1.5
                    }
                }),
            },
            OpenLoopRun {
                name: "s_J, s_E, s_R = 1.5, 0.5, 1.5",
                scales: [1.5, 0.5, 1.5],
                disturbance: vec![sine(0.5, 3.0, -0.5), sine(0.1, 20.0, 1.0)],
                voltage: periods(&|t| 1.2 * (tau * 0.75 * t).sin() + 0.3),
            },
        ]
    }

    /// Calls `f` with this run's axis model.
    pub fn with_model<R>(&self, f: impl FnOnce(&AxisModel<'_>) -> R) -> R {
        let p = PlantParams::default();
        let [sj, se, sr] = self.scales;
        let amplitude: Vec<f64> = self.disturbance.iter().map(|c| c.amplitude).collect();
        let omega: Vec<f64> = self.disturbance.iter().map(|c| c.omega).collect();
        let phase: Vec<f64> = self.disturbance.iter().map(|c| c.phase).collect();
        f(&AxisModel {
            coefficients: AxisCoefficients::new(&p, sj, se, sr),
            friction: Stribeck::from(&p),
            disturbance: Disturbance {
                amplitude: &amplitude,
                omega: &omega,
                phase: &phase,
            },
            period: None,
        })
    }

    /// The default integrator on this run, exactly as users step it: a one-instance
    /// [`Batch`] (both axes driven alike; axis 0 is returned), from rest. Also returns the
    /// friction mode at the end of each period.
    pub fn simulate(&self) -> (Trajectory, Vec<FrictionMode>) {
        let mut batch = Batch::new(1, RUN_DT, Parallelism::sequential()).expect("valid batch");
        for (which, s) in ParamScale::ALL.into_iter().zip(self.scales) {
            batch.set_param_scale(which, &[s, s]).expect("valid scales");
        }
        let k = self.disturbance.len();
        let both = |f: fn(&Sinusoid) -> f64| -> Vec<f64> {
            (0..2)
                .flat_map(|_| self.disturbance.iter().map(f))
                .collect()
        };
        batch
            .set_disturbance(
                &both(|c| c.amplitude),
                &both(|c| c.omega),
                &both(|c| c.phase),
                k,
            )
            .expect("valid disturbance");
        let mut out = Vec::with_capacity(self.voltage.len());
        let mut modes = Vec::with_capacity(self.voltage.len());
        for &u in &self.voltage {
            batch.step(&[u, u]).expect("finite voltage");
            out.push([batch.rate()[0], batch.torque()[0]]);
            modes.push(FrictionMode::from_i8(batch.friction_mode()[0]));
        }
        (out, modes)
    }

    /// Runs the default integrator, the fixed-step baselines and the reference.
    pub fn report(&self) -> FidelityReport {
        self.with_model(|model| self.report_on(model))
    }

    fn report_on(&self, model: &AxisModel<'_>) -> FidelityReport {
        let reference = fixed_step_rk4(model, &self.voltage, RUN_DT, REFERENCE_SUBSTEPS);
        let finer = fixed_step_rk4(model, &self.voltage, RUN_DT, 2 * REFERENCE_SUBSTEPS);
        let (default, modes) = self.simulate();
        let stuck = modes.iter().filter(|m| **m == FrictionMode::Stick).count();
        FidelityReport {
            default: normalized_rms(&default, &reference),
            rk4: normalized_rms(&fixed_step_rk4(model, &self.voltage, RUN_DT, 1), &reference),
            rk4_30: normalized_rms(
                &fixed_step_rk4(model, &self.voltage, RUN_DT, 30),
                &reference,
            ),
            reference_convergence: normalized_rms(&reference, &finer),
            stuck_fraction: stuck as f64 / modes.len() as f64,
            events: modes.windows(2).filter(|w| w[0] != w[1]).count(),
        }
    }
}

/// Normalized RMS error of each state: RMS(a - b) / RMS(b), `b` the reference.
pub fn normalized_rms<const N: usize>(a: &[[f64; N]], reference: &[[f64; N]]) -> [f64; N] {
    std::array::from_fn(|j| {
        let (num, den) = a.iter().zip(reference).fold((0.0, 0.0), |(n, d), (x, r)| {
            (n + (x[j] - r[j]).powi(2), d + r[j] * r[j])
        });
        (num / den).sqrt()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nrms_of_identical_is_zero_and_scales() {
        let r = vec![[1.0, 2.0], [-1.0, -2.0]];
        assert_eq!(normalized_rms(&r, &r), [0.0, 0.0]);
        let a: Vec<[f64; 2]> = r.iter().map(|x| [x[0] * 1.01, x[1]]).collect();
        let e = normalized_rms(&a, &r);
        assert!((e[0] - 0.01).abs() < 1e-12 && e[1] == 0.0);
    }
}
