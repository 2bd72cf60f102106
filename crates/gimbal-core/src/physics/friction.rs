//! Stribeck friction (paper eq. 2) and the stick/slip rules at zero relative rate.

use crate::physics::exp::exp;
use crate::physics::params::PlantParams;

/// Friction law of one axis. Torques in N·m, rates in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stribeck {
    /// Coulomb torque F_c, N·m.
    pub coulomb: f64,
    /// Static (break-away) torque F_s, N·m.
    pub stiction: f64,
    /// Viscous coefficient B_v, N·m·s/rad.
    pub viscous: f64,
    /// Stribeck velocity v_s, rad/s.
    pub stribeck_velocity: f64,
    /// 1 / v_s, s/rad: derived from `stribeck_velocity`, kept to spare the integrator a
    /// division per friction evaluation.
    pub inv_stribeck_velocity: f64,
}

impl From<&PlantParams> for Stribeck {
    fn from(p: &PlantParams) -> Self {
        Self {
            coulomb: p.coulomb,
            stiction: p.stiction,
            viscous: p.viscous,
            stribeck_velocity: p.stribeck_velocity,
            inv_stribeck_velocity: 1.0 / p.stribeck_velocity,
        }
    }
}

/// Which branch of the set-valued friction law an axis is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i8)]
pub enum FrictionMode {
    /// Relative rate negative, friction on its negative branch.
    SlipNegative = -1,
    /// Relative rate held at zero; friction is whatever torque sticking needs.
    Stick = 0,
    /// Relative rate positive.
    SlipPositive = 1,
}

impl FrictionMode {
    /// The sign of the slip branch (0 for stick).
    pub fn sign(self) -> f64 {
        f64::from(self as i8)
    }

    /// Decodes the stored `i8`; anything other than ±1 is stick.
    pub fn from_i8(m: i8) -> Self {
        match m {
            1 => Self::SlipPositive,
            -1 => Self::SlipNegative,
            _ => Self::Stick,
        }
    }
}

impl Stribeck {
    /// Eq. 2 taken literally, with sgn(0) = 0: the single-valued law that a naive fixed-step
    /// integrator uses. `v` is the relative rate of the bearing.
    pub fn torque(&self, v: f64) -> f64 {
        if v == 0.0 {
            0.0
        } else {
            self.slip_torque(v, v.signum())
        }
    }

    /// The smooth branch of eq. 2 with the sign of the Coulomb/Stribeck part fixed to
    /// `sign` (±1) whatever the sign of `v`. Slip phases are integrated on this branch so the
    /// integrator never sees the discontinuity; the zero crossing of `v` ends the phase.
    #[inline(always)]
    pub fn slip_torque(&self, v: f64, sign: f64) -> f64 {
        self.slip_torque_and_slope(v, sign).0
    }

    /// [`Stribeck::slip_torque`] and its derivative with respect to `v`, N·m/(rad/s),
    /// from one exponential.
    #[inline(always)]
    pub fn slip_torque_and_slope(&self, v: f64, sign: f64) -> (f64, f64) {
        let r = v * self.inv_stribeck_velocity;
        let stribeck = (self.stiction - self.coulomb) * exp(-r * r);
        let torque = sign * (self.coulomb + stribeck) + self.viscous * v;
        let slope = -2.0 * sign * stribeck * r * self.inv_stribeck_velocity + self.viscous;
        (torque, slope)
    }

    /// The mode an axis enters at relative rate `v` when the friction would need to supply
    /// `stick_torque` N·m to hold `v` at zero (x2 + (J_L/s_J) dw/dt). At `v = 0` it sticks
    /// while that torque is within F_s and breaks away in its direction otherwise.
    pub fn mode_at(&self, v: f64, stick_torque: f64) -> FrictionMode {
        if v > 0.0 {
            FrictionMode::SlipPositive
        } else if v < 0.0 {
            FrictionMode::SlipNegative
        } else if stick_torque.abs() <= self.stiction {
            FrictionMode::Stick
        } else if stick_torque > 0.0 {
            FrictionMode::SlipPositive
        } else {
            FrictionMode::SlipNegative
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Stribeck {
        Stribeck::from(&PlantParams::default())
    }

    #[test]
    fn values_match_eq_2_by_hand() {
        let f = paper();
        // v = 0.2 = v_s: 0.2 + 0.1 e^-1 + 0.017 * 0.2
        assert!((f.torque(0.2) - (0.2 + 0.1 * (-1.0f64).exp() + 0.0034)).abs() < 1e-15);
        // far from zero the Stribeck part vanishes: 0.2 + 0.017 * 10
        assert!((f.torque(10.0) - 0.37).abs() < 1e-12);
        // just above zero the friction is the static torque
        assert!((f.torque(1e-9) - 0.3).abs() < 1e-9);
        assert_eq!(f.torque(0.0), 0.0);
    }

    #[test]
    fn friction_is_odd() {
        let f = paper();
        for v in [1e-6, 0.01, 0.1, 0.2, 0.5, 1.0, 3.0, 50.0] {
            assert_eq!(f.torque(-v), -f.torque(v));
        }
    }

    #[test]
    fn slip_slope_matches_finite_differences() {
        let f = paper();
        let h = 1e-7;
        for sign in [-1.0, 1.0] {
            for v in [-0.5, -0.1, 0.0, 0.05, 0.2, 0.7, 3.0] {
                let fd = (f.slip_torque(v + h, sign) - f.slip_torque(v - h, sign)) / (2.0 * h);
                let (torque, slope) = f.slip_torque_and_slope(v, sign);
                assert_eq!(torque, f.slip_torque(v, sign));
                assert!(
                    (slope - fd).abs() < 1e-6,
                    "v {v} sign {sign}: {slope} vs {fd}"
                );
            }
        }
    }

    #[test]
    fn stribeck_dip_makes_friction_fall_then_rise() {
        let f = paper();
        assert!(f.torque(0.3) < f.torque(0.01));
        assert!(f.torque(20.0) > f.torque(0.5));
    }

    #[test]
    fn slip_branch_extends_smoothly_through_zero() {
        let f = paper();
        assert!((f.slip_torque(-1e-9, 1.0) - 0.3).abs() < 1e-9);
        assert!((f.slip_torque(0.1, -1.0) - f.torque(-0.1) - 2.0 * 0.017 * 0.1).abs() < 1e-15);
    }

    #[test]
    fn sticks_up_to_static_torque_then_breaks_away() {
        let f = paper();
        assert_eq!(f.mode_at(0.0, 0.3), FrictionMode::Stick);
        assert_eq!(f.mode_at(0.0, -0.3), FrictionMode::Stick);
        assert_eq!(f.mode_at(0.0, 0.300001), FrictionMode::SlipPositive);
        assert_eq!(f.mode_at(0.0, -0.31), FrictionMode::SlipNegative);
        assert_eq!(f.mode_at(1e-12, 0.0), FrictionMode::SlipPositive);
        assert_eq!(f.mode_at(-1e-12, 0.0), FrictionMode::SlipNegative);
    }
}
