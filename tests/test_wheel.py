"""gimbal-gym installed as a user installs it: the abi3 wheel that `maturin build` makes,
in a fresh venv without extras, on every CPython >= 3.11 this machine has."""

import glob
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

SMOKE = """
import sys
import gymnasium as gym
import numpy as np
import gimbal_gym

assert gimbal_gym._core.__file__.endswith("_core.abi3.so"), gimbal_gym._core.__file__
assert "site-packages" in gimbal_gym.__file__, gimbal_gym.__file__
env = gym.make("gimbal_gym/Gimbal-v0", scenario="paper-step-dr")
obs, _ = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(np.array([0.5, -0.5], np.float32))
assert obs.shape == (15,) and np.isfinite(obs).all() and np.isfinite(reward)
venv = gym.make_vec("gimbal_gym/Gimbal-v0", num_envs=4, vectorization_mode="vector_entry_point",
                    scenario="paper-sine")
obs, _ = venv.reset(seed=0)
obs, reward, *_ = venv.step(np.zeros((4, 2), np.float32))
assert obs.shape == (4, 15) and np.isfinite(reward).all()
assert not {"matplotlib", "torch", "pyarrow"} & set(sys.modules)
print(sys.version_info[:2])
"""


def interpreters():
    """This venv's Python (3.11) and the newest patch of each later 3.x found on PATH or
    in pyenv, where it runs."""
    found = {sys.version_info[1]: sys.executable}
    for minor in range(sys.version_info[1] + 1, 16):
        candidates = [shutil.which(f"python3.{minor}")]
        candidates += sorted(
            glob.glob(os.path.expanduser(f"~/.pyenv/versions/3.{minor}.*/bin/python3"))
        )
        for exe in filter(None, reversed(candidates)):
            if subprocess.run([exe, "-c", ""], capture_output=True).returncode == 0:
                found[minor] = exe
                break
    return found


INTERPRETERS = interpreters()


def run(*args, **kwargs):
    done = subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, timeout=600, **kwargs
    )
    assert done.returncode == 0, (args, done.stdout[-2000:], done.stderr[-3000:])
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    maturin = Path(sys.executable).with_name("maturin")
    run(maturin, "build", "--release", "--out", out, cwd=ROOT)
    (built,) = out.glob("*.whl")
    assert "-cp311-abi3-" in built.name
    return built


@pytest.mark.parametrize("minor", sorted(INTERPRETERS), ids=lambda m: f"cp3{m}")
def test_wheel_installs_and_runs_without_extras(wheel, minor, tmp_path):
    env = tmp_path / "venv"
    run(INTERPRETERS[minor], "-m", "venv", env)
    python, pip = env / "bin" / "python", [env / "bin" / "python", "-m", "pip", "-q"]
    # The wheel's own dependencies for this interpreter (from pip's cache or PyPI), then
    # an offline install from that folder alone: what the wheel declares is what it needs.
    wheelhouse = tmp_path / "wheelhouse"
    run(*pip, "download", "--dest", wheelhouse, wheel)
    run(*pip, "install", "--no-index", "--find-links", wheelhouse, wheel)
    assert run(python, "-c", SMOKE, cwd=tmp_path).stdout.strip() == f"(3, {minor})"
    # Without the reproduce extra, the command says which one, with no traceback.
    done = subprocess.run(
        [env / "bin" / "gimbal-gym", "reproduce", "--out", tmp_path / "out"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr[-3000:]
    assert "pip install 'gimbal-gym[reproduce]'" in done.stderr
