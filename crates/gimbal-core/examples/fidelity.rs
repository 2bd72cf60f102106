//! Prints the fidelity of the default integrator on the open-loop validation runs.
//!
//!     cargo run --release -p gimbal-core --example fidelity
use gimbal_core::eval::validation::OpenLoopRun;

fn main() {
    println!("| run | stuck % | events | default x1 | default x2 | RK4 1 ms x1 | RK4 1 ms x2 | RK4x30 x1 | RK4x30 x2 | reference 0.1 µs vs 0.05 µs |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for run in OpenLoopRun::all() {
        let r = run.report();
        let pct = |x: f64| format!("{:.4} %", 100.0 * x);
        println!(
            "| {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} |",
            run.name,
            100.0 * r.stuck_fraction,
            r.events,
            pct(r.default[0]),
            pct(r.default[1]),
            pct(r.rk4[0]),
            pct(r.rk4[1]),
            pct(r.rk4_30[0]),
            pct(r.rk4_30[1]),
            pct(r.reference_convergence[0].max(r.reference_convergence[1])),
        );
    }
}
