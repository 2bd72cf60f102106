//! Counts of the event path's root-search work (feature `event-stats`, off by default):
//! how many RK4 trial steps each zero-crossing search integrates and how many closed-form
//! evaluations each break-away search makes, per thread. They measure how good the
//! searches' seeds are; `examples/event_stats.rs` prints them for the bench workload and
//! the fidelity runs.

use std::cell::RefCell;

/// Histogram bins: searches that took `BINS - 1` or more evaluations share the last one.
pub const BINS: usize = 16;

/// How many evaluations each search of one kind took.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Histogram {
    /// `bins[k]`: searches that took `k` evaluations (the last bin: `BINS - 1` or more).
    pub bins: [u64; BINS],
    /// Evaluations of all searches together.
    pub evaluations: u64,
}

impl Histogram {
    /// Number of searches.
    pub fn searches(&self) -> u64 {
        self.bins.iter().sum()
    }

    /// Mean evaluations per search.
    pub fn mean(&self) -> f64 {
        self.evaluations as f64 / self.searches().max(1) as f64
    }

    /// Adds another histogram's counts to this one.
    pub fn add(&mut self, other: &Histogram) {
        for (a, b) in self.bins.iter_mut().zip(other.bins) {
            *a += b;
        }
        self.evaluations += other.evaluations;
    }

    fn record(&mut self, evaluations: usize) {
        self.bins[evaluations.min(BINS - 1)] += 1;
        self.evaluations += evaluations as u64;
    }
}

/// The root searches run on this thread since the last [`take`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EventStats {
    /// RK4 trial steps per zero-crossing search.
    pub crossing_trials: Histogram,
    /// Closed-form evaluations of the stick torque per break-away search (the two ends of
    /// the stick phase, which decide whether there is a break-away, not counted).
    pub break_away_evaluations: Histogram,
    /// Event lanes that the batch kernel's event pass finished (their searches are in
    /// neither histogram).
    pub event_pass_finished: u64,
    /// Event lanes that the event pass handed back to the scalar path (their searches on
    /// that path are in the histograms).
    pub event_pass_fallbacks: u64,
}

thread_local! {
    static STATS: RefCell<EventStats> = RefCell::new(EventStats::default());
}

/// This thread's counts since the last call; resets them.
pub fn take() -> EventStats {
    STATS.with(|s| std::mem::take(&mut *s.borrow_mut()))
}

/// Adds one event pass's lanes: `finished` by it, `fallbacks` redone on the scalar path.
pub(crate) fn record_event_pass(finished: u64, fallbacks: u64) {
    STATS.with(|s| {
        let mut s = s.borrow_mut();
        s.event_pass_finished += finished;
        s.event_pass_fallbacks += fallbacks;
    });
}

/// Which histogram a [`Tally`] adds to.
#[derive(Clone, Copy)]
pub(crate) enum Search {
    Crossing,
    BreakAway,
}

/// Counts the evaluations of one search and adds the count to its histogram when the
/// search ends (is dropped), whichever way it returns.
pub(crate) struct Tally {
    search: Search,
    count: std::cell::Cell<usize>,
}

impl Tally {
    pub(crate) fn new(search: Search) -> Self {
        Self {
            search,
            count: std::cell::Cell::new(0),
        }
    }

    pub(crate) fn add(&self) {
        self.count.set(self.count.get() + 1);
    }
}

impl Drop for Tally {
    fn drop(&mut self) {
        let k = self.count.get();
        STATS.with(|s| {
            let mut s = s.borrow_mut();
            match self.search {
                Search::Crossing => s.crossing_trials.record(k),
                Search::BreakAway => s.break_away_evaluations.record(k),
            }
        });
    }
}
