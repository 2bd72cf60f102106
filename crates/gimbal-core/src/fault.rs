//! Numerical faults: an instance whose state turned non-finite or left its physical
//! bounds (possible only with extreme parameters, e.g. `C_m = 1e200`).
//!
//! The task environment ([`crate::env`]) truncates such an episode (`numerical_fault`)
//! and restarts it at the next step; the raw simulator's bindings call [`contain`] after
//! every step, which resets the instance at once and flags it. Either way no NaN reaches
//! the caller silently, and every other instance is untouched (each instance's kernel
//! reads only its own state).

use crate::batch::{Batch, AXES};
pub use crate::env::STATE_BOUND;
use crate::error::{GimbalError, Result};

/// True if both states are finite and within [`STATE_BOUND`].
#[inline]
pub fn in_bounds(rate: f64, torque: f64) -> bool {
    rate.abs() < STATE_BOUND && torque.abs() < STATE_BOUND
}

/// Sets `faults[env]` (one flag per instance) where an axis of `env` is out of bounds or
/// non-finite, resets those instances (zero state and clock, as [`Batch::reset`]) and
/// returns how many there were. Allocates nothing.
pub fn contain(batch: &mut Batch, faults: &mut [bool]) -> Result<usize> {
    if faults.len() != batch.num_envs() {
        return Err(GimbalError::Shape {
            name: "numerical_fault".into(),
            expected: format!("{} flags (one per instance)", batch.num_envs()),
            got: format!("{}", faults.len()),
        });
    }
    let mut count = 0;
    for (env, fault) in faults.iter_mut().enumerate() {
        let axes = env * AXES..(env + 1) * AXES;
        *fault = axes
            .into_iter()
            .any(|i| !in_bounds(batch.rate()[i], batch.torque()[i]));
        if *fault {
            batch.reset_env(env);
            count += 1;
        }
    }
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Parallelism, ParamScale};

    #[test]
    fn bounds_reject_non_finite_and_huge_states() {
        assert!(in_bounds(0.0, -3.0));
        assert!(!in_bounds(f64::NAN, 0.0));
        assert!(!in_bounds(0.0, f64::INFINITY));
        assert!(!in_bounds(STATE_BOUND, 0.0));
    }

    #[test]
    fn faulted_instance_is_reset_and_flagged_and_others_are_untouched() {
        let n = 3;
        let run = |extreme: bool| {
            let mut b = Batch::new(n, 1e-3, Parallelism::sequential()).unwrap();
            if extreme {
                // Only instance 1 gets an absurd inertia multiplier.
                let mut s = vec![1.0; n * AXES];
                s[AXES] = 1e300;
                s[AXES + 1] = 1e300;
                b.set_param_scale(ParamScale::InvInertia, &s).unwrap();
            }
            let mut faults = vec![false; n];
            let mut seen = vec![0usize; n];
            let mut states = Vec::new();
            for _ in 0..50 {
                b.step(&vec![3.0; n * AXES]).unwrap();
                contain(&mut b, &mut faults).unwrap();
                for (s, &f) in seen.iter_mut().zip(&faults) {
                    *s += f as usize;
                }
                assert!(b.rate().iter().chain(b.torque()).all(|x| x.is_finite()));
                states.push((b.rate().to_vec(), b.torque().to_vec()));
            }
            (states, seen)
        };
        let (nominal, none) = run(false);
        let (extreme, seen) = run(true);
        assert_eq!(none, vec![0; n]);
        assert!(seen[1] > 0 && seen[0] == 0 && seen[2] == 0, "{seen:?}");
        for (a, b) in nominal.iter().zip(&extreme) {
            for env in [0, 2] {
                for i in env * AXES..(env + 1) * AXES {
                    assert_eq!(a.0[i].to_bits(), b.0[i].to_bits());
                    assert_eq!(a.1[i].to_bits(), b.1[i].to_bits());
                }
            }
        }
    }

    #[test]
    fn wrong_flag_length_is_an_error() {
        let mut b = Batch::new(2, 1e-3, Parallelism::sequential()).unwrap();
        assert!(contain(&mut b, &mut [false; 3]).is_err());
    }
}
