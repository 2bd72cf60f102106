//! Physical properties of the batched plant through its public API.

use gimbal_core::{Batch, Parallelism, ParamScale, PlantParams};

fn settle(u: f64, seconds: f64) -> Batch {
    let mut b = Batch::new(1, 1e-3, Parallelism::sequential()).unwrap();
    for _ in 0..(seconds / 1e-3) as usize {
        b.step(&[u, -u]).unwrap();
    }
    b
}

#[test]
fn constant_voltage_settles_at_analytic_equilibrium_of_eq_1() {
    let p = PlantParams::default();
    let g = p.torque_constant * p.pwm_gain / p.inductance;
    let b = p.torque_constant * p.back_emf_constant / p.inductance;
    let c = p.resistance / p.inductance;
    let u = 5.0;
    // Far above the Stribeck velocity the friction is F_c + B_v x1.
    let x1 = (g * u - c * p.coulomb) / (b + c * p.viscous);
    let sim = settle(u, 2.0);
    let (rate, torque) = (sim.rate(), sim.torque());
    assert!((rate[0] - x1).abs() < 1e-9 * x1, "{} vs {x1}", rate[0]);
    assert!((rate[1] + x1).abs() < 1e-9 * x1);
    // and the torque balances friction
    assert!((torque[0] - (p.coulomb + p.viscous * x1)).abs() < 1e-9);
}

#[test]
fn voltage_below_break_away_never_moves_the_axis() {
    // Stuck torque C_m k_PWM u / R_a = 0.46 u N·m stays below F_s = 0.3 for u < 0.65 V.
    let sim = settle(0.6, 2.0);
    assert_eq!(sim.rate(), &[0.0, 0.0]);
    let expect = 0.625 * 3.75 * 0.6 / 5.1;
    assert!((sim.torque()[0] - expect).abs() < 1e-12);
}

#[test]
fn heavier_axis_accelerates_more_slowly() {
    let mut b = Batch::new(2, 1e-3, Parallelism::sequential()).unwrap();
    b.set_param_scale(ParamScale::InvInertia, &[1.0, 1.0, 0.5, 0.5])
        .unwrap();
    for _ in 0..30 {
        b.step(&[3.0; 4]).unwrap();
    }
    let r = b.rate();
    assert!(r[0] > r[2] && r[2] > 0.0, "{r:?}");
}
