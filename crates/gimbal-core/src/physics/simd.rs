//! The one place that decides how the batch kernel's vectorized passes run: with AVX-512,
//! with AVX2, or lane by lane.
//!
//! The CPU is asked once per process. The environment variable [`ENV_VAR`]
//! (`GIMBAL_GYM_SIMD`), read once, the first time a [`Batch`](crate::Batch) is built,
//! may ask for a path: `avx512`, `avx2`, `scalar`, or `auto` (the default when unset or
//! empty: the widest path the CPU has). Asking for a path the CPU lacks, or for an
//! unknown name, makes every [`Batch::new`](crate::Batch::new) fail with an error that
//! says what this CPU supports; it never runs instructions the CPU does not have.
//!
//! Every path gives the same bits: the kernel uses only correctly rounded IEEE-754
//! arithmetic and conversions, comparisons, selections and integer bit operations, never a
//! fused multiply-add, and each of those gives the same result at any vector width. So
//! the choice changes speed, never results; `tests/simd_paths.rs` forces each path and
//! compares the bits.

use std::fmt;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::OnceLock;

use crate::error::{GimbalError, Result};

/// The environment variable that picks a path (`avx512`, `avx2`, `scalar` or `auto`).
pub const ENV_VAR: &str = "GIMBAL_GYM_SIMD";

/// Below this many lanes a pass runs lane by lane whatever the path (unless it names its
/// own minimum): the SIMD passes compute every lane of a block, so a nearly empty block
/// (small batches) is cheaper scalar.
pub(crate) const MIN_LANES: usize = 16;

/// Doubles in the widest vector register of any path (AVX-512): a SIMD loop whose width
/// is a multiple of it runs whole registers on every path.
pub(crate) const VECTOR_LANES: usize = 8;

/// How the kernel's vectorized passes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SimdPath {
    /// 8 doubles per instruction (x86-64 with AVX-512 F and DQ).
    Avx512 = 0,
    /// 4 doubles per instruction (x86-64 with AVX2).
    Avx2 = 1,
    /// Lane by lane, with the target's baseline instructions.
    Scalar = 2,
}

impl SimdPath {
    /// Every path, widest first.
    pub const ALL: [SimdPath; 3] = [SimdPath::Avx512, SimdPath::Avx2, SimdPath::Scalar];

    /// The name [`ENV_VAR`] uses for it.
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Avx512 => "avx512",
            SimdPath::Avx2 => "avx2",
            SimdPath::Scalar => "scalar",
        }
    }

    /// Whether this CPU can run it.
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512dq")
            }
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            SimdPath::Scalar => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// The path named `name` (see [`ENV_VAR`]), or `None` for `auto` and the empty string.
    fn parse(name: &str) -> Result<Option<SimdPath>> {
        let name = name.trim();
        if name.is_empty() || name.eq_ignore_ascii_case("auto") {
            return Ok(None);
        }
        SimdPath::ALL
            .into_iter()
            .find(|p| name.eq_ignore_ascii_case(p.name()))
            .map(Some)
            .ok_or_else(|| GimbalError::UnknownName {
                kind: format!("SIMD path in {ENV_VAR}"),
                name: name.into(),
                valid: "auto, avx512, avx2, scalar".into(),
            })
    }

    fn from_index(i: u8) -> SimdPath {
        SimdPath::ALL[i as usize]
    }
}

impl fmt::Display for SimdPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The widest path this CPU supports (asked once per process).
pub fn detected() -> SimdPath {
    static DETECTED: OnceLock<SimdPath> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        SimdPath::ALL
            .into_iter()
            .find(|p| p.supported())
            .unwrap_or(SimdPath::Scalar)
    })
}

/// The path the passes take now: the one [`force`]d, else the one [`ENV_VAR`] asks for
/// (if valid), else [`detected`]. Always one this CPU supports.
pub fn active() -> SimdPath {
    match FORCED.load(Ordering::Relaxed) {
        NOT_FORCED => requested()
            .as_ref()
            .ok()
            .copied()
            .flatten()
            .unwrap_or_else(detected),
        i => SimdPath::from_index(i),
    }
}

/// Checks what [`ENV_VAR`] asks for: an error if it names an unknown path or one this
/// CPU lacks. [`Batch::new`](crate::Batch::new) calls it, so a bad setting is reported
/// before anything is stepped.
pub fn check_request() -> Result<()> {
    requested().as_ref().map(|_| ()).map_err(Clone::clone)
}

/// Makes every pass in the process take `path` (`None`: back to [`ENV_VAR`] or
/// detection), for tests that compare the paths. A path this CPU lacks is refused.
#[doc(hidden)]
pub fn force(path: Option<SimdPath>) -> Result<()> {
    let index = match path {
        Some(p) => {
            ensure_supported(p, "forced")?;
            p as u8
        }
        None => NOT_FORCED,
    };
    FORCED.store(index, Ordering::Relaxed);
    Ok(())
}

/// How many vectorized passes have run on each path (indexed by `SimdPath as usize`)
/// since the process started, so a test can tell which path really ran.
#[doc(hidden)]
pub fn passes_run() -> [u64; 3] {
    PASSES.each_ref().map(|c| c.load(Ordering::Relaxed))
}

/// Adds a worker's pass counts (indexed by `SimdPath as usize`) to [`passes_run`]; called
/// once per chunk, not per pass, so the shared counters see a few atomic additions per
/// chunk.
pub(crate) fn record(passes: &[u64; 3]) {
    for (total, &n) in PASSES.iter().zip(passes) {
        if n > 0 {
            total.fetch_add(n, Ordering::Relaxed);
        }
    }
}

/// A path this CPU supports: only [`selected`] makes one, so [`lane_loop!`] may run the
/// path's instructions without checking again.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Selected(SimdPath);

impl Selected {
    /// The path for a pass over `lanes` lanes: [`SimdPath::Scalar`] below `min`.
    #[inline(always)]
    pub(crate) fn for_lanes(self, lanes: usize, min: usize) -> SimdPath {
        if lanes < min {
            SimdPath::Scalar
        } else {
            self.0
        }
    }
}

/// [`active`], as a token the passes trust.
pub(crate) fn selected() -> Selected {
    Selected(active())
}

const NOT_FORCED: u8 = u8::MAX;
static FORCED: AtomicU8 = AtomicU8::new(NOT_FORCED);
static PASSES: [AtomicU64; 3] = [AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0)];

/// What [`ENV_VAR`] asked for when first read: `None` for `auto`.
fn requested() -> &'static Result<Option<SimdPath>> {
    static REQUESTED: OnceLock<Result<Option<SimdPath>>> = OnceLock::new();
    REQUESTED.get_or_init(|| {
        let value = std::env::var(ENV_VAR).unwrap_or_default();
        let path = SimdPath::parse(&value)?;
        if let Some(p) = path {
            ensure_supported(p, "requested")?;
        }
        Ok(path)
    })
}

fn ensure_supported(path: SimdPath, how: &str) -> Result<()> {
    if path.supported() {
        return Ok(());
    }
    let available: Vec<_> = SimdPath::ALL
        .into_iter()
        .filter(|p| p.supported())
        .map(SimdPath::name)
        .collect();
    Err(GimbalError::OutOfRange {
        name: ENV_VAR.into(),
        message: format!(
            "SIMD path {path} {how}, but this CPU lacks it; it supports {}",
            available.join(", ")
        ),
    })
}

/// Runs a loop over the lanes of a block on the [`Selected`] path and evaluates to the
/// [`SimdPath`] it took.
///
/// ```ignore
/// lane_loop!(
///     selected, n, width n,
///     (n: usize = n, a: &[f64] = &x[..], out: &mut [f64; BLOCK] = &mut y),
///     setup { let a = &a[..n]; },
///     |l| { out[l] = 2.0 * a[l]; }
/// )
/// ```
///
/// The body is compiled once per path, inside a function with that path's target
/// features: LLVM vectorizes a loop only there, not when the loop is inlined into such a
/// function from a shared helper. The functions see only the listed arguments (each
/// `name: type = value`) and items in scope. The optional `setup` statements run before
/// the loop; re-slicing each slice to the loop's length there lets the compiler drop the
/// bounds checks that would otherwise stop it from vectorizing. On the SIMD paths the loop
/// runs `0..width`: a constant such as the block size, so that no remainder loop is
/// needed (lanes in `n..width` must then be harmless to compute: finite padding whose
/// results nobody reads), or an expression of the arguments. Lane by lane, and for blocks
/// of fewer than [`MIN_LANES`] lanes (or `min`, given as `width W, min M,`), it runs
/// `0..n`.
macro_rules! lane_loop {
    (
        $selected:expr, $n:expr, width $width:expr,
        ($($arg:ident: $ty:ty = $val:expr),* $(,)?),
        |$l:ident| $body:block
    ) => {
        $crate::physics::simd::lane_loop!(
            $selected, $n, width $width, min $crate::physics::simd::MIN_LANES,
            ($($arg: $ty = $val),*), setup {}, |$l| $body
        )
    };
    (
        $selected:expr, $n:expr, width $width:expr,
        ($($arg:ident: $ty:ty = $val:expr),* $(,)?),
        setup { $($setup:tt)* },
        |$l:ident| $body:block
    ) => {
        $crate::physics::simd::lane_loop!(
            $selected, $n, width $width, min $crate::physics::simd::MIN_LANES,
            ($($arg: $ty = $val),*), setup { $($setup)* }, |$l| $body
        )
    };
    (
        $selected:expr, $n:expr, width $width:expr, min $min:expr,
        ($($arg:ident: $ty:ty = $val:expr),* $(,)?),
        setup { $($setup:tt)* },
        |$l:ident| $body:block
    ) => {{
        // An argument that only the SIMD paths' width uses goes unused lane by lane.
        #[allow(clippy::too_many_arguments, clippy::needless_range_loop, unused_variables)]
        #[inline(always)]
        fn scalar(lanes: usize, $($arg: $ty),*) {
            $($setup)*
            for $l in 0..lanes $body
        }
        #[cfg(target_arch = "x86_64")]
        #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
        #[target_feature(enable = "avx512f,avx512dq")]
        unsafe fn avx512($($arg: $ty),*) {
            $($setup)*
            for $l in 0..$width $body
        }
        #[cfg(target_arch = "x86_64")]
        #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
        #[target_feature(enable = "avx2")]
        unsafe fn avx2($($arg: $ty),*) {
            $($setup)*
            for $l in 0..$width $body
        }
        let lanes: usize = $n;
        let path = $crate::physics::simd::Selected::for_lanes($selected, lanes, $min);
        let ($($arg,)*) = ($($val,)*);
        match path {
            // SAFETY: a `Selected` holds only paths this CPU supports.
            #[cfg(target_arch = "x86_64")]
            $crate::physics::simd::SimdPath::Avx512 => unsafe { avx512($($arg),*) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            $crate::physics::simd::SimdPath::Avx2 => unsafe { avx2($($arg),*) },
            _ => scalar(lanes, $($arg),*),
        }
        path
    }};
}
pub(crate) use lane_loop;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_bad_names_are_refused() {
        for p in SimdPath::ALL {
            assert_eq!(SimdPath::parse(p.name()).unwrap(), Some(p));
            assert_eq!(SimdPath::parse(&p.name().to_uppercase()).unwrap(), Some(p));
        }
        assert_eq!(SimdPath::parse("").unwrap(), None);
        assert_eq!(SimdPath::parse(" auto ").unwrap(), None);
        let err = SimdPath::parse("sse9").unwrap_err().to_string();
        assert!(
            err.contains("sse9") && err.contains("avx512, avx2"),
            "{err}"
        );
    }

    #[test]
    fn detection_picks_the_widest_supported_path() {
        let d = detected();
        assert!(d.supported() && SimdPath::Scalar.supported());
        let wider = &SimdPath::ALL[..d as usize];
        assert!(wider.iter().all(|p| !p.supported()), "{d}");
    }

    #[test]
    fn small_blocks_run_lane_by_lane() {
        let s = Selected(detected());
        assert_eq!(s.for_lanes(MIN_LANES - 1, MIN_LANES), SimdPath::Scalar);
        assert_eq!(s.for_lanes(MIN_LANES, MIN_LANES), detected());
        assert_eq!(s.for_lanes(1, 1), detected());
    }

    #[test]
    fn every_path_computes_the_same_lanes() {
        const W: usize = 32;
        let x: [f64; W] = std::array::from_fn(|l| l as f64 * 0.37 - 3.0);
        let f = |x: f64| x * x + 1.0 / (1.0 + x);
        let expected = x.map(|x| f(x).to_bits());
        for path in SimdPath::ALL.into_iter().filter(|p| p.supported()) {
            for n in [5, W] {
                let mut y = [f64::NAN; W];
                let ran = lane_loop!(
                    Selected(path), n, width W,
                    (x: &[f64; W] = &x, y: &mut [f64; W] = &mut y),
                    |l| { y[l] = x[l] * x[l] + 1.0 / (1.0 + x[l]); }
                );
                assert_eq!(
                    ran,
                    if n < MIN_LANES {
                        SimdPath::Scalar
                    } else {
                        path
                    }
                );
                let y = y.map(f64::to_bits);
                assert_eq!(y[..n], expected[..n], "{path}, {n} lanes");
                // Lane by lane, lanes past `n` are left alone.
                assert!(y[n..].iter().all(|&b| b == f64::NAN.to_bits()));
            }
        }
    }
}
