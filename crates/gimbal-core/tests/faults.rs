//! Numerical faults: an instance driven out of its physical bounds by
//! extreme parameters is flagged and reset, and every other instance stays bitwise
//! identical to a run in which that instance was nominal, across the fault and its reset.

use gimbal_core::physics::faults::{contain_faults, STATE_BOUND};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism, ParamScale, AXES};

const N: usize = 6;
const K: usize = 2; // the instance that faults

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn raw_batch_fault_is_contained_to_its_instance() {
    // s_J = 1e300 on instance K only: its rate overflows within a step or two.
    let run = |extreme: bool, threads: usize| {
        let mut b = Batch::new(N, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
        b.perturb(0.5, 5, &[0; N], None).unwrap();
        if extreme {
            let mut s = b.param_scale(ParamScale::InvInertia).to_vec();
            s[K * AXES] = 1e300;
            b.set_param_scale(ParamScale::InvInertia, &s).unwrap();
        }
        let mut faults = vec![false; N];
        let (mut trace, mut flagged) = (Vec::new(), 0);
        for k in 0..300u64 {
            let v: Vec<f64> = (0..N * AXES)
                .map(|i| 8.0 * uniform(1, &[k, i as u64]) - 4.0)
                .collect();
            b.step(&v).unwrap();
            flagged += contain_faults(&mut b, &mut faults).unwrap();
            assert!(b
                .rate()
                .iter()
                .chain(b.torque())
                .all(|x| x.abs() < STATE_BOUND));
            if extreme {
                assert!(faults.iter().enumerate().all(|(i, &f)| !f || i == K));
            }
            trace.push((bits(b.rate()), bits(b.torque()), bits(b.time())));
        }
        (trace, flagged)
    };
    let (nominal, none) = run(false, 1);
    assert_eq!(none, 0);
    for threads in [1, 2, 7] {
        let (extreme, flagged) = run(true, threads);
        assert!(flagged > 0, "the extreme instance never faulted");
        for (a, b) in nominal.iter().zip(&extreme) {
            for env in (0..N).filter(|&e| e != K) {
                let r = env * AXES..(env + 1) * AXES;
                assert_eq!(a.0[r.clone()], b.0[r.clone()], "rate of {env}");
                assert_eq!(a.1[r.clone()], b.1[r], "torque of {env}");
                assert_eq!(a.2[env], b.2[env], "time of {env}");
            }
        }
    }
}

#[test]
fn wrong_flag_length_is_an_error_and_changes_nothing() {
    let mut b = Batch::new(2, 1e-3, Parallelism::sequential()).unwrap();
    b.step(&[1.0; 4]).unwrap();
    let before = bits(b.rate());
    assert!(contain_faults(&mut b, &mut [false; 3]).is_err());
    assert_eq!(bits(b.rate()), before);
}

const SCENARIO: &str = r#"
perturbation = 0.5
disturbance_amplitude = 1.0
disturbance_omega = 3.0
disturbance_phase = { min = -3.0, max = 3.0 }
episode_seconds = 0.2
u_max = 1e300
"#;

/// Instance K gets the full action (1e300 V, out of any physical bound); the others get
/// actions of a few volts. With `extreme = false` instance K gets a few volts too.
fn actions(step: u64, extreme: bool) -> Vec<f64> {
    (0..N * AXES)
        .map(|i| {
            if extreme && i / AXES == K && step % 50 < 3 {
                1.0
            } else {
                (2.0 * uniform(3, &[step, i as u64]) - 1.0) * 4e-300
            }
        })
        .collect()
}

#[test]
fn env_fault_truncates_resets_next_step_and_leaves_the_others_bitwise_identical() {
    for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
        let run = |extreme: bool, threads: usize| {
            let s = Scenario::parse(SCENARIO, &[]).unwrap();
            let p = Parallelism::new(Some(threads)).unwrap();
            let mut e = EnvBatch::new(s, N, p, mode, 40).unwrap();
            e.reset(None, None).unwrap();
            let d = e.obs_dim();
            let (mut trace, mut faults) = (Vec::new(), 0);
            let mut pending = false;
            for k in 0..600u64 {
                e.step(&actions(k, extreme)).unwrap();
                let f = e.numerical_fault();
                assert!(f.iter().enumerate().all(|(i, &x)| !x || i == K));
                if f[K] {
                    faults += 1;
                    assert!(e.truncated()[K] && e.ended()[K] && !e.terminated()[K]);
                    assert_eq!(e.reward()[K], 0.0);
                    if mode == AutoresetMode::SameStep {
                        // Restarted at once: the new episode's first observation.
                        assert_eq!(e.obs()[K * d + 14], 0.0);
                    }
                    pending = mode == AutoresetMode::NextStep;
                } else if pending {
                    // The step after the fault restarted the instance.
                    assert_eq!(e.obs()[K * d + 14], 0.0);
                    assert_eq!(e.reward()[K], 0.0);
                    pending = false;
                }
                assert!(e.reward().iter().all(|r| r.is_finite()));
                let obs: Vec<u32> = e.obs().iter().map(|x| x.to_bits()).collect();
                trace.push((obs, bits(e.reward()), e.truncated().to_vec()));
            }
            (trace, faults)
        };
        let (nominal, none) = run(false, 1);
        assert_eq!(none, 0, "{mode:?}");
        for threads in [1, 2, 7] {
            let (extreme, faults) = run(true, threads);
            assert!(faults >= 10, "{mode:?}: only {faults} faults");
            for (step, (a, b)) in nominal.iter().zip(&extreme).enumerate() {
                for env in (0..N).filter(|&e| e != K) {
                    let d = a.0.len() / N;
                    let r = env * d..(env + 1) * d;
                    assert_eq!(a.0[r.clone()], b.0[r], "{mode:?} step {step} env {env}");
                    assert_eq!(a.1[env], b.1[env]);
                    assert_eq!(a.2[env], b.2[env]);
                }
            }
        }
    }
}

/// A valid but absurd scenario whose state stays bounded while what the controller
/// observes does not: the reset flags it, and every step truncates it with the fault flag
/// and reward 0, in both autoreset modes.
#[test]
fn an_observation_beyond_its_bounds_is_a_fault_at_reset_and_in_every_step() {
    for (key, value) in [
        ("gyro_noise", toml::Value::Float(1e30)), // measured rate >= STATE_BOUND
        ("reference_amplitude", toml::Value::Float(1e300)), // reference inf as f32
    ] {
        let over = [
            (key.to_string(), value),
            ("episode_seconds".into(), 0.01.into()),
        ];
        let s = Scenario::parse("", &over).unwrap();
        for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
            let mut e =
                EnvBatch::new(s.clone(), 3, Parallelism::new(Some(2)).unwrap(), mode, 0).unwrap();
            e.reset(Some(&[1, 2, 3]), None).unwrap();
            assert!(e.numerical_fault().iter().all(|&f| f), "{key}: reset");
            for k in 0..4 {
                e.step(&[0.0f64; 6]).unwrap();
                assert!(e.numerical_fault().iter().all(|&f| f), "{key}");
                assert!(e.reward().iter().all(|&r| r == 0.0), "{key}");
                // NEXT_STEP: every other step is the reset step of the ended episodes.
                let ends = mode == AutoresetMode::SameStep || k % 2 == 0;
                assert!(
                    e.truncated().iter().all(|&t| t == ends),
                    "{key} {mode:?} {k}"
                );
                assert!(e.sim().rate().iter().all(|x| x.abs() < STATE_BOUND));
            }
        }
    }
    // A nominal scenario is never flagged.
    let s = Scenario::parse("episode_seconds = 0.01", &[]).unwrap();
    let mut e = EnvBatch::new(
        s,
        3,
        Parallelism::new(Some(2)).unwrap(),
        AutoresetMode::NextStep,
        0,
    )
    .unwrap();
    e.reset(Some(&[1, 2, 3]), None).unwrap();
    for _ in 0..20 {
        assert!(!e.numerical_fault().iter().any(|&f| f));
        e.step(&[0.1f64; 6]).unwrap();
    }
}
