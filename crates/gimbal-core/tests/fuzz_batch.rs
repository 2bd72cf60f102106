//! Property tests ("fuzzing") of the batch step: random sequences of
//! steps, resets, perturbations, parameter changes and disturbances, valid and not, on
//! the raw batch and on the task batch. Never a panic; a refused call changes nothing;
//! with fault containment the state is always finite and within bounds; instances never
//! influence each other.
//!
//! Bounded for `make test` (a few seconds); for a long run set PROPTEST_CASES, e.g.
//! `PROPTEST_CASES=20000 cargo test --release -p gimbal-core --test fuzz_batch`.

use gimbal_core::physics::faults::{contain_faults, STATE_BOUND};
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism, ParamScale, PlantParams, AXES};
use proptest::prelude::*;

const N: usize = 5;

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

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -20.0..20.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
        1 => Just(1e300),
        1 => Just(0.0),
    ]
}

fn values(len: usize) -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        4 => prop::collection::vec(value(), len),
        1 => prop::collection::vec(value(), 0..2 * len + 2),
    ]
}

#[derive(Debug, Clone)]
enum Op {
    Step(Vec<f64>, u8),
    Reset(Option<Vec<bool>>),
    Perturb(f64, u64, Option<Vec<bool>>),
    Scale(usize, Vec<f64>),
    Plant(usize, usize, f64),
    Disturbance(Vec<f64>, Vec<f64>, Vec<f64>, usize),
    VoltageLimit(Option<f64>),
}

fn mask() -> impl Strategy<Value = Option<Vec<bool>>> {
    prop_oneof![
        Just(None),
        prop::collection::vec(any::<bool>(), N).prop_map(Some),
        prop::collection::vec(any::<bool>(), 0..N + 3).prop_map(Some),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => (values(N * AXES), 1..6u8).prop_map(|(v, k)| Op::Step(v, k)),
        2 => mask().prop_map(Op::Reset),
        1 => (-0.5..1.5f64, any::<u64>(), mask()).prop_map(|(p, s, m)| Op::Perturb(p, s, m)),
        2 => (0..3usize, values(N * AXES)).prop_map(|(w, v)| Op::Scale(w, v)),
        2 => (0..3usize, 0..11usize, value()).prop_map(|(a, s, v)| Op::Plant(a, s, v)),
        1 => (0..3usize).prop_flat_map(|k| {
            let len = N * AXES * k;
            (values(len), values(len), values(len), Just(k))
        })
        .prop_map(|(a, o, p, k)| Op::Disturbance(a, o, p, k)),
        1 => prop::option::of(value()).prop_map(Op::VoltageLimit),
    ]
}

type Snapshot = Vec<u64>;

fn snapshot(b: &Batch) -> Snapshot {
    let mut s: Vec<u64> = [b.rate(), b.torque(), b.relative_rate(), b.time()]
        .iter()
        .flat_map(|x| x.iter().map(|v| v.to_bits()))
        .collect();
    for w in ParamScale::ALL {
        s.extend(b.param_scale(w).iter().map(|v| v.to_bits()));
    }
    for axis in 0..AXES {
        s.extend(
            b.plant_params(axis)
                .unwrap()
                .values()
                .iter()
                .map(|(_, v)| v.to_bits()),
        );
    }
    s.push(b.voltage_limit().map_or(0, f64::to_bits));
    s
}

fn apply(b: &mut Batch, faults: &mut [bool], op: &Op) -> gimbal_core::Result<()> {
    match op {
        Op::Step(v, k) => {
            for _ in 0..*k {
                b.step(v)?;
                contain_faults(b, faults)?;
            }
            Ok(())
        }
        Op::Reset(m) => b.reset(m.as_deref()),
        Op::Perturb(p, s, m) => b.perturb(*p, *s, &[0; N], m.as_deref()),
        Op::Scale(w, v) => b.set_param_scale(ParamScale::ALL[*w], v),
        Op::Plant(axis, symbol, value) => {
            let mut p = b.plant_params((*axis).min(AXES - 1))?;
            let name = PlantParams::default().values()[*symbol % 10].0;
            p.set(name, *value)?;
            b.set_plant_params(*axis, p)
        }
        Op::Disturbance(a, o, p, k) => b.set_disturbance(a, o, p, *k),
        Op::VoltageLimit(l) => b.set_voltage_limit(*l),
    }
}

proptest! {
    #![proptest_config(cases(64))]

    #[test]
    fn random_call_sequences_never_panic_and_refusals_change_nothing(
        ops in prop::collection::vec(op(), 1..25),
        threads in 1..3usize,
    ) {
        let mut b = Batch::new(N, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
        let mut faults = vec![false; N];
        for op in &ops {
            let before = snapshot(&b);
            let multi_step = matches!(op, Op::Step(_, k) if *k > 1);
            if apply(&mut b, &mut faults, op).is_err() && !multi_step {
                prop_assert_eq!(&before, &snapshot(&b), "{:?}", op);
            }
            prop_assert!(b.rate().iter().chain(b.torque()).all(|x| x.abs() < STATE_BOUND));
            prop_assert!(b.time().iter().all(|t| t.is_finite() && *t >= 0.0));
            prop_assert!(b.friction_mode().iter().all(|m| (-1..=1).contains(m)));
        }
    }

    #[test]
    fn an_instance_never_influences_another(
        steps in prop::collection::vec(prop::collection::vec(-12.0..12.0f64, AXES), 1..30),
        others in prop::collection::vec(-12.0..12.0f64, AXES * (N - 1)),
        // (1e300 makes instance 0 fault and take the integrator's maximum substeps.)
        scale in prop_oneof![6 => 0.2..5.0f64, 1 => Just(1e300)],
        threads in 1..4usize,
    ) {
        // Instance 0 gets arbitrary voltages and multiplier; the rest a fixed input. The
        // rest must not notice.
        let run = |own: bool| {
            let mut b = Batch::new(N, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
            b.perturb(0.5, 17, &[0; N], None).unwrap();
            let mut s = b.param_scale(ParamScale::BackEmf).to_vec();
            if own {
                s[0] = scale;
            }
            b.set_param_scale(ParamScale::BackEmf, &s).unwrap();
            let mut faults = vec![false; N];
            let mut out: Vec<Vec<u64>> = Vec::new();
            for v in &steps {
                let mut u = vec![0.0; AXES];
                if own {
                    u.copy_from_slice(v);
                }
                u.extend_from_slice(&others);
                b.step(&u).unwrap();
                contain_faults(&mut b, &mut faults).unwrap();
                out.push(b.rate()[AXES..].iter().chain(&b.torque()[AXES..]).map(|x| x.to_bits()).collect());
            }
            out
        };
        prop_assert_eq!(run(true), run(false));
    }

    #[test]
    fn task_batch_sequences_never_panic(
        ops in prop::collection::vec(
            prop_oneof![
                3 => values(N * AXES).prop_map(|a| (0u8, a, None, None)),
                1 => (mask(), prop::option::of(prop::collection::vec(any::<u64>(), N)))
                    .prop_map(|(m, s)| (1u8, Vec::new(), m, s)),
            ],
            1..40,
        ),
        same_step in any::<bool>(),
        u_max in prop_oneof![Just(10.0), Just(1e300)],
    ) {
        let text = format!(
            "perturbation = 0.5\ndisturbance_amplitude = 1.0\ndisturbance_omega = 3.0\n\
             episode_seconds = 0.01\ngyro_noise = 0.01\nu_max = {u_max:e}\n"
        );
        let s = Scenario::parse(&text, &[]).unwrap();
        let mode = if same_step { AutoresetMode::SameStep } else { AutoresetMode::NextStep };
        let mut e = EnvBatch::new(s, N, Parallelism::sequential(), mode, 3).unwrap();
        e.reset(None, None).unwrap();
        for (kind, actions, m, seeds) in &ops {
            let before: Vec<u32> = e.obs().iter().map(|x| x.to_bits()).collect();
            let result = if *kind == 0 {
                e.step(actions)
            } else {
                e.reset(seeds.as_deref(), m.as_deref())
            };
            if result.is_err() {
                let after: Vec<u32> = e.obs().iter().map(|x| x.to_bits()).collect();
                prop_assert_eq!(before, after);
            }
            for env in 0..N {
                let r = e.reward()[env];
                prop_assert!(r.is_finite() && (-1.0..=1.0).contains(&r), "reward {}", r);
                prop_assert!(!e.numerical_fault()[env] || e.truncated()[env]);
            }
        }
    }
}
