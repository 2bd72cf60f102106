//! How much work the event path's root searches do: RK4 trial steps per zero-crossing
//! search and closed-form evaluations per break-away search, as histograms, on the bench
//! workload (paper-step, 4096 instances, uniformly random normalized actions, one thread)
//! and on the open-loop fidelity runs. Also prints a fingerprint of the bench workload's
//! final state, so two builds can be compared for bitwise equality.
//!
//!     cargo run --release -p gimbal-core --features event-stats --example event_stats
use gimbal_core::eval::validation::OpenLoopRun;
use gimbal_core::physics::integrator::stats::{self, EventStats, Histogram, BINS};
use gimbal_core::physics::perturbation::uniform;
use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::Parallelism;

const NUM_ENVS: usize = 4096;
const STEPS: u64 = 1000;

thread_local! {
    /// The event pass's lane counts of each workload, printed after the histograms.
    static EVENT_PASS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn row(label: &str, h: &Histogram) {
    let bins: Vec<String> = h.bins.iter().map(u64::to_string).collect();
    let (n, mean) = (h.searches(), h.mean());
    println!("| {label} | {n} | {mean:.3} | {} |", bins.join(" | "));
}

fn table(workload: &str, s: &EventStats) {
    EVENT_PASS.with(|rows| {
        rows.borrow_mut().push(format!(
            "| {workload} | {} | {} |",
            s.event_pass_finished, s.event_pass_fallbacks
        ))
    });
    row(&format!("{workload}: crossing trials"), &s.crossing_trials);
    row(
        &format!("{workload}: break-away evaluations"),
        &s.break_away_evaluations,
    );
}

fn main() {
    let header: Vec<String> = (0..BINS)
        .map(|k| {
            if k + 1 < BINS {
                k.to_string()
            } else {
                format!("{k}+")
            }
        })
        .collect();
    println!("| search | searches | mean | {} |", header.join(" | "));
    println!("|---|---|---|{}", "---|".repeat(BINS));

    let text = include_str!("../../../envs/paper-step.toml");
    let scenario = Scenario::parse(text, &[]).expect("the paper-step scenario parses");
    let mut env = EnvBatch::new(
        scenario,
        NUM_ENVS,
        Parallelism::sequential(),
        AutoresetMode::NextStep,
        0,
    )
    .expect("valid batch");
    env.reset(None, None).expect("reset");
    let mut actions = vec![0.0; 2 * NUM_ENVS];
    stats::take();
    for k in 0..STEPS {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = 2.0 * uniform(5, &[k, i as u64]) - 1.0;
        }
        env.step(&actions).expect("step");
    }
    table("paper-step, random actions", &stats::take());

    let mut all = EventStats::default();
    for run in OpenLoopRun::all() {
        run.simulate();
        let s = stats::take();
        all.crossing_trials.add(&s.crossing_trials);
        all.break_away_evaluations.add(&s.break_away_evaluations);
        all.event_pass_finished += s.event_pass_finished;
        all.event_pass_fallbacks += s.event_pass_fallbacks;
    }
    table("fidelity runs", &all);

    println!("\n| workload | event-pass lanes finished | handed to the scalar path |");
    println!("|---|---|---|");
    EVENT_PASS.with(|rows| rows.borrow().iter().for_each(|r| println!("{r}")));

    // FNV-1a over the bits of every axis's final state.
    let sim = env.sim();
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for x in sim.rate().iter().chain(sim.torque()) {
        for byte in x.to_bits().to_le_bytes() {
            hash = (hash ^ u64::from(byte)).wrapping_mul(0x100_0000_01b3);
        }
    }
    println!("\nfinal state fingerprint after {STEPS} steps: {hash:016x}");
}
