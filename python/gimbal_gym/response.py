"""Frequency response of a closed rate loop, measured on the simulator (docs/response.md).

Three measurements, each a log sweep of sine cells run batched in Rust, one instance per
(frequency, amplitude, plant) cell of one :class:`gimbal_gym._core.EnvBatch`, with the
cells' values fixed by ``EnvBatch.set_disturbance`` and ``set_reference_timing``:

* ``isolation``: the carrier rate w = A sin(2 pi f t) shakes every axis; the response is
  the line-of-sight (inertial) rate x1 at f, relative to w: |X1/W| in dB, its phase, and
  the isolation degree 100 (1 - |X1/W|) % (the paper's "95 % isolation", docs/design.md
  section 5);
* ``tracking``: the reference is x_d = A sin(2 pi f t) and there is no carrier; the
  response is X1/X_d;
* ``loop``: the standard injection at the plant input (the two-point measurement of real
  rigs): a voltage d = D sin(2 pi f t) (held over each period) is added to the
  controller's output c, the plant receives u = c + d, and the loop gain at the plant
  input is L = -C/U; its gain and phase margins and crossovers follow.

Every response is the least-squares fit of a sinusoid at f plus a constant to the
samples of the whole periods that fit after the transient (``transient`` seconds, 0.5 s
by default, the metrics' ``TRANSIENT_SECONDS``), accumulated while the batch runs, so a
sweep stores no time series. A sample is the state at t_k = k dt before action k, as in
every rollout. Episode lengths adapt to frequency: the cells are grouped by frequency
into batches whose length holds at least ``periods`` whole periods (and at least
``window`` seconds) after the transient.

Plants: plant j of ``plants`` is the scenario's own draw for the instance seeded
``seed + j`` (its s_J, s_E, s_R in U[1 - p, 1 + p], p the scenario's ``perturbation``), the
same plant in every cell and every measurement.

The policy is any controller on batched observations: a factory returning a fresh one per
batch (:func:`reference_factory` builds one for the reference policies, adopting the
scenario's u_max and, for PPC, its rate envelope, as :func:`gimbal_gym.policies.rollout`
does). The ``gimbal-gym response`` and ``robustness`` commands are the command-line face.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import TRANSIENT_SECONDS, OutOfRangeError
from gimbal_gym.envs import load_scenario, new_env_batch
from gimbal_gym.policies import POLICIES, check_actions

__all__ = [
    "KINDS",
    "Response",
    "friction_off",
    "log_frequencies",
    "margins",
    "measure",
    "reference_factory",
    "summarize",
    "tracking_bandwidth",
]

#: The measurements of :func:`measure`.
KINDS = ("isolation", "tracking", "loop")

#: The scenario keys of each axis's friction (Table 1), set to 0 by :func:`friction_off`.
FRICTION_SYMBOLS = ("F_c", "F_s", "B_v")

PolicyFactory = Callable[[], Callable[[NDArray[np.float32]], Any]]


def friction_off() -> dict[str, float]:
    """Scenario overrides that remove friction on both axes (the linear loop)."""
    return {f"{axis}.{s}": 0.0 for axis in ("pitch", "yaw") for s in FRICTION_SYMBOLS}


def log_frequencies(low: float, high: float, count: int) -> NDArray[np.float64]:
    """``count`` log-spaced frequencies from ``low`` to ``high`` Hz."""
    if not (0.0 < low <= high and math.isfinite(high)) or count < 1:
        raise OutOfRangeError(
            f"frequencies: need 0 < low <= high and count >= 1, got {low}, {high}, {count}"
        )
    return np.geomspace(low, high, count) if count > 1 else np.array([low])


def reference_factory(
    kind: str, params: Mapping[str, float], task: str | None, scenario: Mapping[str, Any]
) -> PolicyFactory:
    """A factory of fresh reference policies (``ppc``, ``pid``, ``adrc``, ``pid-ff``) with
    ``params`` over the gains of ``task``, adopting the scenario's u_max and, for PPC, its
    rate envelope (what a Rust rollout does)."""
    cls = POLICIES[kind]

    def make() -> Any:
        policy = cls(task=task)
        policy.set_params(**params)
        adopted = {
            k: float(scenario[k])
            for k in ("u_max", "kappa1", "theta1", "h_inf1", "delta1")
            if k in policy.params and k in scenario
        }
        policy.set_params(**adopted)
        return policy

    return make


@dataclass
class Response:
    """One sweep: the cells and their complex responses.

    Attributes:
        kind: ``isolation``, ``tracking`` or ``loop``.
        frequency, amplitude: (F,) Hz and (M,) the excitation amplitudes (rad/s; V for
            ``loop``).
        plants: the number of plants P.
        value: complex (F, M, P, 2): X1/W, X1/X_d, or L = -C/U, per (frequency,
            amplitude, plant, axis).
        scales: (P, 3, 2) each plant's s_J, s_E, s_R per axis.
        seconds: wall time of the measurement, s.
        settings: what was measured and how (scenario, overrides, seed, windows).
    """

    kind: str
    frequency: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    plants: int
    value: NDArray[np.complex128]
    scales: NDArray[np.float64]
    seconds: float
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def magnitude_db(self) -> NDArray[np.float64]:
        """20 log10 |value|, (F, M, P, 2); -inf where the response is exactly 0 (an axis
        that friction holds stuck)."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.value))

    @property
    def phase_deg(self) -> NDArray[np.float64]:
        """The phase of value in degrees, (F, M, P, 2), in (-180, 180]."""
        return np.degrees(np.angle(self.value))

    @property
    def isolation_percent(self) -> NDArray[np.float64]:
        """100 (1 - |value|) (the isolation degree, for ``isolation``), (F, M, P, 2)."""
        return 100.0 * (1.0 - np.abs(self.value))


def _sums(theta: NDArray[np.float64], start: NDArray[np.int64], stop: int) -> NDArray[Any]:
    """The 3x3 Gram matrices of [cos(theta k), sin(theta k), 1] summed over k in
    [start, stop), per cell, in closed form (geometric sums): (n, 3, 3)."""
    n_samples = (stop - start).astype(np.float64)

    def geometric(a: NDArray[np.float64]) -> NDArray[np.complex128]:
        # sum of exp(i a k) over [start, stop)
        small = np.abs(np.sin(a / 2.0)) < 1e-12
        safe = np.where(small, 1.0, a)
        ratio = (np.exp(1j * safe * stop) - np.exp(1j * safe * start)) / (np.exp(1j * safe) - 1.0)
        return np.where(small, n_samples + 0j, ratio)

    e1, e2 = geometric(theta), geometric(2.0 * theta)
    cc = 0.5 * (n_samples + e2.real)
    ss = 0.5 * (n_samples - e2.real)
    cs = 0.5 * e2.imag
    gram = np.empty((theta.size, 3, 3))
    gram[:, 0, 0], gram[:, 1, 1], gram[:, 2, 2] = cc, ss, n_samples
    gram[:, 0, 1] = gram[:, 1, 0] = cs
    gram[:, 0, 2] = gram[:, 2, 0] = e1.real
    gram[:, 1, 2] = gram[:, 2, 1] = e1.imag
    return gram


class _Fit:
    """Running least-squares fit of x_k = a cos(theta k) + b sin(theta k) + c over each
    cell's window [start, stop), for signals (n, 2)."""

    def __init__(self, theta: NDArray[np.float64], start: NDArray[np.int64], stop: int):
        n = theta.size
        self.theta, self.start, self.stop = theta, start, stop
        self.rotor = np.ones(n, dtype=np.complex128)
        self.turn = np.exp(-1j * theta)
        self.weight = np.zeros(n, dtype=np.complex128)
        self.sums: dict[str, NDArray[Any]] = {}

    def advance(self, k: int) -> None:
        """Sets the weights of sample k (call before :meth:`add`), then rotates."""
        active = k >= self.start
        # exp(-i theta k), recomputed exactly every 1024 samples against drift.
        if k % 1024 == 0:
            self.rotor = np.exp(-1j * self.theta * k)
        np.multiply(self.rotor, active, out=self.weight)
        self.active = active
        self.rotor *= self.turn

    def add(self, name: str, x: NDArray[np.float64]) -> None:
        if name not in self.sums:
            n = self.theta.size
            self.sums[name] = np.zeros((n, 2), dtype=np.complex128)
            self.sums[name + "/1"] = np.zeros((n, 2))
        self.sums[name] += x * self.weight[:, None]
        self.sums[name + "/1"] += x * self.active[:, None]

    def phasor(self, name: str) -> NDArray[np.complex128]:
        """The fitted complex amplitude X (x = Im(X exp(i theta k)) + c), (n, 2)."""
        s = self.sums[name]
        rhs = np.stack([s.real, -s.imag, self.sums[name + "/1"]], axis=-1)  # (n, 2, 3)
        gram = _sums(self.theta, self.start, self.stop)
        coef = np.linalg.solve(gram[:, None, :, :], rhs[..., None])[..., 0]
        a, b = coef[..., 0], coef[..., 1]
        # a cos + b sin = Im((b + i a) exp(i theta k))
        return b + 1j * a


def _groups(
    frequency: NDArray[np.float64], dt: float, transient: float, periods: float, window: float
) -> list[tuple[NDArray[np.int64], int]]:
    """Frequency indices grouped into batches (a batch at most 1.5 times as long as its
    shortest cell needs) and each batch's number of samples."""
    need = transient + np.maximum(periods / frequency, window)
    order = np.argsort(-need)
    groups: list[tuple[NDArray[np.int64], int]] = []
    i = 0
    while i < order.size:
        longest = need[order[i]]
        j = i
        while j < order.size and need[order[j]] * 1.5 >= longest:
            j += 1
        groups.append((order[i:j], math.ceil(longest / dt) + 1))
        i = j
    return groups


def measure(
    kind: str,
    make_policy: PolicyFactory,
    scenario: str,
    overrides: Mapping[str, Any] | None = None,
    *,
    frequencies: Sequence[float] | NDArray[np.float64],
    amplitudes: Sequence[float] | NDArray[np.float64],
    plants: int = 1,
    seed: int = 0,
    transient: float = TRANSIENT_SECONDS,
    periods: float = 2.0,
    window: float = 0.5,
    num_threads: int | None = None,
    progress: Callable[..., Any] | None = None,
) -> Response:
    """Measures ``kind`` (:data:`KINDS`) for every (frequency, amplitude, plant) cell.

    Args:
        kind: ``isolation``, ``tracking`` or ``loop`` (see the module docs).
        make_policy: returns a fresh controller ``f(obs) -> actions (N, 2)`` (with an
            optional ``reset(mask)``); called once per batch.
        scenario, overrides: the task (a name in ``envs/`` or a path) and scenario keys.
            The sweep sets the disturbance (isolation), the sine reference (tracking) or
            removes the carrier (tracking, loop) on top.
        frequencies: Hz, each > 0 and below the Nyquist frequency 1 / (2 dt).
        amplitudes: rad/s (isolation, tracking) or V (loop), each > 0.
        plants: plants per cell (module docs); seed: plant j is the instance seeded
            ``seed + j``.
        transient, periods, window: the samples before ``transient`` s are dropped; a
            batch holds at least ``periods`` whole periods and ``window`` s after it.
        num_threads: physics threads (None: all cores); results do not depend on it.
        progress: a tqdm-like wrapper of an iterable of batches (``desc=``, ``unit=``).

    Raises:
        OutOfRangeError: an unknown kind, a frequency or amplitude out of range, plants
            < 1. ScenarioError, UnknownNameError: a bad scenario or override.
    """
    import time as _time

    started = _time.perf_counter()
    if kind not in KINDS:
        raise OutOfRangeError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    freq = np.asarray(frequencies, dtype=np.float64).reshape(-1)
    amp = np.asarray(amplitudes, dtype=np.float64).reshape(-1)
    if isinstance(plants, bool) or not isinstance(plants, int) or plants < 1:
        raise OutOfRangeError(f"plants: must be an integer >= 1, got {plants!r}")
    if freq.size == 0 or amp.size == 0:
        raise OutOfRangeError("frequencies and amplitudes: give at least one of each")
    if not (np.isfinite(amp).all() and (amp > 0).all()):
        raise OutOfRangeError(f"amplitudes: must be finite and > 0, got {amp.tolist()}")
    base = dict(overrides or {})
    probe = new_env_batch(scenario, base, num_envs=1, num_threads=1, autoreset="same_step", seed=0)
    dt = float(probe.dt)
    nyquist = 0.5 / dt
    if not (np.isfinite(freq).all() and (freq > 0).all() and (freq < nyquist).all()):
        raise OutOfRangeError(
            f"frequencies: must be > 0 and below the Nyquist frequency {nyquist:g} Hz, "
            f"got {freq.tolist()}"
        )
    if not (transient >= 0 and periods > 0 and window >= 0):
        raise OutOfRangeError("transient, periods, window: must be >= 0, > 0, >= 0")
    u_max = float(probe.scenario["u_max"])
    cell = _cell_overrides(kind, freq, amp, base)
    value = np.empty((freq.size, amp.size, plants, 2), dtype=np.complex128)
    scales = np.empty((plants, 3, 2))
    groups = _groups(freq, dt, transient, periods, window)
    iterator: Iterable[Any] = (
        progress(groups, desc=kind, unit="batch") if progress is not None else groups
    )
    for indices, steps in iterator:
        # Cells of this batch in (frequency, amplitude, plant) order; tracking runs one
        # batch per amplitude (the reference amplitude is a scenario key).
        per_batch = [np.arange(amp.size)] if kind != "tracking" else [[m] for m in range(amp.size)]
        for ms in per_batch:
            ms = np.asarray(ms)
            fi = np.repeat(indices, ms.size * plants)
            mi = np.tile(np.repeat(ms, plants), indices.size)
            plant = np.tile(np.arange(plants), indices.size * ms.size)
            n = fi.size
            own = {**cell, "episode_seconds": (steps + 2) * dt}
            if kind == "tracking":
                own["reference_amplitude"] = float(amp[ms[0]])
            batch = new_env_batch(
                scenario, own, num_envs=n, num_threads=num_threads, autoreset="same_step", seed=0
            )
            omega = 2.0 * math.pi * freq[fi]
            if kind == "isolation":
                both = np.repeat(amp[mi][:, None], 2, axis=1)
                batch.set_disturbance(both, np.repeat(omega[:, None], 2, axis=1), np.zeros((n, 2)))
            elif kind == "tracking":
                batch.set_reference_timing(freq[fi], np.zeros(n))
            value[fi, mi, plant] = _run(
                batch, make_policy, kind, omega, plant, seed, steps, dt, transient, u_max, amp[mi]
            )
            scales[plant] = np.stack([batch.inv_inertia, batch.back_emf, batch.resistance], axis=1)
    settings = {
        "kind": kind,
        "scenario": scenario,
        "overrides": base,
        "cell_overrides": {k: v for k, v in cell.items() if k not in base},
        "seed": seed,
        "plants": plants,
        "transient": transient,
        "periods": periods,
        "window": window,
        "dt": dt,
        "batches": [{"frequencies": freq[i].tolist(), "samples": s} for i, s in groups],
    }
    return Response(
        kind, freq, amp, plants, value, scales, _time.perf_counter() - started, settings
    )


def _cell_overrides(
    kind: str, freq: NDArray[np.float64], amp: NDArray[np.float64], base: Mapping[str, Any]
) -> dict[str, Any]:
    """The scenario keys a sweep adds: ranges that hold every cell's fixed draw."""

    def span(low: float, high: float) -> Any:
        return low if low == high else {"min": low, "max": high}

    omega = 2.0 * math.pi * freq
    out = dict(base)
    if kind == "isolation":
        out["disturbance_amplitude"] = span(0.0, float(amp.max()))
        out["disturbance_omega"] = span(float(omega.min()), float(omega.max()))
        out["disturbance_phase"] = 0.0
    else:
        out["disturbance_amplitude"] = 0.0
    if kind == "tracking":
        out["reference"] = "sine"
        out["reference_frequency"] = span(float(freq.min()), float(freq.max()))
        out["reference_phase"] = 0.0
    return out


def _run(
    batch: Any,
    make_policy: PolicyFactory,
    kind: str,
    omega: NDArray[np.float64],
    plant: NDArray[np.int64],
    seed: int,
    steps: int,
    dt: float,
    transient: float,
    u_max: float,
    amplitude: NDArray[np.float64],
) -> NDArray[np.complex128]:
    """Runs one batch for ``steps`` samples and returns each cell's response (n, 2)."""
    n = omega.size
    theta = omega * dt
    # Each cell's window: the whole periods after the transient, ending at the last sample.
    period_samples = 2.0 * math.pi / theta
    first = math.ceil(transient / dt)
    whole = np.floor((steps - first) / period_samples)
    start = (steps - np.rint(whole * period_samples)).astype(np.int64)
    start = np.where(whole >= 1, start, first)
    fit = _Fit(theta, start, steps)
    policy = make_policy()
    batch.reset(seeds=(seed + plant).astype(np.uint64))
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(np.ones(n, dtype=bool))
    sim, obs = batch.sim, batch.obs
    injection = np.zeros((n, 2))
    if kind == "loop":
        injection_amplitude = np.repeat((amplitude / u_max)[:, None], 2, axis=1)
    for k in range(steps):
        fit.advance(k)
        if kind != "loop":
            fit.add("x", sim.rate)
        action = check_actions(policy, policy(obs), n, k)
        if kind == "loop":
            fit.add("c", action * u_max)
            np.multiply(injection_amplitude, np.sin(theta * k)[:, None], out=injection)
            action = action + injection
        batch.step(action)
        if kind == "loop":
            fit.add("u", batch.voltage)
        if batch.num_ended:
            raise OutOfRangeError(
                f"{kind}: an episode ended at sample {k} (a numerical fault or a breach "
                "with terminate_on_breach); the response is not measured"
            )
    if kind == "loop":
        return -fit.phasor("c") / fit.phasor("u")
    x = fit.phasor("x")
    # The excitation's own phasor: A sin(theta k) fitted the same way is A exactly.
    return x / np.repeat(amplitude[:, None], 2, axis=1)


def summarize(response: Response) -> dict[str, NDArray[np.float64]]:
    """Mean, best and worst over plants and axes, per (frequency, amplitude): the magnitude
    (dB), phase (degrees, of the mean response) and, for isolation, the isolation degree
    (%). Worst is the largest magnitude (least isolation) for ``isolation`` and ``loop``,
    the farthest from 0 dB for ``tracking``."""
    mag = response.magnitude_db.reshape(*response.value.shape[:2], -1)
    with np.errstate(divide="ignore"):
        mean_db = 20.0 * np.log10(np.abs(response.value).reshape(*mag.shape).mean(axis=2))
    phase = np.degrees(np.angle(response.value.reshape(*response.value.shape[:2], -1)))
    out = {
        "mean_db": mean_db,
        "best_db": mag.min(axis=2),
        "worst_db": mag.max(axis=2),
        "phase_deg": np.degrees(np.angle(response.value.reshape(*mag.shape).mean(axis=2))),
        "phase_min_deg": phase.min(axis=2),
        "phase_max_deg": phase.max(axis=2),
    }
    if response.kind == "tracking":
        far = np.abs(mag).argmax(axis=2)
        out["worst_db"] = np.take_along_axis(mag, far[..., None], axis=2)[..., 0]
    if response.kind == "isolation":
        iso = response.isolation_percent.reshape(*mag.shape)
        out["mean_percent"] = iso.mean(axis=2)
        out["worst_percent"] = iso.min(axis=2)
    return out


def tracking_bandwidth(
    frequency: NDArray[np.float64], magnitude_db: NDArray[np.float64]
) -> tuple[float, float, float]:
    """(-3 dB bandwidth Hz, resonance peak dB, its frequency Hz) of one tracking curve
    (F,): the first crossing of -3 dB, interpolated in log frequency (NaN if the curve
    stays above -3 dB over the sweep)."""
    below = np.flatnonzero(magnitude_db < -3.0)
    bandwidth = math.nan
    if below.size and below[0] > 0:
        i = int(below[0])
        x0, x1 = np.log10(frequency[i - 1]), np.log10(frequency[i])
        y0, y1 = magnitude_db[i - 1], magnitude_db[i]
        bandwidth = float(10 ** (x0 + (-3.0 - y0) * (x1 - x0) / (y1 - y0)))
    peak = int(np.argmax(magnitude_db))
    return bandwidth, float(magnitude_db[peak]), float(frequency[peak])


def margins(frequency: NDArray[np.float64], loop: NDArray[np.complex128]) -> dict[str, float]:
    """Gain and phase margins of one measured loop gain L (F,) at frequencies (F,) Hz,
    crossings interpolated linearly in log frequency between sweep points (NaN where the
    sweep holds none):

    * gain crossover: the last frequency where |L| falls through 1; the phase margin is
      180 deg plus L's phase there;
    * phase crossover: the first frequency above the gain crossover where L's phase
      (unwrapped along the sweep, starting within (-270, 90] deg) passes -180 deg; the
      gain margin is -20 log10 |L| there, the gain increase that destabilizes the loop.
    """
    mag = 20.0 * np.log10(np.abs(loop))
    phase = np.degrees(np.unwrap(np.angle(loop)))
    phase -= 360.0 * np.ceil((phase[0] - 90.0) / 360.0)
    logf = np.log10(frequency)
    out = {
        "gain_crossover_hz": math.nan,
        "phase_margin_deg": math.nan,
        "phase_crossover_hz": math.nan,
        "gain_margin_db": math.nan,
    }

    def at(y: NDArray[np.float64], level: float, i: int) -> float:
        w = (level - y[i - 1]) / (y[i] - y[i - 1])
        return float(logf[i - 1] + w * (logf[i] - logf[i - 1]))

    down = [i for i in range(1, mag.size) if mag[i - 1] >= 0.0 > mag[i]]
    if not down:
        return out
    i = down[-1]
    x = at(mag, 0.0, i)
    out["gain_crossover_hz"] = 10**x
    out["phase_margin_deg"] = 180.0 + float(np.interp(x, logf, phase))
    for j in range(i, phase.size):
        if (phase[j - 1] + 180.0) * (phase[j] + 180.0) <= 0.0 and phase[j - 1] != phase[j]:
            xp = at(phase, -180.0, j)
            if xp >= x:
                out["phase_crossover_hz"] = 10**xp
                out["gain_margin_db"] = -float(np.interp(xp, logf, mag))
                break
    return out


def scenario_in_effect(scenario: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario's keys with ``overrides`` applied (the batch's own view)."""
    load_scenario(scenario)
    batch = new_env_batch(
        scenario, dict(overrides), num_envs=1, num_threads=1, autoreset="same_step", seed=0
    )
    return dict(batch.scenario)
