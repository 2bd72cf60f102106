//! A fixed workload for profilers and old/new comparisons, one thread, 4096 instances:
//!
//! * `physics` (the default): `Batch::step` of perturbed paper-step gimbals with random
//!   voltages in [-3, 3] V, 2000 steps;
//! * `task`: `EnvBatch::step` of the paper-step task with random normalized actions in
//!   [-1, 1] (the bench's workload), 2000 steps.
//!
//! Build and run:
//!
//!     cargo build --release -p gimbal-core --example profile_step
//!     perf record -g target/release/examples/profile_step [physics|task]
//!
//! It prints the rate and a fingerprint of the final bits, so that two builds can be
//! checked for bitwise equality.
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism};

const NUM_ENVS: usize = 4096;
const STEPS: usize = 2000;

/// The workload's batch.
enum Workload {
    Physics(Box<Batch>),
    Task(Box<EnvBatch>),
}

impl Workload {
    fn step(&mut self, inputs: &[f64]) {
        match self {
            Self::Physics(b) => b.step(inputs).unwrap(),
            Self::Task(e) => e.step(inputs).unwrap(),
        }
    }

    /// FNV-1a over the bits of the final state and, for the task, of the observations and
    /// rewards: equal for two builds only if they computed the same bits.
    fn fingerprint(&self) -> u64 {
        let (sim, outputs): (&Batch, Vec<u64>) = match self {
            Self::Physics(b) => (b, Vec::new()),
            Self::Task(e) => {
                let obs = e.obs().iter().map(|x| u64::from(x.to_bits()));
                (
                    e.sim(),
                    obs.chain(e.reward().iter().map(|x| x.to_bits())).collect(),
                )
            }
        };
        let state = sim.rate().iter().chain(sim.torque()).map(|x| x.to_bits());
        let mut hash = 0xcbf2_9ce4_8422_2325u64;
        for word in state.chain(outputs) {
            for byte in word.to_le_bytes() {
                hash = (hash ^ u64::from(byte)).wrapping_mul(0x100_0000_01b3);
            }
        }
        hash
    }
}

/// 64 pre-drawn input vectors in [-scale, scale], cycled.
fn inputs(scale: f64) -> Vec<Vec<f64>> {
    (0..64u64)
        .map(|k| {
            (0..2 * NUM_ENVS as u64)
                .map(|i| scale * (2.0 * uniform(5, &[k, i]) - 1.0))
                .collect()
        })
        .collect()
}

fn main() {
    let n = NUM_ENVS;
    let name = std::env::args().nth(1).unwrap_or_else(|| "physics".into());
    let mut workload = match name.as_str() {
        "physics" => {
            let mut b = Batch::new(n, 1e-3, Parallelism::sequential()).unwrap();
            b.perturb(0.5, 1, &vec![0; n], None).unwrap();
            let ones = vec![1.0; 2 * n];
            b.set_disturbance(&ones, &vec![3.0; 2 * n], &vec![-0.5; 2 * n], 1)
                .unwrap();
            b.set_voltage_limit(Some(10.0)).unwrap();
            Workload::Physics(Box::new(b))
        }
        "task" => {
            let text = include_str!("../../../envs/paper-step.toml");
            let scenario = Scenario::parse(text, &[]).unwrap();
            let p = Parallelism::sequential();
            let mut e = EnvBatch::new(scenario, n, p, AutoresetMode::NextStep, 0).unwrap();
            e.reset(None, None).unwrap();
            Workload::Task(Box::new(e))
        }
        other => panic!("unknown workload {other:?}: physics or task"),
    };
    let scale = if name == "task" { 1.0 } else { 3.0 };
    let u = inputs(scale);
    let start = std::time::Instant::now();
    for k in 0..STEPS {
        workload.step(&u[k % u.len()]);
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "{name}: {:.3} M env steps/s, fingerprint {:016x}",
        (STEPS * n) as f64 / s / 1e6,
        workload.fingerprint()
    );
}
