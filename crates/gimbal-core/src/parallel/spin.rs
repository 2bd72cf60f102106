//! How long an idle helper spins for the next job before it parks: the setting, and the
//! adaptive rule that watches the gaps between jobs.
//!
//! Waking a parked helper is slow (on the 2-core VM of docs/performance.md, section 3.5, it
//! costs most of a step's second thread), while a helper that spins holds a core that the
//! caller's side may need between steps. So by default a helper spins through a gap only when the last
//! gap was short, nothing but the calling thread ran in it, and the calling thread had its
//! core through the job before it, as far as the CPU clocks tell: a stepping loop with
//! numpy actions on cores it does not share. A policy that runs threads of its own between
//! steps (PyTorch's intra-op threads), other processes competing for the cores, or a long
//! gap make the helpers park.

use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// How an idle helper waits for the next job before it parks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Wait {
    /// [`spin_budget`] of the last gap between jobs. The default.
    Adaptive,
    /// Spin this many polls of the job ticket (each followed by a spin-loop pause, a few
    /// ns), then park, whatever the gaps: [`SPIN_ENV_VAR`]'s setting.
    Polls(u32),
}

/// The longest gap between jobs that an idle helper spins through under [`Wait::Adaptive`]:
/// at 4096 instances on the 2-core VM, the Python side of a step with numpy actions takes
/// 0.1-0.3 ms, a small PyTorch MLP's forward pass 1.2-1.7 ms.
pub const SPIN_THROUGH: Duration = Duration::from_micros(500);
/// How long an idle helper spins under [`Wait::Adaptive`] when it does not spin through
/// the gap, before it parks.
pub const SHORT_SPIN: Duration = Duration::from_micros(20);
/// Under [`Wait::Adaptive`], the share of a gap that threads other than the gang's may
/// spend on the CPU before the helpers stop spinning through gaps: they would take a core
/// those threads need.
const OTHERS_SHARE: f64 = 0.25;

/// The environment variable that fixes the polls an idle helper makes before it parks (an
/// integer in 0..=[`MAX_SPIN_POLLS`]; unset: [`Wait::Adaptive`]), read once per process.
pub const SPIN_ENV_VAR: &str = "GIMBAL_GYM_SPIN_POLLS";
/// Largest accepted [`SPIN_ENV_VAR`]: about a tenth of a second of spinning.
pub const MAX_SPIN_POLLS: u32 = 20_000_000;

/// The wait [`SPIN_ENV_VAR`] asks for, or why it is not a valid setting.
pub(crate) fn wait_setting() -> Result<Wait, String> {
    static WAIT: OnceLock<Result<Wait, String>> = OnceLock::new();
    WAIT.get_or_init(|| parse_wait(std::env::var(SPIN_ENV_VAR).ok().as_deref()))
        .clone()
}

/// [`SPIN_ENV_VAR`]'s value (`None` when unset) as a wait.
fn parse_wait(value: Option<&str>) -> Result<Wait, String> {
    let Some(v) = value else {
        return Ok(Wait::Adaptive);
    };
    v.trim()
        .parse::<u32>()
        .ok()
        .filter(|&n| n <= MAX_SPIN_POLLS)
        .map(Wait::Polls)
        .ok_or_else(|| format!("must be an integer from 0 to {MAX_SPIN_POLLS} (polls), got {v:?}"))
}

/// Under [`Wait::Adaptive`], the least share of a job's wall time that the calling thread
/// must have run on a CPU for the helpers to spin through the next gap: below it, other
/// processes (or a host that takes the VM's cores) compete for the cores, and a spinning
/// helper would take time they need.
const CALLER_SHARE: f64 = 0.9;

/// What the caller saw of the last job and the gap after it (`None`: a clock could not be
/// read).
#[derive(Clone, Copy, Debug)]
struct Seen {
    /// The gap between the last job's end and this job's start.
    gap: Duration,
    /// The CPU time that threads outside the gang spent in the gap.
    others: Option<Duration>,
    /// The last job's wall time and the calling thread's CPU time in it.
    job: Option<(Duration, Duration)>,
}

/// How long an idle helper spins for the next job: through the gap (twice its last
/// length) when the last gap was short and nothing else ran in it, and the caller had its
/// core through the last job; else [`SHORT_SPIN`].
fn spin_budget(seen: Seen) -> Duration {
    let Seen { gap, others, job } = seen;
    let quiet = others.is_some_and(|o| o.as_secs_f64() <= OTHERS_SHARE * gap.as_secs_f64());
    let own_core =
        job.is_some_and(|(wall, cpu)| cpu.as_secs_f64() >= CALLER_SHARE * wall.as_secs_f64());
    if quiet && own_core && gap <= SPIN_THROUGH {
        (2 * gap).max(SHORT_SPIN)
    } else {
        SHORT_SPIN
    }
}

/// Clock readings at a job's start or end.
#[derive(Clone, Copy)]
struct Reading {
    wall: Instant,
    /// CPU time of the whole process, of the calling thread, of the helpers.
    cpu: Option<[Duration; 3]>,
}

/// The readings of the last job.
#[derive(Clone, Copy, Default)]
struct Marks {
    start: Option<Reading>,
    end: Option<Reading>,
}

/// What the caller measures of its jobs and the gaps between them, under
/// [`Wait::Adaptive`].
pub(super) struct GapMeter {
    /// The helpers' CPU clocks (`None`: not all of them can be read).
    helpers: Option<Vec<cpu::Clock>>,
    marks: Mutex<Marks>,
}

impl GapMeter {
    /// A meter for a gang whose helpers have these CPU clocks.
    pub(super) fn new(helpers: Option<Vec<cpu::Clock>>) -> Self {
        Self {
            helpers,
            marks: Mutex::new(Marks::default()),
        }
    }

    fn read(&self) -> Reading {
        let cpu = (|| {
            let mut helpers = Duration::ZERO;
            for clock in self.helpers.as_ref()? {
                helpers += clock.read()?;
            }
            Some([
                cpu::Clock::PROCESS.read()?,
                cpu::Clock::THREAD.read()?,
                helpers,
            ])
        })();
        Reading {
            wall: Instant::now(),
            cpu,
        }
    }

    /// At a job's start: how long an idle helper should spin after it, from the last job
    /// and the gap since its end.
    pub(super) fn job_starts(&self) -> Duration {
        let now = self.read();
        let mut marks = self.marks.lock().unwrap_or_else(|e| e.into_inner());
        let last = std::mem::replace(
            &mut *marks,
            Marks {
                start: Some(now),
                end: None,
            },
        );
        let (Some(start), Some(end)) = (last.start, last.end) else {
            return SHORT_SPIN;
        };
        // Other threads' CPU in the gap: the process's, less the caller's and the helpers'.
        let others = match (end.cpu, now.cpu) {
            (Some([p0, c0, h0]), Some([p1, c1, h1])) => {
                let own = c1.saturating_sub(c0) + h1.saturating_sub(h0);
                Some(p1.saturating_sub(p0).saturating_sub(own))
            }
            _ => None,
        };
        let job = match (start.cpu, end.cpu) {
            (Some([_, c0, _]), Some([_, c1, _])) => {
                Some((end.wall - start.wall, c1.saturating_sub(c0)))
            }
            _ => None,
        };
        spin_budget(Seen {
            gap: now.wall - end.wall,
            others,
            job,
        })
    }

    /// At a job's end.
    pub(super) fn job_ends(&self) {
        let now = self.read();
        self.marks.lock().unwrap_or_else(|e| e.into_inner()).end = Some(now);
    }
}

/// CPU-time clocks of the process and of threads, where the OS has them.
pub(super) mod cpu {
    use std::time::Duration;

    /// A CPU-time clock.
    #[derive(Clone, Copy, Debug)]
    pub struct Clock(#[cfg(target_os = "linux")] libc::clockid_t);

    impl Clock {
        /// The whole process's CPU time.
        #[cfg(target_os = "linux")]
        pub const PROCESS: Self = Self(libc::CLOCK_PROCESS_CPUTIME_ID);
        /// The calling thread's CPU time.
        #[cfg(target_os = "linux")]
        pub const THREAD: Self = Self(libc::CLOCK_THREAD_CPUTIME_ID);
        #[cfg(not(target_os = "linux"))]
        pub const PROCESS: Self = Self();
        #[cfg(not(target_os = "linux"))]
        pub const THREAD: Self = Self();

        /// The CPU clock of the thread behind `handle`.
        #[cfg(target_os = "linux")]
        pub fn of<T>(handle: &std::thread::JoinHandle<T>) -> Option<Self> {
            use std::os::unix::thread::JoinHandleExt;
            let mut id: libc::clockid_t = 0;
            // SAFETY: the thread is joinable (its handle is borrowed), so its pthread_t
            // is valid; `id` is a valid place to write the clock to.
            let rc = unsafe { libc::pthread_getcpuclockid(handle.as_pthread_t(), &mut id) };
            (rc == 0).then_some(Self(id))
        }
        #[cfg(not(target_os = "linux"))]
        pub fn of<T>(_handle: &std::thread::JoinHandle<T>) -> Option<Self> {
            None
        }

        /// The clock's time, or `None` where it cannot be read.
        #[cfg(target_os = "linux")]
        pub fn read(self) -> Option<Duration> {
            let mut t = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: `t` is a valid timespec to write to.
            let rc = unsafe { libc::clock_gettime(self.0, &mut t) };
            let secs = u64::try_from(t.tv_sec).ok()?;
            let nanos = u32::try_from(t.tv_nsec).ok()?;
            (rc == 0).then(|| Duration::new(secs, nanos))
        }
        #[cfg(not(target_os = "linux"))]
        pub fn read(self) -> Option<Duration> {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spin_setting_is_a_bounded_integer() {
        assert_eq!(parse_wait(None), Ok(Wait::Adaptive));
        assert_eq!(parse_wait(Some("0")), Ok(Wait::Polls(0)));
        assert_eq!(parse_wait(Some(" 16384 ")), Ok(Wait::Polls(16384)));
        for bad in ["", "-1", "1e4", "fast", "20000001"] {
            let e = parse_wait(Some(bad)).unwrap_err();
            assert!(e.contains("from 0 to 20000000") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn helpers_spin_through_short_quiet_gaps_only() {
        let us = Duration::from_micros;
        let job = Some((us(700), us(690)));
        let budget = |gap, others, job| spin_budget(Seen { gap, others, job });
        let quiet = Some(Duration::ZERO);
        assert_eq!(budget(us(0), quiet, job), SHORT_SPIN);
        assert_eq!(budget(us(200), quiet, job), us(400));
        assert_eq!(budget(us(200), Some(us(50)), job), us(400));
        assert_eq!(budget(SPIN_THROUGH, quiet, job), 2 * SPIN_THROUGH);
        // Long gaps, gaps where other threads ran, jobs where the caller lost its core,
        // and whatever nobody could measure.
        assert_eq!(budget(SPIN_THROUGH + us(1), quiet, job), SHORT_SPIN);
        assert_eq!(budget(Duration::from_secs(3600), quiet, job), SHORT_SPIN);
        assert_eq!(budget(us(200), Some(us(51)), job), SHORT_SPIN);
        assert_eq!(budget(us(200), quiet, Some((us(700), us(600)))), SHORT_SPIN);
        assert_eq!(budget(us(200), None, job), SHORT_SPIN);
        assert_eq!(budget(us(200), quiet, None), SHORT_SPIN);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn cpu_clocks_count_work_on_their_threads_only() {
        let busy = |d: Duration| {
            let t = Instant::now();
            while t.elapsed() < d {
                std::hint::spin_loop();
            }
        };
        let handle = std::thread::spawn(move || busy(Duration::from_millis(30)));
        let clock = cpu::Clock::of(&handle).unwrap();
        let [p0, t0, h0] =
            [cpu::Clock::PROCESS, cpu::Clock::THREAD, clock].map(|c| c.read().unwrap());
        std::thread::sleep(Duration::from_millis(20));
        let [p1, t1, h1] =
            [cpu::Clock::PROCESS, cpu::Clock::THREAD, clock].map(|c| c.read().unwrap());
        handle.join().unwrap();
        // This thread slept; the other one spun, and the process counts its time.
        assert!(t1 - t0 < Duration::from_millis(5), "{:?}", t1 - t0);
        assert!(h1 - h0 > Duration::from_millis(1), "{:?}", h1 - h0);
        assert!(p1 - p0 >= h1 - h0, "{:?} {:?}", p1 - p0, h1 - h0);
    }
}
