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
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

use super::spin::{cpu, GapMeter, Wait};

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
    /// How an idle helper waits before it parks.
    wait: Wait,
    /// Under [`Wait::Adaptive`]: how long an idle helper spins (ns), set by the caller
    /// at the start of each job from the gap before it.
    spin_ns: AtomicU64,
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
    /// The gaps between jobs, under [`Wait::Adaptive`].
    meter: Option<GapMeter>,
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
    /// each waiting as `wait` says before it parks when idle.
    pub(super) fn new(threads: usize, wait: Wait) -> std::io::Result<Self> {
        let helpers = threads - 1;
        let shared = Arc::new(Shared {
            wait,
            spin_ns: AtomicU64::new(0),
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
            meter: None,
        };
        for i in 0..helpers {
            let shared = Arc::clone(&gang.shared);
            let handle = thread::Builder::new()
                .name(format!("gimbal-{}", i + 1))
                .spawn(move || helper(&shared, i))?;
            gang.helpers.push((handle.thread().clone(), handle));
        }
        if wait == Wait::Adaptive {
            let clocks = gang.helpers.iter().map(|(_, h)| cpu::Clock::of(h));
            gang.meter = Some(GapMeter::new(clocks.collect()));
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
        if let Some(meter) = &self.meter {
            let budget = meter.job_starts().as_nanos();
            s.spin_ns
                .store(budget.try_into().unwrap_or(u64::MAX), Ordering::Relaxed);
        }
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
        if let Some(meter) = &self.meter {
            meter.job_ends();
        }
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
        let mut ticket = next_job(s, i, seen);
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
/// as `s.wait` says, then parks (announcing it in `sleeping[i]`, so the caller knows to
/// unpark).
fn next_job(s: &Shared, i: usize, seen: u64) -> u64 {
    let poll = |polls: u32| {
        for _ in 0..polls {
            let t = s.ticket.load(Ordering::Acquire);
            if t >> NUMBER_SHIFT != seen {
                return Some(t);
            }
            std::hint::spin_loop();
        }
        None
    };
    match s.wait {
        Wait::Polls(n) => {
            if let Some(t) = poll(n) {
                return t;
            }
        }
        Wait::Adaptive => {
            let budget = Duration::from_nanos(s.spin_ns.load(Ordering::Relaxed));
            let start = Instant::now();
            // The clock is read once per 64 polls (a few microseconds).
            while start.elapsed() < budget {
                if let Some(t) = poll(64) {
                    return t;
                }
            }
        }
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
    fn every_chunk_runs_once_and_helpers_take_part() {
        let gang = Gang::new(3, Wait::Adaptive).unwrap();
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
        for wait in [Wait::Adaptive, Wait::Polls(0), Wait::Polls(1024)] {
            let gang = Gang::new(2, wait).unwrap();
            // Gaps shorter and longer than what the adaptive wait spins through.
            for pause_us in [0, 300, 5000, 300, 5000] {
                thread::sleep(Duration::from_micros(pause_us));
                let sum = AtomicUsize::new(0);
                gang.run(10, &|c| {
                    sum.fetch_add(c, Ordering::Relaxed);
                });
                assert_eq!(sum.into_inner(), 45, "{wait:?}");
            }
        }
    }

    #[test]
    fn a_panic_reaches_the_caller_and_the_gang_still_works() {
        let gang = Gang::new(2, Wait::Polls(1024)).unwrap();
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
        let gang = Gang::new(2, Wait::Polls(1024)).unwrap();
        let count = AtomicUsize::new(0);
        gang.run(4, &|_| {
            gang.run(3, &|_| {
                count.fetch_add(1, Ordering::Relaxed);
            });
        });
        assert_eq!(count.into_inner(), 12);
    }
}
