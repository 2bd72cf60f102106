//! Explicit parallelism: an owned worker gang of a chosen size, or the sequential path.

mod gang;
mod spin;

use std::marker::PhantomData;
use std::ops::Range;

use crate::error::{GimbalError, Result};
use gang::Gang;

/// How a batch runs its per-instance kernels.
///
/// One thread runs on the calling thread with no helpers at all; more threads use a gang
/// of helper threads that this value owns (the calling thread works too), so two
/// simulators never contend for one pool.
#[derive(Debug)]
pub struct Parallelism {
    gang: Option<Gang>,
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
        // Checked at every thread count, so a bad setting never goes unnoticed.
        let wait = spin::wait_setting().map_err(|message| GimbalError::OutOfRange {
            name: spin::SPIN_ENV_VAR.into(),
            message,
        })?;
        if threads == 1 {
            return Ok(Self::sequential());
        }
        let gang = Gang::new(threads, wait).map_err(|e| GimbalError::ThreadPool {
            threads,
            reason: e.to_string(),
        })?;
        Ok(Self {
            gang: Some(gang),
            threads,
        })
    }

    /// Runs everything on the calling thread.
    pub fn sequential() -> Self {
        Self {
            gang: None,
            threads: 1,
        }
    }

    /// Number of worker threads, the calling thread included (1 for the sequential path).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f(c)` for every chunk `c` in `0..chunks`, each once, spread over the threads
    /// (in order on the calling thread when sequential); returns when all are done. A
    /// panic in `f` reaches the caller.
    pub fn for_each_chunk(&self, chunks: usize, f: impl Fn(usize) + Sync) {
        match &self.gang {
            Some(gang) if chunks > 1 => gang.run(chunks, &f),
            _ => (0..chunks).for_each(f),
        }
    }

    /// Instances per chunk for a batch of `n`: a few chunks per thread, and never so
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

    /// Number of elements.
    pub(crate) fn len(&self) -> usize {
        self.len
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
        assert!(p.gang.is_none());
        assert_eq!(p.threads(), 1);
        assert_eq!(Parallelism::new(Some(3)).unwrap().threads(), 3);
    }

    #[test]
    fn chunks_cover_small_and_large_batches() {
        let p = Parallelism::new(Some(2)).unwrap();
        assert_eq!(p.chunk_len(1), 1);
        assert_eq!(p.chunk_len(100), 100);
        assert_eq!(p.chunk_len(1 << 20), (1 << 20) / 8);
    }
}
