//! Plant parameters of one gimbal axis (paper Table 1) and the three perturbed coefficients.

use crate::error::{GimbalError, Result};
use crate::named_params::parameter_names;

/// Physical parameters of one axis: the DC motor, the load and the Stribeck friction
/// (paper eq. 1, 2). SI units; the defaults are the paper's Table 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantParams {
    /// Load inertia J_L, kg·m². Default 0.0012.
    pub inertia: f64,
    /// Motor torque constant C_m, N·m/A. Default 0.625.
    pub torque_constant: f64,
    /// Armature inductance L_a, H. Default 0.062.
    pub inductance: f64,
    /// Armature resistance R_a, Ω. Default 5.1.
    pub resistance: f64,
    /// PWM power-amplifier gain k_PWM, V/V. Default 3.75.
    pub pwm_gain: f64,
    /// Back-EMF constant C_e, V·s/rad. Default 0.75.
    pub back_emf_constant: f64,
    /// Coulomb friction torque F_c, N·m. Default 0.2.
    pub coulomb: f64,
    /// Static (break-away) friction torque F_s, N·m. Default 0.3.
    pub stiction: f64,
    /// Viscous friction coefficient B_v, N·m·s/rad. Default 0.017.
    pub viscous: f64,
    /// Stribeck velocity v_s, rad/s. Default 0.2.
    pub stribeck_velocity: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            inertia: 0.0012,
            torque_constant: 0.625,
            inductance: 0.062,
            resistance: 5.1,
            pwm_gain: 3.75,
            back_emf_constant: 0.75,
            coulomb: 0.2,
            stiction: 0.3,
            viscous: 0.017,
            stribeck_velocity: 0.2,
        }
    }
}

parameter_names! {
    /// The paper's symbols of the Table 1 parameters, in declaration order.
    PLANT_PARAM_NAMES for PlantParams, "plant parameter" {
        inertia => "J_L",
        torque_constant => "C_m",
        inductance => "L_a",
        resistance => "R_a",
        pwm_gain => "k_PWM",
        back_emf_constant => "C_e",
        coulomb => "F_c",
        stiction => "F_s",
        viscous => "B_v",
        stribeck_velocity => "v_s",
    }
}

impl PlantParams {
    /// Checks that every parameter is finite, the motor and load parameters are positive
    /// and the friction torques and viscous coefficient are non-negative.
    pub fn validate(&self) -> Result<()> {
        for (i, (name, value)) in self.values().into_iter().enumerate() {
            let friction = (6..9).contains(&i);
            let ok = value.is_finite() && if friction { value >= 0.0 } else { value > 0.0 };
            if !ok {
                let need = if friction { ">= 0" } else { "> 0" };
                return Err(GimbalError::OutOfRange {
                    name: name.into(),
                    message: format!("must be finite and {need}, got {value}"),
                });
            }
        }
        Ok(())
    }
}

/// The three coefficients of eq. 1 that the paper perturbs, each scaled by a multiplier
/// (nominal 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamScale {
    /// s_J, multiplies 1/J_L.
    InvInertia,
    /// s_E, multiplies C_m C_e / L_a.
    BackEmf,
    /// s_R, multiplies R_a / L_a.
    Resistance,
}

impl ParamScale {
    /// All three, in the order used by [`crate::physics::perturbation`].
    pub const ALL: [ParamScale; 3] = [Self::InvInertia, Self::BackEmf, Self::Resistance];

    /// The public name: `"inv_inertia"`, `"back_emf"` or `"resistance"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::InvInertia => "inv_inertia",
            Self::BackEmf => "back_emf",
            Self::Resistance => "resistance",
        }
    }

    /// Parses a public name.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| GimbalError::UnknownName {
                kind: "parameter scale".into(),
                name: name.into(),
                valid: Self::ALL.map(Self::name).join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_1() {
        let p = PlantParams::default();
        let expect = [0.0012, 0.625, 0.062, 5.1, 3.75, 0.75, 0.2, 0.3, 0.017, 0.2];
        for ((_, v), e) in p.values().iter().zip(expect) {
            assert_eq!(*v, e);
        }
        p.validate().unwrap();
    }

    #[test]
    fn set_by_symbol_and_reject_unknown() {
        let mut p = PlantParams::default();
        p.set("J_L", 0.002).unwrap();
        assert_eq!(p.inertia, 0.002);
        let err = p.set("J", 1.0).unwrap_err().to_string();
        assert!(err.contains("J_L") && err.contains("\"J\""), "{err}");
    }

    #[test]
    fn validation_rejects_nonpositive_inertia_and_negative_friction() {
        let p = PlantParams {
            inertia: -1.0,
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("J_L"));
        let mut p = PlantParams {
            coulomb: 0.0,
            ..Default::default()
        };
        p.validate().unwrap();
        p.viscous = f64::NAN;
        assert!(p.validate().is_err());
    }

    #[test]
    fn scale_names_round_trip() {
        for s in ParamScale::ALL {
            assert_eq!(ParamScale::from_name(s.name()).unwrap(), s);
        }
        assert!(ParamScale::from_name("inertia")
            .unwrap_err()
            .to_string()
            .contains("inv_inertia"));
    }
}
