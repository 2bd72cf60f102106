//! The observation options `relative_rate`, `adrc_states` and `history`: what each field
//! holds, checked against the simulator, the ADRC law run by hand and the observations
//! before it, under all three autoreset modes.

use gimbal_core::law::adrc::AdrcState;
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::observation::{self, AxisField, HISTORY_BLOCK};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::task::sensor::GyroFilter;
use gimbal_core::Parallelism;

const AXES: usize = 2;

/// The paper's step task with a carrier disturbance and drawn multipliers, short episodes.
const BASE: &str = r#"
disturbance_amplitude = 1.0
disturbance_omega = 3.0
disturbance_phase = -0.5
perturbation = 0.5
episode_seconds = 0.05
"#;

fn scenario(extra: &str) -> Scenario {
    Scenario::parse(&format!("{BASE}\n{extra}"), &[]).unwrap()
}

fn env(s: Scenario, n: usize, mode: AutoresetMode) -> EnvBatch {
    let mut e = EnvBatch::new(s, n, Parallelism::new(Some(2)).unwrap(), mode, 0).unwrap();
    e.reset(Some(&(5..5 + n as u64).collect::<Vec<_>>()), None)
        .unwrap();
    e
}

/// Deterministic pseudo-random actions in [-1.2, 1.2].
fn actions(n: usize, k: u64) -> Vec<f64> {
    (0..2 * n as u64)
        .map(|i| 2.4 * uniform(77, &[k, i]) - 1.2)
        .collect()
}

#[test]
fn the_ideal_relative_rate_is_x1_plus_w_and_its_noise_changes_no_other_draw() {
    let s = scenario("relative_rate = true\nprivileged = true\ngyro_noise = 0.01");
    let layout = s.obs_layout();
    let mut e = env(s, 3, AutoresetMode::SameStep);
    let d = e.obs_dim();
    for k in 0..120 {
        e.step(&actions(3, k)).unwrap();
        for i in 0..3 {
            let o = &e.obs()[i * d..(i + 1) * d];
            for axis in 0..AXES {
                let at = AXES * i + axis;
                let v = o[layout.relative_rate(axis)];
                // Ended rows hold the next episode's first observation (same-step).
                assert_eq!(v, e.sim().relative_rate()[at] as f32, "step {k}");
                // The privileged w and the true rate add up to it (up to f32 rounding).
                let w = f64::from(o[observation::carrier_rate(axis)]);
                let x1 = e.sim().rate()[at];
                assert!((f64::from(v) - (x1 + w)).abs() <= 1e-6 * (1.0 + x1.abs() + w.abs()));
            }
        }
    }
    // Its noise has a stream of its own: every other field keeps its bits.
    let common = |extra: &str| {
        let s = scenario(&format!("gyro_noise = 0.01\n{extra}"));
        let mut e = env(s, 2, AutoresetMode::SameStep);
        let d = e.obs_dim();
        let mut rows = Vec::new();
        for k in 0..120 {
            e.step(&actions(2, k)).unwrap();
            for i in 0..2 {
                rows.extend_from_slice(&e.obs()[i * d..i * d + observation::BASE_DIM]);
            }
            rows.extend(e.reward().iter().map(|&r| r as f32));
        }
        rows.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    let noisy = "relative_rate = true\nrelative_rate_noise = 0.05";
    assert_eq!(common(""), common(noisy));
}

#[test]
fn the_relative_rate_sensor_is_the_gyros_filter_plus_its_noise() {
    let s =
        scenario("relative_rate = true\nrelative_rate_omega_n = 300.0\nrelative_rate_zeta = 0.5");
    let layout = s.obs_layout();
    let filter = GyroFilter::new(300.0, 0.5, s.dt);
    let mut e = env(s, 1, AutoresetMode::NextStep);
    let mut state = [0, 1].map(|a| GyroFilter::settled(e.sim().relative_rate()[a]));
    let mut lagged = false;
    for k in 0..49 {
        e.step(&actions(1, k)).unwrap();
        for (axis, st) in state.iter_mut().enumerate() {
            let v = e.sim().relative_rate()[axis];
            let y = filter.step(st, v);
            assert_eq!(e.obs()[layout.relative_rate(axis)], y as f32, "step {k}");
            lagged |= (y - v).abs() > 1e-3;
        }
    }
    assert!(lagged, "the filter never lagged");
    // With noise the measurement moves off the truth by about its sd.
    let s = scenario("relative_rate = true\nrelative_rate_noise = 0.02");
    let mut e = env(s.clone(), 1, AutoresetMode::NextStep);
    let mut sq = 0.0;
    for k in 0..40 {
        e.step(&actions(1, k)).unwrap();
        for axis in 0..AXES {
            let v = e.sim().relative_rate()[axis];
            sq += (f64::from(e.obs()[s.obs_layout().relative_rate(axis)]) - v).powi(2);
        }
    }
    let sd = (sq / 80.0).sqrt();
    assert!(sd > 0.012 && sd < 0.03, "{sd}");
}

/// Steps `e` (one instance) `steps` times with `act`, checking after each step that the
/// observation's ADRC states equal `law` run by hand on the observation acted on and the
/// voltage applied. `control`: the law's full sample (the residual ADRC), else its
/// observer alone.
fn check_adrc_states(
    s: &Scenario,
    control: bool,
    steps: u64,
    act: impl Fn(u64) -> [f64; 2],
) -> usize {
    let layout = s.obs_layout();
    let law = s.residual_adrc_controller();
    let mut e = env(s.clone(), 1, AutoresetMode::NextStep);
    let mut by_hand = [AdrcState::default(); AXES];
    let mut checked = 0;
    for k in 0..steps {
        let before = e.obs().to_vec();
        if before[observation::TIME] == 0.0 {
            by_hand = [AdrcState::default(); AXES];
            for axis in 0..AXES {
                for z in 0..3 {
                    assert_eq!(before[layout.adrc_state(axis, z)], 0.0);
                }
            }
        }
        e.step(&act(k)).unwrap();
        if !e.stepped()[0] {
            continue;
        }
        for (axis, st) in by_hand.iter_mut().enumerate() {
            let rate = f64::from(before[observation::index(axis, AxisField::Rate)]);
            if control {
                let reference = f64::from(before[observation::index(axis, AxisField::Reference)]);
                law.voltage(st, rate, reference, s.dt);
            } else {
                law.observe(st, rate, s.dt);
            }
            st.previous_voltage = e.voltage()[axis];
            for z in 0..3 {
                let got = e.obs()[layout.adrc_state(axis, z)];
                assert_eq!(
                    got,
                    st.estimate[z] as f32,
                    "step {k} axis {axis} z{}",
                    z + 1
                );
            }
            checked += 1;
        }
    }
    checked
}

#[test]
fn adrc_states_are_the_residual_adrcs_own_bit_for_bit() {
    let s = scenario("residual = \"adrc\"\nresidual_scale = 0.5\nadrc_states = true");
    let checked = check_adrc_states(&s, true, 130, |k| [(k as f64 * 0.37).sin(), -0.3]);
    assert!(checked > 200, "{checked}");
}

#[test]
fn adrc_states_without_a_residual_adrc_run_its_observer_on_the_applied_voltage() {
    // A residual PID with a slew-limited amplifier: the applied voltage is neither the
    // agent's command nor the PID's.
    let gains = "residual_adrc = { omega_o = 1500.0, omega_c = 150.0, b0 = 30000.0 }";
    let s = scenario(&format!(
        "residual = \"pid\"\nadrc_states = true\n{gains}\namplifier_slew_rate = 3000.0"
    ));
    assert_eq!(s.residual_adrc_controller().omega_o, 1500.0);
    let checked = check_adrc_states(&s, false, 130, |k| [(k as f64 * 0.21).cos(), 0.8]);
    assert!(checked > 200, "{checked}");
    // And with a plain agent (the default gains).
    let s = scenario("adrc_states = true");
    assert!(check_adrc_states(&s, false, 60, |k| actions(1, k).try_into().unwrap()) > 90);
}

/// Checks every step of `e` under `mode`: history block j of each row is block 0..14 of
/// the observation j + 1 steps back within the episode, and the first observation's own
/// fields before that. Returns how many episode ends it crossed.
fn check_history(mode: AutoresetMode) -> usize {
    let k_hist = 3;
    let s = scenario(&format!(
        "history = {k_hist}\nterminate_on_breach = true\nkappa1 = 150.0\nrelative_rate = true"
    ));
    let layout = s.obs_layout();
    let n = 4;
    let mut e = env(s, n, mode);
    let d = e.obs_dim();
    let block = |row: &[f32]| row[..HISTORY_BLOCK].to_vec();
    // Per instance, the blocks of its episode so far, the latest last.
    let mut past: Vec<Vec<Vec<f32>>> = (0..n).map(|i| vec![block(&e.obs()[i * d..])]).collect();
    let check = |row: &[f32], episode: &[Vec<f32>], what: &str| {
        for j in 0..k_hist {
            let h = layout.history(j);
            // The observation j + 1 steps back, or the episode's first.
            let back = episode.len().saturating_sub(j + 2);
            let expected = if episode.len() >= j + 2 {
                &episode[back]
            } else {
                &episode[0]
            };
            assert_eq!(
                &row[h..h + HISTORY_BLOCK],
                &expected[..],
                "{what} block {j}"
            );
        }
    };
    for (row, episode) in e.obs().chunks_exact(d).zip(&past) {
        check(row, episode, "reset");
    }
    let mut ends = 0;
    for k in 0..150 {
        e.step(&actions(n, k)).unwrap();
        for (i, episode) in past.iter_mut().enumerate() {
            let row = &e.obs()[i * d..(i + 1) * d];
            if !e.stepped()[i] {
                // Next-step autoreset restarted it: a first observation.
                *episode = vec![block(row)];
                check(row, episode, "restart");
                continue;
            }
            if mode == AutoresetMode::SameStep && e.ended()[i] {
                let fin = &e.final_obs()[i * d..(i + 1) * d];
                episode.push(block(fin));
                check(fin, episode, &format!("final obs, step {k}"));
                *episode = vec![block(row)];
                check(row, episode, "same-step restart");
                ends += 1;
                continue;
            }
            episode.push(block(row));
            check(row, episode, &format!("step {k} env {i}"));
            ends += usize::from(e.ended()[i]);
        }
        if mode == AutoresetMode::Disabled && e.ended().contains(&true) {
            let mask = e.ended().to_vec();
            e.reset(None, Some(&mask)).unwrap();
            for i in (0..n).filter(|&i| mask[i]) {
                past[i] = vec![block(&e.obs()[i * d..])];
                check(&e.obs()[i * d..(i + 1) * d], &past[i], "masked reset");
            }
        }
    }
    ends
}

#[test]
fn history_shifts_by_exactly_one_step_and_pads_with_the_reset_observation() {
    for mode in [
        AutoresetMode::NextStep,
        AutoresetMode::SameStep,
        AutoresetMode::Disabled,
    ] {
        let ends = check_history(mode);
        assert!(ends >= 8, "{mode:?}: only {ends} episode ends");
    }
}

#[test]
fn bad_values_and_orphan_options_are_refused_naming_the_key() {
    for (text, key) in [
        ("history = -1", "history"),
        ("history = 17", "history"),
        ("history = 2.5", "history"),
        ("history = \"x\"", "history"),
        (
            "relative_rate = true\nrelative_rate_noise = -1.0",
            "relative_rate_noise",
        ),
        (
            "relative_rate = true\nrelative_rate_noise = nan",
            "relative_rate_noise",
        ),
        (
            "relative_rate = true\nrelative_rate_noise = inf",
            "relative_rate_noise",
        ),
        ("relative_rate_noise = 0.1", "relative_rate_noise"),
        (
            "relative_rate = false\nrelative_rate_noise = 0.1",
            "relative_rate_noise",
        ),
        ("relative_rate_omega_n = 300.0", "relative_rate_omega_n"),
        ("relative_rate_zeta = 0.5", "relative_rate_zeta"),
        (
            "relative_rate = true\nrelative_rate_omega_n = 0.0",
            "relative_rate_omega_n",
        ),
        (
            "relative_rate = true\nrelative_rate_omega_n = nan",
            "relative_rate_omega_n",
        ),
        (
            "relative_rate = true\nrelative_rate_omega_n = 1e300",
            "relative_rate_omega_n",
        ),
        (
            "relative_rate = true\nrelative_rate_zeta = 0.5",
            "relative_rate_zeta",
        ),
        (
            "relative_rate = true\nrelative_rate_omega_n = 300.0\nrelative_rate_zeta = 1e9",
            "relative_rate_zeta",
        ),
        ("relative_rate = 1", "relative_rate"),
        ("adrc_states = \"yes\"", "adrc_states"),
        ("residual_adrc = { omega_o = 100.0 }", "residual_adrc"),
        (
            "adrc_states = true\nresidual_adrc = { omega_o = -1.0 }",
            "residual_adrc",
        ),
    ] {
        let err = Scenario::parse(&format!("{BASE}\n{text}"), &[])
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{text}: {err}");
    }
    // The edges are accepted.
    for text in [
        "history = 16",
        "history = 0",
        "relative_rate = true\nrelative_rate_noise = 0.0",
        "adrc_states = true\nresidual_adrc = { omega_o = 900.0 }",
    ] {
        Scenario::parse(&format!("{BASE}\n{text}"), &[]).unwrap();
    }
}
