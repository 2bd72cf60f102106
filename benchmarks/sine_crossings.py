"""Where the classical controllers leave the envelope on ``paper-sine-dr``: at the zero
crossings of the bearing's relative rate.

    python benchmarks/sine_crossings.py [--num-envs 1000] [--out docs/evaluate/sine-crossings]

Runs PID, ADRC and PID-FF (the tuned defaults of ``default_gains.toml``) on the same
``paper-sine-dr`` instances (seeds 0 .. num_envs - 1) and writes ``crossings.png``: the
normalized error e1 / (delta1 h1(t)) over instances and axes (median and 5-95 % band, the
envelope at +-1) with the zero crossings of x_d + w = sin(pi t) + cos(3 t), the relative
rate of a tracking axis, marked; and ``crossings.md``: per controller the breach rate after
0.5 s (mean / worst instance), the share of those breaches within 20 ms after a crossing,
and the RMS voltage (mean over instances and axes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gimbal_gym import provenance
from gimbal_gym.figures import pyplot
from gimbal_gym.policies import ADRC, PID, PIDFF, rollout

SCENARIO = "paper-sine-dr"
#: A breach counts as at a crossing when it falls within this time after one, s.
NEAR = 0.05


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=Path("docs/evaluate/sine-crossings"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    plt = pyplot()
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(13, 4), gridspec_kw={"width_ratios": [2, 1]})
    rows = []
    crossings: np.ndarray = np.array([])
    for i, policy in enumerate((PID(), ADRC(), PIDFF())):
        run = rollout(
            policy,
            SCENARIO,
            num_envs=args.num_envs,
            seed=0,
            fields=("reference", "carrier_rate", "normalized_error", "breach", "voltage"),
        )
        t = run.time[:, 0]
        v_d = run.reference[:, 0, 0] + run.carrier_rate[:, 0, 0]
        crossings = t[1:][np.sign(v_d[1:]) != np.sign(v_d[:-1])]
        late = t >= 0.5
        breach = run.breach[late]
        rate = breach.mean(axis=0)
        since = t[late][:, None] - crossings[None, :]
        near = ((since >= 0) & (since < NEAR)).any(axis=1)
        share = breach[near].sum() / max(breach.sum(), 1)
        rms = float(np.sqrt(np.mean(np.square(run.voltage), axis=0)).mean())
        rows.append((policy.label, rate.mean(), rate.max(), share, rms))
        nu = run.normalized_error.reshape(run.steps, -1)
        p5, p50, p95 = np.percentile(nu, [5, 50, 95], axis=1)
        for a in (ax, zoom):
            a.fill_between(t, p5, p95, color=f"C{i}", alpha=0.25, linewidth=0)
            a.plot(t, p50, color=f"C{i}", linewidth=0.8, label=f"{policy.label} median, 5-95 %")
    first = crossings[0]
    for a in (ax, zoom):
        for c in crossings:
            a.axvline(c, color="grey", linewidth=0.6, linestyle=":")
        a.axhline(1.0, color="C3", linewidth=1.0, label="envelope")
        a.axhline(-1.0, color="C3", linewidth=1.0)
        a.set_ylim(-4, 4)
    ax.set_xlim(0.5, run.time[-1, 0])
    zoom.set_xlim(first - 0.02, first + 0.08)
    ax.set_xlabel("t (s); dotted: zero crossings of x_d + w")
    zoom.set_xlabel(f"t (s), around the first crossing ({first:.3f} s)")
    ax.set_ylabel("e1 / (delta1 h1(t))")
    ax.set_title(f"{SCENARIO}: {args.num_envs} instances x 2 axes", fontsize=10)
    zoom.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "crossings.png", dpi=90)
    lines = [
        provenance.line(f"python benchmarks/sine_crossings.py --num-envs {args.num_envs}")
        + f" On `{SCENARIO}` (seeds 0..{args.num_envs - 1}, tuned default gains).",
        "",
        "| policy | breach rate after 0.5 s, mean / worst | share of those within "
        f"{NEAR * 1e3:g} ms after a zero crossing of x_d + w | RMS voltage, V |",
        "|---|---|---|---|",
        *(f"| {n} | {m:.4f} / {w:.4f} | {s:.3f} | {r:.3f} |" for n, m, w, s, r in rows),
        "",
        "Zero crossings of x_d + w: " + ", ".join(f"{c:.3f}" for c in crossings) + " s.",
        "",
        "![crossings.png](crossings.png)",
        "",
    ]
    (args.out / "crossings.md").write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines[:-3]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
