"""The observation options relative_rate, adrc_states and history through the Python
environments: the relative rate against the simulator, the ADRC states against the observer
law re-run in numpy, the history's shift and reset padding, the refusals, and the
benchmark's variants that use them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from env_cases import FAST, STAGGERED, random_actions
from gimbal_gym import GimbalVectorEnv, ScenarioError
from gimbal_gym.experiments.benchmark.protocol import VARIANTS
from gimbal_gym.policies import default_gains


def _indices(venv, names):
    return [venv.field_names.index(n) for n in names]


AXES = ("pitch", "yaw")


def test_ideal_relative_rate_is_the_true_rate_plus_the_carrier_rate():
    venv = GimbalVectorEnv(4, "paper-sine-dr", relative_rate=True, **STAGGERED)  # privileged
    rel = _indices(venv, [f"{a}.relative_rate" for a in AXES])
    carrier = _indices(venv, [f"{a}.carrier_rate" for a in AXES])
    obs, _ = venv.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        obs, *_ = venv.step(random_actions(rng, 4))
        # The simulator's x1 + w, exactly (as float32).
        np.testing.assert_array_equal(obs[:, rel], venv.sim.relative_rate.astype(np.float32))
        # And the true rate plus the privileged w, up to the float32 rounding of w.
        v = venv.sim.rate + obs[:, carrier].astype(np.float64)
        np.testing.assert_allclose(obs[:, rel], v, rtol=1e-6, atol=1e-6)
    assert np.abs(obs[:, carrier]).max() > 0.1  # the carrier really moves


def test_relative_rate_noise_moves_only_the_relative_rate():
    def run(**extra):
        venv = GimbalVectorEnv(3, "paper-sine-dr", gyro_noise=0.01, **FAST, **extra)
        rng = np.random.default_rng(1)
        rows = [venv.reset(seed=5)[0][:, :15].ravel()]
        for _ in range(70):
            obs, reward, *_ = venv.step(random_actions(rng, 3))
            rows += [obs[:, :15].ravel(), reward.astype(np.float32)]
        return np.concatenate(rows), venv

    base, _ = run()
    noisy, venv = run(relative_rate=True, relative_rate_noise=0.05)
    np.testing.assert_array_equal(base, noisy)
    rel = _indices(venv, [f"{a}.relative_rate" for a in AXES])
    error = venv.batch.obs[:, rel] - venv.sim.relative_rate
    assert 0.0 < np.abs(error).max() < 0.5


def _observer_rerun(rates, voltages, gains, dt):
    """law::adrc's observer in numpy: rates[t] the measured rate the update at step t
    reads (float32 from the observation), voltages[t] the voltage applied over step t.
    Returns z after each update, (T, 3)."""
    omega_o, b0 = gains["omega_o"], gains["b0"]
    beta = np.exp(-omega_o * dt)
    m = 1.0 - beta
    l1, l2, l3 = 1.0 - beta**3, 1.5 * m * m * (1.0 + beta) / dt, m**3 / (dt * dt)
    z = np.zeros(3)
    out = []
    for t, y in enumerate(rates):
        if t == 0:
            z = np.array([y, 0.0, 0.0])
        else:
            bu = b0 * voltages[t - 1]
            p1 = z[0] + dt * z[1] + 0.5 * dt * dt * (z[2] + bu)
            p2 = z[1] + dt * (z[2] + bu)
            innovation = y - p1
            z = np.array([p1 + l1 * innovation, p2 + l2 * innovation, z[2] + l3 * innovation])
        out.append(z.copy())
    return np.array(out)


@pytest.mark.parametrize(
    "overrides",
    [
        {"residual": "pid"},
        {"residual": "adrc", "residual_scale": 0.5},
        {"amplifier_slew_rate": 3000.0},
    ],
    ids=["residual-pid", "residual-adrc", "plain-slew"],
)
def test_adrc_states_are_the_observer_law_on_the_measured_rate_and_applied_voltage(overrides):
    gains = default_gains()["adrc"]
    venv = GimbalVectorEnv(2, "paper-sine-dr", adrc_states=True, episode_seconds=0.2, **overrides)
    dt = venv.scenario["dt"]
    rate = _indices(venv, [f"{a}.rate" for a in AXES])
    z = [_indices(venv, [f"{a}.adrc_z{k}" for k in (1, 2, 3)]) for a in AXES]
    obs, _ = venv.reset(seed=7)
    assert not obs[:, z[0] + z[1]].any()  # before the observer's first sample
    rng = np.random.default_rng(2)
    rates, voltages, states = [], [], []
    for _ in range(150):
        rates.append(obs[:, rate].astype(np.float64))
        obs, *_ = venv.step(random_actions(rng, 2) * 0.5)
        voltages.append(venv.batch.voltage.copy())
        states.append(np.stack([obs[:, z[0]], obs[:, z[1]]], axis=1))
    rates, voltages, states = np.array(rates), np.array(voltages), np.array(states)
    for env in range(2):
        for axis in range(2):
            expected = _observer_rerun(rates[:, env, axis], voltages[:, env, axis], gains, dt)
            got = states[:, env, axis].astype(np.float64)
            # float32 rounding of the observed states; the law's exp may differ by an ulp.
            for c, scale in enumerate(np.abs(expected).max(axis=0)):
                np.testing.assert_allclose(got[:, c], expected[:, c], rtol=1e-5, atol=1e-6 * scale)
    assert np.abs(states[..., 2]).max() > 1.0  # the disturbance estimate really moves


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_history_shifts_by_one_step_and_pads_at_reset(mode):
    k = 3
    venv = GimbalVectorEnv(4, "paper-sine-dr", history=k, autoreset_mode=mode, **STAGGERED)
    h = venv.field_names.index("history1.pitch.rate_error")
    assert venv.field_names[h + 14 * k - 1] == f"history{k}.yaw.previous_action"
    obs, _ = venv.reset(seed=11)
    past = [[o[:14].copy()] for o in obs]

    def check(row, episode):
        for j in range(k):
            back = episode[-2 - j] if len(episode) >= j + 2 else episode[0]
            np.testing.assert_array_equal(row[h + 14 * j : h + 14 * (j + 1)], back)

    for row, episode in zip(obs, past, strict=True):
        check(row, episode)
    rng = np.random.default_rng(4)
    ends = 0
    for _ in range(150):
        obs, _, term, trunc, info = venv.step(random_actions(rng, 4))
        done = term | trunc
        for i in range(4):
            if mode == AutoresetMode.NEXT_STEP and not venv.batch.stepped[i]:
                past[i] = [obs[i, :14].copy()]
            elif mode == AutoresetMode.SAME_STEP and done[i]:
                final = info["final_obs"][i]
                past[i].append(final[:14].copy())
                check(final, past[i])
                past[i] = [obs[i, :14].copy()]
                ends += 1
            else:
                past[i].append(obs[i, :14].copy())
                ends += int(done[i])
            check(obs[i], past[i])
        if mode == AutoresetMode.DISABLED and done.any():
            obs, _ = venv.reset(options={"reset_mask": done})
            for i in np.flatnonzero(done):
                past[i] = [obs[i, :14].copy()]
                check(obs[i], past[i])
    assert ends >= 8


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"history": -1}, "history"),
        ({"history": 17}, "history"),
        ({"history": 2.5}, "history"),
        ({"history": "x"}, "history"),
        ({"relative_rate": True, "relative_rate_noise": -1.0}, "relative_rate_noise"),
        ({"relative_rate": True, "relative_rate_noise": float("nan")}, "relative_rate_noise"),
        ({"relative_rate_noise": 0.1}, "relative_rate_noise"),
        ({"relative_rate_omega_n": 300.0}, "relative_rate_omega_n"),
        ({"relative_rate_zeta": 0.5}, "relative_rate_zeta"),
        ({"relative_rate": True, "relative_rate_omega_n": 1e300}, "relative_rate_omega_n"),
        ({"relative_rate": True, "relative_rate_zeta": 0.5}, "relative_rate_zeta"),
        ({"residual_adrc": {"omega_o": 900.0}}, "residual_adrc"),
    ],
)
def test_bad_values_and_orphan_options_are_refused_naming_the_key(overrides, key):
    with pytest.raises(ScenarioError, match=key):
        GimbalVectorEnv(2, "paper-step", **overrides)


def test_the_benchmark_runs_the_observation_variants(tmp_path):
    pytest.importorskip("rliable")
    from gimbal_gym.experiments import benchmark
    from gimbal_gym.experiments.benchmark.protocol import BenchmarkConfig
    from gimbal_gym.experiments.comparison import parse_policies, policy_overrides
    from gimbal_gym.policies import MLP

    variants = ["residual-adrc-obs", "plain-obs"]
    for name in variants:
        assert {"relative_rate", "adrc_states", "history"} <= set(VARIANTS[name])
    out = tmp_path / "bench"
    config = BenchmarkConfig(
        tasks=["paper-step-dr"],
        algos=["ars"],
        variants=variants,
        seeds=1,
        timesteps=1000,
        out=out,
        num_envs=4,
        eval_instances=2,
        bootstrap_reps=200,
        plots=False,
    )
    benchmark.run(config, log=lambda _: None)
    for name in variants:
        run = out / "runs" / f"paper-step-dr__ars__{name}__s0__n4"
        record = json.loads((run / "run.json").read_text())
        assert np.isfinite(record["evaluation"]["late_breach_rate"])
        train = json.loads((run / "train.json").read_text())
        assert train["overrides"] == VARIANTS[name]
        dim = 15 + 2 + 6 + 14 * VARIANTS[name]["history"]
        assert MLP.load(run / "policy.npz").sizes == [dim, 2]
        # The observation options follow the searched policy into `evaluate`.
        (spec,) = parse_policies([f"mlp:{run}"], dim, "paper-step-dr")
        assert spec.recorded == VARIANTS[name]
        assert policy_overrides(spec, {"perturbation": 0.2}) == {
            "perturbation": 0.2,
            **VARIANTS[name],
        }
