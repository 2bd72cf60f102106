//! PID's secant correction on the coupled gimbal: the yaw loop's gain falls as cos θ with
//! the elevation θ, and the correction restores it.

use gimbal_core::control::pid::PidParams;
use gimbal_core::eval::rollout::{rollout, Controller, RolloutOptions, Trace};
use gimbal_core::task::observation::elevation;
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Parallelism, AXES};

/// coupled-sine-dr with a 0.2 rad/s cosine reference (the elevation swings only ±0.064 rad
/// around its start) started at `theta` rad.
fn scenario(theta: f64) -> Scenario {
    let text = std::fs::read_to_string(format!(
        "{}/../../envs/coupled-sine-dr.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let over = [
        ("elevation", toml::Value::Float(theta)),
        ("reference_amplitude", toml::Value::Float(0.2)),
        (
            "reference_phase",
            toml::Value::Float(std::f64::consts::FRAC_PI_2),
        ),
        ("episode_seconds", toml::Value::Float(2.0)),
    ]
    .map(|(k, v)| (k.to_string(), v));
    Scenario::parse(&text, &over).unwrap()
}

fn run(theta: f64, secant_limit: f64) -> Trace {
    let pid = Controller::Pid(vec![PidParams {
        secant_limit,
        ..PidParams::default()
    }]);
    let p = Parallelism::new(Some(1)).unwrap();
    rollout(scenario(theta), 40, p, 3, &pid, &RolloutOptions::default()).unwrap()
}

/// Mean |e1| of `axis` over every instance and sample, rad/s.
fn mean_abs_error(t: &Trace, axis: usize) -> f64 {
    let e: Vec<f64> = t
        .rate_error
        .iter()
        .skip(axis)
        .step_by(AXES)
        .map(|e| e.abs())
        .collect();
    e.iter().sum::<f64>() / e.len() as f64
}

#[test]
fn the_correction_cuts_the_yaw_error_at_high_elevation() {
    let theta = 75f64.to_radians(); // sec θ ≈ 3.9
    let (plain, corrected) = (run(theta, 0.0), run(theta, 6.0));
    let (yaw_plain, yaw_corrected) = (mean_abs_error(&plain, 1), mean_abs_error(&corrected, 1));
    assert!(
        yaw_corrected < 0.7 * yaw_plain,
        "yaw mean |e|: {yaw_plain} without, {yaw_corrected} with the correction"
    );
    // Pitch runs the same law on the same draws: only the coupling through yaw differs.
    let (pitch_plain, pitch_corrected) = (mean_abs_error(&plain, 0), mean_abs_error(&corrected, 0));
    assert!(
        (pitch_corrected / pitch_plain - 1.0).abs() < 0.2,
        "{pitch_plain} {pitch_corrected}"
    );
    // Near θ = 0 sec θ ≈ 1: the correction changes almost nothing.
    let (a, b) = (run(0.0, 0.0), run(0.0, 6.0));
    let (low_plain, low_corrected) = (mean_abs_error(&a, 1), mean_abs_error(&b, 1));
    assert!(
        (low_corrected / low_plain - 1.0).abs() < 0.02,
        "{low_plain} {low_corrected}"
    );
}

#[test]
fn the_coupled_observation_ends_with_the_elevation() {
    let s = scenario(0.6);
    let d = s.obs_dim();
    assert_eq!(s.field_names()[elevation(d)], "elevation");
    let mut env = gimbal_core::task::env::EnvBatch::new(
        s,
        1,
        Parallelism::new(Some(1)).unwrap(),
        gimbal_core::task::env::AutoresetMode::NextStep,
        0,
    )
    .unwrap();
    env.reset(None, None).unwrap();
    assert_eq!(env.obs()[elevation(d)], 0.6f32);
    for _ in 0..50 {
        env.step(&[0.3, 0.0]).unwrap();
        let theta = env.sim().gimbal().unwrap().angle()[0];
        assert_eq!(env.obs()[elevation(d)], theta as f32);
    }
}

#[test]
fn the_correction_needs_the_coupled_model() {
    let text = "episode_seconds = 0.1";
    let pid = Controller::Pid(vec![PidParams {
        secant_limit: 4.0,
        ..PidParams::default()
    }]);
    let p = Parallelism::new(Some(1)).unwrap();
    let err = rollout(
        Scenario::parse(text, &[]).unwrap(),
        2,
        p,
        0,
        &pid,
        &RolloutOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("coupling"), "{err}");
}
