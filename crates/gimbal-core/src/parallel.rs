//! Explicit parallelism: an owned rayon pool of a chosen size, or the sequential path.

use std::marker::PhantomData;
use std::ops::Range;

use rayon::{ThreadPool, ThreadPoolBuilder};

use crate::error::{GimbalError, Result};

/// How a batch runs its per-instance kernels.
///
/// One thread runs on the calling thread with no pool at all; more threads use a pool that
/// this value owns, so two simulators never contend for rayon's global pool.
#[derive(Debug)]
pub struct Parallelism {
    pool: Option<ThreadPool>,
    threads: usize,
}

impl Parallelism {
    /// `None` uses every core the OS reports; `Some(0)` is an error.
    pub fn new(threads: Option<usize>) -> Result<Self> {
        let threads = match threads {
            Some(0) => {
                return Err(GimbalError::OutOfRange {
                    name: "num_threads".into(),
                    message: "must be >= 1 (or None for all cores), got 0".into(),
                })
            }
            Some(n) => n,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        if threads == 1 {
            return Ok(Self::sequential());
        }
        let pool = ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("gimbal-{i}"))
            .build()
            .map_err(|e| GimbalError::ThreadPool {
                threads,
                reason: e.to_string(),
            })?;
        Ok(Self {
            pool: Some(pool),
            threads,
        })
    }

    /// Runs everything on the calling thread.
    pub fn sequential() -> Self {
        Self {
            pool: None,
            threads: 1,
        }
    }

    /// Number of worker threads (1 for the sequential path).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f` inside the pool, or directly when sequential.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }

    /// Instances per rayon task for a batch of `n`: a few tasks per thread, and never so
    /// few instances that dispatch dominates.
    pub fn chunk_len(&self, n: usize) -> usize {
        const MIN_CHUNK: usize = 256;
        n.div_ceil(4 * self.threads).max(MIN_CHUNK).min(n.max(1))
    }
}

/// A mutable slice that parallel workers write in disjoint ranges: the task's per-instance
/// outputs, written by whichever worker stepped those instances.
pub(crate) struct DisjointMut<'a, T> {
    ptr: *mut T,
    len: usize,
    _slice: PhantomData<&'a mut [T]>,
}

// SAFETY: a DisjointMut only hands out ranges of its slice, and `range`'s contract makes
// concurrent ranges disjoint, so sharing it across threads is sharing `&mut [T]` pieces.
unsafe impl<T: Send> Send for DisjointMut<'_, T> {}
unsafe impl<T: Send> Sync for DisjointMut<'_, T> {}

impl<'a, T> DisjointMut<'a, T> {
    pub(crate) fn new(slice: &'a mut [T]) -> Self {
        Self {
            ptr: slice.as_mut_ptr(),
            len: slice.len(),
            _slice: PhantomData,
        }
    }

    /// The elements in `range`.
    ///
    /// # Safety
    /// Ranges obtained while another is still in use must not overlap.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn range(&self, range: Range<usize>) -> &'a mut [T] {
        assert!(
            range.start <= range.end && range.end <= self.len,
            "range out of bounds"
        );
        // SAFETY: in bounds (checked above) and, by the caller's contract, not aliased.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(range.start), range.len()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_threads_is_an_error_and_one_is_sequential() {
        assert!(Parallelism::new(Some(0)).is_err());
        let p = Parallelism::new(Some(1)).unwrap();
        assert!(p.pool.is_none());
        assert_eq!(p.threads(), 1);
        assert_eq!(
            Parallelism::new(Some(3))
                .unwrap()
                .install(rayon::current_num_threads),
            3
        );
    }

    #[test]
    fn chunks_cover_small_and_large_batches() {
        let p = Parallelism::new(Some(2)).unwrap();
        assert_eq!(p.chunk_len(1), 1);
        assert_eq!(p.chunk_len(100), 100);
        assert_eq!(p.chunk_len(1 << 20), (1 << 20) / 8);
    }
}
