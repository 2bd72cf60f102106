//! Determinism: an instance's trajectory is a function of its own seed,
//! parameters and inputs only, bit for bit, whatever the thread count (1, 2, 7) and the
//! chunking. Chunks are formed by `Parallelism::chunk_len(n)` (at least 256 instances,
//! about four per thread), which is not a user knob, so the chunking is varied through
//! the batch size: instance i of a batch of 300, 1000 or 2100 instances sits in a
//! different chunk, at a different offset, for every (size, threads) pair here, and must
//! still give the same bits. Different seeds must give different runs.

use gimbal_core::control::adrc::AdrcParams;
use gimbal_core::control::pid::PidParams;
use gimbal_core::control::pid_ff::PidFfParams;
use gimbal_core::control::ppc::PpcParams;
use gimbal_core::eval::rollout::{rollout, Controller, RolloutOptions, Trace};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism, AXES};

const SIZES: [usize; 3] = [300, 1000, 2100];
const THREADS: [usize; 3] = [1, 2, 7];
/// Instances compared across every configuration (all exist in the smallest batch).
const WATCHED: [usize; 6] = [0, 1, 137, 255, 256, 299];

const SCENARIO: &str = r#"
perturbation = 0.5
reference = "sine"
reference_frequency = 2.0
disturbance_amplitude = { min = 0.5, max = 1.5 }
disturbance_omega = { min = 1.0, max = 6.0 }
disturbance_phase = { min = -3.0, max = 3.0 }
gyro_noise = 0.002
episode_seconds = 0.1
"#;

fn scenario() -> Scenario {
    Scenario::parse(SCENARIO, &[]).unwrap()
}

/// The scenario with the privileged observation (the carrier rate PID-FF reads).
fn privileged() -> Scenario {
    Scenario::parse(&format!("{SCENARIO}\nprivileged = true"), &[]).unwrap()
}

fn chunkings() -> impl Iterator<Item = (usize, usize)> {
    SIZES
        .into_iter()
        .flat_map(|n| THREADS.into_iter().map(move |t| (n, t)))
}

#[test]
fn chunk_boundaries_really_differ_between_the_configurations() {
    // Where instance 299 sits: (chunk index, offset in its chunk).
    let mut places = std::collections::HashSet::new();
    let mut lens = std::collections::HashSet::new();
    for (n, t) in chunkings() {
        let len = Parallelism::new(Some(t)).unwrap().chunk_len(n);
        lens.insert(len);
        places.insert((299 / len, 299 % len));
    }
    assert!(lens.len() >= 3 && places.len() >= 3, "{lens:?} {places:?}");
}

/// Per watched instance: its rate and torque bits over 250 steps of a raw batch with
/// per-instance perturbation, disturbance and voltages (all keyed by the instance index).
fn raw_batch(n: usize, threads: usize, seed: u64) -> Vec<Vec<u64>> {
    let mut b = Batch::new(n, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
    b.perturb(0.5, seed, &vec![0; n], None).unwrap();
    let draw = |what: u64, i: usize| uniform(seed, &[what, i as u64]);
    let amp: Vec<f64> = (0..n * AXES).map(|i| draw(1, i)).collect();
    let omega: Vec<f64> = (0..n * AXES).map(|i| 1.0 + 5.0 * draw(2, i)).collect();
    let phase: Vec<f64> = (0..n * AXES).map(|i| 6.0 * draw(3, i) - 3.0).collect();
    b.set_disturbance(&amp, &omega, &phase, 1).unwrap();
    b.set_voltage_limit(Some(10.0)).unwrap();
    let mut out = vec![Vec::new(); WATCHED.len()];
    for k in 0..250u64 {
        let v: Vec<f64> = (0..n * AXES)
            .map(|i| 16.0 * uniform(seed, &[9, k, i as u64]) - 8.0)
            .collect();
        b.step(&v).unwrap();
        if k % 50 == 49 {
            let mask: Vec<bool> = (0..n).map(|i| draw(4 + k, i) < 0.3).collect();
            b.reset(Some(&mask)).unwrap();
        }
        for (o, &i) in out.iter_mut().zip(&WATCHED) {
            for j in i * AXES..(i + 1) * AXES {
                o.push(b.rate()[j].to_bits());
                o.push(b.torque()[j].to_bits());
                o.push(b.relative_rate()[j].to_bits());
            }
            o.push(b.time()[i].to_bits());
        }
    }
    out
}

#[test]
fn raw_batch_is_bitwise_identical_for_any_threads_and_chunking() {
    let reference = raw_batch(300, 1, 3);
    for (n, t) in chunkings() {
        assert!(raw_batch(n, t, 3) == reference, "batch of {n}, {t} threads");
    }
    assert!(
        raw_batch(300, 2, 4) != reference,
        "another seed gave the same run"
    );
}

/// Per watched instance: its observations and rewards over 250 steps (two and a half
/// episodes with autoresets, random partial resets) of the task batch.
fn task_batch(n: usize, threads: usize, seed: u64, mode: AutoresetMode) -> Vec<Vec<u32>> {
    let p = Parallelism::new(Some(threads)).unwrap();
    let mut e = EnvBatch::new(scenario(), n, p, mode, seed).unwrap();
    e.reset(None, None).unwrap();
    let d = e.obs_dim();
    let mut out = vec![Vec::new(); WATCHED.len()];
    for k in 0..250u64 {
        let a: Vec<f64> = (0..n * AXES)
            .map(|i| 2.4 * uniform(seed, &[k, i as u64]) - 1.2)
            .collect();
        e.step(&a).unwrap();
        if k == 120 {
            let mask: Vec<bool> = (0..n).map(|i| i % 3 == 1).collect();
            e.reset(None, Some(&mask)).unwrap();
        }
        for (o, &i) in out.iter_mut().zip(&WATCHED) {
            o.extend(e.obs()[i * d..(i + 1) * d].iter().map(|x| x.to_bits()));
            o.push((e.reward()[i] as f32).to_bits());
            o.push(e.ended()[i] as u32);
        }
    }
    out
}

#[test]
fn task_batch_is_bitwise_identical_for_any_threads_and_chunking() {
    for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
        let reference = task_batch(300, 1, 10, mode);
        for (n, t) in chunkings() {
            assert!(task_batch(n, t, 10, mode) == reference, "{mode:?} {n} {t}");
        }
        assert!(task_batch(300, 7, 11, mode) != reference, "{mode:?}: seeds");
    }
}

fn watched(trace: &Trace) -> Vec<u64> {
    let (t, n) = (trace.steps, trace.num_envs);
    let mut out = Vec::new();
    for &i in &WATCHED {
        for k in 0..t {
            for a in 0..AXES {
                let j = (k * n + i) * AXES + a;
                out.push(trace.rate[j].to_bits());
                out.push(trace.torque[j].to_bits());
                out.push(trace.voltage[j].to_bits());
                out.push(trace.carrier_rate[j].to_bits());
            }
            out.push(trace.time[k * n + i].to_bits());
        }
    }
    out
}

#[test]
fn rollouts_of_every_policy_are_bitwise_identical_for_any_threads_and_chunking() {
    for (controller, scenario) in [
        (Controller::Ppc(vec![PpcParams::default()]), scenario()),
        (Controller::Pid(vec![PidParams::default()]), scenario()),
        (Controller::Adrc(vec![AdrcParams::default()]), scenario()),
        (
            Controller::PidFf(vec![PidFfParams::default()]),
            privileged(),
        ),
    ] {
        let run = |n: usize, t: usize, seed: u64| {
            let p = Parallelism::new(Some(t)).unwrap();
            let opts = RolloutOptions::default();
            watched(&rollout(scenario.clone(), n, p, seed, &controller, &opts).unwrap())
        };
        let reference = run(300, 1, 21);
        for (n, t) in chunkings() {
            assert!(run(n, t, 21) == reference, "{n} instances, {t} threads");
        }
        assert!(
            run(300, 2, 22) != reference,
            "another seed gave the same rollout"
        );
    }
}

/// Every output of the task (observations, rewards, voltages, end flags) over 120 steps
/// (two episode ends) with the actions `actions(k)` of each step.
fn task_outputs<A: Copy + Into<f64> + Sync>(
    scenario: &Scenario,
    threads: usize,
    mode: AutoresetMode,
    actions: impl Fn(u64) -> Vec<A>,
) -> Vec<u64> {
    let n = 700;
    let p = Parallelism::new(Some(threads)).unwrap();
    let mut e = EnvBatch::new(scenario.clone(), n, p, mode, 5).unwrap();
    e.reset(None, None).unwrap();
    let mut out = Vec::new();
    for k in 0..120 {
        let a = actions(k);
        assert_eq!(a.len(), n * AXES);
        e.step(&a).unwrap();
        out.extend(e.obs().iter().map(|x| u64::from(x.to_bits())));
        out.extend(e.reward().iter().map(|x| x.to_bits()));
        out.extend(e.voltage().iter().map(|x| x.to_bits()));
        out.extend(e.ended().iter().map(|&x| u64::from(x)));
    }
    out
}

#[test]
fn f32_actions_give_the_bits_of_the_same_values_as_f64_for_any_threads() {
    // 700 instances are three chunks with 2 or 3 threads; each option of the action pass
    // keeps state across steps (command, PID, amplifier), so a chunk that saw another
    // chunk's actions, or a value widened differently, would show.
    let decoupled = "perturbation = 0.5\nepisode_seconds = 0.05\n";
    let options = [
        format!("{decoupled}reference = \"sine\""),
        format!("{decoupled}action_mode = \"increment\"\nincrement_scale = 0.3"),
        format!(
            "{decoupled}residual = \"pid\"\nresidual_scale = 0.3\n\
             amplifier_dead_zone = 0.4\namplifier_slew_rate = 3000.0"
        ),
        "coupling = \"gimbal\"\ncarrier_amplitude = [0.3, 0.2, 0.3]\nelevation = 0.7\n\
         perturbation = 0.5\nepisode_seconds = 0.05"
            .to_string(),
    ];
    let f32_actions = |k: u64| -> Vec<f32> {
        (0..700 * AXES as u64)
            .map(|i| (2.4 * uniform(8, &[k, i]) - 1.2) as f32)
            .collect()
    };
    for text in &options {
        let s = Scenario::parse(text, &[]).unwrap();
        for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
            let widened = |k| f32_actions(k).into_iter().map(f64::from).collect();
            let reference = task_outputs(&s, 1, mode, widened);
            for threads in [1, 2, 3] {
                let got = task_outputs(&s, threads, mode, f32_actions);
                assert!(got == reference, "{text}, {mode:?}, {threads} threads");
            }
            // The comparison sees the actions' last bits: unrounded f64 actions differ.
            let unrounded = |k| (0..1400).map(|i| 2.4 * uniform(8, &[k, i]) - 1.2).collect();
            assert!(task_outputs(&s, 2, mode, unrounded) != reference, "{text}");
        }
    }
}
