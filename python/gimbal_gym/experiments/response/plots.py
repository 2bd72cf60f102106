"""``gimbal-gym response``'s figures: Bode-style curves and the amplitude dependence."""

from __future__ import annotations

import math
from pathlib import Path

from gimbal_gym import response
from gimbal_gym.figures import pyplot

__all__ = ["plot_amplitude", "plot_bode"]


def plot_bode(results: dict[str, dict[str, response.Response]], kind: str, path: Path) -> None:
    """Magnitude and phase against frequency, a column per amplitude, every policy
    overlaid: the mean over plants and axes, and a band from the best to the worst."""
    plt = pyplot()
    first = next(k[kind] for k in results.values() if kind in k)
    cols = first.amplitude.size
    fig, axes = plt.subplots(2, cols, figsize=(4.2 * cols, 6), sharex=True, squeeze=False)
    unit = "V" if kind == "loop" else "rad/s"
    for label, kinds in results.items():
        r = kinds.get(kind)
        if r is None:
            continue
        s = response.summarize(r)
        for m in range(cols):
            (line,) = axes[0, m].semilogx(r.frequency, s["mean_db"][:, m], label=label)
            axes[0, m].fill_between(
                r.frequency,
                s["best_db"][:, m],
                s["worst_db"][:, m],
                alpha=0.2,
                color=line.get_color(),
            )
            axes[1, m].semilogx(r.frequency, s["phase_deg"][:, m], color=line.get_color())
            axes[1, m].fill_between(
                r.frequency,
                s["phase_min_deg"][:, m],
                s["phase_max_deg"][:, m],
                alpha=0.15,
                color=line.get_color(),
            )
            axes[0, m].set_title(f"amplitude {r.amplitude[m]:g} {unit}")
    ylabel = {
        "isolation": "|LOS rate / carrier rate| (dB)",
        "tracking": "|x1 / x_d| (dB)",
        "loop": "|L| at plant input (dB)",
    }[kind]
    for m in range(cols):
        axes[0, m].set_ylabel(ylabel)
        axes[1, m].set_ylabel("phase (deg)")
        axes[1, m].set_xlabel("frequency (Hz)")
        for ax in axes[:, m]:
            ax.grid(True, which="both", alpha=0.3)
        if kind == "isolation":
            axes[0, m].axhline(20 * math.log10(0.05), color="k", ls=":", lw=1)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{kind}: mean over plants and axes, band best to worst plant")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_amplitude(results: dict[str, dict[str, response.Response]], path: Path) -> None:
    """Isolation degree and tracking magnitude against amplitude at fixed frequencies."""
    plt = pyplot()
    kinds = [k for k in ("isolation", "tracking") if any(k in v for v in results.values())]
    first = next(iter(results.values()))[kinds[0]]
    cols = first.frequency.size
    fig, axes = plt.subplots(len(kinds), cols, figsize=(4 * cols, 3.3 * len(kinds)), squeeze=False)
    for label, by in results.items():
        for row, kind in enumerate(kinds):
            r = by[kind]
            s = response.summarize(r)
            for i in range(r.frequency.size):
                ax = axes[row, i]
                y = s["mean_percent"][i] if kind == "isolation" else s["mean_db"][i]
                lo = s["worst_percent"][i] if kind == "isolation" else s["best_db"][i]
                hi = (
                    (100 - 100 * 10 ** (s["best_db"][i] / 20))
                    if kind == "isolation"
                    else s["worst_db"][i]
                )
                (line,) = ax.semilogx(r.amplitude, y, marker="o", ms=3, label=label)
                ax.fill_between(r.amplitude, lo, hi, alpha=0.2, color=line.get_color())
                ax.set_title(f"{kind} at {r.frequency[i]:g} Hz")
                ax.set_xlabel("amplitude (rad/s)")
                ax.set_ylabel("isolation (%)" if kind == "isolation" else "|x1/x_d| (dB)")
                ax.grid(True, which="both", alpha=0.3)
                if kind == "isolation":
                    ax.axhline(95, color="k", ls=":", lw=1)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
