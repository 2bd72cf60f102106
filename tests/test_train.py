"""gimbal-gym train at tiny sizes: outputs, the printed evaluate command, bad input."""

import csv
import json
import shlex

import pytest

from gimbal_gym.agents import load_agent
from gimbal_gym.cli.main import build_parser, main
from gimbal_gym.experiments.train import TrainConfig, file_sha256
from gimbal_gym.experiments.train import run as train

TINY = ["--set", "episode_seconds=0.1", "--num-envs", "4", "--no-progress"]


def test_ppo_run_writes_model_statistics_record_curve_and_an_evaluate_command(tmp_path, capsys):
    out = tmp_path / "agent"
    argv = ["train", "--algo", "ppo", "--scenario", "paper-step-dr", "--timesteps", "2048"]
    argv += [*TINY, "--n-steps", "128", "--batch-size", "256", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for name in ("model.zip", "vecnormalize.pkl", "train.json", "learning_curve.png"):
        assert (out / name).stat().st_size > 0, name
    record = json.loads((out / "train.json").read_text())
    assert record["command"] == "gimbal-gym " + shlex.join(argv)
    assert record["algo"] == "ppo" and record["timesteps"] >= 2048
    assert record["overrides"] == {"episode_seconds": 0.1}
    assert record["observation_shape"] == [15]
    assert record["sha256"]["model"] == file_sha256(out / "model.zip")
    assert record["sha256"]["normalization"] == file_sha256(out / "vecnormalize.pkl")
    with open(out / "learning_curve.csv", newline="") as f:
        episodes = list(csv.DictReader(f))
    # 2048 steps of 4 instances with 100-step episodes: at least 16 finished episodes.
    assert len(episodes) >= 16
    assert {int(e["episode_length"]) for e in episodes} == {100}
    assert all(0 <= float(e["episode_cost"]) <= 200 for e in episodes)
    agent = load_agent(out)
    assert agent.algo == "PPO" and agent.obs_dim == 15
    # The printed command evaluates what was made.
    line = next(
        x.strip() for x in printed.splitlines() if x.strip().startswith("gimbal-gym evaluate")
    )
    command = [*shlex.split(line)[1:], "--num-envs", "2", "--no-progress", "--no-plots"]
    assert main(command) == 0
    assert "PPO agent" in (out / "evaluate" / "metrics.md").read_text()


def test_sac_run_and_unnormalized_run(tmp_path):
    out = tmp_path / "sac"
    model = train(
        TrainConfig(
            "sac",
            "paper-sine-dr",
            300,
            out,
            overrides={"episode_seconds": 0.05},
            num_envs=2,
            batch_size=32,
            normalize=False,
        ),
        progress=False,
        log=lambda _: None,
    )
    assert model.is_file() and not (out / "vecnormalize.pkl").exists()
    agent = load_agent(out)
    assert agent.algo == "SAC"
    assert json.loads((out / "train.json").read_text())["files"] == {"model": "model.zip"}


def test_bad_training_settings_fail_before_any_work(tmp_path, capsys):
    out = tmp_path / "never"
    base = ["train", "--algo", "ppo", "--timesteps", "100", "--out", str(out)]
    assert main([*base, "--scenario", "paper-step", "--set", "gyro_nois=0.1"]) == 2
    assert "gyro_noise" in capsys.readouterr().err
    assert main([*base, "--scenario", "nowhere"]) == 2
    assert "valid names" in capsys.readouterr().err
    assert main([*base, "--scenario", "paper-step", "--net-arch", "64,x"]) == 2
    assert "--net-arch" in capsys.readouterr().err
    assert not out.exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([*base[:-1], str(blocker), "--scenario", "paper-step"]) == 2
    assert "is a file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        build_parser().parse_args([*base, "--scenario", "paper-step", "--algo", "dqn"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--algo", "ppo", "--scenario", "paper-step"])
