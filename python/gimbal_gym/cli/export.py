"""``gimbal-gym export``: a controller as dependency-free C99 or ONNX, with its parity
with the original measured in the simulator (docs/export.md).

    gimbal-gym export --policy pid --format c [--precision f32] [--delay 0] --out DIR
    gimbal-gym export --policy sb3:agents/NAME --format onnx --out DIR --check

``--policy`` is named as ``gimbal-gym evaluate`` takes it. Into ``DIR``: ``NAME.h`` and
``NAME.c`` (``--format c``) or ``NAME.onnx``, and ``export.json`` (the command and the
controller's identity). ``--check`` compiles the C with the machine's ``cc`` (or runs the
ONNX graph with onnxruntime) and reports the open-loop difference on the observations of
``--open-loop-envs`` instances and the largest relative difference of the evaluate table's
figures over ``--num-envs`` instances (seeds ``--seed`` + i), into ``parity.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import __version__
from gimbal_gym.cli._common import positive_int
from gimbal_gym.experiments.export import (
    CLOSED_LOOP_TOLERANCE,
    OPEN_LOOP_TOLERANCE,
    evaluate_figures,
    open_loop_tolerance,
)
from gimbal_gym.experiments.settings import SettingsError, check_output_dir, parse_overrides
from gimbal_gym.export import DELAYS, FORMATS, PRECISIONS, ExportError
from gimbal_gym.export.c import generate_c, write_c
from gimbal_gym.export.compiled import compile_c
from gimbal_gym.export.controllers import Controller, Mlp, controller_of
from gimbal_gym.export.parity import Report, calibrate, check, scales_note

__all__ = ["add_export"]


def _name(ctrl: Controller, given: str | None) -> str:
    if given:
        return given
    stem = "agent" if isinstance(ctrl, Mlp) else ctrl.kind.replace("-", "_")
    return f"gg_{stem}"


def run_export(args: argparse.Namespace) -> int:
    fmt, precision, delay = args.format, args.precision, args.delay
    if fmt not in FORMATS:
        raise SettingsError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if precision not in PRECISIONS:
        raise SettingsError(f"--precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    if delay not in DELAYS:
        raise SettingsError(f"--delay {delay}: expected 0 or 1 (control periods)")
    if fmt == "onnx" and precision != "f32":
        raise SettingsError("--format onnx is float (--precision f32); quantized exports are C")
    overrides = parse_overrides(args.overrides)
    ctrl = controller_of(args.policy, args.scenario, overrides)
    if fmt == "onnx" and not isinstance(ctrl, Mlp):
        raise ExportError(
            f"--format onnx: {ctrl.label} has no ONNX export (docs/export.md says why); "
            "use --format c"
        )
    out = check_output_dir(args.out)
    scenario = ctrl.scenario
    name = _name(ctrl, args.name)
    files: list[str] = []
    scales = calibrate(ctrl, scenario, **overrides) if precision in ("q15", "int8") else None
    if fmt == "c":
        code = generate_c(ctrl, name, precision, delay, scales, note=scales_note(scales or {}))
        files = [p.name for p in write_c(code, out)]
    else:
        from gimbal_gym.export.onnx import onnx_bytes, write_onnx

        data = onnx_bytes(ctrl, delay)
        files = [write_onnx(data, out, name).name]
    record: dict[str, Any] = {
        "command": "gimbal-gym " + shlex.join(args.argv),
        "gimbal_gym": __version__,
        "policy": args.policy,
        "label": ctrl.label,
        "scenario": str(scenario),
        "format": fmt,
        "precision": precision,
        "delay": delay,
        "files": files,
        "params": getattr(ctrl, "params", None),
        "full_scales": scales,
    }
    (out / "export.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {', '.join(str(out / f) for f in files)}, export.json")
    if not args.check:
        return 0
    exported: Any
    replayed: Any
    if fmt == "c":
        lib = compile_c(code)
        opened = compile_c(generate_c(ctrl, name, precision, 0, scales, command_from_obs=True))
        exported, replayed = lib.policy, opened.policy
    else:
        from gimbal_gym.export.onnx import OnnxPolicy

        def exported(n: int) -> Any:
            return OnnxPolicy(data, n)

        def replayed(n: int) -> Any:
            return OnnxPolicy(data, n, command_from_obs=True)

    if delay:
        print("--delay 1 changes the controller on purpose: parity is not checked")
        return 0
    report = check(
        ctrl,
        exported,
        replayed,
        scenario,
        evaluate_figures,
        num_envs=args.num_envs,
        open_loop_envs=args.open_loop_envs,
        seed=args.seed,
        **overrides,
    )
    key = "onnx" if fmt == "onnx" else precision
    ok = _print_report(report, key, open_loop_tolerance(ctrl, key))
    (out / "parity.json").write_text(
        json.dumps({**report.__dict__, "passed": ok}, indent=2, default=_json) + "\n",
        encoding="utf-8",
    )
    return 0 if ok or key not in OPEN_LOOP_TOLERANCE else 1


def _json(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))


def _print_report(r: Report, key: str, open_tol: float) -> bool:
    ok = r.open_loop_max_abs <= open_tol and r.closed_loop_max_relative <= CLOSED_LOOP_TOLERANCE
    print(
        f"open loop: {r.open_loop_observations} observations, max abs difference "
        f"{r.open_loop_max_abs:.3g} (tolerance {open_tol:g})"
    )
    print(
        f"closed loop: {r.closed_loop_instances} instances, {len(r.original)} figures, max "
        f"relative difference {r.closed_loop_max_relative:.3g} "
        f"({r.closed_loop_worst_figure or '-'}; tolerance {CLOSED_LOOP_TOLERANCE:g})"
    )
    if key in OPEN_LOOP_TOLERANCE:
        print("parity: " + ("passed" if ok else "FAILED"))
    else:
        print(f"parity: not expected at {key} (quantized); the figures are in parity.json")
    return ok


def add_export(subparsers: Any) -> None:
    """``gimbal-gym export``: the parser and its handler."""
    p = subparsers.add_parser(
        "export",
        help="export a controller (pid, adrc, pid-ff, ppc, sb3:PATH) to C99 or ONNX",
        description="Write a controller as one C99 header and source (or an ONNX graph for "
        "an sb3 MLP), with its tuned gains or weights baked in; --check measures its open- "
        "and closed-loop parity with the original in the simulator.",
    )
    p.add_argument("--policy", required=True, help="ppc, pid, adrc, pid-ff or sb3:PATH")
    p.add_argument("--format", default="c", help="c or onnx (default c)")
    p.add_argument("--precision", default="f32", help="f64, f32, q15 or int8 (default f32)")
    p.add_argument("--delay", type=int, default=0, help="computation delay, 0 or 1 periods")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--name", default=None, help="C identifier prefix (default gg_<policy>)")
    p.add_argument(
        "--scenario",
        default=None,
        help="the task whose u_max, period and envelope the controller adopts and on which "
        "it is checked (default: an agent's training task, else paper-step-dr)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override (repeatable)",
    )
    p.add_argument("--check", action="store_true", help="compile and measure parity")
    p.add_argument("--num-envs", type=positive_int, default=1000, help="closed-loop instances")
    p.add_argument(
        "--open-loop-envs",
        type=positive_int,
        default=20,
        help="instances whose observations the open-loop check replays (20 x 5000 = 1e5)",
    )
    p.add_argument("--seed", type=int, default=0, help="first seed (instance i: seed + i)")

    def handler(args: argparse.Namespace) -> int:
        return run_export(args)

    p.set_defaults(handler=handler)
