"""The seed ranges of every command, in one table, so that training and evaluation never meet.

Every draw of an episode (plant multipliers, disturbance, reference timing, gyro bias) is
keyed by its instance's seed and the episode's index, and a batch seeds its instance i
with ``seed + i``; so a command that runs ``n`` instances from seed ``s`` (any number of
episodes each) uses the instance seeds ``s .. s + n - 1``, and two commands share an
episode only if their instance seed ranges meet. Each range below is where a command's
default seed starts and how far its instances may reach before the next range begins
(docs/benchmark.md, "Seeds", prints the table).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_SEEDS", "SEED_RANGES", "SeedRange", "instance_range"]


@dataclass(frozen=True)
class SeedRange:
    """Instance seeds ``first .. end - 1`` and what uses them."""

    first: int
    end: int
    used_for: str

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.first <= seed < self.end


#: The ranges, by name. ``train`` holds every training instance: ``gimbal-gym train``
#: (default seed 0, instances 0 .. num_envs - 1), the benchmark's training runs
#: (s * 2**16 + i < 2**31) and the gain tuning's plants (1 000 000 + d).
SEED_RANGES: dict[str, SeedRange] = {
    "train": SeedRange(
        0,
        2**31,
        "`gimbal-gym train`, the benchmark's training runs (s * 2^16 + i), "
        "`benchmarks/tune.py`'s plants (1 000 000 + d)",
    ),
    "validation": SeedRange(
        2**39, 2**39 + 2**20, "the benchmark's model selection (2^39 + i, i < 200)"
    ),
    "benchmark": SeedRange(
        2**40, 2**40 + 2**20, "the benchmark's reported figures (2^40 + i, i < 1000)"
    ),
    "evaluate": SeedRange(
        2**41, 2**41 + 2**32, "`gimbal-gym evaluate` (and `rollout` commands that take its seeds)"
    ),
    "sweep": SeedRange(2**42, 2**42 + 2**32, "`gimbal-gym sweep`"),
}

#: The default ``--seed`` of each command: the first seed of its range.
DEFAULT_SEEDS: dict[str, int] = {
    "train": SEED_RANGES["train"].first,
    "evaluate": SEED_RANGES["evaluate"].first,
    "sweep": SEED_RANGES["sweep"].first,
}


def instance_range(seed: int, instances: int) -> range:
    """The instance seeds of ``instances`` instances from ``seed`` (``seed + i``)."""
    return range(seed, seed + instances)
