//! A persistent worker gang: the calling thread and `threads - 1` helpers that live as
//! long as the gang, wait for the next batch step by spinning briefly and then parking,
//! and share out a step's chunks through atomic counters.
//!
//! A step allocates nothing and queues nothing: the caller publishes the job (a pointer to
//! its closure and the chunk count) in the gang's one job slot, opens it under a new job
//! number and unparks the helpers that went to sleep, works on chunks itself, then closes
//! the job and waits only for the helpers that joined it. A helper that the OS has not
//! scheduled in time (the machine is busy) misses the job instead of delaying it. Which
//! thread runs a chunk varies from step to step; what a chunk computes does not, so
//! results never depend on it.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::{self, JoinHandle, Thread};

/// Polls of the job ticket (each followed by a spin-loop pause, ~50 ns on current x86) an
/// idle helper makes before it parks, unless [`SPIN_ENV_VAR`] says otherwise: a few tens
/// of microseconds, enough for a caller that steps in a tight loop, while between Python
/// calls (observations and infos take ~0.1-0.2 ms at 4096 instances, a policy's forward
/// pass in training far longer) the helper sleeps and leaves its core to the Python
/// thread, to PyTorch's threads and to other processes. Spinning through the Python side
/// pays only on an otherwise idle machine: there, 16384 polls made `make_vec` 1.2x faster
/// with two threads, while on the shared, loaded machine spinning made it slower
/// (benchmarks/NOTES.md).
pub const DEFAULT_SPIN_POLLS: u32 = 1024;

/// The environment variable that sets the polls an idle helper makes before it parks
/// (an integer in 0..=[`MAX_SPIN_POLLS`]; default [`DEFAULT_SPIN_POLLS`]), read once per
/// process.
pub const SPIN_ENV_VAR: &str = "GIMBAL_GYM_SPIN_POLLS";
/// Largest accepted [`SPIN_ENV_VAR`]: about a second of spinning.
pub const MAX_SPIN_POLLS: u32 = 20_000_000;

/// The polls [`SPIN_ENV_VAR`] asks for, or why it is not a valid setting.
pub(crate) fn spin_polls() -> Result<u32, String> {
    static POLLS: OnceLock<Result<u32, String>> = OnceLock::new();
    POLLS
        .get_or_init(|| parse_spin_polls(std::env::var(SPIN_ENV_VAR).ok().as_deref()))
        .clone()
}

/// [`SPIN_ENV_VAR`]'s value (`None` when unset) as a poll count.
fn parse_spin_polls(value: Option<&str>) -> Result<u32, String> {
    let Some(v) = value else {
        return Ok(DEFAULT_SPIN_POLLS);
    };
    v.trim()
        .parse::<u32>()
        .ok()
        .filter(|&n| n <= MAX_SPIN_POLLS)
        .ok_or_else(|| format!("must be an integer from 0 to {MAX_SPIN_POLLS} (polls), got {v:?}"))
}

/// The ticket bit of a closed job: no helper may join it any more.
const CLOSED: u64 = 1 << 31;
/// The ticket's job number is `ticket >> NUMBER_SHIFT`.
const NUMBER_SHIFT: u32 = 32;

/// A chunk function with its lifetime erased; valid while its job runs (see [`Gang::run`]).
type ChunkFn = *const (dyn Fn(usize) + Sync);

/// What the caller and the helpers share.
struct Shared {
    /// The current job's number (bits 32..), whether it is closed ([`CLOSED`]) and how
    /// many helpers are inside it (the low bits). A new number means a new job (or
    /// shutdown).
    ticket: AtomicU64,
    /// The current job: its chunk function and chunk count. Written only by the caller
    /// while no helper can read it: the job is closed and no helper is inside.
    job: UnsafeCell<(Option<ChunkFn>, usize)>,
    /// Per thread (the caller is 0, helper `i` is `i + 1`): the next unclaimed chunk of
    /// its share of the current job, a contiguous range (see [`share`]). A thread works
    /// through its own share first, so each thread keeps stepping the same instances and
    /// finds their state in its own cache; then it takes what is left of the others'.
    next: Vec<Padded>,
    /// Per helper: it is parked, or about to park, and needs an unpark to see a new job.
    sleeping: Vec<AtomicBool>,
    /// The first panic of the current job, rethrown on the calling thread.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    shutdown: AtomicBool,
    /// Helpers that have started running.
    started: AtomicUsize,
    /// Polls an idle helper makes before it parks.
    spin: u32,
}

// SAFETY: `job` is written only while no helper reads it (the ticket orders every
// access), and the closure it points to is `Sync`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A counter on its own cache line, so that threads claiming chunks of different shares do
/// not contend.
#[repr(align(128))]
struct Padded(AtomicUsize);

/// Thread `w`'s share of `chunks` chunks among `threads`: a contiguous range.
fn share(w: usize, threads: usize, chunks: usize) -> std::ops::Range<usize> {
    w * chunks / threads..(w + 1) * chunks / threads
}

impl Shared {
    /// Claims and runs chunks of the current job, from thread `w`'s own share first, until
    /// none is left; a panic is kept for the caller and stops this thread's part of the job.
    fn work(&self, w: usize) {
        // SAFETY: read by the caller, or by a helper inside the job (it joined with
        // Acquire after the job was published), so the caller keeps the closure alive.
        let (f, chunks) = unsafe { *self.job.get() };
        let Some(f) = f else { return };
        // SAFETY: as above: the closure outlives the job.
        let f = unsafe { &*f };
        let threads = self.next.len();
        let result = catch_unwind(AssertUnwindSafe(|| {
            for k in 0..threads {
                let owner = (w + k) % threads;
                let end = share(owner, threads, chunks).end;
                loop {
                    let c = self.next[owner].0.fetch_add(1, Ordering::Relaxed);
                    if c >= end {
                        break;
                    }
                    f(c);
                }
            }
        }));
        if let Err(payload) = result {
            let mut slot = self.panic.lock().unwrap_or_else(|e| e.into_inner());
            slot.get_or_insert(payload);
        }
    }
}

/// The helpers of a gang of `threads` threads (the caller is the other one).
pub(super) struct Gang {
    shared: Arc<Shared>,
    helpers: Vec<(Thread, JoinHandle<()>)>,
    /// Set while a job runs: a nested or concurrent call runs sequentially instead.
    busy: AtomicBool,
}

impl std::fmt::Debug for Gang {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gang")
            .field("threads", &(self.helpers.len() + 1))
            .finish()
    }
}

impl Gang {
    /// A gang of `threads >= 2` threads: spawns `threads - 1` helpers named `gimbal-<i>`,
    /// each spinning `spin` polls before it parks when idle.
    pub(super) fn new(threads: usize, spin: u32) -> std::io::Result<Self> {
        let helpers = threads - 1;
        let shared = Arc::new(Shared {
            spin,
            ticket: AtomicU64::new(CLOSED),
            job: UnsafeCell::new((None, 0)),
            next: (0..threads).map(|_| Padded(AtomicUsize::new(0))).collect(),
            sleeping: (0..helpers).map(|_| AtomicBool::new(false)).collect(),
            panic: Mutex::new(None),
            shutdown: AtomicBool::new(false),
            started: AtomicUsize::new(0),
        });
        let mut gang = Self {
            shared,
            helpers: Vec::with_capacity(helpers),
            busy: AtomicBool::new(false),
        };
        for i in 0..helpers {
            let shared = Arc::clone(&gang.shared);
            let handle = thread::Builder::new()
                .name(format!("gimbal-{}", i + 1))
                .spawn(move || helper(&shared, i))?;
            gang.helpers.push((handle.thread().clone(), handle));
        }
        // A helper's start allocates (thread-local set-up); that must not fall into the
        // first steps, which allocate nothing.
        let s = &gang.shared;
        wait_until(|| s.started.load(Ordering::Acquire) == helpers);
        Ok(gang)
    }

    /// Runs `f(c)` for every `c` in `0..chunks`, each exactly once, on the calling thread
    /// and the helpers; returns when all are done. A panic in `f` is rethrown here after
    /// every thread has left the job.
    pub(super) fn run(&self, chunks: usize, f: &(dyn Fn(usize) + Sync)) {
        if self
            .busy
            .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            return (0..chunks).for_each(f);
        }
        let s = &*self.shared;
        // SAFETY: the last job is closed with no helper inside, so nobody reads the slot
        // now, and this call does not return before that holds again: the erased lifetime
        // never outlives `f`.
        unsafe {
            let f: ChunkFn = std::mem::transmute::<&(dyn Fn(usize) + Sync), ChunkFn>(f);
            *s.job.get() = (Some(f), chunks);
        }
        for (w, next) in s.next.iter().enumerate() {
            next.0
                .store(share(w, s.next.len(), chunks).start, Ordering::Relaxed);
        }
        let number = (s.ticket.load(Ordering::Relaxed) >> NUMBER_SHIFT) + 1;
        s.ticket.store(number << NUMBER_SHIFT, Ordering::SeqCst);
        for ((thread, _), sleeping) in self.helpers.iter().zip(&s.sleeping) {
            if sleeping.swap(false, Ordering::SeqCst) {
                thread.unpark();
            }
        }
        s.work(0);
        s.ticket.fetch_or(CLOSED, Ordering::AcqRel);
        wait_until(|| s.ticket.load(Ordering::Acquire) & (CLOSED - 1) == 0);
        // SAFETY: the job is closed and no helper is inside.
        unsafe { *s.job.get() = (None, 0) };
        let panic = s.panic.lock().unwrap_or_else(|e| e.into_inner()).take();
        self.busy.store(false, Ordering::Release);
        if let Some(payload) = panic {
            resume_unwind(payload);
        }
    }
}

impl Drop for Gang {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.shutdown.store(true, Ordering::SeqCst);
        s.ticket.fetch_add(1 << NUMBER_SHIFT, Ordering::SeqCst);
        for (thread, handle) in self.helpers.drain(..) {
            thread.unpark();
            // A helper never panics (its jobs' panics are caught), so join cannot fail.
            let _ = handle.join();
        }
    }
}

/// Helper `i`: waits for each new job, joins it unless it is already closed, works on it
/// and leaves.
fn helper(s: &Shared, i: usize) {
    s.started.fetch_add(1, Ordering::Release);
    let mut seen = 0;
    loop {
        let mut ticket = next_job(s, i, seen, s.spin);
        if s.shutdown.load(Ordering::Acquire) {
            return;
        }
        seen = ticket >> NUMBER_SHIFT;
        // Join: one more helper inside, if the job is still the one seen and still open.
        while ticket >> NUMBER_SHIFT == seen && ticket & CLOSED == 0 {
            match s.ticket.compare_exchange_weak(
                ticket,
                ticket + 1,
                Ordering::Acquire,
                Ordering::Relaxed,
            ) {
                Ok(_) => {
                    s.work(i + 1);
                    s.ticket.fetch_sub(1, Ordering::Release);
                    break;
                }
                Err(now) => ticket = now,
            }
        }
    }
}

/// Waits until the ticket's job number differs from `seen` and returns the ticket: spins
/// for `spin` polls ([`spin_polls`]), then parks (announcing it in `sleeping[i]`, so the
/// caller knows to unpark).
fn next_job(s: &Shared, i: usize, seen: u64, spin: u32) -> u64 {
    for _ in 0..spin {
        let t = s.ticket.load(Ordering::Acquire);
        if t >> NUMBER_SHIFT != seen {
            return t;
        }
        std::hint::spin_loop();
    }
    loop {
        // SeqCst on both sides: either the caller sees `sleeping` and unparks, or this
        // thread sees the new job before parking.
        s.sleeping[i].store(true, Ordering::SeqCst);
        let t = s.ticket.load(Ordering::SeqCst);
        if t >> NUMBER_SHIFT != seen {
            s.sleeping[i].store(false, Ordering::Relaxed);
            return t;
        }
        thread::park();
    }
}

/// Spins until `done()`, yielding the core after the first few microseconds (a helper
/// that the OS descheduled needs it back to finish).
fn wait_until(done: impl Fn() -> bool) {
    let mut spins = 0u32;
    while !done() {
        if spins < 1 << 12 {
            spins += 1;
            std::hint::spin_loop();
        } else {
            thread::yield_now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn spin_setting_is_a_bounded_integer() {
        assert_eq!(parse_spin_polls(None), Ok(DEFAULT_SPIN_POLLS));
        assert_eq!(parse_spin_polls(Some("0")), Ok(0));
        assert_eq!(parse_spin_polls(Some(" 16384 ")), Ok(16384));
        for bad in ["", "-1", "1e4", "fast", "20000001"] {
            let e = parse_spin_polls(Some(bad)).unwrap_err();
            assert!(e.contains("from 0 to 20000000") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn every_chunk_runs_once_and_helpers_take_part() {
        let gang = Gang::new(3, DEFAULT_SPIN_POLLS).unwrap();
        for chunks in [0, 1, 2, 7, 100] {
            let hits: Vec<AtomicUsize> = (0..chunks).map(|_| AtomicUsize::new(0)).collect();
            gang.run(chunks, &|c| {
                hits[c].fetch_add(1, Ordering::Relaxed);
            });
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
        }
        // Chunks that wait for each other can only finish if three threads run them.
        let arrived = AtomicUsize::new(0);
        let names = Mutex::new(HashSet::new());
        gang.run(3, &|_| {
            arrived.fetch_add(1, Ordering::SeqCst);
            wait_until(|| arrived.load(Ordering::SeqCst) == 3);
            let name = thread::current().name().map(str::to_owned);
            names.lock().unwrap().insert(name);
        });
        assert_eq!(names.into_inner().unwrap().len(), 3);
    }

    #[test]
    fn parked_helpers_wake_for_the_next_job() {
        let gang = Gang::new(2, DEFAULT_SPIN_POLLS).unwrap();
        for _ in 0..3 {
            thread::sleep(std::time::Duration::from_millis(5));
            let sum = AtomicUsize::new(0);
            gang.run(10, &|c| {
                sum.fetch_add(c, Ordering::Relaxed);
            });
            assert_eq!(sum.into_inner(), 45);
        }
    }

    #[test]
    fn a_panic_reaches_the_caller_and_the_gang_still_works() {
        let gang = Gang::new(2, DEFAULT_SPIN_POLLS).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            gang.run(8, &|c| assert!(c != 5, "chunk five"));
        }));
        assert!(r.is_err());
        let count = AtomicUsize::new(0);
        gang.run(8, &|_| {
            count.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(count.into_inner(), 8);
    }

    #[test]
    fn a_nested_job_runs_on_the_calling_thread() {
        let gang = Gang::new(2, DEFAULT_SPIN_POLLS).unwrap();
        let count = AtomicUsize::new(0);
        gang.run(4, &|_| {
            gang.run(3, &|_| {
                count.fetch_add(1, Ordering::Relaxed);
            });
        });
        assert_eq!(count.into_inner(), 12);
    }
}
