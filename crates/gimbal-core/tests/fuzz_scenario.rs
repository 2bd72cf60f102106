//! Property tests ("fuzzing") of the scenario parser: any text and any
//! override either parses into a scenario that validates and runs, or is refused with an
//! error; never a panic.
//!
//! Bounded for `make test` (a few seconds); for a long run set PROPTEST_CASES, e.g.
//! `PROPTEST_CASES=100000 cargo test --release -p gimbal-core --test fuzz_scenario`.

use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::{Scenario, SCENARIO_KEYS};
use gimbal_core::{GimbalError, Parallelism, AXES};
use proptest::prelude::*;

fn cases(default: u32) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

const SYMBOLS: [&str; 11] = [
    "J_L", "C_m", "L_a", "R_a", "k_PWM", "C_e", "F_c", "F_s", "B_v", "v_s", "J",
];

fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        -10.0..10.0f64,
        0.0..1.0f64,
        Just(0.0),
        Just(-0.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e300),
        Just(1e-300),
        Just(f64::MIN_POSITIVE),
    ]
}

/// A TOML value of any type, floats weighted towards the interesting ones.
fn value() -> impl Strategy<Value = toml::Value> {
    let leaf = prop_oneof![
        4 => float().prop_map(toml::Value::Float),
        1 => any::<i64>().prop_map(toml::Value::Integer),
        1 => any::<bool>().prop_map(toml::Value::Boolean),
        1 => prop_oneof![
            Just("step"), Just("sine"), Just("envelope"), Just("tracking"), Just("x"), Just("")
        ]
        .prop_map(|s| toml::Value::String(s.into())),
    ];
    leaf.prop_recursive(2, 8, 3, |inner| {
        prop_oneof![
            (float(), float()).prop_map(|(a, b)| {
                let mut t = toml::Table::new();
                t.insert("min".into(), toml::Value::Float(a));
                t.insert("max".into(), toml::Value::Float(b));
                toml::Value::Table(t)
            }),
            prop::collection::vec(inner, 0..3).prop_map(toml::Value::Array),
        ]
    })
}

fn key() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => prop::sample::select(SCENARIO_KEYS.to_vec()).prop_map(String::from),
        3 => (prop::sample::select(vec!["pitch", "yaw", "roll"]), prop::sample::select(SYMBOLS.to_vec()))
            .prop_map(|(a, s)| format!("{a}.{s}")),
        1 => "[a-z_]{1,12}",
    ]
}

/// What a valid scenario must satisfy, and a few steps of it must do.
fn check_valid(s: Scenario) {
    s.validate().expect("a parsed scenario validates");
    assert!(s.u_max.is_finite() && s.u_max > 0.0);
    assert!(s.dt.is_finite() && s.dt > 0.0);
    assert!((0.0..1.0).contains(&s.perturbation));
    assert!(s.episode_steps() >= 1);
    // Keep a fuzz case cheap: huge periods make the integrator take its maximum
    // substeps, which is correct but slow.
    if s.dt > 0.1 {
        return;
    }
    let p = Parallelism::sequential();
    let mut e = EnvBatch::new(s, 2, p, AutoresetMode::SameStep, 1).expect("a valid scenario runs");
    e.reset(None, None).unwrap();
    for k in 0..5 {
        let a = [1.0, -1.0, 0.3 * k as f64, 2.0];
        e.step(&a).unwrap();
        assert!(e.reward().iter().all(|r| r.is_finite()));
        assert!(e.cost().iter().all(|c| (0.0..=AXES as f64).contains(c)));
        for env in 0..2 {
            let faulted = e.numerical_fault()[env];
            assert!(!faulted || e.truncated()[env]);
        }
    }
}

proptest! {
    #![proptest_config(cases(256))]

    #[test]
    fn any_text_parses_or_is_refused(text in "\\PC{0,200}") {
        match Scenario::parse(&text, &[]) {
            Ok(s) => check_valid(s),
            Err(e) => { let _ = e.to_string(); }
        }
    }

    #[test]
    fn toml_shaped_text_parses_or_is_refused(
        lines in prop::collection::vec((key(), "[ -~]{0,12}"), 0..6),
    ) {
        let text: String = lines.iter().map(|(k, v)| format!("{k} = {v}\n")).collect();
        match Scenario::parse(&text, &[]) {
            Ok(s) => check_valid(s),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn any_overrides_parse_or_are_refused(
        pairs in prop::collection::vec((key(), value()), 0..6),
    ) {
        match Scenario::parse("", &pairs) {
            Ok(s) => check_valid(s),
            Err(e) => {
                let named = match &e {
                    GimbalError::Scenario(m) | GimbalError::OutOfRange { message: m, .. } => !m.is_empty(),
                    GimbalError::UnknownName { name, .. } => !name.is_empty(),
                    other => panic!("unexpected error kind {other:?}"),
                };
                prop_assert!(named, "{e}");
            }
        }
    }
}
