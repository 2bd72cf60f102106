//! The coupled gimbal: its degenerate case is the decoupled model, and with no friction,
//! no motor torque and a still carrier it conserves what rigid-body mechanics conserves.

use gimbal_core::physics::coupled::integrator::CoupledState;
use gimbal_core::physics::coupled::{Carrier, CoupledModel, GimbalInertia, AZIMUTH, ELEVATION};
use gimbal_core::physics::disturbance::Disturbance;
use gimbal_core::physics::friction::{FrictionMode, Stribeck};
use gimbal_core::physics::integrator::AxisModel;
use gimbal_core::physics::params::PlantParams;
use gimbal_core::physics::plant::AxisCoefficients;

const DT: f64 = 1e-3;

/// E_x = E_z: the cross-coupling inertia differences vanish.
fn symmetric() -> GimbalInertia {
    GimbalInertia {
        azimuth: [2e-4, 2e-4, 3e-4],
        elevation: [9e-4, 1.2e-3, 9e-4],
    }
}

/// Runs the coupled model with carrier rate `-w` about the driven axis only (r for
/// azimuth; q for elevation, the azimuth held at ψ = 0 by its friction) against the
/// decoupled axis with disturbance w, and returns the largest differences of
/// (relative rate, torque, line-of-sight rate) and the counts of stuck periods and mode
/// changes of the decoupled run.
fn degenerate_run(axis: usize, scales: [f64; 3]) -> ([f64; 3], usize, usize) {
    let p = PlantParams::default();
    let (amplitude, omega, phase) = ([0.5, 0.1], [3.0, 20.0], [-0.5, 1.0]);
    let w = Disturbance {
        amplitude: &amplitude,
        omega: &omega,
        phase: &phase,
    };
    let negated = amplitude.map(|a| -a);
    let minus_w = Disturbance {
        amplitude: &negated,
        ..w
    };
    let mut body_rates = [Disturbance::NONE; 3];
    // About the gimbal axis: q drives the elevation bearing (ψ = 0), r the azimuth one.
    body_rates[if axis == ELEVATION { 1 } else { 2 }] = minus_w;
    let mut both = [[1.0; 3]; 2];
    both[axis] = scales;
    let coupled = CoupledModel::new([&p, &p], both, symmetric(), Carrier { body_rates });
    let decoupled = AxisModel {
        coefficients: AxisCoefficients::new(&p, scales[0], scales[1], scales[2]),
        friction: Stribeck::from(&p),
        disturbance: w,
        period: None,
    };
    let mut c: CoupledState = coupled.state_at([0.0; 2], [0.0; 2], [0.0; 2], 0.0);
    let mut d = decoupled.state_at(-w.rate(0.0), 0.0, 0.0);
    assert_eq!(c.mode[axis], d.mode);
    let other = 1 - axis;
    let (mut worst, mut stuck, mut events) = ([0.0f64; 3], 0, 0);
    for k in 0..3000 {
        let t = k as f64 * DT;
        // Small voltages of both signs: long stick phases and stick-slip.
        let u = 1.2 * (std::f64::consts::TAU * 0.75 * t).sin() + 0.3;
        let mut volts = [0.0; 2];
        volts[axis] = u;
        coupled.advance(&mut c, volts, t, DT, 1);
        let before = d.mode;
        decoupled.advance(&mut d, u, t, DT);
        stuck += usize::from(d.mode == FrictionMode::Stick);
        events += usize::from(d.mode != before);
        assert_eq!(c.mode[axis], d.mode, "axis {axis} step {k}");
        // The undriven axis never leaves θ = 0 (or ψ = 0).
        assert_eq!(c.mode[other], FrictionMode::Stick, "step {k}");
        assert_eq!(c.y[other], 0.0);
        let x1 = d.relative_rate - w.rate(t + DT);
        let los = coupled.gyro_rates(&c, t + DT)[axis];
        let diffs = [
            c.y[2 + axis] - d.relative_rate,
            c.y[4 + axis] - d.torque,
            los - x1,
        ];
        for (m, e) in worst.iter_mut().zip(diffs) {
            *m = m.max(e.abs());
        }
    }
    (worst, stuck, events)
}

#[test]
fn degenerate_coupling_reduces_to_the_decoupled_model() {
    for axis in [ELEVATION, AZIMUTH] {
        for scales in [[1.0; 3], [1.5, 0.5, 1.5], [0.5, 1.4, 0.6]] {
            let (worst, stuck, events) = degenerate_run(axis, scales);
            println!("axis {axis} scales {scales:?}: {worst:?}, {stuck} stuck, {events} events");
            for e in worst {
                assert!(e <= 1e-12, "axis {axis} scales {scales:?}: {worst:?}");
            }
            // The comparison covers stick phases and many stick/slip transitions.
            assert!(stuck > 300 && events >= 4, "{stuck} {events}");
        }
    }
}

/// Frictionless, motorless gimbal on a still carrier, from a state with both rates large
/// and θ away from the symmetric positions.
fn free_gimbal() -> CoupledModel<'static> {
    let p = PlantParams {
        coulomb: 0.0,
        stiction: 0.0,
        viscous: 0.0,
        ..PlantParams::default()
    };
    let mut m = CoupledModel::new(
        [&p, &p],
        [[1.0; 3]; 2],
        GimbalInertia::default(),
        Carrier::STILL,
    );
    for c in &mut m.coefficients {
        // No motor torque: none commanded and none induced by back-EMF.
        c.back_emf = 0.0;
    }
    m
}

/// Largest relative drift of (kinetic energy, azimuth momentum) over 5 s at step `h`.
fn drift(h: f64) -> [f64; 2] {
    let m = free_gimbal();
    let still = m.carrier.motion(0.0);
    let mut s = m.state_at([0.7, 0.2], [3.0, 8.0], [0.0; 2], 0.0);
    let e0 = m.kinetic_energy(&s.y, &still);
    let h0 = m.azimuth_momentum(&s.y, &still);
    let mut worst = [0.0f64; 2];
    let steps = (5.0 / h).round() as usize;
    let (mut theta_min, mut theta_max) = (f64::MAX, f64::MIN);
    for k in 0..steps {
        m.advance(&mut s, [0.0; 2], k as f64 * h, h, 1);
        let e = m.kinetic_energy(&s.y, &still);
        let hz = m.azimuth_momentum(&s.y, &still);
        worst[0] = worst[0].max(((e - e0) / e0).abs());
        worst[1] = worst[1].max(((hz - h0) / h0).abs());
        theta_min = theta_min.min(s.y[0]);
        theta_max = theta_max.max(s.y[0]);
    }
    // The test means something only if the coupling moves energy between the axes.
    assert!(theta_max - theta_min > 0.5, "{theta_min} {theta_max}");
    worst
}

#[test]
fn free_gimbal_conserves_energy_and_azimuth_momentum() {
    let coarse = drift(1e-3);
    let fine = drift(5e-4);
    println!("drift at 1 ms {coarse:?}, at 0.5 ms {fine:?}");
    for (c, f) in coarse.iter().zip(fine) {
        assert!(*c < 1e-9, "{coarse:?}");
        // Integrator accuracy: RK4's error falls by about 2^4 when the step halves.
        assert!(f < c / 8.0, "{coarse:?} {fine:?}");
    }
}

#[test]
fn azimuth_inertia_is_the_paper_value_at_zero_elevation() {
    let i = GimbalInertia::default();
    i.validate().unwrap();
    assert_eq!(i.azimuth_inertia(0.0), 0.0012);
    assert_eq!(i.elevation[1], 0.0012);
    assert!((i.azimuth_inertia(std::f64::consts::FRAC_PI_2) - 9e-4).abs() < 1e-18);
    let bad = GimbalInertia {
        elevation: [1e-4, 1.2e-3, 9e-4],
        ..i
    };
    assert!(bad.validate().unwrap_err().to_string().contains("E_y"));
}

#[test]
fn still_gimbal_under_small_voltage_stays_stuck_at_any_elevation() {
    let p = PlantParams::default();
    let m = CoupledModel::new(
        [&p, &p],
        [[1.0; 3]; 2],
        GimbalInertia::default(),
        Carrier::STILL,
    );
    let mut s = m.state_at([1.2, 0.4], [0.0; 2], [0.0; 2], 0.0);
    for k in 0..500 {
        m.advance(&mut s, [0.5, -0.5], k as f64 * DT, DT, 1);
    }
    assert_eq!(s.mode, [FrictionMode::Stick; 2]);
    assert_eq!((s.y[0], s.y[1], s.y[2], s.y[3]), (1.2, 0.4, 0.0, 0.0));
    assert!((s.y[4] - m.coefficients[0].stuck_torque_equilibrium(0.5)).abs() < 1e-9);
}
