//! Every SIMD path of the batch kernel gives the same bits: each path this CPU supports
//! is forced in turn (paths it lacks are skipped, with a note on stderr), and a raw
//! batch, the paper-step task under random actions and a stick-slip-heavy batch that
//! crosses a rotor re-synchronization must agree to the bit. The pass counters show that
//! the forced path really ran, so an instruction that rounds differently on one path
//! (a fused multiply-add, say) fails this test instead of hiding behind the default path.
//!
//! The path is process-wide, so this binary holds one test that steps batches; the
//! environment variable is checked in child processes of this binary.

use gimbal_core::physics::perturbation::uniform;
use gimbal_core::physics::simd::{self, SimdPath};
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism, AXES};

/// Rate, torque, relative rate and mode bits of every axis, and every clock.
fn snapshot(b: &Batch, out: &mut Vec<u64>) {
    for i in 0..b.rate().len() {
        out.push(b.rate()[i].to_bits());
        out.push(b.torque()[i].to_bits());
        out.push(b.relative_rate()[i].to_bits());
        out.push(b.friction_mode()[i] as u64);
    }
    out.extend(b.time().iter().map(|t| t.to_bits()));
}

/// 300 perturbed instances, two disturbance components, random ±8 V under a 10 V limit,
/// some steps with a third of the instances held, random partial resets; 2 threads.
fn raw_batch() -> Vec<u64> {
    let (n, k) = (300, 2);
    let mut b = Batch::new(n, 1e-3, Parallelism::new(Some(2)).unwrap()).unwrap();
    b.perturb(0.5, 7, &vec![0; n], None).unwrap();
    let draw = |what: u64, i: usize| uniform(7, &[what, i as u64]);
    let m = n * AXES * k;
    let amp: Vec<f64> = (0..m).map(|i| draw(1, i)).collect();
    let omega: Vec<f64> = (0..m).map(|i| 1.0 + 40.0 * draw(2, i)).collect();
    let phase: Vec<f64> = (0..m).map(|i| 6.0 * draw(3, i) - 3.0).collect();
    b.set_disturbance(&amp, &omega, &phase, k).unwrap();
    b.set_voltage_limit(Some(10.0)).unwrap();
    let mut out = Vec::new();
    for s in 0..300u64 {
        let u: Vec<f64> = (0..n * AXES)
            .map(|i| 16.0 * uniform(7, &[9, s, i as u64]) - 8.0)
            .collect();
        if s % 7 == 3 {
            let held: Vec<bool> = (0..n).map(|e| draw(100 + s, e) > 0.33).collect();
            b.step_active(&u, Some(&held)).unwrap();
        } else {
            b.step(&u).unwrap();
        }
        if s % 50 == 49 {
            let mask: Vec<bool> = (0..n).map(|e| draw(4 + s, e) < 0.3).collect();
            b.reset(Some(&mask)).unwrap();
        }
        snapshot(&b, &mut out);
    }
    out
}

/// The paper-step task (the bench's workload): 400 instances, uniformly random
/// normalized actions, 300 steps; observation, reward, cost, normalized error and flag
/// bits. 1 thread.
fn task() -> Vec<u64> {
    let text = include_str!("../../../envs/paper-step.toml");
    let scenario = Scenario::parse(text, &[]).unwrap();
    let n = 400;
    let p = Parallelism::sequential();
    let mut e = EnvBatch::new(scenario, n, p, AutoresetMode::NextStep, 3).unwrap();
    e.reset(None, None).unwrap();
    let mut out = Vec::new();
    for s in 0..300u64 {
        let a: Vec<f64> = (0..n * AXES)
            .map(|i| 2.0 * uniform(3, &[s, i as u64]) - 1.0)
            .collect();
        e.step(&a).unwrap();
        out.extend(e.obs().iter().map(|x| x.to_bits() as u64));
        let floats = e
            .reward()
            .iter()
            .chain(e.cost())
            .chain(e.normalized_error());
        out.extend(floats.map(|r| r.to_bits()));
        out.extend(e.ended().iter().chain(e.breach()).map(|&d| d as u64));
    }
    out
}

/// 48 instances (one full block and one of 32 axes) driven near break-away with voltages
/// that change sign, on a slow two-component carrier, for 4200 steps: it sticks and
/// slips again and again, and crosses the rotors' re-synchronization at step 4096.
/// Returns the bits and the number of friction mode changes.
fn stick_slip() -> (Vec<u64>, usize) {
    let (n, k) = (48, 2);
    let mut b = Batch::new(n, 1e-3, Parallelism::sequential()).unwrap();
    b.perturb(0.3, 5, &vec![0; n], None).unwrap();
    let m = n * AXES * k;
    let amp: Vec<f64> = (0..m).map(|i| 0.05 * uniform(5, &[1, i as u64])).collect();
    let omega: Vec<f64> = (0..m)
        .map(|i| 2.0 + 20.0 * uniform(5, &[2, i as u64]))
        .collect();
    let phase = vec![0.3; m];
    b.set_disturbance(&amp, &omega, &phase, k).unwrap();
    let mut out = Vec::new();
    let mut changes = 0;
    let mut last = b.friction_mode().to_vec();
    for s in 0..4200u64 {
        let u: Vec<f64> = (0..n * AXES)
            .map(|i| {
                let sign = if (s / 40 + i as u64).is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                };
                sign * (0.6 + 0.8 * uniform(5, &[3, s, i as u64]))
            })
            .collect();
        b.step(&u).unwrap();
        changes += last
            .iter()
            .zip(b.friction_mode())
            .filter(|(a, b)| a != b)
            .count();
        last.copy_from_slice(b.friction_mode());
        if s % 10 == 0 || s > 4090 {
            snapshot(&b, &mut out);
        }
    }
    (out, changes)
}

#[test]
fn every_path_gives_the_same_bits() {
    let mut reference: Option<(SimdPath, [Vec<u64>; 3])> = None;
    let mut compared = 0;
    for path in SimdPath::ALL {
        if !path.supported() {
            eprintln!("skipping the {path} path: this CPU lacks it");
            continue;
        }
        simd::force(Some(path)).unwrap();
        assert_eq!(simd::active(), path);
        let before = simd::passes_run();
        let (raw, task, (slip, changes)) = (raw_batch(), task(), stick_slip());
        let after = simd::passes_run();
        for p in SimdPath::ALL {
            let ran = after[p as usize] - before[p as usize];
            if p == path {
                assert!(ran > 0, "forced {path}: no pass ran on it");
            } else if p != SimdPath::Scalar {
                // (Blocks of fewer than 16 axes run lane by lane on any path.)
                assert_eq!(ran, 0, "forced {path}, yet {ran} passes ran on {p}");
            }
        }
        eprintln!("{path}: {changes} friction mode changes");
        // About 100 per axis: every axis sticks and breaks away again and again.
        assert!(changes > 10_000, "only {changes} friction mode changes");
        match &reference {
            None => reference = Some((path, [raw, task, slip])),
            Some((first, [r, t, s])) => {
                assert!(raw == *r, "raw batch: {path} differs from {first}");
                assert!(task == *t, "task: {path} differs from {first}");
                assert!(slip == *s, "stick-slip: {path} differs from {first}");
                compared += 1;
            }
        }
    }
    simd::force(None).unwrap();
    eprintln!("{compared} paths compared with the widest one");
    #[cfg(target_arch = "x86_64")]
    assert!(compared > 0 || !SimdPath::Avx2.supported());
}

/// Runs [`child`] in a fresh process of this binary with `GIMBAL_GYM_SIMD=value`.
fn run_child(value: &str, expect: &str) {
    let exe = std::env::current_exe().unwrap();
    let run = std::process::Command::new(exe)
        .args(["child", "--exact", "--ignored", "--quiet"])
        .env(simd::ENV_VAR, value)
        .env("SIMD_PATHS_EXPECT", expect)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}={value}: the child failed:\n{}{}",
        simd::ENV_VAR,
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
}

#[test]
fn the_environment_variable_picks_the_path_or_is_refused() {
    for path in SimdPath::ALL.into_iter().filter(|p| p.supported()) {
        run_child(path.name(), path.name());
    }
    run_child("auto", simd::detected().name());
    run_child("sse9", "error");
    if let Some(missing) = SimdPath::ALL.into_iter().find(|p| !p.supported()) {
        run_child(missing.name(), "error");
    }
}

/// The child's side: what the environment variable asked for, `SIMD_PATHS_EXPECT` says
/// what must follow (a path name, or `error`: no batch can be built).
#[test]
#[ignore = "run by the_environment_variable_picks_the_path_or_is_refused"]
fn child() {
    let expect = std::env::var("SIMD_PATHS_EXPECT").unwrap();
    let built = Batch::new(64, 1e-3, Parallelism::sequential());
    if expect == "error" {
        let err = built.unwrap_err().to_string();
        assert!(err.contains(simd::ENV_VAR), "{err}");
        return;
    }
    let mut b = built.unwrap();
    assert_eq!(simd::active().name(), expect);
    b.step(&[3.0; 128]).unwrap();
    let passes = simd::passes_run();
    for p in SimdPath::ALL {
        assert_eq!(
            passes[p as usize] > 0,
            p == simd::active(),
            "{p}: {passes:?}"
        );
    }
}
