"""Policy search over the Rust MLP (gimbal_gym.search): --algo cma-es and ars in
`gimbal-gym train` and `gimbal-gym benchmark` at tiny sizes, evaluated by `evaluate
--policy mlp:DIR`, and bad settings refused."""

import json

import numpy as np
import pytest

from gimbal_gym.cli.main import main
from gimbal_gym.policies import MLP
from gimbal_gym.search import SearchSettings, search

TINY = ["--set", "episode_seconds=0.05", "--num-envs", "8", "--no-progress"]


@pytest.mark.parametrize(
    ("algo", "extra", "sizes"),
    [
        ("ars", ["--population", "4", "--top", "2", "--instances", "2"], [15, 2]),
        ("cma-es", ["--hidden", "4", "--population", "6", "--instances", "2"], [15, 4, 2]),
    ],
)
def test_train_writes_a_policy_that_evaluate_runs(tmp_path, algo, extra, sizes):
    if algo == "cma-es":
        pytest.importorskip("cmaes")
    out = tmp_path / algo
    argv = ["train", "--algo", algo, "--scenario", "sine-random", "--timesteps", "4000"]
    assert main([*argv, *TINY, *extra, "--out", str(out)]) == 0
    record = json.loads((out / "train.json").read_text())
    assert record["algo"] == algo and record["sizes"] == sizes
    assert record["timesteps"] >= 4000 and record["iterations"] >= 1
    assert 0 <= record["best_iteration"] <= record["iterations"]
    assert (out / "learning_curve.png").stat().st_size > 1000
    policy = MLP.load(out / "policy.npz")
    assert policy.sizes == sizes
    command = ["evaluate", "--scenario", "sine-random", "--set", "episode_seconds=0.05"]
    command += ["--policy", "pid", "--policy", f"mlp:{out}", "--num-envs", "2"]
    assert main([*command, "--no-progress", "--no-plots", "--out", str(tmp_path / "e")]) == 0
    assert f"{algo.upper()} {algo}" in (tmp_path / "e" / "metrics.md").read_text()


def test_search_improves_on_its_start_and_selects_on_validation():
    seeds = np.arange(8, dtype=np.uint64)
    validation = np.arange(2**39, 2**39 + 8, dtype=np.uint64)
    settings = SearchSettings("ars", population=8, top=4, instances=4, validate_every=1)
    result = search(
        "sine-random", {"episode_seconds": 0.2}, settings, seeds, validation, 8 * 2 * 4 * 200 * 6
    )
    assert result.iterations == 6 and len(result.curve) == 7
    returns = [c[3] for c in result.curve]
    assert result.best_iteration == int(np.argmax(returns))
    # Six iterations already beat the zero action it starts from.
    assert max(returns) > returns[0] and result.best_iteration > 0


def test_benchmark_runs_ars_under_the_protocol(tmp_path):
    pytest.importorskip("rliable")
    from gimbal_gym.experiments import benchmark
    from gimbal_gym.experiments.benchmark.protocol import BenchmarkConfig

    out = tmp_path / "bench"
    config = BenchmarkConfig(
        tasks=["paper-step-dr"],
        algos=["ars"],
        variants=["plain"],
        seeds=1,
        timesteps=1000,
        out=out,
        num_envs=4,
        eval_instances=2,
        bootstrap_reps=200,
        plots=False,
    )
    benchmark.run(config, log=lambda _: None)
    run = out / "runs" / "paper-step-dr__ars__plain__s0__n4"
    record = json.loads((run / "run.json").read_text())
    assert record["evaluation"]["instances"] == 2 and record["validation"]["instances"] == 2
    # Budget checkpoints: the start, then the best policy so far; the last is the result.
    budget = record["budget"]
    assert budget[0]["timesteps"] == 0 and budget[-1]["timesteps"] == record["timesteps"]
    assert budget[-1] == {**budget[-1], **record["validation"]}
    cpu = [p["train_cpu_seconds"] for p in budget]
    # (the record rounds to 0.1 s, the checkpoints to 0.01 s: at most 0.055 apart)
    assert cpu == sorted(cpu) and cpu[-1] <= record["train_cpu_seconds"] + 0.06
    assert np.isfinite(record["evaluation"]["late_breach_rate"])
    train = json.loads((run / "train.json").read_text())
    assert train["hyperparameters"]["method"] == "ars"
    assert MLP.load(run / "policy.npz").sizes == [15, 2]
    # --export-best copies a search run's own files: its policy loads as mlp:PATH.
    rows = benchmark.run(config, log=lambda _: None)
    [agent] = benchmark.export_best(out / "runs", rows, tmp_path / "agents")
    assert agent.name == "ars-x4-plain-paper-step-dr"
    assert {p.name for p in agent.iterdir()} >= {"policy.npz", "train.json"}
    assert MLP.load(agent / "policy.npz").sizes == [15, 2]


@pytest.mark.parametrize("algo", ["cma-es", "ars"])
def test_benchmark_command_runs_each_search_over_adrc(tmp_path, algo):
    # The README's benchmark command with the search algorithms and the residual over the
    # tuned ADRC, at a tiny size.
    pytest.importorskip("rliable")
    if algo == "cma-es":
        pytest.importorskip("cmaes")
    out = tmp_path / "bench"
    argv = ["benchmark", "--task", "sine-random", "--algo", algo, "--variant", "residual-adrc"]
    argv += ["--seeds", "1", "--timesteps", "2000", "--num-envs", "4", "--eval-instances", "2"]
    argv += ["--checkpoints", "2", "--bootstrap-reps", "100", "--no-plots", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    run = out / "runs" / f"sine-random__{algo}__residual-adrc__s0__n4"
    record = json.loads((run / "run.json").read_text())
    assert record["meta"]["overrides"] == {"residual": "adrc", "residual_scale": 0.3}
    assert record["budget"][0]["timesteps"] == 0 and len(record["budget"]) >= 2
    assert f"{algo} x4 (residual-adrc)" in (out / "results.md").read_text()


def test_bad_settings_are_refused(tmp_path, capsys):
    base = ["train", "--scenario", "sine-random", "--timesteps", "10", "--out", str(tmp_path)]
    assert main([*base, "--algo", "ars", "--hidden", "8"]) == 2
    assert "linear" in capsys.readouterr().err
    assert main([*base, "--algo", "ars", "--population", "2", "--top", "3"]) == 2
    assert "top" in capsys.readouterr().err
    assert main([*base, "--algo", "cma-es", "--hidden", "65"]) == 2
    assert main([*base, "--algo", "cma-es", "--hidden", "a"]) == 2
    command = ["evaluate", "--scenario", "sine-random", "--no-plots", "--out", str(tmp_path)]
    assert main([*command, "--policy", f"mlp:{tmp_path / 'missing'}"]) == 2
    assert "no such file" in capsys.readouterr().err
