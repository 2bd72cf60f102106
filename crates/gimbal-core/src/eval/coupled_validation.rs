//! The coupled integrator against a converged fine-step solution.
//!
//! As for the decoupled model ([`crate::eval::validation`]), the reference integrates the
//! literal equations (friction by eq. 2 with sgn(0) = 0 on both bearings) by classical RK4
//! with many substeps per control period; it knows nothing of stick phases and converges
//! to the Filippov solution that the event integrator computes directly.

use crate::eval::validation::{normalized_rms, REFERENCE_SUBSTEPS, RUN_DT, RUN_PERIODS};
use crate::physics::disturbance::{Disturbance, Sinusoid};
use crate::physics::friction::FrictionMode;
use crate::physics::params::PlantParams;

use crate::physics::coupled::integrator::CoupledState;
use crate::physics::coupled::{
    line_of_sight_rates, Carrier, CoupledModel, GimbalInertia, StateVector,
};

/// Signals compared, sampled at the end of each control period:
/// `[ω_Ey, ω_Ez, T_el, T_az, θ, ψ]` (rad/s, N·m, rad).
pub const SIGNALS: [&str; 6] = ["w_Ey", "w_Ez", "T_el", "T_az", "theta", "psi"];

/// A sampled coupled trajectory, one row of [`SIGNALS`] per period.
pub type Trajectory = Vec<[f64; 6]>;

fn sample(model: &CoupledModel<'_>, y: &StateVector, t: f64) -> [f64; 6] {
    let rate = model.carrier.motion(t).rate;
    let [w_ey, w_ez] = line_of_sight_rates([y[0], y[1]], [y[2], y[3]], rate);
    [w_ey, w_ez, y[4], y[5], y[0], y[1]]
}

/// Plain RK4 of the literal model with `substeps` steps per control period `dt` from
/// `y0`; `voltage[k]` is held over period k.
pub fn fixed_step_rk4(
    model: &CoupledModel<'_>,
    y0: StateVector,
    voltage: &[[f64; 2]],
    dt: f64,
    substeps: usize,
) -> Trajectory {
    let h = dt / substeps as f64;
    let mut y = y0;
    let mut out = Vec::with_capacity(voltage.len());
    for (k, &u) in voltage.iter().enumerate() {
        for j in 0..substeps {
            let t = k as f64 * dt + j as f64 * h;
            let c = &model.carrier;
            let (m0, m1, m2) = (c.motion(t), c.motion(t + 0.5 * h), c.motion(t + h));
            let k1 = model.literal_derivative(&y, u, &m0);
            let k2 = model.literal_derivative(&(y + k1 * (0.5 * h)), u, &m1);
            let k3 = model.literal_derivative(&(y + k2 * (0.5 * h)), u, &m1);
            let k4 = model.literal_derivative(&(y + k3 * h), u, &m2);
            y += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        }
        out.push(sample(model, &y, (k + 1) as f64 * dt));
    }
    out
}

/// One open-loop coupled validation run of 2 s at a 1 ms control period, starting with
/// both bearings at rest relative to the carrier.
#[derive(Debug, Clone)]
pub struct CoupledRun {
    /// Short description.
    pub name: &'static str,
    /// Multipliers `[s_J, s_E, s_R]` of each axis.
    pub scales: [[f64; 3]; 2],
    /// Components of the carrier's p, q, r.
    pub carrier: [Vec<Sinusoid>; 3],
    /// Initial `[θ, ψ]`, rad.
    pub angle: [f64; 2],
    /// Voltages `[u_el, u_az]` held over each period, V.
    pub voltage: Vec<[f64; 2]>,
}

/// Fidelity figures of one run, each normalized RMS per [`SIGNALS`] entry.
#[derive(Debug, Clone, Copy)]
pub struct CoupledReport {
    /// The default event-resolving integrator.
    pub default: [f64; 6],
    /// Plain RK4 at the 1 ms control period.
    pub rk4: [f64; 6],
    /// The reference against the same at half its step.
    pub reference_convergence: [f64; 6],
    /// Fraction of periods that end with each axis stuck.
    pub stuck_fraction: [f64; 2],
    /// Largest |θ| reached, rad.
    pub max_elevation: f64,
}

impl CoupledRun {
    /// Four runs with stick phases and large elevation angles: small voltages under
    /// vehicle-like carrier motion at θ = 60°; voltages changing sign; square waves near
    /// θ = 75°; and ±50 % multipliers with a two-tone carrier at θ = 80°.
    pub fn all() -> Vec<CoupledRun> {
        let sine = |amplitude, omega, phase| Sinusoid {
            amplitude,
            omega,
            phase,
        };
        let periods = |f: &dyn Fn(f64) -> [f64; 2]| -> Vec<[f64; 2]> {
            (0..RUN_PERIODS).map(|k| f(k as f64 * RUN_DT)).collect()
        };
        let square = |t: f64, hz: f64, a: f64| {
            if (t * 2.0 * hz).floor() as i64 % 2 == 0 {
                a
            } else {
                -a
            }
        };
        let tau = std::f64::consts::TAU;
        vec![
            CoupledRun {
                name: "small voltages, vehicle motion, theta = 60 deg",
                scales: [[1.0; 3]; 2],
                carrier: [
                    vec![sine(0.3, 2.0, 0.0)],
                    vec![sine(0.4, 3.0, -0.5)],
                    vec![sine(0.3, 5.0, 0.2)],
                ],
                angle: [60f64.to_radians(), 0.3],
                voltage: periods(&|_| [0.5, 0.6]),
            },
            CoupledRun {
                name: "voltages changing sign, theta from 45 deg",
                scales: [[1.0; 3]; 2],
                carrier: [
                    vec![sine(0.4, 4.0, 0.0)],
                    vec![sine(0.3, 5.0, 0.0)],
                    vec![sine(0.5, 3.0, 1.0)],
                ],
                angle: [45f64.to_radians(), -0.5],
                voltage: periods(&|t| [2.0 * (tau * 1.5 * t).cos(), 1.5 * (tau * t).sin()]),
            },
            CoupledRun {
                name: "square waves, theta near 75 deg",
                scales: [[1.0; 3]; 2],
                carrier: [
                    vec![sine(0.2, 7.0, 0.0)],
                    vec![sine(0.2, 3.0, 0.3)],
                    vec![sine(0.3, 6.0, 0.0)],
                ],
                angle: [75f64.to_radians(), 1.0],
                voltage: periods(&|t| [square(t, 2.0, 1.5), square(t, 1.5, 1.2)]),
            },
            CoupledRun {
                name: "s = (1.5, 0.5, 1.5) / (0.5, 1.5, 0.5), two-tone carrier, theta = 80 deg",
                scales: [[1.5, 0.5, 1.5], [0.5, 1.5, 0.5]],
                carrier: [
                    vec![sine(0.3, 3.0, 0.0), sine(0.05, 10.0, 1.0)],
                    vec![sine(0.3, 2.0, 0.4)],
                    vec![sine(0.4, 4.0, -0.5), sine(0.1, 20.0, 1.0)],
                ],
                angle: [80f64.to_radians(), 0.0],
                voltage: periods(&|t| {
                    [
                        1.2 * (tau * 0.75 * t).sin() + 0.3,
                        0.8 * (tau * 0.5 * t).cos(),
                    ]
                }),
            },
        ]
    }

    /// Calls `f` with this run's model (default plant and inertias).
    pub fn with_model<R>(&self, f: impl FnOnce(&CoupledModel<'_>) -> R) -> R {
        let columns = |k: usize, g: fn(&Sinusoid) -> f64| -> Vec<f64> {
            self.carrier[k].iter().map(g).collect()
        };
        let store: [[Vec<f64>; 3]; 3] = std::array::from_fn(|k| {
            [
                columns(k, |c| c.amplitude),
                columns(k, |c| c.omega),
                columns(k, |c| c.phase),
            ]
        });
        let carrier = Carrier {
            body_rates: std::array::from_fn(|k| Disturbance {
                amplitude: &store[k][0],
                omega: &store[k][1],
                phase: &store[k][2],
            }),
        };
        let p = PlantParams::default();
        f(&CoupledModel::new(
            [&p, &p],
            self.scales,
            GimbalInertia::default(),
            carrier,
        ))
    }

    /// The default integrator on this run, as the batch runs it (the carrier sampled at
    /// each period's start, middle and end and interpolated in between); also the
    /// friction modes at each period's end.
    pub fn simulate_on(&self, model: &CoupledModel<'_>) -> (Trajectory, Vec<[FrictionMode; 2]>) {
        let mut s: CoupledState = model.state_at(self.angle, [0.0; 2], [0.0; 2], 0.0);
        let substeps = model.substeps(RUN_DT);
        let mut out = Vec::with_capacity(self.voltage.len());
        let mut modes = Vec::with_capacity(self.voltage.len());
        for (k, &u) in self.voltage.iter().enumerate() {
            let t0 = k as f64 * RUN_DT;
            let samples = [t0, t0 + 0.5 * RUN_DT, t0 + RUN_DT].map(|t| model.carrier.motion(t));
            model.advance_period(&mut s, u, t0, RUN_DT, substeps, Some(samples));
            out.push(sample(model, &s.y, (k + 1) as f64 * RUN_DT));
            modes.push(s.mode);
        }
        (out, modes)
    }

    /// Runs the default integrator, plain 1 ms RK4 and the reference.
    pub fn report(&self) -> CoupledReport {
        self.with_model(|model| {
            let y0 = StateVector::new(self.angle[0], self.angle[1], 0.0, 0.0, 0.0, 0.0);
            let v = &self.voltage;
            let reference = fixed_step_rk4(model, y0, v, RUN_DT, REFERENCE_SUBSTEPS);
            let finer = fixed_step_rk4(model, y0, v, RUN_DT, 2 * REFERENCE_SUBSTEPS);
            let (default, modes) = self.simulate_on(model);
            let stuck = |i: usize| {
                let n = modes.iter().filter(|m| m[i] == FrictionMode::Stick).count();
                n as f64 / modes.len() as f64
            };
            CoupledReport {
                default: normalized_rms(&default, &reference),
                rk4: normalized_rms(&fixed_step_rk4(model, y0, v, RUN_DT, 1), &reference),
                reference_convergence: normalized_rms(&reference, &finer),
                stuck_fraction: [stuck(0), stuck(1)],
                max_elevation: reference.iter().map(|r| r[4].abs()).fold(0.0, f64::max),
            }
        })
    }
}
