"""The check for optional packages (an experiment that needs an extra refuses to start,
before any work, with the pip command that installs it) and the progress bar."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Sequence
from typing import Any

from gimbal_gym.errors import SettingsError


def require(what: str, extra: str, *modules: str, instead: str = "") -> None:
    """Raises SettingsError, before any work, when a module ``what`` needs is missing,
    naming the modules and the pyproject extra that installs them (e.g. "gimbal-gym
    reproduce needs matplotlib: pip install 'gimbal-gym[reproduce]' (or --no-plots)")."""
    require_all(what, [(extra, modules, instead)])


def require_all(what: str, needs: Sequence[tuple[str, Sequence[str], str]]) -> None:
    """:func:`require` for several extras at once, ``needs`` = (extra, modules, instead)
    each: one message names every missing module and one pip command every extra they
    need (the alternative ``instead`` only where a single extra is missing)."""
    missing = [
        (extra, [m for m in modules if importlib.util.find_spec(m) is None], instead)
        for extra, modules, instead in needs
    ]
    missing = [m for m in missing if m[1]]
    if missing:
        names = [name for _, modules, _ in missing for name in modules]
        extras = ",".join(dict.fromkeys(extra for extra, _, _ in missing))
        alternative = f" (or {missing[0][2]})" if len(missing) == 1 and missing[0][2] else ""
        raise SettingsError(
            f"{what} needs {' and '.join(names)}: pip install 'gimbal-gym[{extras}]'{alternative}"
        )


def progress_bar(show: bool) -> Callable[..., Any] | None:
    """``tqdm.tqdm`` (the ``progress`` argument of the commands' ``run``), or None when
    ``show`` is false (``--no-progress``)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm
