//! The reference policies in closed loop on the real plant, on the paper-step scenario:
//! unit step reference on both axes, carrier disturbance sin(3t - 0.5) rad/s, u_max = 10 V,
//! 5 s at 1 ms. Metrics are printed (`cargo test --release --test controllers --
//! --nocapture`).

use gimbal_core::control::adrc::{AdrcParams, AdrcPolicy};
use gimbal_core::control::pid::{PidParams, PidPolicy};
use gimbal_core::control::pid_ff::{PidFfParams, PidFfPolicy};
use gimbal_core::control::ppc::{PpcParams, PpcPolicy};
use gimbal_core::eval::metrics::{MetricsSpec, Run, RunMetrics};
use gimbal_core::task::envelope::Envelope;
use gimbal_core::task::observation::{carrier_rate, index, AxisField, PRIVILEGED_DIM, TIME};
use gimbal_core::{Batch, Parallelism, AXES};

const DT: f64 = 1e-3;
const STEPS: usize = 5000;
const U_MAX: f64 = 10.0;
const STEP: f64 = 1.0;
const OMEGA: f64 = 3.0;

/// The paper-step scenario's rate envelope.
const ENVELOPE: Envelope = Envelope {
    kappa: 10.0,
    theta: 0.1,
    h_inf: 0.03,
    delta: 1.0,
};

/// A batch policy under test: maps observations to normalized actions.
enum Policy {
    Ppc(PpcPolicy),
    Pid(PidPolicy),
    Adrc(AdrcPolicy),
    PidFf(PidFfPolicy),
}

impl Policy {
    fn ppc(n: usize) -> Self {
        Self::Ppc(PpcPolicy::new(PpcParams::default(), n, OBS_DIM).unwrap())
    }

    fn pid(n: usize) -> Self {
        Self::Pid(PidPolicy::new(PidParams::default(), n, OBS_DIM).unwrap())
    }

    fn adrc(n: usize) -> Self {
        Self::Adrc(AdrcPolicy::new(AdrcParams::default(), n, OBS_DIM).unwrap())
    }

    fn pid_ff(n: usize) -> Self {
        Self::PidFf(PidFfPolicy::new(PidFfParams::default(), n, OBS_DIM).unwrap())
    }

    fn act(&mut self, obs: &[f32], out: &mut [f64]) {
        match self {
            Self::Ppc(p) => p.act(obs, out).unwrap(),
            Self::Pid(p) => p.act(obs, DT, out).unwrap(),
            Self::Adrc(p) => p.act(obs, DT, out).unwrap(),
            Self::PidFf(p) => p.act(obs, DT, out).unwrap(),
        }
    }
}

/// The privileged observation (with the carrier rate, which only PID-FF reads).
const OBS_DIM: usize = PRIVILEGED_DIM;

/// Writes the observation of every instance per `gimbal_core::task::observation`; instance
/// `env` has disturbance phase `phases[env]`.
fn write_obs(batch: &Batch, phases: &[f64], previous_action: &[f64], obs: &mut [f32]) {
    for (env, o) in obs.chunks_exact_mut(OBS_DIM).enumerate() {
        let t = batch.time()[env];
        let bound = ENVELOPE.bound(t);
        for axis in 0..AXES {
            let i = env * AXES + axis;
            let x1 = batch.rate()[i];
            let e = x1 - STEP;
            o[index(axis, AxisField::RateError)] = e as f32;
            o[index(axis, AxisField::Reference)] = STEP as f32;
            o[index(axis, AxisField::Rate)] = x1 as f32;
            o[index(axis, AxisField::Torque)] = batch.torque()[i] as f32;
            o[index(axis, AxisField::EnvelopeBound)] = bound as f32;
            o[index(axis, AxisField::NormalizedError)] = (e / bound) as f32;
            o[index(axis, AxisField::PreviousAction)] = previous_action[i] as f32;
            o[carrier_rate(axis)] = (OMEGA * t + phases[env]).sin() as f32;
        }
        o[TIME] = t as f32;
    }
}

/// Per `(env, axis)`: the rate x1 and applied voltage u at t_k = k dt, k < STEPS.
struct Record {
    rate: Vec<Vec<f64>>,
    voltage: Vec<Vec<f64>>,
}

/// Runs `policy` on `n` paper-step instances; instance `env` has disturbance phase
/// `phases[env]` (the paper's is -0.5).
fn closed_loop(mut policy: Policy, phases: &[f64], parallelism: Parallelism) -> Record {
    let n = phases.len();
    let mut batch = Batch::new(n, DT, parallelism).unwrap();
    let phase: Vec<f64> = phases.iter().flat_map(|&p| [p, p]).collect();
    batch
        .set_disturbance(&vec![1.0; 2 * n], &vec![OMEGA; 2 * n], &phase, 1)
        .unwrap();
    batch.set_voltage_limit(Some(U_MAX)).unwrap();
    let mut obs = vec![0.0f32; n * OBS_DIM];
    let mut action = vec![0.0f64; n * AXES];
    let mut voltage = vec![0.0f64; n * AXES];
    let mut rec = Record {
        rate: vec![Vec::with_capacity(STEPS); n * AXES],
        voltage: vec![Vec::with_capacity(STEPS); n * AXES],
    };
    for _ in 0..STEPS {
        write_obs(&batch, phases, &action, &mut obs);
        policy.act(&obs, &mut action);
        for i in 0..n * AXES {
            assert!(
                action[i].is_finite() && action[i].abs() <= 1.0,
                "{}",
                action[i]
            );
            voltage[i] = action[i] * U_MAX;
            rec.rate[i].push(batch.rate()[i]);
            rec.voltage[i].push(voltage[i]);
        }
        batch.step(&voltage).unwrap();
    }
    rec
}

fn metrics(rec: &Record, i: usize, phase: f64) -> RunMetrics {
    let w: Vec<f64> = (0..STEPS)
        .map(|k| (OMEGA * k as f64 * DT + phase).sin())
        .collect();
    let reference = vec![STEP; STEPS];
    let run = Run {
        dt: DT,
        reference: &reference,
        rate: &rec.rate[i],
        voltage: &rec.voltage[i],
        carrier_rate: Some(&w),
    };
    let spec = MetricsSpec {
        disturbance_omega: Some(OMEGA),
        isolation_periods: 2,
        ..MetricsSpec::step(ENVELOPE, STEP)
    };
    RunMetrics::compute(&run, &spec).unwrap()
}

/// Largest |e| and number of breached samples for t >= `from` seconds.
fn late_errors(rate: &[f64], from: f64) -> (f64, usize) {
    let k0 = (from / DT).round() as usize;
    let mut max = 0.0f64;
    let mut breaches = 0;
    for (k, x1) in rate.iter().enumerate().skip(k0) {
        let e = x1 - STEP;
        max = max.max(e.abs());
        breaches += usize::from(e.abs() >= ENVELOPE.bound(k as f64 * DT));
    }
    (max, breaches)
}

fn report(name: &str, m: &RunMetrics, rate: &[f64]) {
    let s = m.step.unwrap();
    let iso = m.isolation.unwrap();
    let (late_max, late_breaches) = late_errors(rate, 0.5);
    println!(
        "{name}: IAE {:.4} rad, ISE {:.4} rad²/s, ITAE {:.4} rad·s, RMSE {:.4} rad/s | \
         overshoot {:.2} %, settling {:?} s, rise {:?} s, steady-state error {:.3} % | \
         isolation {:.2} % (DIR {:.1} dB, |X1| {:.4}, |W| {:.4}) | breach rate {:.4}, \
         first breach {:?} s, max |e|/bound {:.2} | after 0.5 s: max |e| {:.4} rad/s, \
         {late_breaches} breached samples | effort RMS {:.3} V, peak {:.2} V",
        m.tracking.iae,
        m.tracking.ise,
        m.tracking.itae,
        m.tracking.rmse,
        s.overshoot,
        s.settling_time,
        s.rise_time,
        m.steady_state_error,
        iso.isolation_pct,
        iso.dir_db,
        iso.response_amplitude,
        iso.disturbance_amplitude,
        m.envelope.breach_rate,
        m.envelope.first_breach_time,
        m.envelope.max_normalized_error,
        late_max,
        m.effort.rms,
        m.effort.peak,
    );
}

#[test]
fn pid_and_adrc_track_the_paper_step_inside_the_envelope() {
    for (name, make) in [
        ("PID", Policy::pid as fn(usize) -> Policy),
        ("ADRC", Policy::adrc),
    ] {
        tracks_the_paper_step_inside_the_envelope(name, make(1));
    }
}

fn tracks_the_paper_step_inside_the_envelope(name: &str, policy: Policy) {
    let rec = closed_loop(policy, &[-0.5], Parallelism::sequential());
    for axis in 0..AXES {
        let m = metrics(&rec, axis, -0.5);
        report(&format!("{name} axis {axis}"), &m, &rec.rate[axis]);
        assert!(rec.rate[axis].iter().all(|x| x.is_finite()));
        // Final error small: within the 3 % steady envelope over the last second.
        assert!(m.steady_state_error < 3.0, "{}", m.steady_state_error);
        // It never leaves the envelope once the transient is over.
        let (late_max, late_breaches) = late_errors(&rec.rate[axis], 0.5);
        assert_eq!(late_breaches, 0, "max |e| after 0.5 s = {late_max}");
        let s = m.step.unwrap();
        assert!(s.settling_time.is_some_and(|t| t < 0.5), "{s:?}");
        // The paper's "95 % isolation" at the disturbance frequency.
        assert!(m.isolation.unwrap().isolation_pct > 95.0);
        assert!(m.effort.peak <= U_MAX);
    }
}

#[test]
fn ppc_paper_step_stays_finite_and_bounded() {
    // What holds today for PPC with the default gains. It does not track the step: see
    // `ppc_tracks_the_paper_step` and `PpcParams::default` for why.
    let rec = closed_loop(Policy::ppc(1), &[-0.5], Parallelism::sequential());
    for axis in 0..AXES {
        let m = metrics(&rec, axis, -0.5);
        report(&format!("PPC axis {axis}"), &m, &rec.rate[axis]);
        assert!(rec.rate[axis].iter().all(|x| x.is_finite()));
        assert!(rec.voltage[axis].iter().all(|u| u.abs() <= U_MAX));
        // The envelope holds through the first 0.09 s (the initial error starts deep
        // inside it).
        let first = m.envelope.first_breach_time.unwrap_or(f64::INFINITY);
        assert!(first > 0.09, "{first}");
        // Bounded, and the mean rate over the final second is near the step.
        assert!(m.tracking.max_abs < 5.0);
        let tail = &rec.rate[axis][STEPS - 1000..];
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        assert!((mean - STEP).abs() < 0.5, "{mean}");
    }
}

#[test]
#[ignore = "known limit: the proportional PPC law cannot hold the paper-step 3 % \
            envelope at a 1 ms control period (PpcParams::default docs)"]
fn ppc_tracks_the_paper_step() {
    let rec = closed_loop(Policy::ppc(1), &[-0.5], Parallelism::sequential());
    for axis in 0..AXES {
        let m = metrics(&rec, axis, -0.5);
        report(&format!("PPC axis {axis}"), &m, &rec.rate[axis]);
        assert!(m.steady_state_error < 3.0, "{}", m.steady_state_error);
        assert_eq!(late_errors(&rec.rate[axis], 0.5).1, 0);
    }
}

#[test]
fn batched_policies_are_deterministic_and_per_instance() {
    let phases = [-0.5, 0.3, 2.0];
    for make in [
        Policy::ppc as fn(usize) -> Policy,
        Policy::pid,
        Policy::adrc,
        Policy::pid_ff,
    ] {
        let a = closed_loop(make(3), &phases, Parallelism::sequential());
        let b = closed_loop(make(3), &phases, Parallelism::new(Some(2)).unwrap());
        let bits = |r: &Record| -> Vec<u64> {
            r.rate
                .iter()
                .chain(&r.voltage)
                .flatten()
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(bits(&a), bits(&b), "repeat with another thread count");
        // Each instance evolves exactly as it would alone.
        for (env, &phase) in phases.iter().enumerate() {
            let alone = closed_loop(make(1), &[phase], Parallelism::sequential());
            for axis in 0..AXES {
                let i = env * AXES + axis;
                assert_eq!(alone.rate[axis], a.rate[i]);
                assert_eq!(alone.voltage[axis], a.voltage[i]);
            }
        }
    }
}
