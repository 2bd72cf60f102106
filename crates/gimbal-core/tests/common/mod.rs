//! Helpers shared by the integration tests.

use gimbal_core::task::env::EnvBatch;
use gimbal_core::task::step_copy::StepCopy;
use gimbal_core::ParamScale;

/// Preallocated destinations for [`EnvBatch::step_into`], one per output.
pub struct Buffers {
    pub obs: Vec<f32>,
    pub reward: Vec<f64>,
    pub cost: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub numerical_fault: Vec<bool>,
    pub normalized_error: Vec<f64>,
    pub breach: Vec<bool>,
    pub param_scale: [Vec<f64>; 3],
}

impl Buffers {
    /// Buffers for `n` instances with observations of length `obs_dim`, filled with a
    /// value that no step writes (NaN, true), so a copy that misses an entry shows.
    pub fn new(n: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![f32::NAN; n * obs_dim],
            reward: vec![f64::NAN; n],
            cost: vec![f64::NAN; n],
            terminated: vec![true; n],
            truncated: vec![true; n],
            numerical_fault: vec![true; n],
            normalized_error: vec![f64::NAN; 2 * n],
            breach: vec![true; 2 * n],
            param_scale: std::array::from_fn(|_| vec![f64::NAN; 2 * n]),
        }
    }

    pub fn copy(&mut self) -> StepCopy<'_> {
        let [s_j, s_e, s_r] = &mut self.param_scale;
        StepCopy {
            obs: &mut self.obs,
            reward: &mut self.reward,
            cost: &mut self.cost,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            numerical_fault: &mut self.numerical_fault,
            normalized_error: &mut self.normalized_error,
            breach: &mut self.breach,
            param_scale: [s_j, s_e, s_r],
        }
    }

    /// Whether every buffer holds exactly (bit for bit) the batch's output of that name.
    #[allow(dead_code)] // used by some of the test binaries only
    pub fn equal_outputs(&self, e: &EnvBatch) -> Result<(), String> {
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let same = |name: &str, ok: bool| if ok { Ok(()) } else { Err(name.to_string()) };
        let obs_bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        same("obs", obs_bits(&self.obs) == obs_bits(e.obs()))?;
        same("reward", bits(&self.reward) == bits(e.reward()))?;
        same("cost", bits(&self.cost) == bits(e.cost()))?;
        same("terminated", self.terminated == e.terminated())?;
        same("truncated", self.truncated == e.truncated())?;
        same(
            "numerical_fault",
            self.numerical_fault == e.numerical_fault(),
        )?;
        same(
            "normalized_error",
            bits(&self.normalized_error) == bits(e.normalized_error()),
        )?;
        same("breach", self.breach == e.breach())?;
        for which in ParamScale::ALL {
            let ok = bits(&self.param_scale[which as usize]) == bits(e.param_scale(which));
            same(which.name(), ok)?;
        }
        Ok(())
    }
}
