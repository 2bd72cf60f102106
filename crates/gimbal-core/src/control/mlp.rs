//! A small batched multilayer perceptron on the task's observations: tanh hidden layers of
//! at most [`MAX_HIDDEN`] units (none: a linear policy), a linear output of one value per
//! axis, clipped to the action range [-1, 1]. Its weights come from outside (numpy, an
//! evolution strategy), so that whole episodes of a learned policy run in Rust
//! ([`crate::eval::rollout`]).
//!
//! # The network
//!
//! ```text
//! x   = (obs - input_mean) ⊙ input_scale          (obs_dim entries, shared by the bank)
//! h_l = tanh(h_{l-1} W_l + b_l)                   (hidden layers, W_l of shape (in, out))
//! a   = clip(h_L W_out + b_out, -1, 1)            (one normalized voltage per axis)
//! ```
//!
//! A *bank* holds `count` networks of one architecture; on a batch of `n` observations
//! (`n` a multiple of `count`) instance `i` runs network `i / (n / count)`: one network
//! for every instance, one per instance, or one per block of instances (a population of
//! candidates of an evolution strategy, each on the same block of plants).
//!
//! Arithmetic is `f32` (the observation's type), with the sums in the order of the
//! formulas above (input index ascending) and [`tanh`] a rational approximation within a
//! few `f32` roundings of the exact function; so the output is that of the same network in
//! numpy within float rounding, and bitwise the same for any thread count (the policy runs
//! on the calling thread and allocates nothing per step).

use crate::control::policy::ActionValue;
use crate::error::{GimbalError, Result};
use crate::AXES;

/// The most units a hidden layer may have.
pub const MAX_HIDDEN: usize = 64;
/// The most hidden layers.
pub const MAX_HIDDEN_LAYERS: usize = 4;

/// tanh in `f32`, as a rational function of degree 13/6 on [-7.905, 7.905] (the clamp
/// beyond which tanh rounds to ±1 in `f32`), Eigen's `generic_fast_tanh_float`: within
/// a few units in the last place of the exact value, branch-free, so it vectorizes.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_6e-3;
    const B4: f32 = 1.185_347e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let p = ((((((A13 * x2 + A11) * x2 + A9) * x2 + A7) * x2 + A5) * x2 + A3) * x2 + A1) * x;
    let q = ((B6 * x2 + B4) * x2 + B2) * x2 + B0;
    p / q
}

/// A bank of MLPs of one architecture; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layer widths: the input (obs_dim), the hidden layers, then [`AXES`].
    sizes: Vec<usize>,
    /// Networks in the bank, >= 1.
    count: usize,
    /// Per network, per layer: W (in × out, row-major) then b (out).
    params: Vec<f32>,
    /// Values per network in `params`.
    stride: usize,
    /// Subtracted from each observation entry (obs_dim), shared by the bank.
    input_mean: Vec<f32>,
    /// Multiplies each centred entry (obs_dim), shared by the bank.
    input_scale: Vec<f32>,
}

fn shape_err(name: String, expected: String, got: usize) -> GimbalError {
    GimbalError::Shape {
        name,
        expected,
        got: format!("{got} values"),
    }
}

fn check_finite(name: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(GimbalError::NonFinite {
            name: name.into(),
            index,
            value: f64::from(values[index]),
        }),
        None => Ok(()),
    }
}

impl Mlp {
    /// A bank of `count` networks with layer widths `sizes` (the observation size, the
    /// hidden widths, then 2). `weights[l]` holds `count × sizes[l] × sizes[l + 1]`
    /// values (network, in, out; row-major) and `biases[l]` `count × sizes[l + 1]`;
    /// `input_mean` and `input_scale` `sizes[0]` values each (None: 0 and 1).
    ///
    /// Errors: a count of 0, an input narrower than 1, more than [`MAX_HIDDEN_LAYERS`]
    /// hidden layers or one wider than [`MAX_HIDDEN`] units, an output other than 2
    /// ([`GimbalError::OutOfRange`]); an array of another length
    /// ([`GimbalError::Shape`]); a value that is not finite ([`GimbalError::NonFinite`]).
    pub fn new(
        sizes: &[usize],
        count: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        input_mean: Option<&[f32]>,
        input_scale: Option<&[f32]>,
    ) -> Result<Self> {
        let range = |name: &str, message: String| GimbalError::OutOfRange {
            name: name.into(),
            message,
        };
        if count == 0 {
            return Err(range("count", "a bank needs >= 1 network, got 0".into()));
        }
        if sizes.len() < 2 || sizes[0] == 0 {
            return Err(range(
                "sizes",
                format!("need the input size (>= 1) and the output size, got {sizes:?}"),
            ));
        }
        let hidden = &sizes[1..sizes.len() - 1];
        if hidden.len() > MAX_HIDDEN_LAYERS {
            return Err(range(
                "sizes",
                format!(
                    "at most {MAX_HIDDEN_LAYERS} hidden layers, got {} ({sizes:?})",
                    hidden.len()
                ),
            ));
        }
        if let Some(&w) = hidden.iter().find(|&&w| w == 0 || w > MAX_HIDDEN) {
            return Err(range(
                "sizes",
                format!("hidden layers have 1 to {MAX_HIDDEN} units, got {w} ({sizes:?})"),
            ));
        }
        if sizes[sizes.len() - 1] != AXES {
            return Err(range(
                "sizes",
                format!(
                    "the output layer has {AXES} units (one action per axis), got {}",
                    sizes[sizes.len() - 1]
                ),
            ));
        }
        let layers = sizes.len() - 1;
        if weights.len() != layers || biases.len() != layers {
            return Err(range(
                "weights",
                format!(
                    "{layers} weight matrices and bias vectors for sizes {sizes:?}, got {} and {}",
                    weights.len(),
                    biases.len()
                ),
            ));
        }
        let stride: usize = sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        let mut params = Vec::with_capacity(count * stride);
        for (l, (w, b)) in weights.iter().zip(biases).enumerate() {
            let (i, o) = (sizes[l], sizes[l + 1]);
            if w.len() != count * i * o {
                return Err(shape_err(
                    format!("weights[{l}]"),
                    format!("({count}, {i}, {o}) = {} values", count * i * o),
                    w.len(),
                ));
            }
            if b.len() != count * o {
                return Err(shape_err(
                    format!("biases[{l}]"),
                    format!("({count}, {o}) = {} values", count * o),
                    b.len(),
                ));
            }
            check_finite(&format!("weights[{l}]"), w)?;
            check_finite(&format!("biases[{l}]"), b)?;
        }
        for k in 0..count {
            for (l, (w, b)) in weights.iter().zip(biases).enumerate() {
                let (i, o) = (sizes[l], sizes[l + 1]);
                params.extend_from_slice(&w[k * i * o..(k + 1) * i * o]);
                params.extend_from_slice(&b[k * o..(k + 1) * o]);
            }
        }
        let input = sizes[0];
        let vector = |name: &str, given: Option<&[f32]>, default: f32| -> Result<Vec<f32>> {
            match given {
                None => Ok(vec![default; input]),
                Some(v) if v.len() != input => Err(shape_err(
                    name.into(),
                    format!("({input},) = {input} values"),
                    v.len(),
                )),
                Some(v) => check_finite(name, v).map(|()| v.to_vec()),
            }
        };
        Ok(Self {
            sizes: sizes.to_vec(),
            count,
            params,
            stride,
            input_mean: vector("input_mean", input_mean, 0.0)?,
            input_scale: vector("input_scale", input_scale, 1.0)?,
        })
    }

    /// Layer widths: the input, the hidden layers, the output.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Observation entries the networks read.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Networks in the bank.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Parameters (weights and biases) of one network.
    pub fn params_per_network(&self) -> usize {
        self.stride
    }

    /// Checks a batch of `num_envs` observations against the bank: `num_envs` a
    /// multiple of the bank's count, every observation exactly the input size.
    pub fn check_batch(&self, num_envs: usize, obs_dim: usize) -> Result<()> {
        if obs_dim != self.input_dim() {
            return Err(GimbalError::OutOfRange {
                name: "obs_dim".into(),
                message: format!(
                    "the MLP reads observations of {} entries, the scenario's have {obs_dim}",
                    self.input_dim()
                ),
            });
        }
        if num_envs == 0 || !num_envs.is_multiple_of(self.count) {
            return Err(GimbalError::OutOfRange {
                name: "num_envs".into(),
                message: format!(
                    "must be a positive multiple of the bank's {} network(s), got {num_envs}",
                    self.count
                ),
            });
        }
        Ok(())
    }

    /// The normalized actions of every observation in `obs` (`n × input_dim` entries,
    /// finite, `n` a multiple of the bank's count) into `out` (`n × 2`): instance `i` by
    /// network `i / (n / count)`. Checked before anything is written; allocates nothing.
    pub fn act<A: ActionValue>(&self, obs: &[f32], out: &mut [A]) -> Result<()> {
        let input = self.input_dim();
        let n = out.len() / AXES;
        if out.len() != n * AXES || obs.len() != n * input {
            return Err(GimbalError::Shape {
                name: "obs".into(),
                expected: format!("(n, {input}) observations and (n, {AXES}) actions"),
                got: format!("{} and {} values", obs.len(), out.len()),
            });
        }
        self.check_batch(n, input)?;
        check_finite("obs", obs)?;
        let per_network = n / self.count;
        let mut a = [0.0f32; MAX_HIDDEN];
        let mut b = [0.0f32; MAX_HIDDEN];
        for (env, (o, y)) in obs
            .chunks_exact(input)
            .zip(out.chunks_exact_mut(AXES))
            .enumerate()
        {
            let normalized = o
                .iter()
                .zip(self.input_mean.iter().zip(&self.input_scale))
                .map(|(&v, (&m, &s))| (v - m) * s);
            let k = env / per_network;
            let mut p = &self.params[k * self.stride..(k + 1) * self.stride];
            let (mut cur, mut next) = (&mut a, &mut b);
            let layers = self.sizes.len() - 1;
            for l in 0..layers {
                let (i, o) = (self.sizes[l], self.sizes[l + 1]);
                let (w, rest) = p.split_at(i * o);
                let (bias, rest) = rest.split_at(o);
                p = rest;
                let h = &mut cur[..o];
                if l == 0 {
                    dense(w, bias, normalized.clone(), h);
                } else {
                    dense(w, bias, next[..i].iter().copied(), h);
                }
                if l + 1 < layers {
                    for v in h.iter_mut() {
                        *v = tanh(*v);
                    }
                    std::mem::swap(&mut cur, &mut next);
                } else {
                    for (ya, &v) in y.iter_mut().zip(h.iter()) {
                        *ya = A::from_f64(f64::from(v).clamp(-1.0, 1.0));
                    }
                }
            }
        }
        Ok(())
    }
}

/// y = x W + b, W of shape (|x|, y.len()) row-major, summed over x in index order
/// (the inner loop runs along y, so it vectorizes without reordering a sum).
#[inline(always)]
fn dense(w: &[f32], b: &[f32], x: impl Iterator<Item = f32>, y: &mut [f32]) {
    y.copy_from_slice(b);
    for (xi, row) in x.zip(w.chunks_exact(y.len())) {
        for (yj, &wij) in y.iter_mut().zip(row) {
            *yj += wij * xi;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net(sizes: &[usize], count: usize, seed: u32) -> Mlp {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        let mut draw = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state as f32 / u32::MAX as f32) * 2.0 - 1.0
        };
        let w: Vec<Vec<f32>> = sizes
            .windows(2)
            .map(|s| (0..count * s[0] * s[1]).map(|_| draw() * 0.5).collect())
            .collect();
        let b: Vec<Vec<f32>> = sizes
            .windows(2)
            .map(|s| (0..count * s[1]).map(|_| draw() * 0.1).collect())
            .collect();
        let wr: Vec<&[f32]> = w.iter().map(|v| &v[..]).collect();
        let br: Vec<&[f32]> = b.iter().map(|v| &v[..]).collect();
        Mlp::new(sizes, count, &wr, &br, None, None).unwrap()
    }

    #[test]
    fn tanh_is_within_float_rounding() {
        let mut worst = 0.0f64;
        for k in -200_000..=200_000 {
            let x = k as f32 * 5e-5;
            let exact = f64::from(x).tanh();
            worst = worst.max((f64::from(tanh(x)) - exact).abs());
        }
        for x in [-1e30f32, -20.0, 20.0, 1e30] {
            assert!((tanh(x).abs() - 1.0).abs() < 1e-6);
        }
        assert!(worst < 5e-7, "{worst}");
    }

    #[test]
    fn linear_policy_is_w_x_plus_b_clipped() {
        let w = [0.5f32, -1.0, 2.0, 0.25];
        let b = [0.1f32, -0.2];
        let m = Mlp::new(&[2, 2], 1, &[&w], &[&b], None, None).unwrap();
        let mut out = [0.0f64; 4];
        m.act(&[0.2, 0.1, 10.0, -10.0], &mut out).unwrap();
        // y = x W + b: 0.2 * 0.5 + 0.1 * 2 + 0.1 and 0.2 * -1 + 0.1 * 0.25 - 0.2.
        assert!((out[0] - 0.4).abs() < 1e-6, "{out:?}");
        assert!((out[1] + 0.375).abs() < 1e-6, "{out:?}");
        // 10 * 0.5 - 10 * 2 + 0.1 and 10 * -1 - 10 * 0.25 - 0.2, clipped to -1.
        assert_eq!(&out[2..], &[-1.0, -1.0]);
    }

    #[test]
    fn bank_blocks_use_their_network() {
        let bank = net(&[15, 8, 2], 3, 1);
        let obs: Vec<f32> = (0..6 * 15).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut all = [0.0f64; 12];
        bank.act(&obs, &mut all).unwrap();
        for k in 0..3 {
            // Network k alone, on its block of two instances.
            let p = &bank.params[k * bank.stride..(k + 1) * bank.stride];
            let (w0, rest) = p.split_at(15 * 8);
            let (b0, rest) = rest.split_at(8);
            let (w1, b1) = rest.split_at(8 * 2);
            let one = Mlp::new(&[15, 8, 2], 1, &[w0, w1], &[b0, b1], None, None).unwrap();
            let mut out = [0.0f64; 4];
            one.act(&obs[k * 30..(k + 1) * 30], &mut out).unwrap();
            assert_eq!(out[..], all[k * 4..(k + 1) * 4]);
        }
        assert!(bank.act(&obs[..15 * 4], &mut all[..8]).is_err()); // 4 is no multiple of 3
    }

    #[test]
    fn bad_inputs_are_errors() {
        let w = vec![0.0f32; 15 * 2];
        let b = [0.0f32; 2];
        let ok = Mlp::new(&[15, 2], 1, &[&w], &[&b], None, None);
        assert!(ok.is_ok());
        assert!(matches!(
            Mlp::new(&[15, 3], 1, &[&w], &[&b], None, None),
            Err(GimbalError::OutOfRange { .. })
        ));
        assert!(matches!(
            Mlp::new(&[14, 2], 1, &[&w], &[&b], None, None),
            Err(GimbalError::Shape { .. })
        ));
        let mut nan = w.clone();
        nan[7] = f32::NAN;
        assert!(matches!(
            Mlp::new(&[15, 2], 1, &[&nan], &[&b], None, None),
            Err(GimbalError::NonFinite { index: 7, .. })
        ));
        let wide = vec![0.0f32; 15 * 65];
        assert!(Mlp::new(
            &[15, 65, 2],
            1,
            &[&wide, &[0.0; 130]],
            &[&[0.0; 65], &b],
            None,
            None
        )
        .is_err());
        assert!(Mlp::new(&[15, 2], 0, &[&w], &[&b], None, None).is_err());
        assert!(Mlp::new(&[15, 2], 1, &[&w], &[&b], Some(&[0.0; 3]), None).is_err());
        let m = ok.unwrap();
        let mut out = [0.0f64; 2];
        assert!(m.act(&[0.0; 14], &mut out).is_err());
        let mut obs = [0.0f32; 15];
        obs[3] = f32::INFINITY;
        assert!(matches!(
            m.act(&obs, &mut out),
            Err(GimbalError::NonFinite { index: 3, .. })
        ));
        assert_eq!(out, [0.0, 0.0]);
    }
}
