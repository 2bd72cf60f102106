"""The Makefile's set-up: `make demo` installs only the demo's packages (no torch, Ray or
other heavy tools), `make test` all of them; each requirements file pins every package."""

import re
import subprocess

import pytest

from conftest import ROOT

HEAVY = {"torch", "ray", "torchrl", "tensordict", "skrl", "stable-baselines3", "envpool"}


def dry_run(target, tmp_path):
    """The commands `make TARGET` would run for a venv that does not exist yet."""
    done = subprocess.run(
        ["make", "-n", target, f"VENV={tmp_path / 'venv'}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def pins(name):
    """Package name -> version of a requirements file, following its `-r` includes."""
    found = {}
    for line in (ROOT / name).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line.startswith("-r "):
            found.update(pins(line[3:].strip()))
        elif line:
            package, version = re.fullmatch(r"([A-Za-z0-9_.-]+)==(\S+)", line).groups()
            found[package.lower()] = version
    return found


@pytest.mark.parametrize("target", ["demo", "dev"])
def test_demo_installs_only_the_demo_packages(target, tmp_path):
    commands = dry_run(target, tmp_path)
    assert "-r requirements-demo.txt" in commands
    assert "requirements-dev.txt" not in commands
    assert not HEAVY & set(pins("requirements-demo.txt"))


def test_test_installs_every_tool(tmp_path):
    commands = dry_run("test", tmp_path)
    assert "-r requirements-demo.txt" in commands and "-r requirements-dev.txt" in commands
    assert set(pins("requirements-dev.txt")) >= HEAVY
    # The dev file pins each demo package once, through its include.
    demo = pins("requirements-demo.txt")
    assert {k: pins("requirements-dev.txt")[k] for k in demo} == demo
