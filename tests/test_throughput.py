"""``gimbal-gym bench`` and its numpy baseline at tiny sizes (a smoke run, not a benchmark)."""

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import gimbal_gym
from conftest import ROOT
from gimbal_gym import provenance
from gimbal_gym._throughput import numpy_gimbal
from gimbal_gym.cli.main import main


def test_bench_quick_writes_every_selected_row(tmp_path):
    out = tmp_path / "bench"
    only = [
        "make_vec",
        "EnvBatch.step",
        "single env",
        "numpy RK4",
        "CartPole vector",
        "CartPole-v1 (gym.make)",
    ]
    args = ["bench", "--quick", "--no-kernel", "--no-progress", "--out", str(out)]
    for name in only:
        args += ["--only", name]
    assert main(args) == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    names = {r["implementation"] for r in rows}
    assert names == {
        "gimbal_gym vector env (make_vec)",
        "gimbal_gym EnvBatch.step (the kernel: one binding call, no copies)",
        "gimbal_gym single env (gym.make)",
        "numpy RK4 1 ms",
        "Gymnasium CartPole vector env (numpy)",
        "Gymnasium CartPole-v1 (gym.make)",
    }
    # Every size at 1 and 2 threads, each a positive finite median within its repeats.
    for prefix in ("gimbal_gym vector", "gimbal_gym EnvBatch"):
        threaded = [r for r in rows if r["implementation"].startswith(prefix)]
        assert sorted((int(r["threads"]), int(r["num_envs"])) for r in threaded) == sorted(
            (t, n) for t in (1, 2) for n in (1, 16, 256, 4096, 16384)
        )
    for r in rows:
        rate, low, high = float(r["steps_per_s"]), float(r["min"]), float(r["max"])
        assert 0 < low <= rate <= high < float("inf")
    table = (out / "results.md").read_text()
    assert "Machine:" in table and "| gimbal_gym vector env (make_vec) | 2 |" in table
    assert (out / "throughput.png").stat().st_size > 10_000
    # The targets' configurations among the selected rows, once per round, in turn.
    with open(out / "side_by_side.csv") as f:
        paired = list(csv.DictReader(f))
    configs = [
        ("gimbal_gym vector env (make_vec)", "1", "4096"),
        ("gimbal_gym vector env (make_vec)", "2", "4096"),
        ("gimbal_gym EnvBatch.step (the kernel: one binding call, no copies)", "2", "4096"),
        ("Gymnasium CartPole vector env (numpy)", "", "4096"),
        ("gimbal_gym single env (gym.make)", "", "1"),
        ("Gymnasium CartPole-v1 (gym.make)", "", "1"),
    ]
    assert [(r["implementation"], r["threads"], r["num_envs"], r["round"]) for r in paired] == [
        (*c, str(k)) for k in (1, 2) for c in configs
    ]
    assert all(0 < float(r["steps_per_s"]) < float("inf") for r in paired)
    assert "Side by side" in table and "| Gymnasium CartPole-v1 (gym.make) | - | 1 |" in table


def test_numpy_baseline_is_the_same_plant():
    # From rest with full drive the torque rises at C_m k_PWM u_max / L_a (Table 1), less
    # the R_a / L_a decay over the first millisecond (~4 %).
    sim = numpy_gimbal.NumpyGimbal(3, perturbation=0.0)
    sim.amplitude[:] = 0.0
    obs, reward = sim.step(np.ones((3, 2)))
    g = numpy_gimbal.C_M * numpy_gimbal.K_PWM / numpy_gimbal.L_A
    assert np.allclose(sim.x2, g * numpy_gimbal.U_MAX * 1e-3, rtol=0.05)
    assert obs.shape == (3, 5) and obs.dtype == np.float32
    assert reward.shape == (3,) and np.all((reward >= 0) & (reward <= 1))
    # 50% perturbation: the three multipliers differ per instance and axis.
    sim = numpy_gimbal.NumpyGimbal(100, seed=1)
    inertia = numpy_gimbal.J_L
    assert 0.5 / inertia <= sim.a.min() and sim.a.max() <= 1.5 / inertia
    assert sim.a.max() / sim.a.min() > 2.5


def test_bench_runs_from_an_installed_package_without_the_checkout(tmp_path):
    # The package alone, copied out of the source tree (links resolved, as in a wheel),
    # imported first and run from elsewhere: no file of the checkout is reachable from it.
    site = tmp_path / "site"
    shutil.copytree(Path(gimbal_gym.__file__).parent, site / "gimbal_gym")
    code = (
        "import sys, gimbal_gym; from gimbal_gym.cli.main import main; "
        "print(gimbal_gym.__file__); "
        "sys.exit(main(['bench', '--quick', '--no-progress', '--only', 'numpy RK4', "
        "'--out', 'out']))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": ""},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.startswith(str(site / "gimbal_gym" / "__init__.py")), done.stdout
    assert "no source checkout, so no criterion rows" in done.stderr
    with open(tmp_path / "out" / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["implementation"] for r in rows} == {"numpy RK4 1 ms"}
    assert len(rows) == 5


def test_outside_harness_writes_its_rounds_and_record(tmp_path):
    # The check on the bench that shares none of its code, at a tiny size: each round's
    # figures of both envs and their ratio, the bench's pair beside them, and the record.
    out = tmp_path / "harness.csv"
    argv = ["--num-envs", "64", "--seconds", "0.05", "--rounds", "2", "--with-bench"]
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "outside_harness.py"), *argv, "--csv", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    with open(out, newline="") as f:
        rounds = list(csv.DictReader(f))
    assert [int(r["round"]) for r in rounds] == [1, 2]
    for r in rounds:
        rates = {k: float(r[k]) for k in ("gimbal", "cartpole", "bench_gimbal", "bench_cartpole")}
        assert all(v > 0 for v in rates.values())
        assert float(r["ratio"]) == rates["gimbal"] / rates["cartpole"]
    assert provenance.record_of(out)["command"].startswith("python benchmarks/outside_harness.py")
    assert "median over 2 rounds" in done.stdout
