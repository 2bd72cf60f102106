"""Disjoint default seeds: one table (gimbal_gym.seeds), every command's default in its
own range, and docs/benchmark.md's table the same as the code's."""

from __future__ import annotations

import itertools
import re

from conftest import ROOT
from gimbal_gym.cli.main import build_parser
from gimbal_gym.experiments.benchmark.protocol import (
    EVAL_INSTANCES,
    EVAL_SEED_BASE,
    MAX_TRAIN_SEED,
    TRAIN_SEED_STRIDE,
    VALIDATION_INSTANCES,
    VALIDATION_SEED_BASE,
    evaluation_seeds,
    training_seeds,
)
from gimbal_gym.experiments.evaluate import EvaluateConfig
from gimbal_gym.experiments.sweep import SweepConfig
from gimbal_gym.experiments.train import TrainConfig
from gimbal_gym.seeds import DEFAULT_SEEDS, SEED_RANGES, instance_range
from gimbal_gym.tuning import ROBUST_SEED


def _meet(a: range, b: range) -> bool:
    return a.start < b.stop and b.start < a.stop


def test_the_ranges_are_disjoint():
    ranges = {name: range(r.first, r.end) for name, r in SEED_RANGES.items()}
    for (a, ra), (b, rb) in itertools.combinations(ranges.items(), 2):
        assert not _meet(ra, rb), (a, b)
    assert all(r.end <= 2**64 for r in SEED_RANGES.values())


def _default_seed(command: str) -> int:
    parser = build_parser()
    args = parser.parse_args(
        [command, "--scenario", "paper-step", "--out", "x"]
        + (["--policy", "pid"] if command != "train" else ["--algo", "ppo", "--timesteps", "1"])
        + (["--grid", "perturbation=0"] if command == "sweep" else [])
    )
    return int(args.seed)


def test_every_commands_default_starts_its_own_range():
    for command, config in (
        ("train", TrainConfig),
        ("evaluate", EvaluateConfig),
        ("sweep", SweepConfig),
    ):
        seed = _default_seed(command)
        assert seed == DEFAULT_SEEDS[command] == SEED_RANGES[command].first, command
        assert config.__dataclass_fields__["seed"].default == seed, command


def test_no_default_range_of_train_meets_evaluate_sweep_or_the_benchmark():
    train = SEED_RANGES["train"]
    # gimbal-gym train: instances seed .. seed + num_envs - 1 for any num_envs in the range.
    trained = instance_range(DEFAULT_SEEDS["train"], train.end - DEFAULT_SEEDS["train"])
    # The benchmark's training runs: every seed and batch size it accepts.
    first = training_seeds(0, TRAIN_SEED_STRIDE)
    last = training_seeds(MAX_TRAIN_SEED - 1, TRAIN_SEED_STRIDE)
    assert int(first[0]) in train and int(last[-1]) in train
    assert ROBUST_SEED in train and ROBUST_SEED + 1000 in train  # the tuning's plants
    reported = {
        # evaluate and sweep with their default sizes (1000 instances, 1 episode) and far
        # beyond: their ranges hold 2**32 instances.
        "evaluate": instance_range(DEFAULT_SEEDS["evaluate"], 1000),
        "sweep": instance_range(DEFAULT_SEEDS["sweep"], 1000),
        "benchmark": range(int(evaluation_seeds()[0]), int(evaluation_seeds()[-1]) + 1),
        "validation": range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + VALIDATION_INSTANCES),
    }
    for name, seeds in reported.items():
        r = SEED_RANGES[name]
        assert seeds.start in r and seeds.stop - 1 in r, name
        assert not _meet(trained, seeds), name
        assert not _meet(range(int(first[0]), int(last[-1]) + 1), seeds), name
    assert SEED_RANGES["benchmark"].first == EVAL_SEED_BASE
    assert SEED_RANGES["benchmark"].end - EVAL_SEED_BASE >= EVAL_INSTANCES


def test_the_docs_table_is_the_codes():
    text = (ROOT / "docs" / "benchmark.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| (\w+) \| 2\^(\d+) \.\. 2\^(\d+) \+ 2\^(\d+) - 1 \|", text, re.M)
    rows += [
        (m, "0", "31", None) for m in re.findall(r"^\| (train) \| 0 \.\. 2\^31 - 1 \|", text, re.M)
    ]
    documented = {}
    for name, base, start, size in rows:
        if size is None:
            documented[name] = (0, 2**31)
        else:
            assert base == start, name
            documented[name] = (2 ** int(base), 2 ** int(base) + 2 ** int(size))
    assert documented == {name: (r.first, r.end) for name, r in SEED_RANGES.items()}
