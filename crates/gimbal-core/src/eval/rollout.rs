//! Closed-loop rollouts of the reference policies with no Python per step: an
//! [`EnvBatch`] driven by PPC or PID for one episode, every signal recorded into
//! preallocated time-major arrays.
//!
//! # What is recorded
//!
//! Sample `k` (k = 0 … T-1) of instance `env`, axis `a` is the state at that instance's
//! episode time t_k **before** action k, and the action and voltage applied over
//! [t_k, t_k + dt): the sample convention of [`crate::eval::metrics`], so a recorded series is
//! exactly a metrics [`Run`]. Per-axis signals are stored as one `Vec<f64>` of
//! `T * num_envs * 2` values in `(k, env, axis)` order (a C-contiguous `(T, N, 2)` array);
//! per-instance ones (time, ended) as `(T, N)`.
//!
//! The policy sees only the environment's observation (the gyro rate with its noise, if
//! any), exactly as an agent would; the recorded signals are the true ones.
//!
//! # Policies
//!
//! [`Controller`] holds PPC, PID, ADRC or PID-FF parameters, or a bank of MLPs
//! ([`crate::control::mlp`], stateless, one network per block of instances), either one set shared by all
//! instances or one set per instance (what a batched gain search needs: one candidate per
//! instance). The policies act through [`PpcPolicy::act`] / [`StatefulPolicy::act`] on
//! the observation buffer, the same code that acts on observations passed from Python,
//! so a policy fed the observations of a rollout reproduces its actions bit for bit. PPC
//! adopts the scenario's rate envelope (κ1, θ1, h1∞, δ1), and every policy its voltage
//! limit u_max, so that normalized actions mean the volts the law computed. The state of
//! the stateful policies (PID, ADRC, PID-FF) is cleared whenever an instance's episode
//! ends (it restarts in the same step). PID-FF reads the privileged carrier rate: its
//! scenario must set `privileged = true`, or the rollout fails before it starts.
//!
//! # Episode ends
//!
//! A rollout lasts the scenario's `episode_steps` control periods. An instance whose
//! episode ends earlier (terminate-on-breach, numerical fault) either restarts at once
//! ([`EpisodeEnd::Autoreset`], Gymnasium's same-step mode: its next sample is its new
//! episode's t = 0) or stops the whole rollout after that step
//! ([`EpisodeEnd::StopAtFirstEnd`]: the trace has fewer than T samples).
//!
//! Results are bitwise identical for any thread count: the physics is (see
//! [`crate::physics::batch`]), and the policies and recording run on the calling thread.

use crate::control::adrc::AdrcParams;
use crate::control::mlp::Mlp;
use crate::control::pid::PidParams;
use crate::control::pid_ff::PidFfParams;
use crate::control::ppc::{PpcParams, PpcPolicy};
use crate::control::stateful::{AxisLaw, StatefulPolicy};
use crate::error::{GimbalError, Result};
use crate::eval::metrics::{MetricsSpec, Run, RunMetrics};
use crate::parallel::Parallelism;
use crate::task::env::{AutoresetMode, EnvBatch};
use crate::task::reward;
use crate::task::scenario::{Coupling, Scenario};
use crate::AXES;

/// The policy of a rollout and its parameters: one set for every instance, or one per
/// instance.
#[derive(Debug, Clone, PartialEq)]
pub enum Controller {
    /// The PPC law; `len` 1 (shared) or `num_envs`.
    Ppc(Vec<PpcParams>),
    /// The PID law; `len` 1 (shared) or `num_envs`.
    Pid(Vec<PidParams>),
    /// Linear ADRC; `len` 1 (shared) or `num_envs`.
    Adrc(Vec<AdrcParams>),
    /// PID with friction feed-forward (needs a `privileged` scenario); `len` 1 or
    /// `num_envs`.
    PidFf(Vec<PidFfParams>),
    /// A bank of MLPs ([`crate::control::mlp`]) reading the whole observation: its count
    /// divides `num_envs`, and instance i runs network `i / (num_envs / count)`.
    Mlp(Mlp),
}

impl Controller {
    /// Number of parameter sets.
    pub fn len(&self) -> usize {
        match self {
            Self::Ppc(p) => p.len(),
            Self::Pid(p) => p.len(),
            Self::Adrc(p) => p.len(),
            Self::PidFf(p) => p.len(),
            Self::Mlp(m) => m.count(),
        }
    }

    /// True when there is no parameter set (an error for a rollout).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What happens when an instance's episode ends before the rollout's last step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EpisodeEnd {
    /// It restarts in the same step and the rollout goes on (the default).
    #[default]
    Autoreset,
    /// The rollout stops after the step in which any instance's episode ended.
    StopAtFirstEnd,
}

/// Declares the per-axis `f64` signals once: each becomes a flag of [`Fields`], a buffer
/// of [`Trace`] and a name of [`Fields::NAMES`] (its field name). `breach`, a `bool`
/// signal, follows them.
macro_rules! per_axis_signals {
    ($($(#[doc = $doc:literal])+ $field:ident,)+) => {
        /// Which signals a rollout records (all by default). A trace of `T` samples and
        /// `N` instances takes `16 T N` bytes per per-axis f64 signal.
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub struct Fields {
            $($(#[doc = $doc])+ pub $field: bool,)+
            /// |normalized error| >= 1.
            pub breach: bool,
        }

        impl Fields {
            /// Every signal.
            pub const ALL: Self = Self { $($field: true,)+ breach: true };
            /// No per-axis signal (only time and episode ends).
            pub const NONE: Self = Self { $($field: false,)+ breach: false };
            /// The field names, as the bindings use them.
            pub const NAMES: [&'static str; [$(stringify!($field)),+].len() + 1] =
                [$(stringify!($field),)+ "breach"];

            fn slot(&mut self, name: &str) -> Option<&mut bool> {
                match name {
                    $(stringify!($field) => Some(&mut self.$field),)+
                    "breach" => Some(&mut self.breach),
                    _ => None,
                }
            }

            fn per_axis_f64(&self) -> usize {
                [$(self.$field),+].iter().filter(|&&on| on).count()
            }
        }

        /// The recorded signals of a rollout; see the module docs for layout and sampling.
        /// Signals that were not requested are empty.
        #[derive(Debug, Clone, PartialEq)]
        pub struct Trace {
            /// Samples recorded, T (the scenario's episode steps, or fewer after a stop).
            pub steps: usize,
            /// Instances, N.
            pub num_envs: usize,
            /// Control period, s.
            pub dt: f64,
            $($(#[doc = $doc])+ #[doc = "`(T, N, 2)`."] pub $field: Vec<f64>,)+
            /// Envelope breached, `(T, N, 2)`.
            pub breach: Vec<bool>,
            /// Each instance's episode time t_k, s, `(T, N)` (always recorded).
            pub time: Vec<f64>,
            /// The episode ended in the step after sample k, `(T, N)` (always recorded).
            pub ended: Vec<bool>,
            /// Each instance's sum of the task's rewards over the recorded steps (across
            /// restarts), `(N,)` (always recorded): what a policy search maximizes.
            pub episode_return: Vec<f64>,
        }

        impl Trace {
            /// Buffers for `steps` samples of the signals `f` asks for.
            fn allocate(f: &Fields, steps: usize, num_envs: usize, dt: f64) -> Result<Self> {
                let per_axis = steps
                    .checked_mul(num_envs * AXES)
                    .filter(|&len| len.checked_mul(8 * f.per_axis_f64().max(1)).is_some())
                    .ok_or_else(|| GimbalError::OutOfRange {
                        name: "num_envs".into(),
                        message: format!(
                            "{num_envs} instances × {steps} steps is too large a trace"
                        ),
                    })?;
                let per_env = steps * num_envs;
                Ok(Self {
                    steps,
                    num_envs,
                    dt,
                    $($field: buffer(f.$field, per_axis)?,)+
                    breach: buffer(f.breach, per_axis)?,
                    time: buffer(true, per_env)?,
                    ended: buffer(true, per_env)?,
                    episode_return: buffer(true, num_envs)?,
                })
            }

            /// The per-axis `f64` signals as `(name, values)`, in [`Fields::NAMES`] order,
            /// moved out of the trace (they are left empty).
            pub fn take_per_axis(&mut self) -> [(&'static str, Vec<f64>); Fields::NAMES.len() - 1] {
                [$((stringify!($field), std::mem::take(&mut self.$field))),+]
            }

            fn per_axis_mut(&mut self) -> [&mut Vec<f64>; Fields::NAMES.len() - 1] {
                [$(&mut self.$field),+]
            }
        }
    };
}

per_axis_signals! {
    /// True rate error e1 = x1 - x_d, rad/s.
    rate_error,
    /// Reference x_d, rad/s.
    reference,
    /// Inertial rate x1, rad/s.
    rate,
    /// Motor torque x2, N·m.
    torque,
    /// Applied voltage u, V: the action clipped to [-1, 1] times u_max, through the
    /// scenario's amplifier (dead zone, slew limit) when it has one.
    voltage,
    /// Normalized action in [-1, 1], as the policy returned it.
    action,
    /// Carrier rate w, rad/s.
    carrier_rate,
    /// e1 / (δ1 h1(t)), true error over the task envelope's half-width.
    normalized_error,
}

impl Fields {
    /// Turns on the signal called `name` (one of [`Fields::NAMES`]).
    pub fn enable(&mut self, name: &str) -> Result<()> {
        let slot = self.slot(name).ok_or_else(|| GimbalError::UnknownName {
            kind: "rollout field".into(),
            name: name.into(),
            valid: Self::NAMES.join(", "),
        })?;
        *slot = true;
        Ok(())
    }
}

impl Default for Fields {
    fn default() -> Self {
        Self::ALL
    }
}

/// How a rollout runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RolloutOptions {
    /// Early episode ends: restart or stop. Default [`EpisodeEnd::Autoreset`].
    pub end: EpisodeEnd,
    /// The signals to record. Default all.
    pub fields: Fields,
    /// One seed per instance, replacing `seed + i` (e.g. the same perturbed plants for
    /// every gain candidate of a search). Default `None`.
    pub seeds: Option<Vec<u64>>,
}

/// The policies of a rollout: one batched policy for all instances, or one per instance.
enum Policies {
    Ppc(Vec<PpcPolicy>),
    Pid(Stateful<PidParams>),
    Adrc(Stateful<AdrcParams>),
    PidFf(Stateful<PidFfParams>),
    Mlp(Mlp),
}

/// One batched stateful policy for all instances, or one per instance.
struct Stateful<L: AxisLaw>(Vec<StatefulPolicy<L>>);

impl<L: AxisLaw> Stateful<L> {
    /// `sets` with the scenario's voltage limit put in by `limit`.
    fn new(sets: &[L], batch: usize, obs_dim: usize, limit: impl Fn(L) -> L) -> Result<Self> {
        sets.iter()
            .map(|&p| StatefulPolicy::new(limit(p), batch, obs_dim))
            .collect::<Result<_>>()
            .map(Self)
    }

    fn act(&mut self, obs: &[f32], obs_dim: usize, dt: f64, out: &mut [f64]) -> Result<()> {
        match &mut self.0[..] {
            [shared] => shared.act(obs, dt, out),
            many => many
                .iter_mut()
                .zip(obs.chunks_exact(obs_dim).zip(out.chunks_exact_mut(AXES)))
                .try_for_each(|(p, (o, a))| p.act(o, dt, a)),
        }
    }

    fn reset(&mut self, ended: &[bool]) -> Result<()> {
        match &mut self.0[..] {
            [shared] => shared.reset(Some(ended)),
            many => {
                for (p, _) in many.iter_mut().zip(ended).filter(|(_, &e)| e) {
                    p.reset(None)?;
                }
                Ok(())
            }
        }
    }
}

impl Policies {
    fn new(controller: &Controller, scenario: &Scenario, n: usize, obs_dim: usize) -> Result<Self> {
        let count = controller.len();
        // A bank of MLPs checks its own count against the batch.
        if !matches!(controller, Controller::Mlp(_)) && count != 1 && count != n {
            return Err(GimbalError::Shape {
                name: "policy params".into(),
                expected: format!("1 shared set or one per instance ({n})"),
                got: count.to_string(),
            });
        }
        let batch = if count == 1 { n } else { 1 };
        let u_max = scenario.u_max;
        if let Controller::Pid(sets) = controller {
            if scenario.coupling != Coupling::Gimbal && sets.iter().any(|p| p.secant_limit > 0.0) {
                return Err(GimbalError::Scenario(
                    "the PID's secant correction reads the coupled gimbal's elevation: it needs \
                     coupling = \"gimbal\" (set secant_limit = 0 for the decoupled axes)"
                        .into(),
                ));
            }
        }
        Ok(match controller {
            Controller::Ppc(sets) => Self::Ppc(
                sets.iter()
                    .map(|p| {
                        let p = PpcParams {
                            u_max,
                            ..p.with_rate_envelope(scenario.envelope())
                        };
                        PpcPolicy::new(p, batch, obs_dim)
                    })
                    .collect::<Result<_>>()?,
            ),
            Controller::Pid(sets) => Self::Pid(Stateful::new(sets, batch, obs_dim, |p| {
                PidParams { u_max, ..p }
            })?),
            Controller::Adrc(sets) => Self::Adrc(Stateful::new(sets, batch, obs_dim, |p| {
                AdrcParams { u_max, ..p }
            })?),
            Controller::Mlp(m) => {
                m.check_batch(n, obs_dim)?;
                Self::Mlp(m.clone())
            }
            Controller::PidFf(sets) => {
                Self::PidFf(Stateful::new(sets, batch, obs_dim, |p| PidFfParams {
                    pid: PidParams { u_max, ..p.pid },
                    ..p
                })?)
            }
        })
    }

    fn act(&mut self, obs: &[f32], obs_dim: usize, dt: f64, out: &mut [f64]) -> Result<()> {
        match self {
            Self::Ppc(p) if p.len() == 1 => p[0].act(obs, out),
            Self::Ppc(p) => p
                .iter()
                .zip(obs.chunks_exact(obs_dim).zip(out.chunks_exact_mut(AXES)))
                .try_for_each(|(p, (o, a))| p.act(o, a)),
            Self::Pid(p) => p.act(obs, obs_dim, dt, out),
            Self::Adrc(p) => p.act(obs, obs_dim, dt, out),
            Self::PidFf(p) => p.act(obs, obs_dim, dt, out),
            Self::Mlp(m) => m.act(obs, out),
        }
    }

    /// Clears the state of the instances whose episode just ended.
    fn reset(&mut self, ended: &[bool]) -> Result<()> {
        match self {
            Self::Ppc(_) | Self::Mlp(_) => Ok(()),
            Self::Pid(p) => p.reset(ended),
            Self::Adrc(p) => p.reset(ended),
            Self::PidFf(p) => p.reset(ended),
        }
    }
}

fn buffer<T: Clone + Default>(on: bool, len: usize) -> Result<Vec<T>> {
    if !on {
        return Ok(Vec::new());
    }
    let mut v = Vec::new();
    v.try_reserve_exact(len)
        .map_err(|_| GimbalError::OutOfRange {
            name: "num_envs".into(),
            message: format!("a trace of {len} values per signal cannot be allocated"),
        })?;
    v.resize(len, T::default());
    Ok(v)
}

/// Runs `controller` on `num_envs` instances of `scenario` (instance `i` seeded
/// `seed + i`, as [`EnvBatch::new`], unless [`RolloutOptions::seeds`] gives its seed) for
/// one episode and returns the recorded trace.
///
/// Errors (before anything runs) on an invalid scenario or policy parameters, a parameter
/// count other than 1 or `num_envs`, or a trace too large to allocate.
pub fn rollout(
    scenario: Scenario,
    num_envs: usize,
    parallelism: Parallelism,
    seed: u64,
    controller: &Controller,
    options: &RolloutOptions,
) -> Result<Trace> {
    let steps = usize::try_from(scenario.episode_steps()).map_err(|_| GimbalError::OutOfRange {
        name: "episode_seconds".into(),
        message: "too many control periods for one rollout".into(),
    })?;
    let mut env = EnvBatch::new(
        scenario,
        num_envs,
        parallelism,
        AutoresetMode::SameStep,
        seed,
    )?;
    let scenario = env.scenario().clone();
    let (dt, obs_dim) = (scenario.dt, env.obs_dim());
    let mut policies = Policies::new(controller, &scenario, num_envs, obs_dim)?;
    let mut trace = Trace::allocate(&options.fields, steps, num_envs, dt)?;
    let envelope = env.envelope();
    let mut action = vec![0.0f64; num_envs * AXES];
    env.reset(options.seeds.as_deref(), None)?;
    let mut recorded = steps;
    for k in 0..steps {
        let row = k * num_envs;
        for e in 0..num_envs {
            let t = env.sim().time()[e];
            trace.time[row + e] = t;
            let (x_d, bound) = (env.reference_of(e).rate(t), envelope.bound(t));
            for axis in 0..AXES {
                let i = e * AXES + axis;
                let s = row * AXES + i;
                let x1 = env.sim().rate()[i];
                let e1 = x1 - x_d;
                let nu = e1 / bound;
                let put = |v: &mut Vec<f64>, x: f64| {
                    if let Some(slot) = v.get_mut(s) {
                        *slot = x;
                    }
                };
                put(&mut trace.rate_error, e1);
                put(&mut trace.reference, x_d);
                put(&mut trace.rate, x1);
                put(&mut trace.torque, env.sim().torque()[i]);
                put(&mut trace.carrier_rate, env.sim().carrier_rate(i));
                put(&mut trace.normalized_error, nu);
                if let Some(b) = trace.breach.get_mut(s) {
                    *b = reward::breached(nu);
                }
            }
        }
        policies.act(env.obs(), obs_dim, dt, &mut action)?;
        for (i, &a) in action.iter().enumerate() {
            let s = row * AXES + i;
            if let Some(slot) = trace.action.get_mut(s) {
                *slot = a;
            }
        }
        env.step(&action)?;
        if let Some(slots) = trace.voltage.get_mut(row * AXES..(row + num_envs) * AXES) {
            slots.copy_from_slice(env.voltage());
        }
        trace.ended[row..row + num_envs].copy_from_slice(env.ended());
        for (sum, &r) in trace.episode_return.iter_mut().zip(env.reward()) {
            *sum += r;
        }
        if env.ended().iter().any(|&e| e) {
            policies.reset(env.ended())?;
            if options.end == EpisodeEnd::StopAtFirstEnd {
                recorded = k + 1;
                break;
            }
        }
    }
    trace.truncate(recorded);
    Ok(trace)
}

impl Trace {
    fn truncate(&mut self, steps: usize) {
        let per_axis = steps * self.num_envs * AXES;
        for v in self.per_axis_mut() {
            v.truncate(per_axis);
        }
        self.breach.truncate(per_axis);
        self.time.truncate(steps * self.num_envs);
        self.ended.truncate(steps * self.num_envs);
        self.steps = steps;
    }

    /// Sample `k` of `(env, axis)` of a per-axis signal.
    #[inline]
    pub fn at(&self, signal: &[f64], k: usize, env: usize, axis: usize) -> f64 {
        signal[(k * self.num_envs + env) * AXES + axis]
    }

    /// The series of `(env, axis)` of a recorded per-axis signal, copied out of the
    /// time-major layout into `out` (cleared first).
    pub fn series_into(&self, signal: &[f64], env: usize, axis: usize, out: &mut Vec<f64>) {
        out.clear();
        out.extend((0..self.steps).map(|k| self.at(signal, k, env, axis)));
    }

    /// [`RunMetrics`] of every `(env, axis)`, row-major. Needs `rate`, `reference` and
    /// `voltage` recorded (and `carrier_rate` when `spec` asks for isolation), and every
    /// instance's samples to form one episode (no early end before the last sample).
    pub fn metrics(&self, spec: &MetricsSpec) -> Result<Vec<RunMetrics>> {
        let missing = |name: &str| GimbalError::OutOfRange {
            name: name.into(),
            message: "metrics need this signal: record it in the rollout".into(),
        };
        if self.rate.is_empty() || self.steps == 0 {
            return Err(missing("rate"));
        }
        if self.reference.is_empty() {
            return Err(missing("reference"));
        }
        if self.voltage.is_empty() {
            return Err(missing("voltage"));
        }
        if spec.disturbance_omega.is_some() && self.carrier_rate.is_empty() {
            return Err(missing("carrier_rate"));
        }
        if let Some(j) = self.ended[..(self.steps - 1) * self.num_envs]
            .iter()
            .position(|&e| e)
        {
            return Err(GimbalError::OutOfRange {
                name: "trace".into(),
                message: format!(
                    "instance {} restarted after sample {}: its samples are not one episode",
                    j % self.num_envs,
                    j / self.num_envs
                ),
            });
        }
        let (mut x1, mut xd, mut u, mut w) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut out = Vec::with_capacity(self.num_envs * AXES);
        for env in 0..self.num_envs {
            for axis in 0..AXES {
                self.series_into(&self.rate, env, axis, &mut x1);
                self.series_into(&self.reference, env, axis, &mut xd);
                self.series_into(&self.voltage, env, axis, &mut u);
                let carrier = if self.carrier_rate.is_empty() {
                    None
                } else {
                    self.series_into(&self.carrier_rate, env, axis, &mut w);
                    Some(&w[..])
                };
                let run = Run {
                    dt: self.dt,
                    reference: &xd,
                    rate: &x1,
                    voltage: &u,
                    carrier_rate: carrier,
                };
                out.push(RunMetrics::compute(&run, spec)?);
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::{index, AxisField, TIME};

    const STEP: &str = r#"
        disturbance_amplitude = 1.0
        disturbance_omega = 3.0
        disturbance_phase = { min = -3.0, max = 3.0 }
        perturbation = 0.5
        episode_seconds = 0.3
    "#;

    fn scenario(text: &str) -> Scenario {
        Scenario::parse(text, &[]).unwrap()
    }

    fn run(controller: &Controller, n: usize, threads: usize) -> Trace {
        rollout(
            scenario(STEP),
            n,
            Parallelism::new(Some(threads)).unwrap(),
            7,
            controller,
            &RolloutOptions::default(),
        )
        .unwrap()
    }

    fn controllers() -> [Controller; 3] {
        [
            Controller::Ppc(vec![PpcParams::default()]),
            Controller::Pid(vec![PidParams::default()]),
            Controller::Adrc(vec![AdrcParams::default()]),
        ]
    }

    #[test]
    fn pid_ff_needs_the_privileged_observation() {
        let c = Controller::PidFf(vec![PidFfParams::default()]);
        let run = |text: &str| {
            rollout(
                scenario(text),
                2,
                Parallelism::sequential(),
                0,
                &c,
                &RolloutOptions::default(),
            )
        };
        let err = run(STEP).unwrap_err().to_string();
        assert!(err.contains("privileged = true"), "{err}");
        let t = run(&format!("{STEP}\nprivileged = true")).unwrap();
        assert!(t.rate.iter().all(|x| x.is_finite()));
        // The privileged fields change what the policy sees, not the plant.
        let pid = Controller::Pid(vec![PidParams::default()]);
        let with = |text: &str| {
            rollout(
                scenario(text),
                2,
                Parallelism::sequential(),
                0,
                &pid,
                &RolloutOptions::default(),
            )
            .unwrap()
        };
        assert_eq!(with(STEP), with(&format!("{STEP}\nprivileged = true")));
    }

    #[test]
    fn shapes_and_sampling() {
        for c in controllers() {
            let t = run(&c, 3, 1);
            assert_eq!(t.steps, 300);
            for v in [
                &t.rate_error,
                &t.rate,
                &t.torque,
                &t.voltage,
                &t.carrier_rate,
            ] {
                assert_eq!(v.len(), 300 * 3 * 2);
                assert!(v.iter().all(|x| x.is_finite()));
            }
            assert_eq!(t.time.len(), 300 * 3);
            // Sample 0 is the reset state at t = 0, before any action.
            for e in 0..3 {
                assert_eq!(t.time[e], 0.0);
                for a in 0..AXES {
                    assert_eq!(t.at(&t.rate, 0, e, a), 0.0);
                    assert_eq!(t.at(&t.rate_error, 0, e, a), -1.0);
                }
            }
            for k in 0..300 {
                assert!((t.time[k * 3 + 2] - k as f64 * 1e-3).abs() < 1e-12);
                for e in 0..3 {
                    for a in 0..AXES {
                        let (x1, xd) = (t.at(&t.rate, k, e, a), t.at(&t.reference, k, e, a));
                        assert_eq!(t.at(&t.rate_error, k, e, a), x1 - xd);
                        let u = t.at(&t.voltage, k, e, a);
                        assert_eq!(u, t.at(&t.action, k, e, a).clamp(-1.0, 1.0) * 10.0);
                        assert!(u.abs() <= 10.0);
                        let nu = t.at(&t.normalized_error, k, e, a);
                        assert_eq!(t.breach[(k * 3 + e) * 2 + a], nu.abs() >= 1.0);
                    }
                }
            }
            // Only the time limit ends the episodes, at the last step.
            assert!(t.ended[..299 * 3].iter().all(|&e| !e));
            assert!(t.ended[299 * 3..].iter().all(|&e| e));
        }
    }

    #[test]
    fn bitwise_identical_for_any_thread_count() {
        for c in controllers() {
            // 600 instances: several chunks of the physics pool.
            let a = run(&c, 600, 1);
            let b = run(&c, 600, 2);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn recorded_carrier_rate_is_the_drawn_disturbance() {
        let t = run(&Controller::Pid(vec![PidParams::default()]), 4, 1);
        for e in 0..4 {
            // w = sin(3t + φ) with one φ per (env, axis): recover φ from samples 0 and 1
            // (sin(a + φ) = sin a cos φ + cos a sin φ, a = 3 dt).
            for a in 0..AXES {
                let (w0, w1) = (
                    t.at(&t.carrier_rate, 0, e, a),
                    t.at(&t.carrier_rate, 1, e, a),
                );
                let step: f64 = 3.0 * 1e-3;
                let phi = w0.atan2((w1 - step.cos() * w0) / step.sin());
                assert!((-3.0..=3.0).contains(&phi), "{phi}");
                for k in [10, 150, 299] {
                    let w = (3.0 * t.time[k * 4 + e] + phi).sin();
                    assert!((t.at(&t.carrier_rate, k, e, a) - w).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn per_instance_params_equal_separate_rollouts() {
        let n = 4;
        let ppc: Vec<PpcParams> = (0..n)
            .map(|i| PpcParams {
                k1: 0.05 * (i + 1) as f64,
                h_inf2: 0.1 + 0.05 * i as f64,
                ..PpcParams::default()
            })
            .collect();
        let pid: Vec<PidParams> = (0..n)
            .map(|i| PidParams {
                kp: 1.0 + i as f64,
                ki: 100.0 * (i + 1) as f64,
                ..PidParams::default()
            })
            .collect();
        let together = [Controller::Ppc(ppc.clone()), Controller::Pid(pid.clone())];
        for (c, which) in together.iter().zip([0, 1]) {
            let all = run(c, n, 2);
            for i in 0..n {
                // Instance i alone, seeded as instance i of the batch.
                let alone = rollout(
                    scenario(STEP),
                    1,
                    Parallelism::sequential(),
                    7 + i as u64,
                    &if which == 0 {
                        Controller::Ppc(vec![ppc[i]])
                    } else {
                        Controller::Pid(vec![pid[i]])
                    },
                    &RolloutOptions::default(),
                )
                .unwrap();
                for k in 0..all.steps {
                    for a in 0..AXES {
                        assert_eq!(alone.at(&alone.rate, k, 0, a), all.at(&all.rate, k, i, a));
                        assert_eq!(
                            alone.at(&alone.voltage, k, 0, a),
                            all.at(&all.voltage, k, i, a)
                        );
                    }
                }
            }
        }
        // A wrong count is an error.
        let bad = Controller::Ppc(vec![PpcParams::default(); 3]);
        let err = rollout(
            scenario(STEP),
            4,
            Parallelism::sequential(),
            0,
            &bad,
            &RolloutOptions::default(),
        );
        assert!(matches!(err, Err(GimbalError::Shape { .. })));
    }

    #[test]
    fn actions_are_the_policy_on_the_observations() {
        // Rebuild each observation from the recorded true signals (no gyro noise) and
        // check the recorded action is the batched policy's output on it.
        let s = scenario(STEP);
        let envelope = s.envelope();
        let t = run(&Controller::Ppc(vec![PpcParams::default()]), 2, 1);
        let p = PpcPolicy::new(PpcParams::default().with_rate_envelope(envelope), 1, 15).unwrap();
        for k in [0, 1, 57, 299] {
            for e in 0..2 {
                let mut obs = [0.0f32; 15];
                obs[TIME] = t.time[k * 2 + e] as f32;
                for a in 0..AXES {
                    obs[index(a, AxisField::RateError)] = t.at(&t.rate_error, k, e, a) as f32;
                    obs[index(a, AxisField::Torque)] = t.at(&t.torque, k, e, a) as f32;
                }
                let mut out = [0.0f64; 2];
                p.act(&obs, &mut out).unwrap();
                for (a, u) in out.iter().enumerate() {
                    assert_eq!(*u, t.at(&t.action, k, e, a), "k {k} env {e} axis {a}");
                }
            }
        }
    }

    #[test]
    fn early_ends_restart_or_stop() {
        // A tight envelope (κ1 = 50 /s, h1∞ = 0.002 rad/s) that the PID breaches early; terminate on breach.
        let text = format!("{STEP}\nterminate_on_breach = true\nkappa1 = 50.0\nh_inf1 = 0.002");
        let c = Controller::Pid(vec![PidParams::default()]);
        let go_on = rollout(
            scenario(&text),
            3,
            Parallelism::sequential(),
            1,
            &c,
            &RolloutOptions::default(),
        )
        .unwrap();
        let first = go_on.ended.iter().position(|&e| e).expect("an early end");
        let (k, e) = (first / 3, first % 3);
        assert!(k + 1 < go_on.steps, "ended at the time limit only");
        // The instance restarted: its next sample is t = 0 of a new episode.
        assert_eq!(go_on.time[(k + 1) * 3 + e], 0.0);
        assert_eq!(go_on.at(&go_on.rate, k + 1, e, 0), 0.0);
        assert!(go_on
            .metrics(&MetricsSpec::step(envelope_of(&text), 1.0))
            .is_err());
        let stop = rollout(
            scenario(&text),
            3,
            Parallelism::sequential(),
            1,
            &c,
            &RolloutOptions {
                end: EpisodeEnd::StopAtFirstEnd,
                ..RolloutOptions::default()
            },
        )
        .unwrap();
        assert_eq!(stop.steps, k + 1);
        assert_eq!(stop.rate.len(), (k + 1) * 3 * 2);
        assert_eq!(stop.rate[..], go_on.rate[..(k + 1) * 6]);
    }

    fn envelope_of(text: &str) -> crate::task::envelope::Envelope {
        scenario(text).envelope()
    }

    #[test]
    fn pid_state_resets_with_the_episode() {
        let text = format!("{STEP}\nterminate_on_breach = true\nkappa1 = 50.0\nh_inf1 = 0.002");
        let c = Controller::Pid(vec![PidParams::default()]);
        let t = rollout(
            scenario(&text),
            1,
            Parallelism::sequential(),
            1,
            &c,
            &RolloutOptions::default(),
        )
        .unwrap();
        let k = t.ended.iter().position(|&e| e).unwrap();
        // After the restart, the PID acts as if fresh: its first action equals what a
        // fresh PID gives on that observation, kp r + ki T r with r = +1 (no derivative
        // kick, no integral carried over).
        let p = PidParams::default();
        let first = t.action[(k + 1) * 2];
        let fresh = (p.kp * 1.0 + p.ki * 1e-3 * 1.0) / 10.0;
        assert!((first - fresh.min(1.0)).abs() < 1e-12, "{first} vs {fresh}");
    }

    #[test]
    fn metrics_of_a_trace_match_the_series() {
        let text = r#"
            disturbance_amplitude = 1.0
            disturbance_omega = 3.0
            disturbance_phase = -0.5
            episode_seconds = 2.5
        "#;
        let s = scenario(text);
        let t = rollout(
            s.clone(),
            2,
            Parallelism::sequential(),
            0,
            &Controller::Pid(vec![PidParams::default()]),
            &RolloutOptions::default(),
        )
        .unwrap();
        let spec = MetricsSpec {
            disturbance_omega: Some(3.0),
            ..MetricsSpec::step(s.envelope(), 1.0)
        };
        let m = t.metrics(&spec).unwrap();
        assert_eq!(m.len(), 4);
        let (mut x1, mut u) = (Vec::new(), Vec::new());
        t.series_into(&t.rate, 1, 1, &mut x1);
        t.series_into(&t.voltage, 1, 1, &mut u);
        let e: Vec<f64> = x1.iter().map(|x| x - 1.0).collect();
        let tracking = crate::eval::metrics::tracking_errors(&e, 1e-3).unwrap();
        assert_eq!(m[3].tracking, tracking);
        assert_eq!(
            m[3].effort,
            crate::eval::metrics::control_effort(&u).unwrap()
        );
        // PID settles inside the 3 % envelope on the nominal plant.
        assert!(m[3].steady_state_error < 3.0, "{:?}", m[3]);
        // Missing signals are errors, not panics.
        let partial = rollout(
            s,
            1,
            Parallelism::sequential(),
            0,
            &Controller::Pid(vec![PidParams::default()]),
            &RolloutOptions {
                fields: Fields {
                    rate_error: true,
                    ..Fields::NONE
                },
                ..RolloutOptions::default()
            },
        )
        .unwrap();
        assert!(partial.rate.is_empty() && partial.rate_error.len() == 2500 * 2);
        assert!(partial.metrics(&spec).is_err());
    }

    #[test]
    fn explicit_seeds_replace_seed_plus_index() {
        let c = Controller::Pid(vec![PidParams::default()]);
        let with = |seeds: Option<Vec<u64>>| {
            rollout(
                scenario(STEP),
                3,
                Parallelism::sequential(),
                7,
                &c,
                &RolloutOptions {
                    seeds,
                    ..RolloutOptions::default()
                },
            )
        };
        assert_eq!(with(Some(vec![7, 8, 9])).unwrap(), with(None).unwrap());
        // The same seed on every instance gives the same instance three times.
        let same = with(Some(vec![8, 8, 8])).unwrap();
        let single = run(&c, 3, 1);
        for k in [0, 100, 299] {
            for e in 0..3 {
                assert_eq!(
                    same.at(&same.rate, k, e, 1),
                    single.at(&single.rate, k, 1, 1)
                );
            }
        }
        assert!(with(Some(vec![1, 2])).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let bad = Controller::Ppc(vec![PpcParams {
            k1: -1.0,
            ..PpcParams::default()
        }]);
        assert!(rollout(
            scenario(STEP),
            2,
            Parallelism::sequential(),
            0,
            &bad,
            &RolloutOptions::default()
        )
        .is_err());
        let none = Controller::Pid(Vec::new());
        assert!(none.is_empty());
        assert!(rollout(
            scenario(STEP),
            2,
            Parallelism::sequential(),
            0,
            &none,
            &RolloutOptions::default()
        )
        .is_err());
        let mut f = Fields::NONE;
        assert!(f.enable("rate").is_ok() && f.rate);
        assert!(f.enable("speed").is_err());
    }
}
