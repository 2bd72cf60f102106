"""What the subcommands share: argument types, the check for optional packages, the
progress bar and the matplotlib set-up."""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Callable
from typing import Any

from gimbal_gym.cli.settings import SettingsError


def require(what: str, extra: str, *modules: str, instead: str = "") -> None:
    """Raises SettingsError, before any work, when a module ``what`` needs is missing,
    naming the modules and the pyproject extra that installs them (e.g. "gimbal-gym
    reproduce needs matplotlib: pip install 'gimbal-gym[reproduce]' (or --no-plots)")."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        alternative = f" (or {instead})" if instead else ""
        raise SettingsError(
            f"{what} needs {' and '.join(missing)}: pip install 'gimbal-gym[{extra}]'{alternative}"
        )


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def progress_bar(show: bool) -> Callable[..., Any] | None:
    """``tqdm.tqdm`` (the ``progress`` argument of the commands' ``run``), or None when
    ``show`` is false (``--no-progress``)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend: the commands write PNG files and never open
    a window (they run on headless machines and Ray workers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
