//! A running step allocates nothing, on the sequential path and with the worker gang
//! alike: the gang hands out a step's chunks through a fixed job slot, with no queue.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use gimbal_core::task::env::{AutoresetMode, EnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::{Batch, Parallelism};

mod common;
use common::Buffers;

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

/// 200 steps, no allocation at all.
fn check(count: usize, threads: usize, what: &str) {
    assert!(
        count == 0,
        "{what} made {count} allocations in 200 steps with {threads} threads"
    );
}

// One function run as the test binary's `main` (no harness, see Cargo.toml): the counter
// is global, so concurrent tests or the harness's own threads would show up in it.
fn main() {
    let n = 3000;
    for threads in [1, 2, 3] {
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
        let a32: Vec<f32> = a.iter().map(|&x| x as f32).collect();
        e.step(&a).unwrap();
        let mut copy = Buffers::new(n, e.obs_dim());
        // 200 steps cross four episode ends with autoreset; every other one takes f32, and
        // every third copies its outputs.
        let count = allocations_during(|| {
            for k in 0..200 {
                match k % 3 {
                    0 => e.step(&a).unwrap(),
                    1 => e.step(&a32).unwrap(),
                    _ => e.step_into(&a32, Some(copy.copy())).unwrap(),
                }
            }
        });
        check(
            count,
            threads,
            "EnvBatch::step and step_into with f64 and f32 actions",
        );

        let text = "coupling = \"gimbal\"\ncarrier_amplitude = [0.3, 0.2, 0.3]\n\
                    elevation = 0.7\nperturbation = 0.5\nepisode_seconds = 0.05\n\
                    gyro_omega_n = 500.0\ngyro_bias = 0.01\ngyro_quantization = 0.001\n\
                    gyro_delay = 3\namplifier_dead_zone = 0.2\namplifier_slew_rate = 4000.0\n\
                    relative_rate = true\nrelative_rate_noise = 0.01\n\
                    relative_rate_omega_n = 400.0\nadrc_states = true\nhistory = 4";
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
        println!("no_alloc: {threads} threads: no allocation in 3 x 200 steps");
    }
}
