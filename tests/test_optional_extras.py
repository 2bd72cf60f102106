"""Each command that needs an optional package says which extra installs it, with exit
status 2 and no traceback (tested with the package hidden from the import system)."""

import subprocess
import sys

import pytest

from conftest import ROOT

AGENT = ROOT / "agents" / "ppo-paper-step-dr"

HIDE_AND_RUN = """
import sys
for name in sys.argv[1].split(","):
    sys.modules[name] = None  # `import name` now raises ImportError, as when not installed
from gimbal_gym.cli.main import main
sys.exit(main(sys.argv[2:]))
"""

CASES = [
    (
        "matplotlib",
        ["reproduce", "--num-envs", "2"],
        "gimbal-gym reproduce needs matplotlib: "
        "pip install 'gimbal-gym[reproduce]' (or --no-plots)",
    ),
    (
        "matplotlib",
        ["evaluate", "--scenario", "paper-step", "--policy", "ppc"],
        "gimbal-gym evaluate needs matplotlib: pip install 'gimbal-gym[sweep]' (or --no-plots)",
    ),
    (
        "stable_baselines3",
        ["evaluate", "--scenario", "paper-step-dr", "--no-plots", "--policy", f"sb3:{AGENT}"],
        "pip install 'gimbal-gym[sb3]'",
    ),
    (
        "matplotlib",
        ["response", "--scenario", "paper-step", "--policy", "pid"],
        "gimbal-gym response needs matplotlib: pip install 'gimbal-gym[response]' (or --no-plots)",
    ),
    (
        "cmaes",
        ["robustness", "--scenario", "paper-step-dr", "--policy", "pid"],
        "gimbal-gym robustness needs cmaes: pip install 'gimbal-gym[response]'",
    ),
    (
        "pyarrow",
        ["sweep", "--scenario", "paper-step", "--policy", "ppc", "--grid", "perturbation=0.1,0.2"],
        "needs pyarrow: pip install 'gimbal-gym[sweep]'",
    ),
    (
        "ray",
        [
            "sweep",
            "--scenario",
            "paper-step",
            "--policy",
            "ppc",
            "--grid",
            "perturbation=0.1,0.2",
            "--backend",
            "ray",
        ],
        "--backend ray needs ray: pip install 'gimbal-gym[ray]' (or --backend local)",
    ),
    (
        "stable_baselines3,torch",
        ["train", "--algo", "ppo", "--scenario", "paper-step", "--timesteps", "100"],
        "gimbal-gym train needs stable_baselines3 and torch: pip install 'gimbal-gym[sb3]'",
    ),
    (
        "sbx,jax",
        ["train", "--algo", "sbx-ppo", "--scenario", "paper-step", "--timesteps", "100"],
        "gimbal-gym train --algo sbx-ppo needs sbx and jax: pip install 'gimbal-gym[sbx]'",
    ),
    (
        "sbx",
        [
            "benchmark",
            "--task",
            "paper-step",
            "--algo",
            "sbx-sac",
            "--seeds",
            "1",
            "--timesteps",
            "100",
        ],
        "gimbal-gym benchmark needs sbx: pip install 'gimbal-gym[sbx]'",
    ),
]


@pytest.mark.parametrize(("hidden", "argv", "message"), CASES, ids=lambda c: str(c)[:30])
def test_missing_extra_is_named_with_status_2(hidden, argv, message, tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", HIDE_AND_RUN, hidden, *argv, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert message in done.stderr
    assert not (tmp_path / "out").exists()  # it stopped before any work
