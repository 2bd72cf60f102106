"""The gimbal-gym console script and benchmarks/tune.py at tiny sizes."""

import csv
import importlib.util
import subprocess
import sys

import pytest

from conftest import ROOT
from gimbal_gym.cli.main import build_parser, main
from gimbal_gym.policies import POLICIES, default_gains
from gimbal_gym.tuning import SEARCHES


def test_reproduce_writes_report_tables_and_plots(tmp_path):
    out = tmp_path / "rep"
    status = main(
        [
            "reproduce",
            "--out",
            str(out),
            "--num-envs",
            "8",
            "--seconds",
            "2.5",
            "--fine-envs",
            "2",
            "--isolation-plants",
            "1",
            "--no-progress",
        ]
    )
    assert status == 0
    for name in (
        "report.md",
        "metrics.csv",
        "metrics.md",
        "fig5.png",
        "fig6.png",
        "fig7.png",
        "fig5-0.1ms.png",
        "isolation.png",
    ):
        assert (out / name).stat().st_size > 0, name
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    experiments = {(r["experiment"], r["policy"]) for r in rows}
    assert {
        ("fig5", "PPC"),
        ("fig5", "PID"),
        ("fig6", "PPC"),
        ("fig7", "PID"),
        ("fig5-0.1ms", "PPC hand-designed"),
    } <= experiments
    fig6 = {r["policy"]: r for r in rows if r["experiment"] == "fig6"}
    assert fig6["PPC"]["instances"] == "8"
    for key in (
        "overshoot_mean",
        "steady_state_error_worst",
        "isolation_pct_worst",
        "breach_rate_mean",
        "rms_voltage_mean",
        "peak_voltage_worst",
    ):
        float(fig6["PID"][key])
    report = (out / "report.md").read_text()
    for claim in (
        "Smaller overshoot",
        "no more than 3 %",
        "95 % isolation",
        "within the prescribed bounds",
        "0.1 ms",
        "Isolation across frequency and amplitude",
    ):
        assert claim in report, claim
    assert report.count("HOLDS") + report.count("FAILS") == 4
    assert "nan" not in report.lower().replace("nan_fraction", "")


def test_reproduce_help_and_bad_arguments(capsys):
    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["reproduce"])  # --out is required
    with pytest.raises(SystemExit):
        parser.parse_args(["reproduce", "--out", "x", "--num-envs", "0"])
    with pytest.raises(SystemExit):
        parser.parse_args([])
    capsys.readouterr()
    done = subprocess.run(
        [sys.executable, "-m", "gimbal_gym.cli", "reproduce", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "--num-envs" in done.stdout and "--seed" in done.stdout


def test_tune_writes_loadable_gains(tmp_path):
    spec = importlib.util.spec_from_file_location("tune", ROOT / "benchmarks" / "tune.py")
    tune = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune)
    out = tmp_path / "gains.toml"
    argv = [
        "--candidates",
        "6",
        "--generations",
        "2",
        "--robust-draws",
        "1",
        "--check-envs",
        "2",
        "--seconds",
        "0.5",
        "--out",
        str(out),
    ]
    assert tune.main(argv) == 0
    gains = default_gains(out)
    for name, search in SEARCHES.items():
        assert set(gains[name]) == set(search.bounds), name
        for param, (lo, hi) in search.bounds.items():
            assert lo * (1 - 1e-12) <= gains[name][param] <= hi * (1 + 1e-12), (name, param)
        # The chosen gains are usable policies.
        POLICIES[name](**gains[name])
    text = out.read_text()
    # Retuning one policy keeps the others' tables; other search settings are refused.
    before = default_gains(out)
    with pytest.raises(SystemExit):
        tune.main([*argv, "--policy", "adrc", "--seed", "1"])
    assert tune.main([*argv, "--policy", "adrc"]) == 0
    after = default_gains(out)
    assert {k: after[k] for k in ("ppc", "pid", "pid-ff")} == {
        k: before[k] for k in ("ppc", "pid", "pid-ff")
    }
    assert "evaluations_per_policy = 12" in text
