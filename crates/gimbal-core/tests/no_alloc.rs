//! A running step allocates nothing on the sequential path. On the pooled path the only
//! allocations are rayon's: each `install` pushes one job onto the pool's crossbeam
//! injector queue, which allocates a new block every 63 pushes, i.e. one small allocation
//! per ~63 steps (measured: 3-4 in 200 steps on an idle machine, up to 6 under load),
//! none of it ours.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    f();
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

/// 200 steps: none sequentially. With a pool, only rayon's own: its injector allocates one
/// block per 63 jobs, and under load its worker deques and epoch-based reclamation add a
/// few more; the allowance (one per 16 steps) is still far below the one-per-step that an
/// allocation of ours would make.
fn check(count: usize, threads: usize, what: &str) {
    let allowed = if threads == 1 { 0 } else { 200 / 16 };
    assert!(
        count <= allowed,
        "{what} made {count} allocations in 200 steps with {threads} threads"
    );
}

// One test function: the counter is global, so concurrent tests would see each other.
#[test]
fn steps_allocate_nothing() {
    let n = 3000;
    for threads in [1, 2] {
        let mut b = Batch::new(n, 1e-3, Parallelism::new(Some(threads)).unwrap()).unwrap();
        b.perturb(0.5, 1, &vec![0; n], None).unwrap();
        let ones = vec![1.0; 2 * n];
        b.set_disturbance(&ones, &vec![3.0; 2 * n], &vec![-0.5; 2 * n], 1)
            .unwrap();
        let u: Vec<f64> = (0..2 * n).map(|i| (i % 7) as f64 - 3.0).collect();
        b.step(&u).unwrap(); // warm the pool
        let count = allocations_during(|| {
            for _ in 0..200 {
                b.step(&u).unwrap();
            }
        });
        check(count, threads, "Batch::step");

        let text = "disturbance_amplitude = 1.0\nperturbation = 0.5\nepisode_seconds = 0.05";
        let s = Scenario::parse(text, &[]).unwrap();
        let par = Parallelism::new(Some(threads)).unwrap();
        let mut e = EnvBatch::new(s, n, par, AutoresetMode::SameStep, 0).unwrap();
        e.reset(None, None).unwrap();
        let a: Vec<f64> = (0..2 * n).map(|i| (i % 5) as f64 * 0.4 - 0.8).collect();
        e.step(&a).unwrap();
        // 200 steps cross four episode ends with autoreset.
        let count = allocations_during(|| {
            for _ in 0..200 {
                e.step(&a).unwrap();
            }
        });
        check(count, threads, "EnvBatch::step");

        let text = "coupling = \"gimbal\"\ncarrier_amplitude = [0.3, 0.2, 0.3]\n\
                    elevation = 0.7\nperturbation = 0.5\nepisode_seconds = 0.05\n\
                    gyro_omega_n = 500.0\ngyro_bias = 0.01\ngyro_quantization = 0.001\n\
                    gyro_delay = 3\namplifier_dead_zone = 0.2\namplifier_slew_rate = 4000.0";
        let s = Scenario::parse(text, &[]).unwrap();
        let par = Parallelism::new(Some(threads)).unwrap();
        let mut e = EnvBatch::new(s, n, par, AutoresetMode::SameStep, 0).unwrap();
        e.reset(None, None).unwrap();
        e.step(&a).unwrap();
        let count = allocations_during(|| {
            for _ in 0..200 {
                e.step(&a).unwrap();
            }
        });
        check(
            count,
            threads,
            "coupled EnvBatch::step with the gyro and amplifier options",
        );
    }
}
