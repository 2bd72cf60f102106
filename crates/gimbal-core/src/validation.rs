//! Tools to check the default integrator against a converged fine-step solution.
//!
//! The reference integrates eq. 1 and eq. 2 exactly as written (inertial rate x1, friction
//! evaluated on v = x1 + w with sgn(0) = 0) by classical RK4 with `substeps` steps per
//! control period and zero-order-held voltage. It knows nothing of stick phases; at a fine
//! enough step it converges to the Filippov solution, which is what the event integrator
//! computes directly.

use crate::integrator::AxisModel;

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

/// The default event-resolving integrator on the same run (one call per control period,
/// exactly as the batch steps), from rest at t = 0.
pub fn event_integrator(model: &AxisModel<'_>, voltage: &[f64], dt: f64) -> Trajectory {
    let mut s = model.state_at(0.0, 0.0, 0.0);
    let mut out = Vec::with_capacity(voltage.len());
    for (k, &u) in voltage.iter().enumerate() {
        let t0 = k as f64 * dt;
        model.advance(&mut s, u, t0, dt);
        out.push([s.relative_rate - model.disturbance.rate(t0 + dt), s.torque]);
    }
    out
}

/// Normalized RMS error of each state: RMS(a - b) / RMS(b), `b` the reference.
pub fn normalized_rms(a: &[[f64; 2]], reference: &[[f64; 2]]) -> [f64; 2] {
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
