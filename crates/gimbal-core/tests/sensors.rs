//! The gyro and amplifier options through the task, for the decoupled and the coupled
//! model: off by default (the observation is the true rate and the voltage the command,
//! bit for bit), each one's effect where it acts, the true signals kept for reward and
//! cost, and determinism for any thread count.

use gimbal_core::control::pid::PidParams;
use gimbal_core::eval::rollout::{rollout, Controller, RolloutOptions};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::observation::{index, AxisField};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Parallelism, AXES};

const MODELS: [&str; 2] = ["paper-sine-dr", "coupled-sine-dr"];

fn scenario(name: &str, overrides: &[(&str, toml::Value)]) -> Scenario {
    let text = std::fs::read_to_string(format!(
        "{}/../../envs/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut over = vec![("episode_seconds".to_string(), toml::Value::Float(0.1))];
    over.extend(overrides.iter().map(|(k, v)| (k.to_string(), v.clone())));
    Scenario::parse(&text, &over).unwrap()
}

fn float(x: f64) -> toml::Value {
    toml::Value::Float(x)
}

/// Deterministic pseudo-random actions in [-1.2, 1.2].
fn actions(n: usize, k: u64) -> Vec<f64> {
    (0..(AXES * n) as u64)
        .map(|i| 2.4 * uniform(5, &[k, i]) - 1.2)
        .collect()
}

/// Per step (the reset included): the true rates, the observed rates, the voltages.
struct Record {
    truth: Vec<[f64; AXES]>,
    measured: Vec<[f64; AXES]>,
    voltage: Vec<[f64; AXES]>,
    bits: Vec<u64>,
}

fn record(s: &Scenario, threads: usize, steps: u64) -> Record {
    let n = 3;
    let mut env = EnvBatch::new(
        s.clone(),
        n,
        Parallelism::new(Some(threads)).unwrap(),
        AutoresetMode::SameStep,
        11,
    )
    .unwrap();
    env.reset(None, None).unwrap();
    let d = env.obs_dim();
    let mut r = Record {
        truth: vec![],
        measured: vec![],
        voltage: vec![],
        bits: vec![],
    };
    let take = |env: &EnvBatch, r: &mut Record| {
        // Instance 1 is the one watched.
        let rate = &env.sim().rate()[AXES..2 * AXES];
        r.truth.push([rate[0], rate[1]]);
        let o = &env.obs()[d..2 * d];
        r.measured
            .push([0, 1].map(|a| f64::from(o[index(a, AxisField::Rate)])));
        let u = &env.voltage()[AXES..2 * AXES];
        r.voltage.push([u[0], u[1]]);
        r.bits
            .extend(env.obs().iter().map(|x| u64::from(x.to_bits())));
        r.bits
            .extend(env.reward().iter().chain(env.cost()).map(|x| x.to_bits()));
    };
    take(&env, &mut r);
    for k in 0..steps {
        env.step(&actions(n, k)).unwrap();
        take(&env, &mut r);
    }
    r
}

#[test]
fn off_by_default_the_observation_is_the_true_rate_and_the_voltage_the_command() {
    for name in MODELS {
        let default = record(&scenario(name, &[]), 1, 60);
        for (t, m) in default.truth.iter().zip(&default.measured) {
            for a in 0..AXES {
                assert_eq!(m[a].to_bits(), f64::from(t[a] as f32).to_bits(), "{name}");
            }
        }
        for (k, u) in default.voltage.iter().skip(1).enumerate() {
            let a = &actions(3, k as u64)[AXES..2 * AXES];
            for axis in 0..AXES {
                let command = a[axis].clamp(-1.0, 1.0) * 10.0;
                assert_eq!(u[axis].to_bits(), command.to_bits(), "{name}");
            }
        }
        // Every key at its documented "off" value is the default, bit for bit.
        let explicit = scenario(
            name,
            &[
                ("gyro_zeta", float(0.7)),
                ("gyro_bias", float(0.0)),
                ("gyro_quantization", float(0.0)),
                ("gyro_delay", toml::Value::Integer(0)),
                ("amplifier_dead_zone", float(0.0)),
            ],
        );
        assert_eq!(record(&explicit, 1, 60).bits, default.bits, "{name}");
    }
}

#[test]
fn the_delay_shifts_the_measurement_by_exactly_k_periods() {
    for name in MODELS {
        let k = 4;
        let r = record(
            &scenario(name, &[("gyro_delay", toml::Value::Integer(k))]),
            1,
            150, // past the 0.1 s episode: the delay restarts with it
        );
        let k = k as usize;
        for (n, m) in r.measured.iter().enumerate() {
            // Same-step autoreset: step 100 is the next episode's first observation.
            let start = if n >= 100 { 100 } else { 0 };
            let t = r.truth[if n >= start + k { n - k } else { start }];
            for a in 0..AXES {
                assert_eq!(m[a], f64::from(t[a] as f32), "{name} sample {n}");
            }
        }
    }
}

#[test]
fn bias_offsets_and_quantization_rounds_the_measurement() {
    for name in MODELS {
        let bias = toml::Value::Table(toml::toml! { min = -0.05
        max = 0.05 });
        let r = record(&scenario(name, &[("gyro_bias", bias)]), 1, 50);
        let offset: Vec<[f64; 2]> = r
            .measured
            .iter()
            .zip(&r.truth)
            .map(|(m, t)| [0, 1].map(|a| m[a] - t[a]))
            .collect();
        let first = offset[0];
        assert!(first[0] != first[1], "{name}: one draw per axis");
        for o in &offset {
            for a in 0..AXES {
                assert!(
                    o[a].abs() <= 0.05 && (o[a] - first[a]).abs() < 1e-6,
                    "{name}"
                );
            }
        }
        let q = 0.01;
        let r = record(&scenario(name, &[("gyro_quantization", float(q))]), 1, 50);
        for (m, t) in r.measured.iter().zip(&r.truth) {
            for a in 0..AXES {
                let steps = m[a] / q;
                assert!((steps - steps.round()).abs() < 1e-4, "{name}: {}", m[a]);
                assert!((m[a] - t[a]).abs() <= 0.5 * q + 1e-6, "{name}");
            }
        }
    }
}

#[test]
fn the_bandwidth_lags_the_measurement_but_not_the_reward() {
    for name in MODELS {
        let s = scenario(name, &[("gyro_omega_n", float(200.0))]);
        let mut env = EnvBatch::new(
            s,
            1,
            Parallelism::new(Some(1)).unwrap(),
            AutoresetMode::NextStep,
            2,
        )
        .unwrap();
        env.reset(None, None).unwrap();
        let mut gap: f64 = 0.0;
        for k in 0..80 {
            env.step(&[0.8, -0.6 + 0.01 * k as f64]).unwrap();
            let truth = env.sim().rate()[0];
            gap = gap.max((f64::from(env.obs()[index(0, AxisField::Rate)]) - truth).abs());
            // The reward's normalized error is the true one.
            let t = env.sim().time()[0];
            let x_d = env.reference().rate(t);
            let bound = env.envelope().bound(t);
            assert!((env.normalized_error()[0] * bound - (truth - x_d)).abs() < 1e-12);
        }
        assert!(gap > 1e-3, "{name}: a 200 rad/s gyro should lag, gap {gap}");
    }
}

#[test]
fn dead_zone_and_slew_limit_shape_the_applied_voltage() {
    for name in MODELS {
        let r = record(
            &scenario(name, &[("amplifier_dead_zone", float(1.5))]),
            1,
            40,
        );
        for (k, u) in r.voltage.iter().skip(1).enumerate() {
            let a = &actions(3, k as u64)[AXES..2 * AXES];
            for axis in 0..AXES {
                let c = a[axis].clamp(-1.0, 1.0) * 10.0;
                let expected = (c.abs() - 1.5).max(0.0).copysign(c);
                assert!((u[axis] - expected).abs() < 1e-12, "{name}");
            }
        }
        let slew = 2000.0; // V/s: 2 V per period
        let r = record(
            &scenario(name, &[("amplifier_slew_rate", float(slew))]),
            1,
            40,
        );
        let mut limited = 0;
        for k in 1..r.voltage.len() {
            let previous = if k == 1 { [0.0; 2] } else { r.voltage[k - 1] };
            let a = &actions(3, (k - 1) as u64)[AXES..2 * AXES];
            for axis in 0..AXES {
                let c = a[axis].clamp(-1.0, 1.0) * 10.0;
                let change = r.voltage[k][axis] - previous[axis];
                assert!(change.abs() <= 2.0 + 1e-12, "{name}: {change}");
                if (c - previous[axis]).abs() > 2.0 {
                    limited += 1;
                } else {
                    assert!((r.voltage[k][axis] - c).abs() < 1e-12, "{name}");
                }
            }
        }
        assert!(limited > 10, "{name}: the limit should act, {limited}");
    }
}

#[test]
fn all_options_together_are_deterministic_for_any_thread_count() {
    for name in MODELS {
        let bias = toml::Value::Table(toml::toml! { min = -0.02
        max = 0.02 });
        let s = scenario(
            name,
            &[
                ("gyro_omega_n", float(800.0)),
                ("gyro_zeta", float(0.5)),
                ("gyro_bias", bias),
                ("gyro_quantization", float(1e-3)),
                ("gyro_delay", toml::Value::Integer(2)),
                ("gyro_noise", float(0.003)),
                ("amplifier_dead_zone", float(0.2)),
                ("amplifier_slew_rate", float(5000.0)),
            ],
        );
        let one = record(&s, 1, 230).bits;
        assert_eq!(one, record(&s, 2, 230).bits, "{name}");
        assert_eq!(one, record(&s, 3, 230).bits, "{name}");
        assert_ne!(one, record(&scenario(name, &[]), 1, 230).bits, "{name}");
    }
}

#[test]
fn rollouts_record_the_applied_voltage() {
    let s = scenario(
        "coupled-step-dr",
        &[
            ("amplifier_dead_zone", float(2.0)),
            ("gyro_delay", toml::Value::Integer(3)),
        ],
    );
    let pid = Controller::Pid(vec![PidParams::default()]);
    let t = rollout(
        s,
        2,
        Parallelism::new(Some(1)).unwrap(),
        4,
        &pid,
        &RolloutOptions::default(),
    )
    .unwrap();
    let mut zeroed = 0;
    for k in 0..100 {
        for e in 0..2 {
            for a in 0..AXES {
                let c = t.at(&t.action, k, e, a).clamp(-1.0, 1.0) * 10.0;
                let u = t.at(&t.voltage, k, e, a);
                assert_eq!(u, (c.abs() - 2.0).max(0.0).copysign(c));
                zeroed += usize::from(c != 0.0 && u == 0.0);
            }
        }
    }
    assert!(zeroed > 0, "the dead zone should swallow some commands");
}
