//! Prints the fidelity of the coupled integrator on the open-loop validation runs.
//!
//!     cargo run --release -p gimbal-core --example coupled_fidelity
use gimbal_core::eval::coupled_validation::{CoupledRun, SIGNALS};

fn main() {
    let pct = |x: f64| format!("{:.4} %", 100.0 * x);
    let max = |e: &[f64]| e.iter().fold(0.0f64, |a, b| a.max(*b));
    println!(
        "| run | stuck % (el / az) | max θ (deg) | default {} | default worst angle | RK4 1 ms worst rate/torque | reference 0.1 µs vs 0.05 µs |",
        SIGNALS[..4].join(" / ")
    );
    println!("|---|---|---|---|---|---|---|");
    for run in CoupledRun::all() {
        let r = run.report();
        println!(
            "| {} | {:.1} / {:.1} | {:.1} | {} | {} | {} | {} |",
            run.name,
            100.0 * r.stuck_fraction[0],
            100.0 * r.stuck_fraction[1],
            r.max_elevation.to_degrees(),
            r.default[..4]
                .iter()
                .map(|e| pct(*e))
                .collect::<Vec<_>>()
                .join(" / "),
            pct(max(&r.default[4..])),
            pct(max(&r.rk4[..4])),
            pct(max(&r.reference_convergence)),
        );
    }
}
