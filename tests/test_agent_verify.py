"""Agent files are pickles: `--verify` checks them against train.json's SHA-256 before
anything is unpickled."""

import os
import pickle
import shutil
from pathlib import Path

import pytest

from gimbal_gym.agents import AgentError, load_agent, read_agent_files
from gimbal_gym.cli.main import main

AGENT = Path(__file__).resolve().parents[1] / "agents" / "ppo-paper-step-dr"


class Payload:
    """A pickle that makes a directory when it is loaded: code that loading runs."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.mkdir, (str(self.marker),)


@pytest.fixture
def agent(tmp_path):
    copy = tmp_path / "agent"
    shutil.copytree(AGENT, copy)
    return copy


def test_matching_files_verify_and_load(agent):
    files = read_agent_files(agent, verify=True)
    assert load_agent(files).obs_dim == 15
    files = read_agent_files(agent / "model.zip", verify=True)  # a model .zip works too
    assert files.sha256 == read_agent_files(agent).sha256


def test_a_swapped_pickle_is_refused_before_it_runs(agent, tmp_path):
    marker = tmp_path / "ran"
    (agent / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(AgentError, match=r"vecnormalize.pkl has SHA-256 [0-9a-f]{64}, but"):
        read_agent_files(agent, verify=True)
    assert not marker.exists()
    # Without --verify the same files run their code when loaded: hence the warning.
    with pytest.raises(AgentError):
        load_agent(agent)
    assert marker.is_dir()


def test_an_altered_model_or_a_missing_record_is_refused(agent):
    (agent / "model.zip").write_bytes((agent / "model.zip").read_bytes() + b"\0")
    with pytest.raises(AgentError, match=r"model\.zip has SHA-256"):
        read_agent_files(agent, verify=True)
    (agent / "train.json").unlink()
    with pytest.raises(AgentError, match="nothing to verify against"):
        read_agent_files(agent, verify=True)
    read_agent_files(agent)  # without --verify nothing is checked


def test_evaluate_verify_on_the_command_line(agent, tmp_path, capsys):
    argv = ["evaluate", "--scenario", "paper-step-dr", "--policy", f"sb3:{agent}", "--verify"]
    argv += ["--num-envs", "2", "--no-plots", "--no-progress", "--set", "episode_seconds=0.05"]
    assert main([*argv, "--out", str(tmp_path / "ok")]) == 0
    (agent / "vecnormalize.pkl").write_bytes(b"not the trained file")
    assert main([*argv, "--out", str(tmp_path / "bad")]) == 2
    assert "vecnormalize.pkl has SHA-256" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_help_warns_that_agent_files_are_pickles(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "pickles: loading one runs its code, so load only agents you trust" in help_text
    assert "--verify" in help_text


@pytest.mark.parametrize("path", sorted((AGENT.parent).iterdir()), ids=lambda p: p.name)
def test_every_committed_agent_verifies_and_acts_on_its_scenario(path):
    # Each agent under agents/ matches the SHA-256 its train.json recorded, and acts on the
    # observation of the scenario and options it was trained with.
    from gimbal_gym.envs import new_env_batch

    files = read_agent_files(path, verify=True)
    agent = load_agent(files)
    record = files.train_record or {}
    batch = new_env_batch(
        record["scenario"],
        dict(record.get("overrides", {})),
        num_envs=2,
        num_threads=1,
        autoreset="same_step",
        seed=0,
    )
    batch.reset()
    assert agent.obs_dim == batch.obs.shape[1]
    action = agent(batch.obs)
    assert action.shape == (2, 2) and ((action >= -1) & (action <= 1)).all()
