"""SBX's JAX learners (``--algo sbx-*``, the [sbx] extra) at tiny sizes: trained through
``gimbal-gym train`` and ``gimbal-gym benchmark``, saved, loaded by the algorithm that
train.json records, evaluated by the protocol, and the loaded model acting exactly as the
trained one. jax compiles each update on first use (seconds), so each algorithm is trained
once per module."""

import json
import subprocess
import sys

import numpy as np
import pytest

from gimbal_gym.experiments import benchmark
from gimbal_gym.experiments.benchmark import BenchmarkConfig, evaluate_policy, hyperparameters
from gimbal_gym.sbx_learners import SBX_ALGOS, torch_twin

TASK = "paper-step-dr"
SHORT = {"episode_seconds": 0.05}


def test_every_sbx_table_equals_its_torch_twins():
    for algo in SBX_ALGOS:
        assert hyperparameters(algo) == hyperparameters(torch_twin(algo)), algo


@pytest.fixture(scope="module")
def sbx_ppo(tmp_path_factory):
    """An sbx-ppo agent trained by the command line, and the trained model itself."""
    pytest.importorskip("sbx")
    from gimbal_gym.cli.main import main
    from gimbal_gym.experiments import train

    made = []
    make = train._make_model

    def keep(config, env):
        made.append(make(config, env))
        return made[-1]

    out = tmp_path_factory.mktemp("sbx") / "agent"
    argv = ["train", "--algo", "sbx-ppo", "--scenario", TASK, "--set", "episode_seconds=0.05"]
    argv += ["--num-envs", "4", "--timesteps", "512", "--n-steps", "64", "--batch-size", "128"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(train, "_make_model", keep)
        assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    return out, made[0]


@pytest.mark.slow
def test_sbx_ppo_trains_saves_and_loads_by_its_recorded_algo(sbx_ppo):
    from gimbal_gym.agents import load_agent

    out, model = sbx_ppo
    record = json.loads((out / "train.json").read_text())
    assert record["algo"] == "sbx-ppo" and record["timesteps"] >= 512
    assert {"sbx", "jax"} <= set(record["versions"])
    agent = load_agent(out)
    assert agent.algo == "SBX-PPO" and type(agent._model).__module__.startswith("sbx.")
    assert_acts_as_trained(agent, model)
    # And it is evaluated by the protocol, as every run is.
    figures = evaluate_policy(agent, TASK, SHORT, 4)
    assert figures["instances"] == 4 and figures["validation"]["instances"] == 4
    # (no late breach rate: the 50 ms episodes end before the transient does)
    assert all(np.isfinite(figures[key]) for key in ("J", "rmse", "rms_voltage"))


@pytest.mark.slow
def test_sbx_ppo_agent_is_evaluated_by_gimbal_gym_evaluate(sbx_ppo, tmp_path):
    from gimbal_gym.cli.main import main

    out, _ = sbx_ppo
    argv = ["evaluate", "--scenario", TASK, "--set", "episode_seconds=0.05", "--policy", "pid"]
    argv += ["--policy", f"sb3:{out}", "--num-envs", "4", "--no-plots", "--no-progress"]
    assert main([*argv, "--verify", "--out", str(tmp_path / "ev")]) == 0
    assert "SBX-PPO" in (tmp_path / "ev" / "metrics.md").read_text()


@pytest.mark.slow
def test_an_sbx_agent_without_sbx_names_the_extra(sbx_ppo, tmp_path):
    from test_optional_extras import HIDE_AND_RUN

    out, _ = sbx_ppo
    argv = ["evaluate", "--scenario", TASK, "--no-plots", "--policy", f"sb3:{out}"]
    done = subprocess.run(
        [sys.executable, "-c", HIDE_AND_RUN, "sbx", *argv, "--out", str(tmp_path / "ev")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert "trained with sbx-ppo and needs sbx: pip install 'gimbal-gym[sbx]'" in done.stderr
    assert not (tmp_path / "ev").exists()


def assert_acts_as_trained(agent, model):
    """The loaded agent (and its frozen statistics) acts exactly as the trained model."""
    obs = np.random.default_rng(0).normal(size=(64, agent.obs_dim)).astype(np.float32) * 3
    env = model.get_env()
    trained, _ = model.predict(env.normalize_obs(obs).astype(np.float32), deterministic=True)
    assert np.array_equal(agent(obs), np.asarray(trained, dtype=np.float32))


@pytest.mark.slow
def test_tiny_sbx_sac_benchmark_run_is_evaluated_by_the_protocol(tmp_path, monkeypatch):
    pytest.importorskip("sbx")
    from gimbal_gym.agents import load_agent
    from gimbal_gym.experiments.benchmark import training

    made = []
    make = training.make_model
    monkeypatch.setattr(training, "make_model", lambda *a: made.append(make(*a)) or made[-1])
    out = tmp_path / "bench"
    config = BenchmarkConfig(
        tasks=[TASK],
        algos=["sbx-sac"],
        variants=["plain"],
        seeds=1,
        timesteps=300,
        out=out,
        num_envs=2,
        eval_instances=4,
        bootstrap_reps=200,
        plots=False,
    )
    rows = benchmark.run(config, log=lambda _: None)
    run_dir = out / "runs" / f"{TASK}__sbx-sac__plain__s0__n2"
    record = json.loads((run_dir / "run.json").read_text())
    assert record["meta"]["hyperparameters"] == hyperparameters("sac")
    assert record["timesteps"] >= 300 and record["evaluation"]["instances"] == 4
    train = json.loads((run_dir / "train.json").read_text())
    assert train["algo"] == "sbx-sac" and train["instance_seeds"] == [0, 1]
    row = next(r for r in rows if r["algo"] == "sbx-sac x2")
    assert np.isfinite(row["score"])
    agent = load_agent(run_dir)
    assert agent.algo == "SBX-SAC" and type(made[0]).__module__.startswith("sbx.")
    assert_acts_as_trained(agent, made[0])
    assert record["evaluation"] == {
        k: v for k, v in evaluate_policy(agent, TASK, {}, 4).items() if k != "validation"
    }
