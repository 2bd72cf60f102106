//! A fixed workload for profilers: 4096 coupled-step-dr instances (the coupled gimbal),
//! random normalized actions, 2000 sequential task steps.
//!
//!     cargo build --release -p gimbal-core --example profile_coupled
//!     perf record -g target/release/examples/profile_coupled
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::Parallelism;

fn main() {
    let n = 4096;
    let name = std::env::args().nth(1).unwrap_or("coupled-step-dr".into());
    let text = std::fs::read_to_string(format!("envs/{name}.toml")).unwrap();
    let scenario = Scenario::parse(&text, &[]).unwrap();
    let mut env = EnvBatch::new(
        scenario,
        n,
        Parallelism::sequential(),
        AutoresetMode::NextStep,
        0,
    )
    .unwrap();
    env.reset(None, None).unwrap();
    let actions: Vec<Vec<f64>> = (0..64u64)
        .map(|k| {
            (0..2 * n as u64)
                .map(|i| 2.0 * uniform(5, &[k, i]) - 1.0)
                .collect()
        })
        .collect();
    let start = std::time::Instant::now();
    for k in 0..2000 {
        env.step(&actions[k % 64]).unwrap();
    }
    let s = start.elapsed().as_secs_f64();
    println!("{name}: {:.3} M env steps/s", 2000.0 * n as f64 / s / 1e6);
}
