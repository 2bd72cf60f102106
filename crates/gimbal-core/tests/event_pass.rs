//! The batch kernel's event pass changes no bits: with no disturbance (so the batch's
//! rotors give dw/dt = 0 exactly), every axis of a batch driven through many slip -> cross
//! -> stick periods, and through the shapes the pass hands back to the scalar path, ends
//! each step with the bits that the scalar `AxisModel::advance_period` gives it, on every
//! SIMD path this CPU supports.
//!
//! The path is process-wide, so this binary holds one test.

use gimbal_core::physics::disturbance::Disturbance;
use gimbal_core::physics::friction::{FrictionMode, Stribeck};
use gimbal_core::physics::integrator::{AxisModel, AxisState};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::physics::plant::AxisCoefficients;
use gimbal_core::physics::simd::{self, SimdPath};
use gimbal_core::{Batch, Parallelism, PlantParams, AXES};

#[test]
fn every_axis_gets_the_scalar_paths_bits_on_every_simd_path() {
    // 1024 instances: a step holds about 200 event axes, so the pass runs on full blocks
    // as well as on a last, partly filled one; on two threads the batch is four chunks,
    // and each ends with a partly filled queue of each shape, often of only a few lanes.
    let (n, steps, dt) = (1024, 200u64, 1e-3);
    let p = PlantParams::default();
    let model = AxisModel {
        coefficients: AxisCoefficients::new(&p, 1.0, 1.0, 1.0),
        friction: Stribeck::from(&p),
        disturbance: Disturbance::NONE,
        period: None,
    };
    // Voltages around the break-away level whose sign flips often: crossings, stick
    // phases, break-aways and crossings straight into slip the other way.
    let voltage = |s: u64, i: usize| {
        let draw = |what: u64| uniform(21, &[what, s / 3, i as u64]);
        let sign = if draw(0) < 0.5 { -1.0 } else { 1.0 };
        sign * 3.0 * draw(1)
    };
    let mut paths = 0;
    let runs = SimdPath::ALL
        .into_iter()
        .filter(|p| p.supported())
        .flat_map(|path| [(path, 1), (path, 2)]);
    for (path, threads) in runs {
        simd::force(Some(path)).unwrap();
        paths += 1;
        let mut b = Batch::new(n, dt, Parallelism::new(Some(threads)).unwrap()).unwrap();
        let mut reference: Vec<AxisState> = (0..n * AXES)
            .map(|_| model.state_at(0.0, 0.0, 0.0))
            .collect();
        let mut stuck_after_slip = 0;
        for s in 0..steps {
            let u: Vec<f64> = (0..n * AXES).map(|i| voltage(s, i)).collect();
            b.step(&u).unwrap();
            for (i, r) in reference.iter_mut().enumerate() {
                let before = r.mode;
                let t0 = s as f64 * dt;
                model.advance_period(r, u[i], t0, dt, Some([0.0; 3]), 1, None);
                if before != FrictionMode::Stick && r.mode == FrictionMode::Stick {
                    stuck_after_slip += 1;
                }
                let what = format!("{path}, {threads} threads, step {s}, axis {i}");
                assert_eq!(
                    b.relative_rate()[i].to_bits(),
                    r.relative_rate.to_bits(),
                    "{what}"
                );
                assert_eq!(b.torque()[i].to_bits(), r.torque.to_bits(), "{what}");
                assert_eq!(b.friction_mode()[i], r.mode as i8, "{what}");
            }
        }
        assert!(stuck_after_slip > 10_000, "{stuck_after_slip}");
    }
    simd::force(None).unwrap();
    assert!(paths >= 1);
}
