//! The coupled two-axis gimbal: an azimuth (outer) gimbal turning about the carrier's z
//! axis carries an elevation (inner) gimbal turning about the azimuth frame's y axis; the
//! gyros ride on the inner gimbal.
//!
//! The equations are the rigid-body Euler equations of the two gimbals, derived in
//! `docs/coupled.md`; every term is kept (principal axes along the gimbal frames, balanced
//! gimbals, rigid bearings). Each bearing has its own DC motor (the electrical part of the
//! paper's eq. 1 on that bearing's relative rate) and its own Stribeck friction with
//! sticking. Axis order is the batch's: elevation (pitch) is axis 0, azimuth (yaw) axis 1.

pub mod integrator;
pub mod store;

use nalgebra::SVector;

use crate::error::{GimbalError, Result};
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::Stribeck;
use crate::physics::params::PlantParams;
use crate::physics::plant::AxisCoefficients;

/// Index of the elevation (inner, pitch) axis.
pub const ELEVATION: usize = 0;
/// Index of the azimuth (outer, yaw) axis.
pub const AZIMUTH: usize = 1;

/// The integration state `[θ, ψ, θ̇, ψ̇, T_el, T_az]`: gimbal angles relative to the
/// carrier (rad), their rates (the bearings' relative rates, rad/s) and the motor torques
/// (N·m). Entry `i`, `2 + i`, `4 + i` belong to axis `i`.
pub type StateVector = SVector<f64, 6>;

/// Principal moments of inertia of the two gimbal bodies, kg·m², each about its own
/// frame's x, y, z axes (the inner gimbal's x axis is the line of sight).
///
/// The defaults give each axis the paper's J_L = 0.0012 at θ = 0: E_y = J_L, and
/// A_z + E_z = J_L. The payload is longest along the line of sight (E_x the smallest), so
/// the azimuth inertia A_z + E_x sin²θ + E_z cos²θ falls from 1.2e-3 at θ = 0 to 9e-4 at
/// θ = 90° and E_x ≠ E_z makes the cross-coupling terms real.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GimbalInertia {
    /// A_x, A_y, A_z of the azimuth gimbal, kg·m². Default (2e-4, 2e-4, 3e-4).
    pub azimuth: [f64; 3],
    /// E_x, E_y, E_z of the elevation gimbal with its payload, kg·m².
    /// Default (6e-4, 1.2e-3, 9e-4).
    pub elevation: [f64; 3],
}

impl Default for GimbalInertia {
    fn default() -> Self {
        Self {
            azimuth: [2e-4, 2e-4, 3e-4],
            elevation: [6e-4, 1.2e-3, 9e-4],
        }
    }
}

impl GimbalInertia {
    /// Names of the six moments, in `[azimuth.., elevation..]` order.
    pub const NAMES: [&'static str; 6] = ["A_x", "A_y", "A_z", "E_x", "E_y", "E_z"];

    /// Checks that every moment is finite and positive and that each body's moments obey
    /// the triangle inequality (I_i <= I_j + I_k), without which no rigid body has them.
    pub fn validate(&self) -> Result<()> {
        for (body, moments, names) in [
            ("azimuth", self.azimuth, &Self::NAMES[..3]),
            ("elevation", self.elevation, &Self::NAMES[3..]),
        ] {
            for (name, m) in names.iter().zip(moments) {
                if !(m.is_finite() && m > 0.0) {
                    return Err(GimbalError::OutOfRange {
                        name: (*name).into(),
                        message: format!("must be a finite inertia > 0 kg·m², got {m}"),
                    });
                }
            }
            let total: f64 = moments.iter().sum();
            if let Some(i) = (0..3).find(|&i| 2.0 * moments[i] > total) {
                return Err(GimbalError::OutOfRange {
                    name: names[i].into(),
                    message: format!(
                        "the {body} gimbal's moments {moments:?} break the triangle \
                         inequality: {} exceeds the sum of the other two",
                        names[i]
                    ),
                });
            }
        }
        Ok(())
    }

    /// The inertia the azimuth motor sees, A_z + E_x sin²θ + E_z cos²θ, kg·m².
    pub fn azimuth_inertia(&self, theta: f64) -> f64 {
        let (s, c) = theta.sin_cos();
        self.azimuth_inertia_sc(s, c)
    }

    #[inline(always)]
    fn azimuth_inertia_sc(&self, s: f64, c: f64) -> f64 {
        let [_, _, az] = self.azimuth;
        let [ex, _, ez] = self.elevation;
        az + ex * s * s + ez * c * c
    }

    /// The smallest azimuth inertia over θ, kg·m².
    pub fn min_azimuth_inertia(&self) -> f64 {
        self.azimuth[2] + self.elevation[0].min(self.elevation[2])
    }
}

/// The carrier's body rates p, q, r (roll, pitch, yaw, rad/s), each a multi-sine.
#[derive(Debug, Clone, Copy)]
pub struct Carrier<'a> {
    /// Components of p, q and r.
    pub body_rates: [Disturbance<'a>; 3],
}

/// The carrier's body rates and their derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CarrierMotion {
    /// p, q, r, rad/s.
    pub rate: [f64; 3],
    /// dp/dt, dq/dt, dr/dt, rad/s².
    pub accel: [f64; 3],
}

impl Carrier<'_> {
    /// A carrier at rest.
    pub const STILL: Carrier<'static> = Carrier {
        body_rates: [Disturbance::NONE; 3],
    };

    /// Body rates and accelerations at `t`.
    #[inline(always)]
    pub fn motion(&self, t: f64) -> CarrierMotion {
        let mut m = CarrierMotion::default();
        for (k, d) in self.body_rates.iter().enumerate() {
            (m.rate[k], m.accel[k]) = d.rate_and_acceleration(t);
        }
        m
    }
}

/// The carrier's motion sampled at the start, middle and end of one control period
/// `[t0, t0 + h]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierPeriod {
    /// Period start, s.
    pub t0: f64,
    /// Period length, s.
    pub h: f64,
    /// The motion at t0, t0 + h/2 and t0 + h.
    pub samples: [CarrierMotion; 3],
}

impl CarrierPeriod {
    /// Quadratic interpolation of every rate and acceleration at `t` in the period: the
    /// samples themselves at the three sample times, elsewhere within A (ω h)³ / 100 of
    /// a component A sin(ω t + φ) (1e-11 A at ω = 10 rad/s, h = 1 ms), and A ω (ω h)³ /
    /// 100 of its derivative.
    #[inline(always)]
    pub fn at(&self, t: f64) -> CarrierMotion {
        let [m0, mm, m1] = &self.samples;
        if t == self.t0 {
            return *m0;
        } else if t == self.t0 + 0.5 * self.h {
            return *mm;
        } else if t == self.t0 + self.h {
            return *m1;
        }
        let x = (t - self.t0) / self.h;
        let w = [
            (1.0 - x) * (1.0 - 2.0 * x),
            4.0 * x * (1.0 - x),
            x * (2.0 * x - 1.0),
        ];
        let blend = |a: f64, b: f64, c: f64| a * w[0] + b * w[1] + c * w[2];
        CarrierMotion {
            rate: std::array::from_fn(|k| blend(m0.rate[k], mm.rate[k], m1.rate[k])),
            accel: std::array::from_fn(|k| blend(m0.accel[k], mm.accel[k], m1.accel[k])),
        }
    }
}

/// Inertial angular rates of both gimbal frames, each in its own frame's axes, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRates {
    /// ω_Ax, ω_Ay, ω_Az of the azimuth frame.
    pub azimuth: [f64; 3],
    /// ω_Ex, ω_Ey, ω_Ez of the elevation frame (the line of sight is its x axis).
    pub elevation: [f64; 3],
}

/// The gimbal kinematics: frame rates from the angles `[θ, ψ]`, the relative rates
/// `[θ̇, ψ̇]` and the carrier's body rates (p, q, r).
pub fn frame_rates(angle: [f64; 2], rate: [f64; 2], carrier_rate: [f64; 3]) -> FrameRates {
    let (s, c) = angle[ELEVATION].sin_cos();
    let (s_psi, c_psi) = angle[AZIMUTH].sin_cos();
    let [p, q, r] = carrier_rate;
    let w_ax = p * c_psi + q * s_psi;
    let w_ay = -p * s_psi + q * c_psi;
    let w_az = r + rate[AZIMUTH];
    FrameRates {
        azimuth: [w_ax, w_ay, w_az],
        elevation: [
            c * w_ax - s * w_az,
            w_ay + rate[ELEVATION],
            s * w_ax + c * w_az,
        ],
    }
}

/// What the two gyros on the inner gimbal measure: `[ω_Ey, ω_Ez]`, rad/s (pitch and yaw
/// line-of-sight rates, in the batch's axis order).
pub fn line_of_sight_rates(angle: [f64; 2], rate: [f64; 2], carrier_rate: [f64; 3]) -> [f64; 2] {
    let trig = AngleTrig {
        elevation: angle[ELEVATION].sin_cos(),
        azimuth: angle[AZIMUTH].sin_cos(),
    };
    line_of_sight_rates_with(&trig, rate, carrier_rate)
}

/// [`line_of_sight_rates`] with the angles' sines and cosines known.
#[inline(always)]
pub fn line_of_sight_rates_with(
    trig: &AngleTrig,
    rate: [f64; 2],
    carrier_rate: [f64; 3],
) -> [f64; 2] {
    let (s, c) = trig.elevation;
    let (s_psi, c_psi) = trig.azimuth;
    let [p, q, r] = carrier_rate;
    let w_ax = p * c_psi + q * s_psi;
    let w_ay = -p * s_psi + q * c_psi;
    let w_az = r + rate[AZIMUTH];
    [w_ay + rate[ELEVATION], s * w_ax + c * w_az]
}

/// sin and cos of both gimbal angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleTrig {
    /// sin θ, cos θ.
    pub elevation: (f64, f64),
    /// sin ψ, cos ψ.
    pub azimuth: (f64, f64),
}

impl AngleTrig {
    /// Of the angles of `y`.
    #[inline(always)]
    pub fn of(y: &StateVector) -> Self {
        Self {
            elevation: y[ELEVATION].sin_cos(),
            azimuth: y[AZIMUTH].sin_cos(),
        }
    }

    /// Of the angles turned by `d_theta`, `d_psi` (rad) from these: within an RK4 step
    /// the angles move little, so two rotations by a short polynomial replace the four
    /// library calls.
    #[inline(always)]
    pub fn turned(&self, d_theta: f64, d_psi: f64) -> Self {
        let rotate = |(s, c): (f64, f64), d: f64| {
            let (sd, cd) = small_sin_cos(d);
            (s * cd + c * sd, c * cd - s * sd)
        };
        Self {
            elevation: rotate(self.elevation, d_theta),
            azimuth: rotate(self.azimuth, d_psi),
        }
    }
}

/// sin and cos of `d`: Taylor polynomials for |d| <= 1/4 (truncation below 1e-17
/// relative; exactly 0 and 1 at d = 0), the library beyond.
#[inline(always)]
fn small_sin_cos(d: f64) -> (f64, f64) {
    if d.abs() > 0.25 {
        return d.sin_cos();
    }
    let x = d * d;
    // Horner forms of the series through d^13 and d^14, with the factorial ratios as
    // reciprocals: a division costs several multiplications, and this runs eight times
    // per RK4 step.
    let mut sin = 1.0;
    for r in SIN_RATIOS {
        sin = 1.0 - x * r * sin;
    }
    let mut cos = 1.0;
    for r in COS_RATIOS {
        cos = 1.0 - x * r * cos;
    }
    (d * sin, cos)
}

/// 1 / ((2k)(2k + 1)) for k = 6, 5, ..., 1.
const SIN_RATIOS: [f64; 6] = [
    1.0 / 156.0,
    1.0 / 110.0,
    1.0 / 72.0,
    1.0 / 42.0,
    1.0 / 20.0,
    1.0 / 6.0,
];
/// 1 / ((2k - 1)(2k)) for k = 7, 6, ..., 1.
const COS_RATIOS: [f64; 7] = [
    1.0 / 182.0,
    1.0 / 132.0,
    1.0 / 90.0,
    1.0 / 56.0,
    1.0 / 30.0,
    1.0 / 12.0,
    1.0 / 2.0,
];

/// Coupled rigid-body loads on the two bearings at one state.
#[derive(Debug, Clone, Copy)]
struct BearingLoads {
    /// Effective inertia of each axis, divided by its s_J: E_y / s_J and J_az(θ) / s_J.
    inertia: [f64; 2],
    /// Their reciprocals.
    inv_inertia: [f64; 2],
    /// Gyroscopic and cross-coupling torques G_i that the motor must overcome, N·m.
    coupling: [f64; 2],
    /// The frame acceleration the bearing rate is measured against: θ̈ = ω̇_Ey - α_Ay
    /// and ψ̈ = ω̇_Az - dr/dt; this holds `[α_Ay, dr/dt]`, rad/s².
    frame_accel: [f64; 2],
}

/// Everything that defines one instance's coupled dynamics.
#[derive(Debug, Clone, Copy)]
pub struct CoupledModel<'a> {
    /// Moments of inertia of the two gimbals.
    pub inertia: GimbalInertia,
    /// s_J of each axis: multiplies the inverse of the axis's effective inertia (E_y for
    /// elevation, J_az(θ) for azimuth), as s_J multiplies 1/J_L in the decoupled model.
    pub inertia_scale: [f64; 2],
    /// The electrical part of eq. 1 of each axis, s_E and s_R applied (their `inertia`
    /// and `inv_inertia` fields are not used: the inertias come from `inertia`).
    pub coefficients: [AxisCoefficients; 2],
    /// Bearing friction of each axis.
    pub friction: [Stribeck; 2],
    /// The carrier's body rates.
    pub carrier: Carrier<'a>,
    /// The carrier sampled over the current control period, if known: queries inside
    /// the period then interpolate instead of evaluating sin and cos.
    pub period: Option<CarrierPeriod>,
}

impl<'a> CoupledModel<'a> {
    /// A model from each axis's Table 1 parameters, its multipliers `[s_J, s_E, s_R]`, the
    /// gimbal inertias and the carrier motion.
    pub fn new(
        params: [&PlantParams; 2],
        scales: [[f64; 3]; 2],
        inertia: GimbalInertia,
        carrier: Carrier<'a>,
    ) -> Self {
        Self {
            inertia,
            inertia_scale: [scales[0][0], scales[1][0]],
            coefficients: std::array::from_fn(|i| {
                let [s_j, s_e, s_r] = scales[i];
                AxisCoefficients::new(params[i], s_j, s_e, s_r)
            }),
            friction: params.map(Stribeck::from),
            carrier,
            period: None,
        }
    }

    #[inline(always)]
    fn loads(&self, y: &StateVector, trig: &AngleTrig, m: &CarrierMotion) -> BearingLoads {
        let (s, c) = trig.elevation;
        let (s_psi, c_psi) = trig.azimuth;
        let (theta_dot, psi_dot) = (y[2 + ELEVATION], y[2 + AZIMUTH]);
        let [p, q, r] = m.rate;
        let [dp, dq, dr] = m.accel;
        let [ax, ay, _] = self.inertia.azimuth;
        let [ex, ey, ez] = self.inertia.elevation;
        let w_ax = p * c_psi + q * s_psi;
        let w_ay = -p * s_psi + q * c_psi;
        let w_az = r + psi_dot;
        let w_ex = c * w_ax - s * w_az;
        let w_ey = w_ay + theta_dot;
        let w_ez = s * w_ax + c * w_az;
        // Derivatives of ω_Ax and ω_Ay: the carrier's acceleration seen from the turning
        // azimuth frame.
        let a_ax = dp * c_psi + dq * s_psi + psi_dot * w_ay;
        let a_ay = -dp * s_psi + dq * c_psi - psi_dot * w_ax;
        let g_el = (ex - ez) * w_ex * w_ez;
        let g_az = s * c * (ez - ex) * a_ax
            + theta_dot * (ez - ex) * (c * w_ex - s * w_ez)
            + (ay - ax) * w_ax * w_ay
            + ey * w_ax * w_ey
            - w_ay * (c * ex * w_ex + s * ez * w_ez);
        let [s_el, s_az] = self.inertia_scale;
        let j_az = self.inertia.azimuth_inertia_sc(s, c);
        BearingLoads {
            inertia: [ey / s_el, j_az / s_az],
            inv_inertia: [s_el / ey, s_az / j_az],
            coupling: [g_el, g_az],
            frame_accel: [a_ay, dr],
        }
    }

    /// d/dt of the state with each axis on friction branch `signs[i]` (±1 slipping; 0
    /// stuck: its rate and angle stay put) under voltages `u` (V); `trig` holds the
    /// sines and cosines of `y`'s angles.
    #[inline(always)]
    pub fn derivative(
        &self,
        y: &StateVector,
        trig: &AngleTrig,
        signs: [f64; 2],
        u: [f64; 2],
        m: &CarrierMotion,
    ) -> StateVector {
        self.derivative_with(y, trig, u, m, |i, v| {
            (signs[i] != 0.0).then(|| self.friction[i].slip_torque(v, signs[i]))
        })
    }

    /// The literal model, friction by eq. 2 with sgn(0) = 0 on both bearings: what the
    /// fine-step reference integrates.
    pub fn literal_derivative(
        &self,
        y: &StateVector,
        u: [f64; 2],
        m: &CarrierMotion,
    ) -> StateVector {
        self.derivative_with(y, &AngleTrig::of(y), u, m, |i, v| {
            Some(self.friction[i].torque(v))
        })
    }

    /// d/dt of the state with bearing `i`'s friction torque `friction(i, rate)`, `None`
    /// for a stuck bearing.
    #[inline(always)]
    fn derivative_with(
        &self,
        y: &StateVector,
        trig: &AngleTrig,
        u: [f64; 2],
        m: &CarrierMotion,
        friction: impl Fn(usize, f64) -> Option<f64>,
    ) -> StateVector {
        let l = self.loads(y, trig, m);
        let mut d = StateVector::zeros();
        for i in 0..2 {
            let (rate, torque) = (y[2 + i], y[4 + i]);
            let c = &self.coefficients[i];
            d[i] = rate;
            if let Some(f) = friction(i, rate) {
                d[2 + i] = l.inv_inertia[i] * (torque - f - l.coupling[i]) - l.frame_accel[i];
            }
            d[4 + i] = -c.back_emf * rate - c.resistance * torque + c.input_gain * u[i];
        }
        d
    }

    /// The friction torque each bearing would have to supply to keep its relative rate
    /// constant (zero, when stuck), N·m: T_i - G_i - (I_i / s_J) a_i.
    #[inline(always)]
    pub fn stick_torques(&self, y: &StateVector, trig: &AngleTrig, m: &CarrierMotion) -> [f64; 2] {
        let l = self.loads(y, trig, m);
        std::array::from_fn(|i| y[4 + i] - l.coupling[i] - l.frame_accel[i] * l.inertia[i])
    }

    /// Kinetic energy of both gimbals, J.
    pub fn kinetic_energy(&self, y: &StateVector, m: &CarrierMotion) -> f64 {
        let f = frame_rates([y[0], y[1]], [y[2], y[3]], m.rate);
        let sum = |i: [f64; 3], w: [f64; 3]| (0..3).map(|k| i[k] * w[k] * w[k]).sum::<f64>();
        0.5 * (sum(self.inertia.azimuth, f.azimuth) + sum(self.inertia.elevation, f.elevation))
    }

    /// Angular momentum of both gimbals about the azimuth axis, N·m·s.
    pub fn azimuth_momentum(&self, y: &StateVector, m: &CarrierMotion) -> f64 {
        let (s, c) = y[ELEVATION].sin_cos();
        let f = frame_rates([y[0], y[1]], [y[2], y[3]], m.rate);
        let [ex, _, ez] = self.inertia.elevation;
        self.inertia.azimuth[2] * f.azimuth[2] - s * ex * f.elevation[0] + c * ez * f.elevation[2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_sin_cos_matches_the_library_where_it_is_used() {
        assert_eq!(small_sin_cos(0.0), (0.0, 1.0));
        for k in -2000..=2000 {
            let d = 0.25 * f64::from(k) / 2000.0;
            let (s, c) = small_sin_cos(d);
            let (s_ref, c_ref) = d.sin_cos();
            assert!(
                (s - s_ref).abs() <= 2.0 * f64::EPSILON * s_ref.abs(),
                "sin {d}"
            );
            assert!((c - c_ref).abs() <= 2.0 * f64::EPSILON, "cos {d}");
        }
        // Beyond 1/4 it is the library's.
        assert_eq!(small_sin_cos(0.3), 0.3f64.sin_cos());
    }
}
