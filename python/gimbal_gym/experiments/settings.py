"""Settings shared by ``gimbal-gym train``, ``evaluate`` and ``sweep``, checked before any
work starts: scenario overrides given as ``KEY=VALUE`` text, the scenario they make, and
output directories.

A value is read as a TOML value (``0.5``, ``3``, ``true``, ``"tracking"``, ``{min = 1, max =
5}``); text that is not valid TOML is taken as a plain string (``reward=tracking``).
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from gimbal_gym.envs import new_env_batch
from gimbal_gym.errors import SettingsError

__all__ = [
    "SettingsError",
    "check_output_dir",
    "check_scenario",
    "parse_assignment",
    "parse_overrides",
    "parse_value",
    "write_atomic",
]


def parse_value(text: str) -> Any:
    """``text`` as a TOML value (number, bool, string, inline table), else as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str, what: str = "override") -> tuple[str, str]:
    """Splits ``KEY=VALUE`` into its key and value text.

    Raises:
        SettingsError: no ``=``, or an empty key or value.
    """
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
        raise SettingsError(f"{what} {text!r}: expected KEY=VALUE, e.g. perturbation=0.3")
    return key, value


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["perturbation=0.3", "reward=tracking"]`` -> ``{"perturbation": 0.3, ...}``.

    Raises:
        SettingsError: a malformed item or a key given twice.
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, value = parse_assignment(item)
        if key in overrides:
            raise SettingsError(f"override {key!r} is given twice")
        overrides[key] = parse_value(value)
    return overrides


def check_scenario(
    scenario: str | os.PathLike[str], overrides: Mapping[str, Any]
) -> tuple[dict[str, Any], int]:
    """The scenario in effect (a dict, as ``env.unwrapped.scenario``) for ``scenario`` with
    ``overrides`` and its observation size, built once on one instance so that a bad name,
    key or value fails here.

    Raises:
        UnknownNameError: an unknown scenario name or key (the message lists the valid ones).
        ScenarioError: a value out of range or of the wrong type.
    """
    batch = new_env_batch(
        scenario, overrides, num_envs=1, num_threads=1, autoreset="same_step", seed=0
    )
    return dict(batch.scenario), int(batch.obs_dim)


def check_output_dir(path: str | os.PathLike[str]) -> Path:
    """Creates ``path`` (and its parents) if needed and checks that a file can be written
    there; returns it as a Path.

    Raises:
        SettingsError: it is a file, or it cannot be created or written.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise SettingsError(f"output directory {os.fspath(out)!r} is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-check-"):
            pass
    except OSError as e:
        raise SettingsError(
            f"output directory {os.fspath(out)!r} cannot be written: {e.strerror or e}"
        ) from e
    return out


def write_atomic(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` through a temporary file in the same directory and
    ``os.replace``, so a reader sees the old file or the whole new one, never a part."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file 0600; an output gets the mode open() would give it
        # (0644 under the usual umask 022), like every other file the commands write.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
