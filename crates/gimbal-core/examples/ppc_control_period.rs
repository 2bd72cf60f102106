//! Is PPC's failure at the paper-step envelope a matter of the 1 ms control period?
//! Runs PPC (default gains, scenario envelope) on nominal paper-step at several control
//! periods and prints the worst normalized error and breach fraction after 0.5 s.
//!
//!     cargo run --release -p gimbal-core --example ppc_control_period
use gimbal_core::control::ppc::{PpcParams, PpcPolicy};
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::Parallelism;

fn main() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../envs/paper-step.toml"
    ))
    .unwrap();
    println!("| control period | k1 | max abs(e1)/bound after 0.5 s | breached fraction after 0.5 s | RMS e1 after 0.5 s |");
    println!("|---|---|---|---|---|");
    for dt in [1e-3, 1e-4, 1e-5] {
        for k1 in [0.14, 0.02, 0.005] {
            let over = vec![
                ("dt".to_string(), toml::Value::Float(dt)),
                ("episode_seconds".to_string(), toml::Value::Float(1.5)),
            ];
            let s = Scenario::parse(&text, &over).unwrap();
            let mut env =
                EnvBatch::new(s, 1, Parallelism::sequential(), AutoresetMode::NextStep, 0).unwrap();
            env.reset(None, None).unwrap();
            let policy = PpcPolicy::new(
                PpcParams {
                    k1,
                    ..PpcParams::default()
                },
                1,
                env.obs_dim(),
            )
            .unwrap();
            let mut action = [0.0f64; 2];
            let (mut worst, mut breached, mut n, mut sq) = (0.0f64, 0usize, 0usize, 0.0);
            loop {
                policy.act(env.obs(), &mut action).unwrap();
                env.step(&action).unwrap();
                if env.truncated()[0] {
                    break;
                }
                if env.sim().time()[0] >= 0.5 {
                    let nu = env.normalized_error()[0];
                    worst = worst.max(nu.abs());
                    breached += env.breach()[0] as usize;
                    n += 1;
                    let e = env.sim().rate()[0] - 1.0;
                    sq += e * e;
                }
            }
            println!(
                "| {dt:e} s | {k1} | {worst:.3} | {:.3} | {:.4} |",
                breached as f64 / n as f64,
                (sq / n as f64).sqrt()
            );
        }
    }
}
