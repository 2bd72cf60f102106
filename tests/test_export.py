"""The C and ONNX exports (gimbal_gym.export, ``gimbal-gym export``): each classical law
and a committed agent compile and match their original in open and closed loop.

Sizes are small so the file runs in well under a minute: 1 s episodes
(``episode_seconds=1``), 4 instances replayed open loop (4000 observations) and 8 in
closed loop; docs/export.md has the 1000-instance figures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gimbal_gym.cli.main import main
from gimbal_gym.experiments.export import (
    CLOSED_LOOP_TOLERANCE,
    OPEN_LOOP_TOLERANCE,
    evaluate_figures,
    open_loop_tolerance,
)
from gimbal_gym.export import ExportError
from gimbal_gym.export.c import generate_c
from gimbal_gym.export.compiled import compile_c, compiler
from gimbal_gym.export.controllers import controller_of
from gimbal_gym.export.parity import check, compare, open_loop, record, replay

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parent.parent
AGENT = f"sb3:{ROOT / 'agents' / 'ppo-lagrangian-residual-paper-sine-dr'}"
SHORT = {"episode_seconds": 1.0}
SCENARIO = "paper-sine-dr"

try:
    compiler()
except ExportError:  # pragma: no cover - every development machine has cc
    pytest.skip("no C compiler", allow_module_level=True)


@pytest.fixture(scope="module")
def agent():
    return controller_of(AGENT, SCENARIO)


@pytest.mark.parametrize("kind", ["pid", "adrc", "pid-ff", "ppc"])
def test_classical_double_export_gives_the_rust_bits(kind):
    ctrl = controller_of(kind, SCENARIO)
    lib = compile_c(generate_c(ctrl, "gg_test", "f64"))
    report = check(
        ctrl,
        lib.policy,
        lib.policy,
        SCENARIO,
        evaluate_figures,
        num_envs=8,
        open_loop_envs=4,
        **SHORT,
    )
    assert report.open_loop_observations == 4 * 1000
    assert report.open_loop_max_abs == 0.0
    assert report.closed_loop_max_relative == 0.0, report.closed_loop_worst_figure
    assert report.original == report.exported


@pytest.mark.parametrize("kind", ["pid", "adrc", "pid-ff", "ppc"])
def test_classical_float_export_within_tolerance(kind):
    ctrl = controller_of(kind, SCENARIO)
    rec = record(ctrl, SCENARIO, np.arange(4), **SHORT)
    assert rec.difference(open_loop(ctrl, rec, "f32")) <= OPEN_LOOP_TOLERANCE["f32"]


#: The evaluate table's headline figures; an agent's closed loop is held to 1e-3 on them
#: (its original computes in float32, whose rounding the closed loop amplifies:
#: docs/export.md).
HEADLINE = ("late_breach_rate.mean", "rmse.mean", "rms_voltage.mean")
AGENT_CLOSED_LOOP_TOLERANCE = 1e-3


def _headline_ok(r):
    worst, key = compare({k: r.original[k] for k in HEADLINE}, {k: r.exported[k] for k in HEADLINE})
    assert worst <= AGENT_CLOSED_LOOP_TOLERANCE, (key, worst)


def test_agent_c_and_onnx_exports_match_in_open_and_closed_loop(agent):
    for precision in ("f64", "f32"):
        lib = compile_c(generate_c(agent, "gg_agent", precision))
        opened = compile_c(generate_c(agent, "gg_agent_open", precision, command_from_obs=True))
        r = check(
            agent,
            lib.policy,
            opened.policy,
            SCENARIO,
            evaluate_figures,
            num_envs=8,
            open_loop_envs=4,
            **SHORT,
        )
        assert r.open_loop_max_abs <= open_loop_tolerance(agent, precision), precision
        _headline_ok(r)
    pytest.importorskip("onnxruntime")
    from gimbal_gym.export.onnx import OnnxPolicy, onnx_bytes

    data = onnx_bytes(agent)
    r = check(
        agent,
        lambda n: OnnxPolicy(data, n),
        lambda n: OnnxPolicy(data, n, command_from_obs=True),
        SCENARIO,
        evaluate_figures,
        num_envs=8,
        open_loop_envs=4,
        **SHORT,
    )
    assert r.open_loop_max_abs <= open_loop_tolerance(agent, "onnx")
    _headline_ok(r)


def test_a_perturbed_gain_fails_parity():
    ctrl = controller_of("pid", SCENARIO)
    wrong = dataclasses.replace(ctrl, params={**ctrl.params, "kp": ctrl.params["kp"] * 1.001})
    lib = compile_c(generate_c(wrong, "gg_wrong", "f64"))
    r = check(
        ctrl,
        lib.policy,
        lib.policy,
        SCENARIO,
        evaluate_figures,
        num_envs=8,
        open_loop_envs=4,
        **SHORT,
    )
    assert r.open_loop_max_abs > 1e-6
    assert r.closed_loop_max_relative > CLOSED_LOOP_TOLERANCE


def test_delay_holds_each_action_one_period_and_quantized_exports_run(agent):
    for ctrl in (controller_of("adrc", SCENARIO), agent):
        rec = record(ctrl, SCENARIO, np.arange(2), episode_seconds=0.05)
        scales = {"command": 1.0} | {f"obs{i}": 16.0 for i in range(17)}
        scales |= {f"act{k}": 16.0 for k in range(3)} | {f"weight{k}": 4.0 for k in range(3)}
        for precision in ("f32", "int8"):
            plain = compile_c(generate_c(ctrl, "gg_d0", precision, 0, scales | _states()))
            held = compile_c(generate_c(ctrl, "gg_d1", precision, 1, scales | _states()))
            a, b = replay(plain.policy(2), rec), replay(held.policy(2), rec)
            assert np.all(np.abs(a) <= 1.0) and np.all(np.isfinite(a))
            np.testing.assert_array_equal(b[1:], a[:-1])
            np.testing.assert_array_equal(b[0], 0.0)


def _states():
    names = ["integral", "derivative", "previous_error", "z1", "z2", "z3"]
    return {n: 2.0**20 for n in names} | {"previous_voltage": 16.0, "previous_reference": 2.0}


def test_generated_code_is_clean_c99(tmp_path):
    ctrl = controller_of("pid-ff", SCENARIO)
    lib = compile_c(generate_c(ctrl, "gg_clean", "f64"), tmp_path)
    assert lib.warnings == ""
    text = (tmp_path / "gg_clean.c").read_text()
    assert "malloc" not in text
    assert str(ctrl.params["kp"]) in text  # the tuned gain, baked in


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--format", "vhdl"], "--format 'vhdl'"),
        (["--precision", "f16"], "--precision 'f16'"),
        (["--delay", "2"], "--delay 2"),
        (["--format", "onnx", "--precision", "q15"], "--format onnx is float"),
        (["--format", "onnx"], "has no ONNX export"),
    ],
)
def test_bad_cli_input_is_a_clear_error(args, message, tmp_path, capsys):
    status = main(["export", "--policy", "pid", "--out", str(tmp_path / "x"), *args])
    assert status == 2
    assert message in capsys.readouterr().err


def test_cli_writes_the_export(tmp_path, capsys):
    out = tmp_path / "pid"
    assert main(["export", "--policy", "pid", "--precision", "f64", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"gg_pid.h", "gg_pid.c", "export.json"}
    with pytest.raises(ExportError):
        controller_of("lqr")


@pytest.mark.parametrize(
    ("option", "words"),
    [("residual=adrc", "residual = 'adrc'"), ("history=2", "observes history")],
)
def test_an_agent_the_export_cannot_rebuild_is_refused(tmp_path, capsys, option, words):
    # The export folds in a residual PID only and reads the base observation: an agent
    # over the ADRC or with a history would otherwise come out without them.
    agent = tmp_path / "agent"
    train = ["train", "--algo", "ppo", "--scenario", "sine-random", "--set", option]
    train += ["--timesteps", "64", "--num-envs", "2", "--n-steps", "32", "--batch-size", "32"]
    assert main([*train, "--no-progress", "--out", str(agent)]) == 0
    capsys.readouterr()
    status = main(["export", "--policy", f"sb3:{agent}", "--out", str(tmp_path / "x")])
    assert status == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
