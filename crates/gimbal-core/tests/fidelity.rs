//! The default integrator against a converged fine-step solution of eq. 1-2.

use gimbal_core::eval::validation::OpenLoopRun;

#[test]
fn default_integrator_within_0_1_percent_of_converged_reference() {
    let runs = OpenLoopRun::all();
    // Each report integrates ~10^7 fine reference steps; run them side by side.
    let reports: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = runs.iter().map(|r| s.spawn(|| r.report())).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut stuck = Vec::new();
    for (run, r) in runs.iter().zip(reports) {
        println!("{}: {r:?}", run.name);
        // The reference itself must have converged well below the tolerance it judges.
        for e in r.reference_convergence {
            assert!(e < 1e-4, "{}: reference not converged: {e}", run.name);
        }
        for (state, e) in ["x1", "x2"].iter().zip(r.default) {
            assert!(
                e < 1e-3,
                "{}: {state} normalized RMS {e} >= 0.1 %",
                run.name
            );
        }
        // The runs exercise the friction discontinuity: a plain 1 ms RK4 fails them.
        assert!(
            r.rk4[0] > 5e-3,
            "{}: too easy, plain RK4 gets {:?}",
            run.name,
            r.rk4
        );
        stuck.push(r.stuck_fraction);
    }
    // Long stick phases in the first run, and stick-slip in most of them.
    assert!(stuck[0] > 0.9, "{stuck:?}");
    assert!(stuck.iter().filter(|s| **s > 0.1).count() >= 3, "{stuck:?}");
}
