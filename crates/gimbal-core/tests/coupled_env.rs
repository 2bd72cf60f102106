//! The coupled gimbal through the batch and the task: default bit for bit, determinism
//! for any thread count, bad input and faults contained.

use gimbal_core::physics::coupled::GimbalInertia;
use gimbal_core::physics::disturbance::Sinusoid;
use gimbal_core::physics::faults::contain_faults;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism};

fn scenario(name: &str, overrides: &[(&str, toml::Value)]) -> Scenario {
    let text = std::fs::read_to_string(format!(
        "{}/../../envs/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let over: Vec<(String, toml::Value)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    Scenario::parse(&text, &over).unwrap()
}

/// Runs `steps` steps of a fixed pseudo-random action sequence; returns every obs, reward
/// and cost as bits.
fn run(s: &Scenario, num_envs: usize, threads: usize, steps: usize) -> Vec<u64> {
    let mut env = EnvBatch::new(
        s.clone(),
        num_envs,
        Parallelism::new(Some(threads)).unwrap(),
        AutoresetMode::NextStep,
        7,
    )
    .unwrap();
    env.reset(None, None).unwrap();
    let mut out = Vec::new();
    let mut actions = vec![0.0; 2 * num_envs];
    for k in 0..steps {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = ((k * 31 + i * 17) % 23) as f64 / 11.0 - 1.0;
        }
        env.step(&actions).unwrap();
        out.extend(env.obs().iter().map(|x| u64::from(x.to_bits())));
        out.extend(env.reward().iter().chain(env.cost()).map(|x| x.to_bits()));
    }
    out
}

#[test]
fn coupling_none_is_the_default_bit_for_bit() {
    let default = scenario(
        "paper-step-dr",
        &[("episode_seconds", toml::Value::Float(0.3))],
    );
    let explicit = scenario(
        "paper-step-dr",
        &[
            ("episode_seconds", toml::Value::Float(0.3)),
            ("coupling", toml::Value::String("none".into())),
        ],
    );
    assert_eq!(run(&default, 5, 1, 400), run(&explicit, 5, 1, 400));
}

#[test]
fn coupled_scenarios_are_deterministic_for_any_thread_count() {
    for name in ["coupled-step-dr", "coupled-sine-dr"] {
        let s = scenario(name, &[("episode_seconds", toml::Value::Float(0.2))]);
        let one = run(&s, 37, 1, 300);
        assert_eq!(one, run(&s, 37, 2, 300), "{name}");
        assert_eq!(one, run(&s, 37, 3, 300), "{name}");
        // And it is not the decoupled task under another name.
        let none = scenario(
            "paper-step-dr",
            &[("episode_seconds", toml::Value::Float(0.2))],
        );
        assert_ne!(one.len(), 0);
        assert_ne!(one, run(&none, 37, 1, 300));
    }
}

#[test]
fn coupled_batch_rejects_decoupled_inputs_and_contains_faults() {
    let mut b = Batch::new(3, 1e-3, Parallelism::sequential()).unwrap();
    b.set_coupling(Some(GimbalInertia::default())).unwrap();
    let z = vec![0.0; 6];
    let err = b.set_disturbance(&z, &z, &z, 1).unwrap_err().to_string();
    assert!(err.contains("set_carrier"), "{err}");
    let c = [Sinusoid {
        amplitude: 0.3,
        omega: 3.0,
        phase: 0.0,
    }];
    b.set_carrier(1, [&c, &c, &c]).unwrap();
    assert!(b.set_carrier(3, [&c, &c, &c]).is_err());
    assert!(b.set_carrier(0, [&c, &c, &[]]).is_err());
    let nan = [Sinusoid {
        amplitude: f64::NAN,
        ..c[0]
    }];
    assert!(b.set_carrier(0, [&nan, &c, &c]).is_err());
    assert!(b.set_initial_angle(0, [f64::INFINITY, 0.0]).is_err());
    b.set_initial_angle(1, [1.0, 0.5]).unwrap();
    b.reset(None).unwrap();
    // Reset: the line of sight is inertially still.
    assert!(
        b.rate()[2].abs() < 1e-15 && b.rate()[3].abs() < 1e-15,
        "{:?}",
        b.rate()
    );
    assert_eq!(&b.gimbal().unwrap().angle()[2..4], &[1.0, 0.5]);
    // A non-finite voltage moves nothing.
    let before = b.rate().to_vec();
    assert!(b.step(&[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).is_err());
    assert_eq!(b.rate(), &before[..]);
    for _ in 0..100 {
        b.step(&[1.0, -1.0, 2.0, 2.0, 0.0, 0.0]).unwrap();
    }
    assert!(b.rate().iter().all(|r| r.is_finite()));
    assert!(b.gimbal().unwrap().angle()[2] > 1.0);
    // A plant that blows up is reset by the fault containment, the others untouched.
    let mut p = b.plant_params(0).unwrap();
    p.torque_constant = 1e200;
    b.set_plant_params(0, p).unwrap();
    b.step(&[1.0, 0.0, 1.0, 0.0, 0.0, 0.0]).unwrap();
    b.step(&[1.0, 0.0, 1.0, 0.0, 0.0, 0.0]).unwrap();
    let mut faults = vec![false; 3];
    let n = contain_faults(&mut b, &mut faults).unwrap();
    assert_eq!(
        (n, faults.clone()),
        (2, vec![true, true, false]),
        "{:?}",
        b.torque()
    );
    assert!(b.rate().iter().chain(b.torque()).all(|x| x.is_finite()));
    assert_eq!(b.time()[..2], [0.0, 0.0]);
    assert!(b.time()[2] > 0.0);
    // Back to independent axes.
    b.set_coupling(None).unwrap();
    assert!(b.gimbal().is_none());
    b.set_disturbance(&z, &z, &z, 1).unwrap();
}
