//! One control period of the coupled gimbal, with both bearings' friction resolved.
//!
//! The scheme is the decoupled integrator's ([`crate::physics::integrator`]) on the joint state:
//! a period is split into phases in which each bearing's friction branch is fixed. In a
//! phase the slipping axes take one RK4 step on the frozen branch (a stuck axis keeps its
//! angle and rate and its torque follows the closed form of x2' = -c x2 + g u). The
//! phase ends at the first event of either axis: a slipping axis's relative rate reaching
//! zero (located by the same Hermite-seeded regula falsi on re-integrated RK4 steps), or
//! the torque that a stuck axis needs leaving [-F_s, F_s] (located by the Illinois method
//! on the same re-integration). The gimbal coupling needs no extra event: the stuck
//! axis's needed torque simply includes the coupling torques of the other axis's motion.
//!
//! A period without events costs one RK4 step of the joint state.

use crate::physics::disturbance::Disturbance;
use crate::physics::exp::exp;
use crate::physics::friction::FrictionMode;
use crate::physics::integrator::{
    crossing, dip_time, find_root, hermite_root, quadratic_root, AxisModel, MAX_EVENTS_PER_STEP,
    MAX_SUBSTEPS,
};
use crate::physics::plant::AxisCoefficients;

use super::{
    AngleTrig, CarrierMotion, CarrierPeriod, CoupledModel, StateVector, AZIMUTH, ELEVATION,
};

/// Integration state of one coupled gimbal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoupledState {
    /// `[θ, ψ, θ̇, ψ̇, T_el, T_az]`; see [`StateVector`].
    pub y: StateVector,
    /// Friction branch of each bearing.
    pub mode: [FrictionMode; 2],
}

/// How a phase ended.
enum Phase {
    /// At an event, after this many seconds.
    Event(f64),
    /// At the end of the interval, with the angles' trig and the carrier motion there.
    End(AngleTrig, CarrierMotion),
}

/// What ends a phase.
#[derive(Debug, Clone, Copy)]
enum Event {
    /// Axis `i`'s relative rate reached zero.
    Crossing(usize),
    /// Stuck axis `i` breaks away in direction `sign`.
    BreakAway(usize, f64),
}

impl CoupledModel<'_> {
    /// The state at episode time `t` with angles `[θ, ψ]`, relative rates `[θ̇, ψ̇]` and
    /// torques `[T_el, T_az]`; each bearing's friction mode follows from them.
    pub fn state_at(
        &self,
        angle: [f64; 2],
        rate: [f64; 2],
        torque: [f64; 2],
        t: f64,
    ) -> CoupledState {
        let y = StateVector::new(angle[0], angle[1], rate[0], rate[1], torque[0], torque[1]);
        let n = self.stick_torques(&y, &AngleTrig::of(&y), &self.carrier.motion(t));
        CoupledState {
            y,
            mode: std::array::from_fn(|i| self.friction[i].mode_at(rate[i], n[i])),
        }
    }

    /// Substeps that keep each axis's RK4 step stable ([`AxisModel::substeps`] with the
    /// axis's largest inverse inertia); 1 for the default plant at 1 ms.
    pub fn substeps(&self, h: f64) -> usize {
        let inertia = [
            self.inertia.elevation[1],
            self.inertia.min_azimuth_inertia(),
        ];
        (0..2)
            .map(|i| {
                let coefficients = AxisCoefficients {
                    inv_inertia: self.inertia_scale[i] / inertia[i],
                    ..self.coefficients[i]
                };
                AxisModel {
                    coefficients,
                    friction: self.friction[i],
                    disturbance: Disturbance::NONE,
                    period: None,
                }
                .substeps(h)
            })
            .max()
            .unwrap_or(1)
            .min(MAX_SUBSTEPS)
    }

    /// Advances `state` from episode time `t0` by `h` seconds under constant voltages `u`
    /// (V), in `substeps` equal substeps ([`CoupledModel::substeps`]). Returns the gyro
    /// outputs `[ω_Ey, ω_Ez]` at the end, rad/s.
    pub fn advance(
        &self,
        state: &mut CoupledState,
        u: [f64; 2],
        t0: f64,
        h: f64,
        substeps: usize,
    ) -> [f64; 2] {
        self.advance_period(state, u, t0, h, substeps, None)
    }

    /// [`CoupledModel::advance`] with the carrier's motion at `t0`, `t0 + h/2` and
    /// `t0 + h` already known (the batch turns each component through the period instead
    /// of evaluating sin and cos). With one substep the whole period then interpolates
    /// the carrier from them ([`CarrierPeriod`]), event phases included.
    pub fn advance_period(
        &self,
        state: &mut CoupledState,
        u: [f64; 2],
        t0: f64,
        h: f64,
        substeps: usize,
        samples: Option<[CarrierMotion; 3]>,
    ) -> [f64; 2] {
        let period = samples
            .filter(|_| substeps == 1)
            .map(|samples| CarrierPeriod { t0, h, samples });
        let model = CoupledModel { period, ..*self };
        let hs = h / substeps as f64;
        let mut end = None;
        for j in 0..substeps {
            end = model.advance_interval(state, u, t0 + j as f64 * hs, hs);
        }
        let y = &state.y;
        let (trig, motion) = end.unwrap_or_else(|| (AngleTrig::of(y), model.motion(t0 + h)));
        super::line_of_sight_rates_with(&trig, [y[2], y[3]], motion.rate)
    }

    /// The carrier's motion at `t`: interpolated within a sampled period, else evaluated.
    #[inline(always)]
    fn motion(&self, t: f64) -> CarrierMotion {
        match &self.period {
            Some(p) => p.at(t),
            None => self.carrier.motion(t),
        }
    }

    /// One interval; returns the angles' trig and the carrier motion at its end if its
    /// last phase computed them.
    fn advance_interval(
        &self,
        state: &mut CoupledState,
        u: [f64; 2],
        t0: f64,
        h: f64,
    ) -> Option<(AngleTrig, CarrierMotion)> {
        // Two bearings: twice the decoupled axis's event budget.
        let max_events = 2 * MAX_EVENTS_PER_STEP;
        let mut elapsed = 0.0;
        for event in 0..max_events {
            let remaining = h - elapsed;
            if remaining <= 0.0 {
                return None;
            }
            match self.phase(state, u, t0 + elapsed, remaining, event + 1 == max_events) {
                Phase::Event(duration) => elapsed += duration,
                Phase::End(trig, motion) => return Some((trig, motion)),
            }
        }
        None
    }

    /// The state `tau` after `y0` (time `t`, angles' trig `trig0`) with the modes of
    /// `signs`, and its angles' trig: one RK4 step of the slipping axes (`k1` is the
    /// derivative at `y0`; `motion` the carrier at `t + tau / 2` and `t + tau`, if known),
    /// the closed form for stuck torques.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn phase_state(
        &self,
        y0: &StateVector,
        trig0: &AngleTrig,
        k1: &StateVector,
        signs: [f64; 2],
        u: [f64; 2],
        t: f64,
        tau: f64,
        motion: Option<(&CarrierMotion, &CarrierMotion)>,
    ) -> (StateVector, AngleTrig) {
        let (mut y, trig) = if signs == [0.0; 2] {
            (*y0, *trig0)
        } else {
            let (mid, end) = match motion {
                Some((mid, end)) => (*mid, *end),
                None => (self.motion(t + 0.5 * tau), self.motion(t + tau)),
            };
            let half = 0.5 * tau;
            let stage =
                |k: &StateVector, dt: f64| (y0 + k * dt, trig0.turned(k[0] * dt, k[1] * dt));
            let (y2, t2) = stage(k1, half);
            let k2 = self.derivative(&y2, &t2, signs, u, &mid);
            let (y3, t3) = stage(&k2, half);
            let k3 = self.derivative(&y3, &t3, signs, u, &mid);
            let (y4, t4) = stage(&k3, tau);
            let k4 = self.derivative(&y4, &t4, signs, u, &end);
            let y = y0 + (k1 + (k2 + k3) * 2.0 + k4) * (tau / 6.0);
            let trig = trig0.turned(y[0] - y0[0], y[1] - y0[1]);
            (y, trig)
        };
        for i in 0..2 {
            if signs[i] == 0.0 {
                let c = &self.coefficients[i];
                let target = c.stuck_torque_equilibrium(u[i]);
                y[4 + i] = target + (y0[4 + i] - target) * exp(-c.resistance * tau);
            }
        }
        (y, trig)
    }

    /// Integrates one phase of at most `h` from `t`: to an event before `h`, or to `h`.
    fn phase(&self, s: &mut CoupledState, u: [f64; 2], t: f64, h: f64, last: bool) -> Phase {
        let signs = s.mode.map(FrictionMode::sign);
        let y0 = s.y;
        let trig0 = AngleTrig::of(&y0);
        let [start, mid, end] = [t, t + 0.5 * h, t + h].map(|t| self.motion(t));
        let stuck = |i: usize| signs[i] == 0.0;
        let any_stuck = stuck(0) || stuck(1);
        // The torques that sticking needs matter only for stuck axes (and, at the end of
        // the last phase, for the modes of all axes).
        let n0 = if any_stuck {
            self.stick_torques(&y0, &trig0, &start)
        } else {
            [0.0; 2]
        };
        // A stuck axis whose needed torque already exceeds F_s breaks away at once.
        if !last {
            for i in (0..2).filter(|&i| stuck(i)) {
                if n0[i].abs() > self.friction[i].stiction {
                    s.mode[i] = FrictionMode::from_i8(n0[i].signum() as i8);
                    return Phase::Event(0.0);
                }
            }
        }
        let k1 = self.derivative(&y0, &trig0, signs, u, &start);
        let state_after = |tau: f64| self.phase_state(&y0, &trig0, &k1, signs, u, t, tau, None);
        let (y1, trig1) = self.phase_state(&y0, &trig0, &k1, signs, u, t, h, Some((&mid, &end)));
        let n1 = if any_stuck || last {
            self.stick_torques(&y1, &trig1, &end)
        } else {
            [0.0; 2]
        };
        if last {
            s.y = y1;
            for i in (0..2).filter(|&i| !stuck(i)) {
                s.mode[i] = self.friction[i].mode_at(y1[2 + i], n1[i]);
            }
            return Phase::End(trig1, end);
        }
        let mut first: Option<(f64, Event, StateVector)> = None;
        let mut consider = |tau: f64, event: Event, y: StateVector| {
            if first.is_none_or(|(best, _, _)| tau < best) {
                first = Some((tau, event, y));
            }
        };
        for i in 0..2 {
            let sign = signs[i];
            if sign == 0.0 {
                let n = n1[i];
                let stiction = self.friction[i].stiction;
                if n.abs() <= stiction {
                    continue;
                }
                let direction = n.signum();
                let g = |tau: f64| {
                    let (y, trig) = state_after(tau);
                    let motion = self.motion(t + tau);
                    let excess = direction * self.stick_torques(&y, &trig, &motion)[i] - stiction;
                    (excess, f64::NAN)
                };
                let g0 = direction * n0[i] - stiction;
                let tau = find_root(g, f64::NAN, (0.0, g0), (h, n.abs() - stiction));
                consider(tau, Event::BreakAway(i, direction), state_after(tau).0);
                continue;
            }
            let (v0, v1) = (y0[2 + i], y1[2 + i]);
            let bracket = if sign * v1 <= 0.0 {
                Some((h, y1))
            } else if let Some(tau) = dip_time(sign, v0, k1[2 + i], v1, h) {
                let y_dip = state_after(tau).0;
                (sign * y_dip[2 + i] < 0.0).then_some((tau, y_dip))
            } else {
                None
            };
            if let Some((hi, y_hi)) = bracket {
                let (tau, y) = if y_hi[2 + i] == 0.0 {
                    (hi, y_hi)
                } else {
                    self.locate_crossing(i, signs, &y0, &k1, &state_after, u, t, hi, y_hi)
                };
                consider(tau, Event::Crossing(i), y);
            }
        }
        let Some((tau, event, y)) = first else {
            s.y = y1;
            return Phase::End(trig1, end);
        };
        s.y = y;
        match event {
            Event::BreakAway(i, direction) => s.mode[i] = FrictionMode::from_i8(direction as i8),
            Event::Crossing(i) => {
                s.y[2 + i] = 0.0;
                let motion = self.motion(t + tau);
                let n = self.stick_torques(&s.y, &AngleTrig::of(&s.y), &motion)[i];
                let next = self.friction[i].mode_at(0.0, n);
                // Arriving at zero from the `sign` side means the net torque points back,
                // so a break-away in the same direction is only round-off: stick instead.
                s.mode[i] = if next.sign() == signs[i] {
                    FrictionMode::Stick
                } else {
                    next
                };
            }
        }
        Phase::Event(tau)
    }

    /// Time and state at which axis `i`'s relative rate reaches zero inside `(0, hi]`,
    /// where `sign * rate` is >= 0 at the start and < 0 at `hi`.
    #[allow(clippy::too_many_arguments)]
    fn locate_crossing(
        &self,
        i: usize,
        signs: [f64; 2],
        y0: &StateVector,
        k1: &StateVector,
        state_after: &impl Fn(f64) -> (StateVector, AngleTrig),
        u: [f64; 2],
        t: f64,
        hi: f64,
        y_hi: StateVector,
    ) -> (f64, StateVector) {
        let sign = signs[i];
        let (v0, dv0, v_hi) = (y0[2 + i], k1[2 + i], y_hi[2 + i]);
        let q = (v_hi - v0 - dv0 * hi) / (hi * hi);
        let start = quadratic_root(v0, dv0, q, hi).unwrap_or(hi * v0 / (v0 - v_hi));
        let motion = self.motion(t + hi);
        let dv_hi = self.derivative(&y_hi, &AngleTrig::of(&y_hi), signs, u, &motion)[2 + i];
        let seed = hermite_root(v0, dv0, v_hi, dv_hi, hi, start);
        let (tau, y, _) = crossing(
            seed.clamp(0.0, hi),
            (0.0, sign * v0),
            (hi, sign * v_hi),
            (hi, y_hi),
            |tau| {
                let y = state_after(tau).0;
                (sign * y[2 + i], f64::NAN, y)
            },
        );
        (tau, y)
    }

    /// The gyro outputs `[ω_Ey, ω_Ez]` of `state` at time `t`, rad/s.
    pub fn gyro_rates(&self, state: &CoupledState, t: f64) -> [f64; 2] {
        let CarrierMotion { rate, .. } = self.carrier.motion(t);
        let y = &state.y;
        super::line_of_sight_rates([y[ELEVATION], y[AZIMUTH]], [y[2], y[3]], rate)
    }
}
