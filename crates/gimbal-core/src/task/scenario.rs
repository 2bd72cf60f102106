//! Task scenarios: what the gimbals must track, what shakes them, how plants are
//! randomized, and the envelope that specifies the task. Read from TOML (`envs/*.toml`).
//!
//! Every key is optional and has a documented default; unknown keys are errors that list
//! the valid ones. Overrides (`key = value` pairs, e.g. from `gym.make(..., perturbation=0.5)`
//! or a sweep grid) replace file values before validation; `pitch.J_L` addresses a plant
//! parameter of one axis.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{GimbalError, Result};
use crate::law::adrc::AdrcParams;
use crate::law::pid::PidParams;
use crate::physics::coupled::GimbalInertia;
use crate::physics::faults::STATE_BOUND;
use crate::physics::params::PlantParams;
use crate::physics::perturbation;
use crate::task::envelope::Envelope;
use crate::task::gains;
use crate::task::observation;
use crate::task::reference::Reference;
use crate::task::sensor::{self, Amplifier, Gyro, GyroFilter};

/// A value fixed by the scenario, or drawn uniformly per episode, axis and instance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Drawn {
    /// Always this value.
    Fixed(f64),
    /// Uniform on `[min, max]`, redrawn at every reset.
    Range {
        /// Lower end.
        min: f64,
        /// Upper end.
        max: f64,
    },
}

impl Drawn {
    /// The value for a uniform draw `u` in [0, 1).
    pub fn at(&self, u: f64) -> f64 {
        match *self {
            Self::Fixed(v) => v,
            Self::Range { min, max } => min + (max - min) * u,
        }
    }

    /// The least and the greatest value (both the value when fixed).
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Self::Fixed(v) => (v, v),
            Self::Range { min, max } => (min, max),
        }
    }

    /// Checks that |value| < `bound` over the whole range (`why` gives the unit and the
    /// reason).
    fn validate_within(&self, name: &str, bound: f64, why: &str) -> Result<()> {
        let (min, max) = self.bounds();
        if min.abs() < bound && max.abs() < bound {
            Ok(())
        } else {
            Err(GimbalError::Scenario(format!(
                "{name} must be within (-{bound:e}, {bound:e}) {why}, got {self:?}"
            )))
        }
    }

    fn validate(&self, name: &str) -> Result<()> {
        let ok = match *self {
            Self::Fixed(v) => v.is_finite(),
            Self::Range { min, max } => min.is_finite() && max.is_finite() && min <= max,
        };
        if ok {
            Ok(())
        } else {
            Err(GimbalError::Scenario(format!(
                "{name} must be a finite number or {{ min = a, max = b }} with a <= b, got {self:?}"
            )))
        }
    }
}

/// Shape of the rate reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    /// A step of `reference_amplitude` at t = 0.
    Step,
    /// `reference_amplitude` sin(2π `reference_frequency` t + `reference_phase`).
    Sine,
}

/// Which mechanics couple the two axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coupling {
    /// Two independent copies of the paper's single-axis model (the default).
    None,
    /// The coupled two-axis gimbal (`physics::coupled`): the carrier's body rates drive
    /// both gimbals through their angles, the gyros measure the line-of-sight rates.
    Gimbal,
}

/// Which reward the environment pays (see `reward.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardKind {
    /// Stay deep inside the envelope (the default).
    Envelope,
    /// Negative squared tracking error relative to the reference amplitude.
    Tracking,
}

/// What the agent's action is (see [`crate::env`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMode {
    /// The action is the normalized voltage command (the default).
    Absolute,
    /// The action changes the normalized command by `increment_scale · a` per step.
    Increment,
}

/// Whether a controller runs under the agent (see [`crate::env`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Residual {
    /// The agent's command is the whole voltage (the default).
    None,
    /// The voltage is the PID's output plus `residual_scale · u_max` times the command.
    Pid,
    /// The voltage is linear ADRC's output plus `residual_scale · u_max` times the
    /// command; its observer sees the voltage applied, the residual included.
    Adrc,
}

/// Gains of the ADRC under a residual agent (`u_max` is the scenario's). The defaults are
/// the tuned `[adrc]` table of the gains file ([`crate::task::gains`]), as
/// [`ResidualPid`]'s are the `[pid]` table's; a parameter the file leaves out keeps
/// [`AdrcParams::default`]'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResidualAdrc {
    /// Observer bandwidth ω_o, rad/s.
    pub omega_o: f64,
    /// Controller bandwidth ω_c, rad/s.
    pub omega_c: f64,
    /// Input gain b0, rad/s³ per V.
    pub b0: f64,
}

impl Default for ResidualAdrc {
    fn default() -> Self {
        let p = AdrcParams::default();
        let tuned = gains::tuned().policy("adrc", None);
        let gain = |name: &str, fallback: f64| tuned.get(name).copied().unwrap_or(fallback);
        Self {
            omega_o: gain("omega_o", p.omega_o),
            omega_c: gain("omega_c", p.omega_c),
            b0: gain("b0", p.b0),
        }
    }
}

/// Principal moments of inertia of the coupled gimbal's bodies (`coupling = "gimbal"`
/// only), kg·m²: `A_x`, `A_y`, `A_z` of the azimuth gimbal and `E_x`, `E_y`, `E_z` of the
/// elevation gimbal with its payload, each about its own frame's axes. A moment left out
/// keeps [`GimbalInertia::default`]'s. Each must be finite and > 0, and each body's three
/// must obey the triangle inequality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GimbalMoments {
    /// A_x, kg·m².
    #[serde(rename = "A_x")]
    pub a_x: f64,
    /// A_y, kg·m².
    #[serde(rename = "A_y")]
    pub a_y: f64,
    /// A_z, kg·m².
    #[serde(rename = "A_z")]
    pub a_z: f64,
    /// E_x (about the line of sight), kg·m².
    #[serde(rename = "E_x")]
    pub e_x: f64,
    /// E_y (about the elevation bearing), kg·m².
    #[serde(rename = "E_y")]
    pub e_y: f64,
    /// E_z, kg·m².
    #[serde(rename = "E_z")]
    pub e_z: f64,
}

impl Default for GimbalMoments {
    fn default() -> Self {
        let GimbalInertia {
            azimuth: [a_x, a_y, a_z],
            elevation: [e_x, e_y, e_z],
        } = GimbalInertia::default();
        Self {
            a_x,
            a_y,
            a_z,
            e_x,
            e_y,
            e_z,
        }
    }
}

impl From<GimbalMoments> for GimbalInertia {
    fn from(m: GimbalMoments) -> Self {
        Self {
            azimuth: [m.a_x, m.a_y, m.a_z],
            elevation: [m.e_x, m.e_y, m.e_z],
        }
    }
}

/// Gains of the PID under a residual agent (`u_max` is the scenario's). The defaults are
/// the tuned `[pid]` table of the gains file ([`crate::task::gains`]), the same for every
/// entry point; a parameter the file leaves out keeps [`PidParams::default`]'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResidualPid {
    /// Proportional gain, V per rad/s.
    pub kp: f64,
    /// Integral gain, V per rad.
    pub ki: f64,
    /// Derivative gain, V·s per rad/s.
    pub kd: f64,
    /// Derivative filter time constant, s.
    pub derivative_filter: f64,
}

impl Default for ResidualPid {
    fn default() -> Self {
        let p = PidParams::default();
        let tuned = gains::tuned().policy("pid", None);
        let gain = |name: &str, fallback: f64| tuned.get(name).copied().unwrap_or(fallback);
        Self {
            kp: gain("kp", p.kp),
            ki: gain("ki", p.ki),
            kd: gain("kd", p.kd),
            derivative_filter: gain("derivative_filter", p.derivative_filter),
        }
    }
}

/// A task scenario. Units are SI; see each field for its default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Free text shown in reports. Default "".
    pub description: String,
    /// Reference shape, `"step"` or `"sine"`. Default step.
    pub reference: ReferenceKind,
    /// Reference amplitude, rad/s (> 0). Default 1.
    pub reference_amplitude: f64,
    /// Sine reference frequency, Hz (>= 0), fixed or drawn per episode and instance.
    /// Default 0.5.
    pub reference_frequency: Drawn,
    /// Sine reference phase, rad, fixed or drawn per episode and instance. Default 0.
    pub reference_phase: Drawn,
    /// Carrier-rate disturbance amplitude A, rad/s. Default 0 (none).
    pub disturbance_amplitude: Drawn,
    /// Disturbance angular frequency ω, rad/s. Default 3.
    pub disturbance_omega: Drawn,
    /// Disturbance phase φ, rad (w = A sin(ω t + φ)). Default 0.
    pub disturbance_phase: Drawn,
    /// p of the "p perturbation" of s_J, s_E, s_R, drawn from U[1-p, 1+p] at every reset,
    /// in [0, 1). Default 0.
    pub perturbation: f64,
    /// Episode length, s (> 0); episodes are truncated after it. Default 5.
    pub episode_seconds: f64,
    /// Control period, s (> 0). Default 0.001.
    pub dt: f64,
    /// Voltage limit: actions in [-1, 1] map to ±u_max volts. Default 10.
    pub u_max: f64,
    /// Envelope decay rate κ1, 1/s. Default 10.
    pub kappa1: f64,
    /// Envelope offset θ1. Default 0.1 (δ1 h1(0) ≈ 10 × the reference amplitude's scale).
    pub theta1: f64,
    /// Steady envelope value h_∞1, rad/s. Default: 3 % of `reference_amplitude` / δ1.
    pub h_inf1: Option<f64>,
    /// Envelope width factor δ1. Default 1.
    pub delta1: f64,
    /// Reward, `"envelope"` or `"tracking"`. Default envelope.
    pub reward: RewardKind,
    /// Weight of the control-effort penalty (mean squared normalized action). Default 0.01.
    pub effort_penalty: f64,
    /// End the episode (terminated) when the envelope is breached. Default false.
    pub terminate_on_breach: bool,
    /// Append the true carrier rate of both axes to the observation. Default false.
    pub privileged: bool,
    /// Standard deviation of white gyro noise on the measured rate, rad/s. Default 0.
    pub gyro_noise: f64,
    /// Natural frequency ω_n of the gyro's second-order bandwidth, rad/s (> 0).
    /// Default none: an ideal gyro (see [`crate::task::sensor`]).
    pub gyro_omega_n: Option<f64>,
    /// Damping ratio ζ of the gyro's bandwidth (> 0); with `gyro_omega_n` only.
    /// Default 0.7.
    pub gyro_zeta: f64,
    /// Gyro bias added to the measured rate, rad/s, fixed or drawn per episode, axis and
    /// instance. Default 0.
    pub gyro_bias: Drawn,
    /// Quantization step of the measured rate, rad/s (>= 0; 0: none). Default 0.
    pub gyro_quantization: f64,
    /// Delay of the measured rate, whole control periods (0 to 1000). Default 0.
    pub gyro_delay: u32,
    /// Half-width of the amplifier's dead zone, V, in [0, u_max). Default 0.
    pub amplifier_dead_zone: f64,
    /// Largest rate of change of the applied voltage, V/s (> 0). Default none: unlimited.
    pub amplifier_slew_rate: Option<f64>,
    /// Axis mechanics, `"none"` (two independent axes) or `"gimbal"` (the coupled
    /// two-axis gimbal). Default none.
    pub coupling: Coupling,
    /// Amplitudes of the carrier's body rates (roll p, pitch q, yaw r), rad/s, each fixed
    /// or drawn per episode; `coupling = "gimbal"` only. Default [0, 0, 0].
    pub carrier_amplitude: [Drawn; 3],
    /// Angular frequencies of p, q, r, rad/s. Default [3, 3, 3].
    pub carrier_omega: [Drawn; 3],
    /// Phases of p, q, r, rad (p = A sin(ω t + φ)). Default [0, 0, 0].
    pub carrier_phase: [Drawn; 3],
    /// Elevation angle θ at each episode start, rad; `coupling = "gimbal"` only.
    /// Default 0.
    pub elevation: Drawn,
    /// Azimuth angle ψ relative to the carrier at each episode start, rad;
    /// `coupling = "gimbal"` only. Default 0.
    pub azimuth: Drawn,
    /// The gimbal bodies' moments of inertia; `coupling = "gimbal"` only (the decoupled
    /// axes' load inertia is `pitch.J_L`, `yaw.J_L`). Default [`GimbalMoments::default`].
    pub gimbal_inertia: GimbalMoments,
    /// What the action is: `"absolute"` (a normalized voltage command) or `"increment"`
    /// (a change of the command per step). Default absolute.
    pub action_mode: ActionMode,
    /// Largest change of the normalized command per step in increment mode, in (0, 1].
    /// Default 0.1 (a full swing takes 20 steps, 20 ms).
    pub increment_scale: f64,
    /// `"none"`, `"pid"` or `"adrc"`: the voltage is the PID of `residual_pid` (the
    /// ADRC of `residual_adrc`) plus `residual_scale · u_max · command`, clipped to
    /// ±u_max. Default none.
    pub residual: Residual,
    /// Authority of a residual agent as a fraction of u_max, in (0, 1]. Default 0.1.
    pub residual_scale: f64,
    /// The PID under a residual agent. Default [`ResidualPid::default`].
    pub residual_pid: ResidualPid,
    /// The ADRC under a residual agent (`residual = "adrc"`), whose gains also drive the
    /// observer behind `adrc_states`. Default [`ResidualAdrc::default`].
    pub residual_adrc: ResidualAdrc,
    /// Append ∫e1 dt of both axes (rad, the measured rate error integrated since reset)
    /// to the observation. Default false.
    pub integral_error: bool,
    /// Append the relative rate v = x1 + w of both axes (rad/s), as a base-mounted rate
    /// gyro measures it, to the observation. Default false.
    pub relative_rate: bool,
    /// Standard deviation of white noise on the relative rate, rad/s (>= 0); with
    /// `relative_rate` only. Default 0.
    pub relative_rate_noise: f64,
    /// Natural frequency ω_n of the relative-rate gyro's bandwidth, rad/s (> 0, bounded
    /// like `gyro_omega_n`); with `relative_rate` only. Default none: an ideal sensor.
    pub relative_rate_omega_n: Option<f64>,
    /// Damping ratio ζ of the relative-rate gyro's bandwidth (> 0); with
    /// `relative_rate_omega_n` only. Default 0.7.
    pub relative_rate_zeta: f64,
    /// Append the ADRC extended-state observer's states (z1, z2, z3) of both axes to the
    /// observation: the residual ADRC's with `residual = "adrc"`, otherwise an observer
    /// with the `residual_adrc` gains fed like it. Default false.
    pub adrc_states: bool,
    /// Append the per-axis fields of the `history` previous observations, most recent
    /// first (0 to 16). Default 0.
    pub history: u32,
    /// Table 1 overrides for the pitch axis, e.g. `{ J_L = 0.0015 }`. Default none.
    pub pitch: BTreeMap<String, f64>,
    /// Table 1 overrides for the yaw axis. Default none.
    pub yaw: BTreeMap<String, f64>,
}

/// The top-level keys a scenario may set.
pub const SCENARIO_KEYS: [&str; 50] = [
    "description",
    "reference",
    "reference_amplitude",
    "reference_frequency",
    "reference_phase",
    "disturbance_amplitude",
    "disturbance_omega",
    "disturbance_phase",
    "perturbation",
    "episode_seconds",
    "dt",
    "u_max",
    "kappa1",
    "theta1",
    "h_inf1",
    "delta1",
    "reward",
    "effort_penalty",
    "terminate_on_breach",
    "privileged",
    "gyro_noise",
    "gyro_omega_n",
    "gyro_zeta",
    "gyro_bias",
    "gyro_quantization",
    "gyro_delay",
    "amplifier_dead_zone",
    "amplifier_slew_rate",
    "coupling",
    "carrier_amplitude",
    "carrier_omega",
    "carrier_phase",
    "elevation",
    "azimuth",
    "gimbal_inertia",
    "action_mode",
    "increment_scale",
    "residual",
    "residual_scale",
    "residual_pid",
    "residual_adrc",
    "integral_error",
    "relative_rate",
    "relative_rate_noise",
    "relative_rate_omega_n",
    "relative_rate_zeta",
    "adrc_states",
    "history",
    "pitch",
    "yaw",
];

/// Largest |elevation| and |azimuth| at an episode's start, rad (one turn, 2π).
pub const MAX_START_ANGLE: f64 = 2.0 * std::f64::consts::PI;

/// Default damping ratio of the gyro's bandwidth filter.
pub const DEFAULT_GYRO_ZETA: f64 = 0.7;

impl Default for Scenario {
    fn default() -> Self {
        Self {
            description: String::new(),
            reference: ReferenceKind::Step,
            reference_amplitude: 1.0,
            reference_frequency: Drawn::Fixed(0.5),
            reference_phase: Drawn::Fixed(0.0),
            disturbance_amplitude: Drawn::Fixed(0.0),
            disturbance_omega: Drawn::Fixed(3.0),
            disturbance_phase: Drawn::Fixed(0.0),
            perturbation: 0.0,
            episode_seconds: 5.0,
            dt: 1e-3,
            u_max: 10.0,
            kappa1: 10.0,
            theta1: 0.1,
            h_inf1: None,
            delta1: 1.0,
            reward: RewardKind::Envelope,
            effort_penalty: 0.01,
            terminate_on_breach: false,
            privileged: false,
            gyro_noise: 0.0,
            gyro_omega_n: None,
            gyro_zeta: DEFAULT_GYRO_ZETA,
            gyro_bias: Drawn::Fixed(0.0),
            gyro_quantization: 0.0,
            gyro_delay: 0,
            amplifier_dead_zone: 0.0,
            amplifier_slew_rate: None,
            coupling: Coupling::None,
            carrier_amplitude: [Drawn::Fixed(0.0); 3],
            carrier_omega: [Drawn::Fixed(3.0); 3],
            carrier_phase: [Drawn::Fixed(0.0); 3],
            elevation: Drawn::Fixed(0.0),
            azimuth: Drawn::Fixed(0.0),
            gimbal_inertia: GimbalMoments::default(),
            action_mode: ActionMode::Absolute,
            increment_scale: 0.1,
            residual: Residual::None,
            residual_scale: 0.1,
            residual_pid: ResidualPid::default(),
            residual_adrc: ResidualAdrc::default(),
            integral_error: false,
            relative_rate: false,
            relative_rate_noise: 0.0,
            relative_rate_omega_n: None,
            relative_rate_zeta: DEFAULT_GYRO_ZETA,
            adrc_states: false,
            history: 0,
            pitch: BTreeMap::new(),
            yaw: BTreeMap::new(),
        }
    }
}

/// The keys of the relative-rate sensor, which need `relative_rate = true`.
const RELATIVE_RATE_KEYS: [&str; 3] = [
    "relative_rate_noise",
    "relative_rate_omega_n",
    "relative_rate_zeta",
];

/// The keys that configure a residual agent, each with the residuals it applies to.
const RESIDUAL_KEYS: [(&str, &[&str]); 3] = [
    ("residual_scale", &["pid", "adrc"]),
    ("residual_pid", &["pid"]),
    ("residual_adrc", &["adrc"]),
];

/// Longest line of a parser's excerpt of the file kept in a [`GimbalError::Scenario`],
/// characters.
const MAX_EXCERPT_LINE: usize = 120;

/// A parser message with each line of its excerpt of the file (`12 | text` and the
/// `   |   ^` marker under it) cut to [`MAX_EXCERPT_LINE`] characters: the excerpt would
/// otherwise repeat a line of any length (a 200 KB line of nested arrays, say). The
/// message's own lines (the list of valid keys, say) are kept whole.
fn excerpt(message: &str) -> String {
    let quotes_the_file = |line: &str| {
        let rest = line
            .trim_start()
            .trim_start_matches(|c: char| c.is_ascii_digit());
        rest.trim_start().starts_with('|')
    };
    message
        .lines()
        .map(|line| match line.char_indices().nth(MAX_EXCERPT_LINE) {
            Some((cut, _)) if quotes_the_file(line) => format!("{}...", &line[..cut]),
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

impl Scenario {
    /// Parses TOML `text`, applies `overrides` and validates the result.
    pub fn parse(text: &str, overrides: &[(String, toml::Value)]) -> Result<Self> {
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            GimbalError::Scenario(format!("not valid TOML: {}", excerpt(&e.to_string())))
        })?;
        for (key, value) in overrides {
            Self::apply_override(&mut table, key, value.clone())?;
        }
        // The residual's settings without a residual would be accepted and ignored.
        let residual = table.get("residual").and_then(toml::Value::as_str);
        let flag = |key: &str| table.get(key).and_then(toml::Value::as_bool) == Some(true);
        for (key, residuals) in RESIDUAL_KEYS {
            // The ADRC states' observer runs with the residual ADRC's gains.
            if key == "residual_adrc" && flag("adrc_states") {
                continue;
            }
            if table.contains_key(key) && !residual.is_some_and(|r| residuals.contains(&r)) {
                let which = residuals
                    .iter()
                    .map(|r| format!("residual = \"{r}\""))
                    .collect::<Vec<_>>()
                    .join(" or ");
                let which = if key == "residual_adrc" {
                    format!("{which} or adrc_states = true")
                } else {
                    which
                };
                return Err(GimbalError::Scenario(format!(
                    "{key} applies to a residual agent only: set {which} too"
                )));
            }
        }
        // Likewise the relative-rate sensor's settings without the relative rate.
        for key in RELATIVE_RATE_KEYS {
            if table.contains_key(key) && !flag("relative_rate") {
                return Err(GimbalError::Scenario(format!(
                    "{key} applies to the relative rate's sensor only: set relative_rate = true too"
                )));
            }
        }
        // Likewise the increment's scale without increment actions.
        if table.get("action_mode").and_then(toml::Value::as_str) != Some("increment")
            && table.contains_key("increment_scale")
        {
            return Err(GimbalError::Scenario(
                "increment_scale applies to increment actions only: set action_mode = \"increment\" too"
                    .into(),
            ));
        }
        let scenario: Scenario =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    // Display adds the key ("in `u_max`") that message() leaves out.
                    let text = excerpt(&e.to_string());
                    let lines: Vec<&str> = text
                        .lines()
                        .map(str::trim)
                        .filter(|l| !l.is_empty())
                        .collect();
                    GimbalError::Scenario(lines.join(" "))
                })?;
        scenario.validate()?;
        Ok(scenario)
    }

    fn apply_override(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
        let unknown = || GimbalError::UnknownName {
            kind: "scenario key".into(),
            name: key.into(),
            valid: SCENARIO_KEYS.join(", ") + ", pitch.<Table 1 symbol>, yaw.<Table 1 symbol>",
        };
        match key.split_once('.') {
            Some((axis @ ("pitch" | "yaw"), symbol)) => {
                PlantParams::default().set(symbol, 0.0)?;
                let sub = table
                    .entry(axis)
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                match sub {
                    toml::Value::Table(t) => {
                        t.insert(symbol.into(), value);
                    }
                    _ => return Err(GimbalError::Scenario(format!("{axis} must be a table"))),
                }
            }
            Some(_) => return Err(unknown()),
            None if SCENARIO_KEYS.contains(&key) => {
                table.insert(key.into(), value);
            }
            None => return Err(unknown()),
        }
        Ok(())
    }

    /// Checks every value's range (see the field docs).
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("reference_amplitude", self.reference_amplitude),
            ("episode_seconds", self.episode_seconds),
            ("dt", self.dt),
            ("u_max", self.u_max),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(GimbalError::Scenario(format!(
                    "{name} must be finite and > 0, got {v}"
                )));
            }
        }
        self.reference_frequency.validate("reference_frequency")?;
        let (low, high) = self.reference_frequency.bounds();
        let non_negative = [
            ("reference_frequency", low.min(high)),
            ("effort_penalty", self.effort_penalty),
            ("gyro_noise", self.gyro_noise),
            ("relative_rate_noise", self.relative_rate_noise),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(GimbalError::Scenario(format!(
                    "{name} must be finite and >= 0, got {v}"
                )));
            }
        }
        for (name, v) in [
            ("increment_scale", self.increment_scale),
            ("residual_scale", self.residual_scale),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(GimbalError::Scenario(format!(
                    "{name} must be in (0, 1], got {v}"
                )));
            }
        }
        self.residual_controller()
            .validate()
            .map_err(|e| GimbalError::Scenario(format!("residual_pid: {e}")))?;
        self.residual_adrc_controller()
            .validate()
            .map_err(|e| GimbalError::Scenario(format!("residual_adrc: {e}")))?;
        self.reference_phase.validate("reference_phase")?;
        if self.reference == ReferenceKind::Step && self.reference_is_drawn() {
            return Err(GimbalError::Scenario(
                "reference_frequency and reference_phase are drawn only for a sine reference: \
                 set reference = \"sine\" or give them as numbers"
                    .into(),
            ));
        }
        perturbation::validate(self.perturbation)
            .map_err(|e| GimbalError::Scenario(e.to_string()))?;
        self.disturbance_amplitude
            .validate("disturbance_amplitude")?;
        self.disturbance_omega.validate("disturbance_omega")?;
        self.disturbance_phase.validate("disturbance_phase")?;
        self.validate_sensors()?;
        self.validate_coupling()?;
        self.envelope()
            .validate("1")
            .map_err(|e| GimbalError::Scenario(e.to_string()))?;
        if self.episode_steps() == 0 {
            return Err(GimbalError::Scenario(format!(
                "episode_seconds = {} is shorter than one control period dt = {}",
                self.episode_seconds, self.dt
            )));
        }
        for axis in 0..2 {
            self.plant(axis)?;
        }
        Ok(())
    }

    fn validate_sensors(&self) -> Result<()> {
        sensor::validate(
            self.gyro_omega_n,
            self.gyro_zeta,
            self.gyro_quantization,
            self.gyro_delay,
            self.amplifier_dead_zone,
            self.amplifier_slew_rate,
            self.u_max,
            self.dt,
        )?;
        self.gyro_bias.validate("gyro_bias")?;
        self.gyro_bias.validate_within(
            "gyro_bias",
            STATE_BOUND,
            "rad/s: a measured rate beyond it is a numerical fault",
        )?;
        if self.gyro_omega_n.is_none() && self.gyro_zeta != DEFAULT_GYRO_ZETA {
            return Err(GimbalError::Scenario(
                "gyro_zeta applies to the gyro's bandwidth filter: set gyro_omega_n too".into(),
            ));
        }
        sensor::validate_filter(
            "relative_rate_omega_n",
            self.relative_rate_omega_n,
            "relative_rate_zeta",
            self.relative_rate_zeta,
            self.dt,
        )?;
        if self.relative_rate_omega_n.is_none() && self.relative_rate_zeta != DEFAULT_GYRO_ZETA {
            return Err(GimbalError::Scenario(
                "relative_rate_zeta applies to the relative rate's bandwidth filter: set \
                 relative_rate_omega_n too"
                    .into(),
            ));
        }
        if self.history as usize > observation::MAX_HISTORY {
            return Err(GimbalError::Scenario(format!(
                "history must be an integer in [0, {}] (past observations), got {}",
                observation::MAX_HISTORY,
                self.history
            )));
        }
        Ok(())
    }

    /// The relative-rate sensor: the gyro's filter, without bias, quantization or delay
    /// (its noise is drawn by the task).
    pub fn relative_rate_gyro(&self) -> Gyro {
        Gyro {
            filter: self
                .relative_rate_omega_n
                .map(|w| GyroFilter::new(w, self.relative_rate_zeta, self.dt)),
            quantum: 0.0,
            delay: 0,
        }
    }

    /// The gyro model, ideal by default.
    pub fn gyro(&self) -> Gyro {
        Gyro {
            filter: self
                .gyro_omega_n
                .map(|w| GyroFilter::new(w, self.gyro_zeta, self.dt)),
            quantum: self.gyro_quantization,
            delay: self.gyro_delay as usize,
        }
    }

    /// The amplifier model, or `None` for an ideal amplifier (the default).
    pub fn amplifier(&self) -> Option<Amplifier> {
        let max_change = self
            .amplifier_slew_rate
            .map_or(f64::INFINITY, |s| s * self.dt);
        (self.amplifier_dead_zone > 0.0 || max_change.is_finite()).then_some(Amplifier {
            dead_zone: self.amplifier_dead_zone,
            max_change,
        })
    }

    /// The carrier keys belong to the coupled gimbal and the disturbance keys to the
    /// decoupled axes: a scenario that sets the other model's input is an error, not a
    /// silently ignored key.
    fn validate_coupling(&self) -> Result<()> {
        let axes = ["p", "q", "r"];
        for (key, drawn) in [
            ("carrier_amplitude", &self.carrier_amplitude),
            ("carrier_omega", &self.carrier_omega),
            ("carrier_phase", &self.carrier_phase),
        ] {
            for (axis, d) in axes.iter().zip(drawn) {
                d.validate(&format!("{key} ({axis})"))?;
            }
        }
        for (axis, d) in axes.iter().zip(&self.carrier_amplitude) {
            d.validate_within(
                &format!("carrier_amplitude ({axis})"),
                STATE_BOUND,
                "rad/s: a body rate beyond it is a numerical fault",
            )?;
        }
        self.elevation.validate("elevation")?;
        self.azimuth.validate("azimuth")?;
        for (key, d) in [("elevation", &self.elevation), ("azimuth", &self.azimuth)] {
            d.validate_within(key, MAX_START_ANGLE, "rad: one turn at most")?;
        }
        let set = |d: &Drawn| *d != Drawn::Fixed(0.0);
        // The other keys of each model count as set when they leave their defaults.
        let defaults = Scenario::default();
        match self.coupling {
            Coupling::None => {
                let gimbal_keys = [
                    ("carrier_amplitude", self.carrier_amplitude.iter().any(set)),
                    (
                        "carrier_omega",
                        self.carrier_omega != defaults.carrier_omega,
                    ),
                    (
                        "carrier_phase",
                        self.carrier_phase != defaults.carrier_phase,
                    ),
                    ("elevation", set(&self.elevation)),
                    ("azimuth", set(&self.azimuth)),
                    (
                        "gimbal_inertia",
                        self.gimbal_inertia != GimbalMoments::default(),
                    ),
                ];
                if let Some((key, _)) = gimbal_keys.iter().find(|(_, s)| *s) {
                    return Err(GimbalError::Scenario(format!(
                        "{key} applies to the coupled gimbal only: set coupling = \"gimbal\" \
                         (the decoupled axes' carrier rate is disturbance_amplitude/omega/phase)"
                    )));
                }
            }
            Coupling::Gimbal => {
                self.gimbal_inertia().validate().map_err(|e| match e {
                    GimbalError::OutOfRange { name, message } => {
                        GimbalError::Scenario(format!("gimbal_inertia.{name}: {message}"))
                    }
                    other => other,
                })?;
                for (axis, table) in [("pitch", &self.pitch), ("yaw", &self.yaw)] {
                    if table.contains_key("J_L") {
                        return Err(GimbalError::Scenario(format!(
                            "{axis}.J_L applies to the decoupled axes only: with coupling = \
                             \"gimbal\" the load is the gimbals' bodies (gimbal_inertia)"
                        )));
                    }
                }
                let axis_keys = [
                    ("disturbance_amplitude", set(&self.disturbance_amplitude)),
                    (
                        "disturbance_omega",
                        self.disturbance_omega != defaults.disturbance_omega,
                    ),
                    (
                        "disturbance_phase",
                        self.disturbance_phase != defaults.disturbance_phase,
                    ),
                ];
                if let Some((key, _)) = axis_keys.iter().find(|(_, s)| *s) {
                    return Err(GimbalError::Scenario(format!(
                        "{key} applies to the decoupled axes only: with coupling = \"gimbal\" \
                         the carrier moves by carrier_amplitude/omega/phase"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The coupled gimbal's moments of inertia (`gimbal_inertia`).
    pub fn gimbal_inertia(&self) -> GimbalInertia {
        self.gimbal_inertia.into()
    }

    /// The task's rate envelope (κ1, θ1, h_∞1, δ1).
    pub fn envelope(&self) -> Envelope {
        Envelope {
            kappa: self.kappa1,
            theta: self.theta1,
            h_inf: self
                .h_inf1
                .unwrap_or(0.03 * self.reference_amplitude / self.delta1),
            delta: self.delta1,
        }
    }

    /// The ADRC under a residual agent, with the scenario's u_max (not validated).
    pub fn residual_adrc_controller(&self) -> AdrcParams {
        let g = self.residual_adrc;
        AdrcParams {
            omega_o: g.omega_o,
            omega_c: g.omega_c,
            b0: g.b0,
            u_max: self.u_max,
        }
    }

    /// The PID under a residual agent, with the scenario's u_max (not validated).
    pub fn residual_controller(&self) -> PidParams {
        let g = self.residual_pid;
        PidParams {
            kp: g.kp,
            ki: g.ki,
            kd: g.kd,
            derivative_filter: g.derivative_filter,
            u_max: self.u_max,
            secant_limit: 0.0,
        }
    }

    /// Whether `reference_frequency` or `reference_phase` is a range, drawn per episode
    /// and instance (then each instance has its own reference).
    pub fn reference_is_drawn(&self) -> bool {
        let drawn = |d: &Drawn| matches!(d, Drawn::Range { .. });
        drawn(&self.reference_frequency) || drawn(&self.reference_phase)
    }

    /// The rate reference for the uniform draws `u = [frequency, phase]` in [0, 1) (any
    /// `u` for a fixed reference).
    pub fn rate_reference_at(&self, u: [f64; 2]) -> Reference {
        match self.reference {
            ReferenceKind::Step => Reference::Step {
                amplitude: self.reference_amplitude,
            },
            ReferenceKind::Sine => Reference::Sine {
                amplitude: self.reference_amplitude,
                frequency: self.reference_frequency.at(u[0]),
                phase: self.reference_phase.at(u[1]),
            },
        }
    }

    /// The rate reference: the scenario's for a fixed one, the lower ends of the ranges
    /// for a drawn one (whose instances each have their own, [`Self::rate_reference_at`]).
    pub fn rate_reference(&self) -> Reference {
        self.rate_reference_at([0.0, 0.0])
    }

    /// The observation's optional fields (see [`crate::task::observation`]).
    pub fn obs_layout(&self) -> observation::Layout {
        observation::Layout {
            privileged: self.privileged,
            integral_error: self.integral_error,
            relative_rate: self.relative_rate,
            adrc_states: self.adrc_states,
            history: self.history as usize,
            elevation: self.coupling == Coupling::Gimbal,
        }
    }

    /// Length of the observation (see [`crate::task::observation`]).
    pub fn obs_dim(&self) -> usize {
        self.obs_layout().dim()
    }

    /// The observation's field names, in index order.
    pub fn field_names(&self) -> Vec<String> {
        self.obs_layout().field_names()
    }

    /// Control periods per episode: `episode_seconds / dt`, rounded.
    pub fn episode_steps(&self) -> u64 {
        (self.episode_seconds / self.dt).round() as u64
    }

    /// Nominal plant parameters of `axis` (0 pitch, 1 yaw): Table 1 with this scenario's
    /// overrides, validated.
    pub fn plant(&self, axis: usize) -> Result<PlantParams> {
        let mut p = PlantParams::default();
        let overrides = if axis == 0 { &self.pitch } else { &self.yaw };
        let name = ["pitch", "yaw"][axis];
        for (symbol, &value) in overrides {
            p.set(symbol, value)
                .map_err(|e| GimbalError::Scenario(format!("{name}: {e}")))?;
        }
        p.validate()
            .map_err(|e| GimbalError::Scenario(format!("{name}: {e}")))?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_documented_defaults() {
        let s = Scenario::parse("", &[]).unwrap();
        assert_eq!(s, Scenario::default());
        assert_eq!(s.episode_steps(), 5000);
        assert!((s.envelope().steady_bound() - 0.03).abs() < 1e-15);
    }

    #[test]
    fn parses_ranges_overrides_and_axis_params() {
        let text = r#"
            reference = "sine"
            disturbance_amplitude = { min = 0.5, max = 1.5 }
            disturbance_omega = 3
            [pitch]
            J_L = 0.002
        "#;
        let over = vec![
            ("perturbation".to_string(), toml::Value::Float(0.5)),
            ("yaw.R_a".to_string(), toml::Value::Float(6.0)),
        ];
        let s = Scenario::parse(text, &over).unwrap();
        assert_eq!(s.reference, ReferenceKind::Sine);
        assert_eq!(s.disturbance_amplitude, Drawn::Range { min: 0.5, max: 1.5 });
        assert_eq!(s.disturbance_omega, Drawn::Fixed(3.0));
        assert_eq!(s.perturbation, 0.5);
        assert_eq!(s.plant(0).unwrap().inertia, 0.002);
        assert_eq!(s.plant(1).unwrap().resistance, 6.0);
    }

    #[test]
    fn unknown_keys_list_the_valid_ones() {
        let err = Scenario::parse("pertubation = 0.5", &[])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("pertubation") && err.contains("perturbation"),
            "{err}"
        );
        let over = vec![("omega".to_string(), toml::Value::Float(1.0))];
        let err = Scenario::parse("", &over).unwrap_err().to_string();
        assert!(err.contains("disturbance_omega"), "{err}");
        let over = vec![("pitch.J".to_string(), toml::Value::Float(1.0))];
        assert!(Scenario::parse("", &over)
            .unwrap_err()
            .to_string()
            .contains("J_L"));
    }

    #[test]
    fn rejects_bad_values() {
        for text in [
            "perturbation = 1.0",
            "u_max = 0",
            "episode_seconds = -1",
            "episode_seconds = 0.0001",
            "kappa1 = 0",
            "disturbance_omega = { min = 2, max = 1 }",
            "reference = \"ramp\"",
            "[pitch]\nJ_L = -1",
            "dt = nan",
            "residual = \"ppc\"",
            "residual = \"pid\"\nresidual_scale = 0",
            "residual = \"pid\"\nresidual_scale = 1.5",
            "increment_scale = nan",
            "action_mode = \"delta\"",
            "residual = \"pid\"\nresidual_pid = { kp = -1.0 }",
            "residual = \"pid\"\nresidual_pid = { kp = 0.0, ki = 0.0, kd = 0.0 }",
            "residual = \"pid\"\nresidual_pid = { gain = 1.0 }",
            "residual = \"adrc\"\nresidual_adrc = { omega_c = -1.0 }",
            "residual = \"adrc\"\nresidual_adrc = { kp = 1.0 }",
            "residual = \"adrc\"\nresidual_scale = 1.5",
            "gyro_omega_n = 0",
            "gyro_zeta = 0.5",
            "gyro_omega_n = 500\ngyro_zeta = -1",
            "gyro_bias = { min = 1, max = 0 }",
            "gyro_quantization = -0.1",
            "gyro_delay = -1",
            "gyro_delay = 1.5",
            "gyro_delay = 1001",
            "amplifier_dead_zone = 10",
            "amplifier_slew_rate = 0",
            "this is not toml",
        ] {
            assert!(Scenario::parse(text, &[]).is_err(), "{text} accepted");
        }
    }

    #[test]
    fn coupling_keys_parse_and_belong_to_their_model() {
        let text = r#"
            coupling = "gimbal"
            carrier_amplitude = [0.2, { min = 0.1, max = 0.4 }, 0.3]
            carrier_omega = [2.0, 4.0, 6.0]
            elevation = { min = 0.0, max = 1.0 }
        "#;
        let s = Scenario::parse(text, &[]).unwrap();
        assert_eq!(s.coupling, Coupling::Gimbal);
        assert_eq!(s.carrier_amplitude[1], Drawn::Range { min: 0.1, max: 0.4 });
        assert_eq!(s.carrier_omega[2], Drawn::Fixed(6.0));
        assert_eq!(Scenario::default().coupling, Coupling::None);
        for (text, needle) in [
            ("carrier_amplitude = [0.1, 0, 0]", "coupling = \"gimbal\""),
            ("elevation = 0.5", "coupling = \"gimbal\""),
            (
                "coupling = \"gimbal\"\ndisturbance_amplitude = 1.0",
                "carrier_amplitude",
            ),
            (
                "coupling = \"gimbal\"\ncarrier_omega = [1, 2]",
                "carrier_omega",
            ),
            (
                "coupling = \"gimbal\"\nelevation = { min = 1, max = 0 }",
                "elevation",
            ),
            ("coupling = \"rigid\"", "coupling"),
            ("coupling = \"gimbal\"\n[pitch]\nJ_L = 0.002", "pitch.J_L"),
            ("coupling = \"gimbal\"\n[yaw]\nJ_L = 0.002", "yaw.J_L"),
            (
                "coupling = \"gimbal\"\ncarrier_amplitude = [1e300, 0, 0]",
                "carrier_amplitude (p)",
            ),
            ("coupling = \"gimbal\"\nelevation = 1e300", "elevation"),
            (
                "coupling = \"gimbal\"\nazimuth = { min = 0, max = 7 }",
                "azimuth",
            ),
        ] {
            let err = Scenario::parse(text, &[]).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        // Other Table 1 symbols still apply to the coupled gimbal's motors.
        Scenario::parse("coupling = \"gimbal\"\n[pitch]\nR_a = 1.5", &[]).unwrap();
    }

    #[test]
    fn residual_settings_need_a_residual() {
        for text in [
            "residual_scale = 0.5",
            "residual_pid = { kp = 1.0 }",
            "residual = \"none\"\nresidual_scale = 0.5",
            "residual = \"adrc\"\nresidual_pid = { kp = 1.0 }",
            "residual = \"pid\"\nresidual_adrc = { omega_c = 100.0 }",
        ] {
            let err = Scenario::parse(text, &[]).unwrap_err().to_string();
            assert!(
                err.contains("applies to a residual agent only"),
                "{text}: {err}"
            );
            let wanted = if text.contains("residual_adrc") {
                "residual = \"adrc\""
            } else {
                "residual = \"pid\""
            };
            assert!(err.contains(wanted), "{text}: {err}");
        }
        let over = [("residual_scale".to_string(), toml::Value::Float(0.5))];
        assert!(Scenario::parse("", &over).is_err());
        let s = Scenario::parse("residual = \"pid\"", &over).unwrap();
        assert_eq!(s.residual_scale, 0.5);
        let s = Scenario::parse("residual = \"adrc\"\nresidual_scale = 1.0", &[]).unwrap();
        assert_eq!(s.residual_scale, 1.0);
    }

    #[test]
    fn residual_adrc_defaults_to_the_tuned_gains() {
        let tuned = gains::tuned().policy("adrc", None);
        let s = Scenario::parse("residual = \"adrc\"", &[]).unwrap();
        let c = s.residual_adrc_controller();
        for (name, value) in [("omega_o", c.omega_o), ("omega_c", c.omega_c), ("b0", c.b0)] {
            assert_eq!(tuned.get(name).copied(), Some(value), "{name}");
        }
        assert_eq!(c.u_max, s.u_max);
    }

    #[test]
    fn each_models_carrier_keys_are_refused_on_the_other() {
        for (text, key) in [
            (
                "carrier_omega = [5.0, 3.0, 3.0]",
                "carrier_omega applies to the coupled",
            ),
            (
                "carrier_phase = [0.0, 0.0, 1.0]",
                "carrier_phase applies to the coupled",
            ),
            (
                "coupling = \"gimbal\"\ndisturbance_omega = 5.0",
                "disturbance_omega applies to the decoupled",
            ),
            (
                "coupling = \"gimbal\"\ndisturbance_phase = { min = 0, max = 1 }",
                "disturbance_phase applies to the decoupled",
            ),
        ] {
            let err = Scenario::parse(text, &[]).unwrap_err().to_string();
            assert!(err.contains(key), "{text}: {err}");
        }
        // Their defaults, written out, are accepted.
        Scenario::parse("carrier_omega = [3.0, 3.0, 3.0]", &[]).unwrap();
        Scenario::parse("coupling = \"gimbal\"\ndisturbance_omega = 3.0", &[]).unwrap();
    }

    #[test]
    fn gimbal_inertia_is_validated_and_coupled_only() {
        let coupled = "coupling = \"gimbal\"\n";
        let s = Scenario::parse(
            &format!("{coupled}gimbal_inertia = {{ E_y = 1.4e-3 }}"),
            &[],
        )
        .unwrap();
        let i = s.gimbal_inertia();
        assert_eq!(i.elevation[1], 1.4e-3);
        assert_eq!(i.azimuth, GimbalInertia::default().azimuth);
        for (text, needle) in [
            (
                "gimbal_inertia = { E_y = 0.0 }",
                "gimbal_inertia.E_y: must be a finite",
            ),
            ("gimbal_inertia = { E_y = nan }", "gimbal_inertia.E_y"),
            ("gimbal_inertia = { E_y = 1.0 }", "triangle inequality"),
            ("gimbal_inertia = { J = 1.0 }", "unknown field `J`"),
        ] {
            let err = Scenario::parse(&format!("{coupled}{text}"), &[])
                .unwrap_err()
                .to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        let err = Scenario::parse("gimbal_inertia = { E_y = 1e300 }", &[])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("gimbal_inertia applies to the coupled gimbal only"),
            "{err}"
        );
    }

    #[test]
    fn increment_scale_needs_increment_actions() {
        for text in [
            "increment_scale = 0.5",
            "action_mode = \"absolute\"\nincrement_scale = 0.5",
        ] {
            let err = Scenario::parse(text, &[]).unwrap_err().to_string();
            assert!(err.contains("action_mode = \"increment\""), "{text}: {err}");
        }
        let over = [("increment_scale".to_string(), toml::Value::Float(0.5))];
        assert!(Scenario::parse("", &over).is_err());
        let s = Scenario::parse("action_mode = \"increment\"", &over).unwrap();
        assert_eq!(s.increment_scale, 0.5);
    }

    #[test]
    fn parser_messages_cut_long_lines() {
        let deep = format!("x = {}{}", "[".repeat(100_000), "]".repeat(100_000));
        let err = Scenario::parse(&deep, &[]).unwrap_err().to_string();
        assert!(err.len() < 2000, "{} characters", err.len());
        assert!(err.contains("not valid TOML"), "{err}");
    }

    #[test]
    fn gyro_bias_beyond_the_fault_bound_is_refused() {
        for text in ["gyro_bias = 1e300", "gyro_bias = { min = 0, max = 1e30 }"] {
            let err = Scenario::parse(text, &[]).unwrap_err().to_string();
            assert!(err.contains("gyro_bias") && err.contains("fault"), "{err}");
        }
        Scenario::parse("gyro_bias = { min = -0.5, max = 0.5 }", &[]).unwrap();
    }

    #[test]
    fn sensor_keys_default_to_ideal_and_parse() {
        let s = Scenario::default();
        assert_eq!(
            s.gyro(),
            Gyro {
                filter: None,
                quantum: 0.0,
                delay: 0
            }
        );
        assert_eq!(s.amplifier(), None);
        let text = r#"
            gyro_omega_n = 600.0
            gyro_zeta = 0.5
            gyro_bias = { min = -0.01, max = 0.01 }
            gyro_quantization = 0.001
            gyro_delay = 2
            amplifier_dead_zone = 0.3
            amplifier_slew_rate = 2000.0
        "#;
        let s = Scenario::parse(text, &[]).unwrap();
        let g = s.gyro();
        assert_eq!(g.filter, Some(GyroFilter::new(600.0, 0.5, 1e-3)));
        assert_eq!((g.quantum, g.delay), (0.001, 2));
        let a = s.amplifier().unwrap();
        assert_eq!((a.dead_zone, a.max_change), (0.3, 2.0));
        let err = Scenario::parse("gyro_delay = 2.5", &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("gyro_delay"), "{err}");
    }

    #[test]
    fn h_inf_follows_reference_amplitude_unless_set() {
        let s = Scenario::parse("reference_amplitude = 2.0\ndelta1 = 0.5", &[]).unwrap();
        assert!((s.envelope().steady_bound() - 0.06).abs() < 1e-15);
        let s = Scenario::parse("h_inf1 = 0.01", &[]).unwrap();
        assert_eq!(s.envelope().h_inf, 0.01);
    }
}
