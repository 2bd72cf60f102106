//! The Rust kernels alone (env steps/s = N / time per iteration):
//!
//! * `env_step`: one `EnvBatch::step` of the paper-step task (physics, observation,
//!   reward, cost, autoreset): what the Python vector env calls once per step;
//! * `batch_step`: one `Batch::step` of N perturbed, disturbed gimbals (physics only);
//! * `open_loop_run_2s`: one 2 s validation run per integrator.
//!
//!     cargo bench -p gimbal-core --bench step
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use gimbal_core::eval::validation::{fixed_step_rk4, OpenLoopRun, RUN_DT};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism};

/// The sizes `gimbal-gym bench` reports.
const NUM_ENVS: [usize; 5] = [1, 16, 256, 4096, 16384];

/// Pre-generated random values in [-scale, scale], cycled so the kernel sees varied input.
fn random_inputs(n: usize, scale: f64) -> Vec<Vec<f64>> {
    (0..64u64)
        .map(|k| {
            (0..2 * n as u64)
                .map(|i| scale * (2.0 * uniform(5, &[k, i]) - 1.0))
                .collect()
        })
        .collect()
}

fn env_step(c: &mut Criterion) {
    let text = include_str!("../../../envs/paper-step.toml");
    let mut group = c.benchmark_group("env_step");
    for n in NUM_ENVS {
        for threads in [1usize, 2] {
            let scenario = Scenario::parse(text, &[]).unwrap();
            let parallelism = Parallelism::new(Some(threads)).unwrap();
            let mut env =
                EnvBatch::new(scenario, n, parallelism, AutoresetMode::NextStep, 0).unwrap();
            env.reset(None, None).unwrap();
            // Normalized actions, as the vector env receives them.
            let actions = random_inputs(n, 1.0);
            let mut k = 0;
            group.throughput(Throughput::Elements(n as u64));
            group.bench_function(BenchmarkId::new(format!("threads{threads}"), n), |bench| {
                bench.iter(|| {
                    env.step(&actions[k % actions.len()]).unwrap();
                    k += 1;
                })
            });
        }
    }
    group.finish();
}

fn paper_batch(n: usize, threads: usize) -> Batch {
    let mut b = Batch::new(n, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
    b.perturb(0.5, 1, &vec![0; n], None).unwrap();
    let ones = vec![1.0; 2 * n];
    b.set_disturbance(&ones, &vec![3.0; 2 * n], &vec![-0.5; 2 * n], 1)
        .unwrap();
    b.set_voltage_limit(Some(10.0)).unwrap();
    b
}

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("batch_step");
    for n in NUM_ENVS {
        for threads in [1usize, 2] {
            let mut b = paper_batch(n, threads);
            let voltages = random_inputs(n, 3.0);
            let mut k = 0;
            group.throughput(Throughput::Elements(n as u64));
            group.bench_with_input(
                BenchmarkId::new(format!("threads{threads}"), n),
                &n,
                |bench, _| {
                    bench.iter(|| {
                        b.step(&voltages[k % voltages.len()]).unwrap();
                        k += 1;
                        if k % 5000 == 0 {
                            b.reset(None).unwrap();
                        }
                    })
                },
            );
        }
    }
    group.finish();
}

/// Cost of one 2 s validation run (2000 control periods of one axis) per integrator.
fn integrators(c: &mut Criterion) {
    let mut group = c.benchmark_group("open_loop_run_2s");
    for (r, run) in OpenLoopRun::all().iter().enumerate() {
        run.with_model(|model| {
            group.bench_function(BenchmarkId::new("event", r), |b| b.iter(|| run.simulate()));
            for substeps in [1, 30] {
                group.bench_function(BenchmarkId::new(format!("rk4x{substeps}"), r), |b| {
                    b.iter(|| fixed_step_rk4(model, &run.voltage, RUN_DT, substeps))
                });
            }
        });
    }
    group.finish();
}

criterion_group!(benches, env_step, step, integrators);
criterion_main!(benches);
