//! A fixed workload for profilers: 4096 perturbed paper-step gimbals, random voltages,
//! 2000 sequential steps.
//!
//!     cargo build --release -p gimbal-core --example profile_step
//!     perf record -g target/release/examples/profile_step
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::{Batch, Parallelism};

fn main() {
    let n = 4096;
    let mut b = Batch::new(n, 1e-3, Parallelism::sequential()).unwrap();
    b.perturb(0.5, 1, &vec![0; n], None).unwrap();
    let ones = vec![1.0; 2 * n];
    b.set_disturbance(&ones, &vec![3.0; 2 * n], &vec![-0.5; 2 * n], 1)
        .unwrap();
    b.set_voltage_limit(Some(10.0)).unwrap();
    let voltages: Vec<Vec<f64>> = (0..64u64)
        .map(|k| {
            (0..2 * n as u64)
                .map(|i| 6.0 * uniform(5, &[k, i]) - 3.0)
                .collect()
        })
        .collect();
    let start = std::time::Instant::now();
    for k in 0..2000 {
        b.step(&voltages[k % 64]).unwrap();
    }
    let s = start.elapsed().as_secs_f64();
    println!("{:.2} M env steps/s", 2000.0 * n as f64 / s / 1e6);
}
