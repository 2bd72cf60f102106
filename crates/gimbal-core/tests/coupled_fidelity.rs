//! The coupled integrator against a converged fine-step solution of the coupled model.

use gimbal_core::eval::coupled_validation::{CoupledRun, SIGNALS};

#[test]
fn coupled_integrator_within_0_1_percent_of_converged_reference() {
    let runs = CoupledRun::all();
    // Each report integrates ~6·10^7 fine reference steps; run them side by side.
    let reports: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = runs.iter().map(|r| s.spawn(|| r.report())).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut stuck = Vec::new();
    for (run, r) in runs.iter().zip(reports) {
        println!("{}: {r:?}", run.name);
        for (signal, e) in SIGNALS.iter().zip(r.reference_convergence) {
            assert!(
                e < 1e-4,
                "{}: reference {signal} not converged: {e}",
                run.name
            );
        }
        for (signal, e) in SIGNALS.iter().zip(r.default) {
            assert!(
                e < 1e-3,
                "{}: {signal} normalized RMS {e} >= 0.1 %",
                run.name
            );
        }
        // The runs exercise the friction discontinuity: plain 1 ms RK4 fails them.
        let rk4 = r.rk4[..4].iter().fold(0.0f64, |a, b| a.max(*b));
        assert!(
            rk4 > 5e-3,
            "{}: too easy, plain RK4 gets {:?}",
            run.name,
            r.rk4
        );
        // Large elevation angles, where the coupling is strong.
        assert!(r.max_elevation > 0.9, "{}: {}", run.name, r.max_elevation);
        stuck.push(r.stuck_fraction);
    }
    // Stick phases on both bearings in most runs.
    for axis in 0..2 {
        let n = stuck.iter().filter(|s| s[axis] > 0.1).count();
        assert!(n >= 3, "axis {axis}: {stuck:?}");
    }
}
