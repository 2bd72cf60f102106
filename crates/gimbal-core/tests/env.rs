//! The batched task environment: seeding, autoreset, signals and bad input.

use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::observation::{self, AxisField};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{GimbalError, Parallelism, ParamScale};

mod common;
use common::Buffers;

const PAPER_STEP: &str = r#"
disturbance_amplitude = 1.0
disturbance_omega = 3.0
disturbance_phase = -0.5
episode_seconds = 0.5
"#;

fn scenario(extra: &[(&str, toml::Value)]) -> Scenario {
    let over: Vec<(String, toml::Value)> = extra
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    Scenario::parse(PAPER_STEP, &over).unwrap()
}

fn env(s: Scenario, n: usize, threads: usize, mode: AutoresetMode) -> EnvBatch {
    EnvBatch::new(s, n, Parallelism::new(Some(threads)).unwrap(), mode, 0).unwrap()
}

/// Deterministic pseudo-random actions in [-1.2, 1.2] (some get clipped).
fn actions(n: usize, k: u64) -> Vec<f64> {
    (0..2 * n as u64)
        .map(|i| 2.4 * uniform(99, &[k, i]) - 1.2)
        .collect()
}

fn run(e: &mut EnvBatch, steps: u64) -> Vec<u32> {
    let mut trace = Vec::new();
    for k in 0..steps {
        e.step(&actions(e.num_envs(), k)).unwrap();
        trace.extend(e.obs().iter().map(|x| x.to_bits()));
        trace.extend(e.reward().iter().map(|x| *x as f32).map(f32::to_bits));
    }
    trace
}

#[test]
fn vector_instance_equals_single_env_with_its_seed() {
    let s = scenario(&[("perturbation", toml::Value::Float(0.5))]);
    let seeds = [11, 12, 13];
    let mut vec_env = env(s.clone(), 3, 2, AutoresetMode::NextStep);
    vec_env.reset(Some(&seeds), None).unwrap();
    let mut singles: Vec<EnvBatch> = seeds
        .iter()
        .map(|&seed| {
            let mut e = env(s.clone(), 1, 1, AutoresetMode::NextStep);
            e.reset(Some(&[seed]), None).unwrap();
            e
        })
        .collect();
    let d = vec_env.obs_dim();
    // 1200 steps cross two episode ends (500 steps each) and their autoresets.
    for k in 0..1200 {
        let a = actions(3, k);
        vec_env.step(&a).unwrap();
        for (i, single) in singles.iter_mut().enumerate() {
            single.step(&a[2 * i..2 * i + 2]).unwrap();
            assert_eq!(
                &vec_env.obs()[i * d..(i + 1) * d],
                single.obs(),
                "step {k} env {i}"
            );
            assert_eq!(vec_env.reward()[i], single.reward()[0]);
            assert_eq!(vec_env.truncated()[i], single.truncated()[0]);
        }
    }
}

#[test]
fn same_seed_same_run_for_any_thread_count_and_different_seed_differs() {
    let s = scenario(&[("perturbation", toml::Value::Float(0.5))]);
    let trace = |threads, seed| {
        let mut e = env(s.clone(), 700, threads, AutoresetMode::NextStep);
        e.reset(Some(&(seed..seed + 700).collect::<Vec<_>>()), None)
            .unwrap();
        run(&mut e, 60)
    };
    let one = trace(1, 0);
    assert_eq!(one, trace(2, 0));
    assert_eq!(one, trace(3, 0));
    assert_ne!(one, trace(2, 1));
}

#[test]
fn next_step_autoreset_returns_first_observation_with_zero_reward() {
    let mut e = env(scenario(&[]), 2, 1, AutoresetMode::NextStep);
    e.reset(Some(&[1, 2]), None).unwrap();
    for _ in 0..499 {
        e.step(&[0.3; 4]).unwrap();
        assert!(!e.truncated()[0]);
    }
    e.step(&[0.3; 4]).unwrap();
    assert_eq!(e.truncated(), &[true, true]);
    assert!((e.obs()[observation::TIME] - 0.5).abs() < 1e-6);
    e.step(&[0.3; 4]).unwrap();
    assert_eq!(e.truncated(), &[false, false]);
    assert_eq!(e.reward(), &[0.0, 0.0]);
    assert_eq!(e.obs()[observation::TIME], 0.0);
    assert_eq!(e.episode(), &[1, 1]);
    assert_eq!(e.sim().rate()[0], 0.0);
}

#[test]
fn same_step_autoreset_keeps_final_observation() {
    let mut e = env(scenario(&[]), 1, 1, AutoresetMode::SameStep);
    e.reset(Some(&[4]), None).unwrap();
    for _ in 0..500 {
        e.step(&[0.3; 2]).unwrap();
    }
    assert!(e.truncated()[0] && e.ended()[0]);
    assert!((e.final_obs()[observation::TIME] - 0.5).abs() < 1e-6);
    assert_eq!(e.obs()[observation::TIME], 0.0);
    let rate = observation::index(0, AxisField::Rate);
    assert!(e.final_obs()[rate] > 0.0);
    assert_eq!(e.obs()[rate], 0.0);
    e.step(&[0.3; 2]).unwrap();
    assert!(!e.ended()[0]);
    assert!(e.reward()[0] != 0.0);
}

#[test]
fn step_into_copies_every_output_and_runs_as_step_does() {
    // Breaches end episodes at scattered steps, so restarts fall inside the chunks (700
    // instances make three), and the time limit ends every remaining one at step 500.
    let s = scenario(&[
        ("perturbation", toml::Value::Float(0.5)),
        ("terminate_on_breach", toml::Value::Boolean(true)),
    ]);
    let n = 700;
    for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
        for threads in [1, 2, 3] {
            let mut plain = env(s.clone(), n, threads, mode);
            let mut copied = env(s.clone(), n, threads, mode);
            plain.reset(None, None).unwrap();
            copied.reset(None, None).unwrap();
            let mut buffers = Buffers::new(n, copied.obs_dim());
            let mut ends = 0;
            for k in 0..600 {
                let a = actions(n, k);
                plain.step(&a).unwrap();
                copied.step_into(&a, Some(buffers.copy())).unwrap();
                if let Err(name) = buffers.equal_outputs(&copied) {
                    panic!("{mode:?}, {threads} threads, step {k}: the copy of {name} differs");
                }
                assert_eq!(
                    plain.obs(),
                    copied.obs(),
                    "step {k}: step_into ran differently"
                );
                ends += copied.ended().iter().filter(|&&x| x).count();
            }
            assert!(ends > 2 * n, "{mode:?}: only {ends} episode ends");
        }
    }
}

#[test]
fn step_into_with_a_wrong_length_names_it_and_nothing_advances() {
    let mut e = env(scenario(&[]), 3, 1, AutoresetMode::NextStep);
    e.reset(None, None).unwrap();
    let mut buffers = Buffers::new(3, e.obs_dim());
    buffers.breach.pop();
    match e.step_into(&[0.5; 6], Some(buffers.copy())) {
        Err(GimbalError::Shape { name, .. }) => assert_eq!(name, "breach"),
        other => panic!("expected a shape error for breach, got {other:?}"),
    }
    assert_eq!(e.sim().steps(), &[0, 0, 0]);
}

#[test]
fn perturbation_is_redrawn_each_episode_within_range() {
    let s = scenario(&[("perturbation", toml::Value::Float(0.5))]);
    let mut e = env(s, 50, 1, AutoresetMode::SameStep);
    e.reset(None, None).unwrap();
    let first = e.param_scale(ParamScale::BackEmf).to_vec();
    assert!(first.iter().all(|s| (0.5..1.5).contains(s)));
    for _ in 0..500 {
        e.step(&[0.0; 100]).unwrap();
    }
    assert_ne!(first, e.param_scale(ParamScale::BackEmf));
}

#[test]
fn zero_action_breaches_and_terminates_when_asked() {
    let s = scenario(&[("terminate_on_breach", toml::Value::Boolean(true))]);
    let mut e = env(s, 1, 1, AutoresetMode::NextStep);
    e.reset(Some(&[0]), None).unwrap();
    let mut steps = 0;
    while !e.terminated()[0] {
        e.step(&[0.0; 2]).unwrap();
        steps += 1;
        assert!(steps < 500, "never breached");
    }
    // Undriven, the axis sticks to the carrier (x1 = -w), so the first breach is the first
    // period end where |-sin(3t - 0.5) - 1| >= δ1 h1(t).
    let env_ = e.envelope();
    let expect = (1..500)
        .find(|k| {
            let t = *k as f64 * 1e-3;
            (-(3.0 * t - 0.5).sin() - 1.0).abs() >= env_.bound(t)
        })
        .unwrap();
    assert_eq!(steps, expect);
    assert_eq!(e.cost()[0], 2.0);
    assert!(e.normalized_error()[0] <= -1.0);
}

#[test]
fn bad_actions_are_rejected_and_nothing_advances() {
    let mut e = env(scenario(&[]), 2, 1, AutoresetMode::NextStep);
    e.reset(None, None).unwrap();
    e.step(&[0.5; 4]).unwrap();
    let before = e.obs().to_vec();
    assert!(e.step(&[0.5, f64::NAN, 0.0, 0.0]).is_err());
    assert!(e.step(&[0.5; 3]).is_err());
    assert!(e.step(&[0.5f32; 3]).is_err());
    assert_eq!(before, e.obs());
    assert_eq!(e.sim().steps(), &[1, 1]);
}

#[test]
fn a_non_finite_f32_action_in_any_chunk_stops_every_instance() {
    // Increment mode and the amplifier keep state in the action pass, which runs inside the
    // dispatch: the check must come before any chunk moves.
    let s = scenario(&[
        ("action_mode", toml::Value::String("increment".into())),
        ("amplifier_slew_rate", toml::Value::Float(3000.0)),
    ]);
    let n = 700;
    let mut e = env(s, n, 3, AutoresetMode::NextStep);
    e.reset(None, None).unwrap();
    let mut a = vec![0.4f32; 2 * n];
    e.step(&a).unwrap();
    let snapshot = |e: &EnvBatch| {
        (
            e.obs().to_vec(),
            e.voltage().to_vec(),
            e.sim().steps().to_vec(),
        )
    };
    let before = snapshot(&e);
    for (index, bad) in [(3, f32::NAN), (2 * n - 1, f32::INFINITY)] {
        a[index] = bad;
        let err = e.step(&a).unwrap_err().to_string();
        assert!(err.contains(&format!("index {index}")), "{err}");
        assert!(before == snapshot(&e), "an instance moved");
        a[index] = 0.4;
    }
    e.step(&a).unwrap();
    assert_eq!(e.sim().steps(), &vec![2; n][..]);
}

#[test]
fn gyro_noise_perturbs_only_the_measurement() {
    let s = scenario(&[("gyro_noise", toml::Value::Float(0.01))]);
    let mut e = env(s, 1, 1, AutoresetMode::NextStep);
    e.reset(Some(&[3]), None).unwrap();
    e.step(&[0.5; 2]).unwrap();
    let measured = e.obs()[observation::index(0, AxisField::Rate)] as f64;
    let truth = e.sim().rate()[0];
    assert!((measured - truth).abs() > 1e-6 && (measured - truth).abs() < 0.06);
    // the reward's error is the true one
    let nu = e.normalized_error()[0];
    let bound = e.envelope().bound(e.sim().time()[0]);
    assert!((nu * bound - (truth - 1.0)).abs() < 1e-12);
}

#[test]
fn shipped_scenarios_parse() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../envs");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let s = Scenario::parse(&std::fs::read_to_string(&path).unwrap(), &[]).unwrap();
        assert!((s.envelope().steady_bound() - 0.03 * s.reference_amplitude).abs() < 1e-12);
        names.push(path.file_stem().unwrap().to_string_lossy().into_owned());
    }
    names.sort();
    assert_eq!(
        names,
        [
            "coupled-sine-dr",
            "coupled-step-dr",
            "paper-sine",
            "paper-sine-dr",
            "paper-step",
            "paper-step-dr",
            "sine-random",
            "step-fast",
            "step-random"
        ]
    );
}

fn options(extra: &[(&str, toml::Value)]) -> Scenario {
    let mut all = vec![("perturbation", toml::Value::Float(0.5))];
    all.extend_from_slice(extra);
    scenario(&all)
}

fn str_value(s: &str) -> toml::Value {
    toml::Value::String(s.into())
}

#[test]
fn option_defaults_leave_the_run_unchanged_bit_for_bit() {
    let trace = |s: Scenario| {
        let mut e = env(s, 5, 2, AutoresetMode::NextStep);
        e.reset(Some(&[4, 5, 6, 7, 8]), None).unwrap();
        run(&mut e, 1100)
    };
    let explicit = options(&[
        ("action_mode", str_value("absolute")),
        ("residual", str_value("none")),
        ("integral_error", toml::Value::Boolean(false)),
        ("relative_rate", toml::Value::Boolean(false)),
        ("adrc_states", toml::Value::Boolean(false)),
        ("history", toml::Value::Integer(0)),
    ]);
    assert_eq!(trace(options(&[])), trace(explicit));
}

/// Instance `i` of a 3-instance batch equals a single env seeded like it, step for step,
/// across two episode ends.
fn assert_instances_equal_singles(s: &Scenario, mode: AutoresetMode) {
    let seeds = [11, 12, 13];
    let mut vec_env = env(s.clone(), 3, 2, mode);
    vec_env.reset(Some(&seeds), None).unwrap();
    let mut singles: Vec<EnvBatch> = seeds
        .iter()
        .map(|&seed| {
            let mut e = env(s.clone(), 1, 1, mode);
            e.reset(Some(&[seed]), None).unwrap();
            e
        })
        .collect();
    let d = vec_env.obs_dim();
    for k in 0..1200 {
        let a = actions(3, k);
        vec_env.step(&a).unwrap();
        for (i, single) in singles.iter_mut().enumerate() {
            single.step(&a[2 * i..2 * i + 2]).unwrap();
            assert_eq!(&vec_env.obs()[i * d..(i + 1) * d], single.obs(), "step {k}");
            assert_eq!(vec_env.reward()[i], single.reward()[0], "step {k}");
        }
    }
}

#[test]
fn every_option_is_the_same_for_any_thread_count_and_instance_equals_single() {
    let variants = [
        vec![("residual", str_value("pid"))],
        vec![
            ("residual", str_value("adrc")),
            ("residual_scale", toml::Value::Float(1.0)),
        ],
        vec![("action_mode", str_value("increment"))],
        vec![
            ("integral_error", toml::Value::Boolean(true)),
            ("privileged", toml::Value::Boolean(true)),
            ("gyro_noise", toml::Value::Float(0.01)),
        ],
        vec![
            ("residual", str_value("pid")),
            ("action_mode", str_value("increment")),
            ("integral_error", toml::Value::Boolean(true)),
        ],
        vec![
            ("residual", str_value("pid")),
            ("relative_rate", toml::Value::Boolean(true)),
            ("relative_rate_noise", toml::Value::Float(0.01)),
            ("relative_rate_omega_n", toml::Value::Float(300.0)),
            ("adrc_states", toml::Value::Boolean(true)),
            ("history", toml::Value::Integer(3)),
        ],
        vec![
            ("residual", str_value("adrc")),
            ("adrc_states", toml::Value::Boolean(true)),
            ("relative_rate", toml::Value::Boolean(true)),
            ("history", toml::Value::Integer(2)),
        ],
    ];
    for extra in variants {
        let s = options(&extra);
        let trace = |threads| {
            let mut e = env(s.clone(), 600, threads, AutoresetMode::SameStep);
            e.reset(Some(&(20..620).collect::<Vec<_>>()), None).unwrap();
            run(&mut e, 60)
        };
        assert_eq!(trace(1), trace(3), "{extra:?}");
        for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
            assert_instances_equal_singles(&s, mode);
        }
    }
}

/// Steps `e` for `steps` periods with `policy` choosing each action from the observation.
fn drive(e: &mut EnvBatch, steps: usize, mut policy: impl FnMut(&[f32]) -> [f64; 2]) -> Vec<f64> {
    let mut rates = Vec::new();
    for _ in 0..steps {
        let a = policy(e.obs());
        e.step(&a).unwrap();
        rates.extend_from_slice(e.sim().rate());
    }
    rates
}

#[test]
fn residual_with_zero_action_is_the_pid_policy_and_the_action_adds_scaled_volts() {
    use gimbal_core::control::pid::{PidParams, PidPolicy};
    let gains = toml::Value::Table(
        [
            ("kp", 2.7),
            ("ki", 1078.0),
            ("kd", 0.0234),
            ("derivative_filter", 4.9e-4),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), toml::Value::Float(v)))
        .collect(),
    );
    let residual = options(&[("residual", str_value("pid")), ("residual_pid", gains)]);
    let plain = options(&[]);
    let mut pid = PidPolicy::new(residual.residual_controller(), 1, observation::BASE_DIM).unwrap();
    let mut a = env(plain, 1, 1, AutoresetMode::NextStep);
    a.reset(Some(&[9]), None).unwrap();
    let by_policy = drive(&mut a, 400, |obs| {
        let mut out = [0.0; 2];
        pid.act(obs, 1e-3, &mut out).unwrap();
        out
    });
    let mut b = env(residual.clone(), 1, 1, AutoresetMode::NextStep);
    b.reset(Some(&[9]), None).unwrap();
    assert_eq!(by_policy, drive(&mut b, 400, |_| [0.0; 2]));
    // The action adds residual_scale * u_max volts on top of the PID: the same as a plain
    // env driven by PID + residual_scale * a (up to rounding of the normalization).
    assert_ne!(residual.residual_controller().kp, PidParams::default().kp);
    let scale = residual.residual_scale;
    let mut pid = PidPolicy::new(residual.residual_controller(), 1, observation::BASE_DIM).unwrap();
    a.reset(Some(&[9]), None).unwrap();
    let by_policy = drive(&mut a, 400, |obs| {
        let mut out = [0.0; 2];
        pid.act(obs, 1e-3, &mut out).unwrap();
        [out[0] + scale * 0.5, out[1] - scale]
    });
    b.reset(Some(&[9]), None).unwrap();
    let by_residual = drive(&mut b, 400, |_| [0.5, -1.0]);
    for (x, y) in by_policy.iter().zip(&by_residual) {
        assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    }
    assert_ne!(by_policy, drive(&mut a, 400, |_| [0.0; 2]));
}

#[test]
fn increment_mode_integrates_the_command() {
    let s = options(&[
        ("action_mode", str_value("increment")),
        ("increment_scale", toml::Value::Float(0.25)),
    ]);
    let mut e = env(s, 1, 1, AutoresetMode::NextStep);
    e.reset(Some(&[2]), None).unwrap();
    let field = observation::index(0, AxisField::PreviousAction);
    let mut seen = Vec::new();
    for a in [1.0, 1.0, 3.0, 1.0, 1.0, -0.5] {
        e.step(&[a, 0.0]).unwrap();
        seen.push(e.obs()[field]);
    }
    // Increments of 0.25 (the 3.0 is clipped to 1), the command saturating at 1.
    assert_eq!(seen, [0.25, 0.5, 0.75, 1.0, 1.0, 0.875]);
    // The effort penalty weighs the applied voltage: at zero increment the command holds.
    e.step(&[0.0, 0.0]).unwrap();
    assert_eq!(e.obs()[field], 0.875);
}

#[test]
fn integral_error_sums_the_observed_error_and_restarts_with_the_episode() {
    let s = options(&[("integral_error", toml::Value::Boolean(true))]);
    let mut e = env(s.clone(), 1, 1, AutoresetMode::NextStep);
    e.reset(Some(&[2]), None).unwrap();
    assert_eq!(e.obs_dim(), observation::BASE_DIM + 2);
    let at = observation::Layout::default().integral_error(1);
    assert_eq!(e.obs()[at], 0.0);
    let mut sum = 0.0;
    for k in 0..500 {
        e.step(&actions(1, k)).unwrap();
        if e.ended()[0] {
            break;
        }
        sum += f64::from(e.obs()[observation::index(1, AxisField::RateError)]) * 1e-3;
        assert!(
            (f64::from(e.obs()[at]) - sum).abs() < 1e-6 * (1.0 + sum.abs()),
            "step {k}"
        );
    }
    assert!(sum.abs() > 1e-3);
    // The episode ended (500 steps): the step after restarts the integral.
    e.step(&[0.0, 0.0]).unwrap();
    assert_eq!(e.obs()[at], 0.0);
}

#[test]
fn residual_adrc_with_zero_action_is_the_adrc_policy_and_its_observer_sees_the_applied_voltage() {
    use gimbal_core::control::adrc::AdrcPolicy;
    let residual = options(&[
        ("residual", str_value("adrc")),
        ("residual_scale", toml::Value::Float(1.0)),
    ]);
    let plain = options(&[]);
    let adrc = residual.residual_adrc_controller();
    let mut policy = AdrcPolicy::new(adrc, 1, observation::BASE_DIM).unwrap();
    let mut a = env(plain.clone(), 1, 1, AutoresetMode::NextStep);
    a.reset(Some(&[9]), None).unwrap();
    let by_policy = drive(&mut a, 400, |obs| {
        let mut out = [0.0; 2];
        policy.act(obs, 1e-3, &mut out).unwrap();
        out
    });
    let mut b = env(residual.clone(), 1, 1, AutoresetMode::NextStep);
    b.reset(Some(&[9]), None).unwrap();
    // The same volts act; the policy's observer keeps its own u, the residual's the
    // applied u / u_max * u_max: equal up to the rounding of that round trip.
    for (x, y) in by_policy.iter().zip(&drive(&mut b, 400, |_| [0.0; 2])) {
        assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    }
    // With a residual, the observer predicts with the voltage applied: the same as the law
    // run by hand with its previous voltage replaced by the applied one.
    use gimbal_core::law::adrc::AdrcState;
    use gimbal_core::task::observation::index;
    let mut states = [AdrcState::default(); 2];
    let mut c = env(plain, 1, 1, AutoresetMode::NextStep);
    c.reset(Some(&[9]), None).unwrap();
    let by_hand = drive(&mut c, 400, |obs| {
        let mut out = [0.0; 2];
        for (axis, (state, o)) in states.iter_mut().zip(&mut out).enumerate() {
            let rate = f64::from(obs[index(axis, AxisField::Rate)]);
            let reference = f64::from(obs[index(axis, AxisField::Reference)]);
            let u = adrc.voltage(state, rate, reference, 1e-3);
            let applied = (u * (1.0 / adrc.u_max) + 1.0 * 0.3).clamp(-1.0, 1.0);
            state.previous_voltage = applied * adrc.u_max;
            *o = applied;
        }
        out
    });
    b.reset(Some(&[9]), None).unwrap();
    let by_residual = drive(&mut b, 400, |_| [0.3, 0.3]);
    assert_eq!(by_hand, by_residual);
}
