"""``gimbal-gym response``'s report: the curves as ``response.json`` records them and the
isolation and margins tables."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gimbal_gym import response

__all__ = ["curves", "isolation_table", "margins_table"]


def curves(r: response.Response) -> dict[str, Any]:
    s = response.summarize(r)
    out: dict[str, Any] = {
        "frequency_hz": r.frequency.tolist(),
        "amplitude": r.amplitude.tolist(),
        "seconds": round(r.seconds, 2),
        **{k: _finite(v) for k, v in s.items()},
    }
    if r.kind == "loop":
        out["margins"] = _margins(r)
    if r.kind == "tracking":
        out["bandwidth"] = [
            dict(
                zip(
                    ("bandwidth_hz", "peak_db", "peak_hz"),
                    response.tracking_bandwidth(r.frequency, s["mean_db"][:, m]),
                    strict=True,
                )
            )
            for m in range(r.amplitude.size)
        ]
    return out


def _finite(values: np.ndarray) -> Any:
    """Values rounded to 4 decimals as lists, a non-finite value (an axis stuck by
    friction responds exactly 0: -inf dB) as None (JSON has no infinity)."""
    v = np.round(values, 4).astype(object)
    v[~np.isfinite(values)] = None
    return v.tolist()


def _margins(r: response.Response) -> list[dict[str, float]]:
    """Per amplitude: median and worst over (plant, axis) of each margin figure."""
    rows = []
    for m in range(r.amplitude.size):
        each = [
            response.margins(r.frequency, r.value[:, m, p, a])
            for p in range(r.plants)
            for a in range(2)
        ]
        row: dict[str, float] = {}
        for key in each[0]:
            v = np.array([e[key] for e in each])
            row[key + "_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan
            worst = np.nanmin(v) if np.isfinite(v).any() else math.nan
            row[key + "_worst"] = float(worst)
        rows.append(row)
    return rows


def _nearest(freq: np.ndarray, f: float) -> int:
    return int(np.argmin(np.abs(np.log(freq / f))))


def isolation_table(results: dict[str, dict[str, response.Response]], at: Sequence[float]) -> str:
    """Markdown: isolation degree (mean, worst) and mean |LOS/w| per policy, amplitude and
    table frequency (the nearest sweep frequency)."""
    first = next(k["isolation"] for k in results.values() if "isolation" in k)
    shown = [first.frequency[_nearest(first.frequency, f)] for f in at]
    lines = [
        "Isolation degree 100 (1 - |LOS/w|) %, mean and worst over plants and axes, and "
        "the mean |LOS/w|, at the sweep frequencies nearest the table's.",
        "",
        "| policy | amplitude (rad/s) | "
        + " | ".join(f"{f:.3g} Hz: mean % / worst % / mean dB" for f in shown)
        + " |",
        "|---|---|" + "---|" * len(at),
    ]
    for label, kinds in results.items():
        r = kinds.get("isolation")
        if r is None:
            continue
        s = response.summarize(r)
        for m, amplitude in enumerate(r.amplitude):
            cells = []
            for f in at:
                i = _nearest(r.frequency, f)
                cells.append(
                    f"{s['mean_percent'][i, m]:.1f} / {s['worst_percent'][i, m]:.1f} / "
                    f"{s['mean_db'][i, m]:.1f}"
                )
            lines.append(f"| {label} | {amplitude:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def margins_table(results: dict[str, dict[str, response.Response]]) -> str:
    """Markdown: margins (median / worst over plants and axes) and tracking bandwidth."""
    lines = [
        "Loop gain at the plant input by injection: median / least over plants and axes. "
        "Tracking of the mean response: -3 dB bandwidth (first crossing; nan: none in the "
        "sweep) and resonance peak.",
        "",
        "| policy | injection (V) | gain crossover (Hz) | phase margin (deg) | "
        "phase crossover (Hz) | gain margin (dB) |",
        "|---|---|---|---|---|---|",
    ]
    fmt = "{:.1f}"
    for label, kinds in results.items():
        r = kinds.get("loop")
        if r is None:
            continue
        for m, row in enumerate(_margins(r)):
            cells = [
                f"{fmt.format(row[k + '_median'])} / {fmt.format(row[k + '_worst'])}"
                for k in (
                    "gain_crossover_hz",
                    "phase_margin_deg",
                    "phase_crossover_hz",
                    "gain_margin_db",
                )
            ]
            lines.append(f"| {label} | {r.amplitude[m]:g} | " + " | ".join(cells) + " |")
    if any("tracking" in k for k in results.values()):
        lines += [
            "",
            "| policy | amplitude (rad/s) | -3 dB bandwidth (Hz) | resonance peak (dB at Hz) |",
            "|---|---|---|---|",
        ]
    for label, kinds in results.items():
        r = kinds.get("tracking")
        if r is None:
            continue
        s = response.summarize(r)
        for m, amplitude in enumerate(r.amplitude):
            bw, peak, at = response.tracking_bandwidth(r.frequency, s["mean_db"][:, m])
            lines.append(f"| {label} | {amplitude:g} | {bw:.1f} | {peak:+.2f} at {at:.3g} |")
    return "\n".join(lines)
