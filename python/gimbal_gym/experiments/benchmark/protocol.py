"""The benchmark's protocol: the algorithm and variant names, the disjoint training,
validation and evaluation seeds, the hyperparameter file, a run's settings, the evaluation
of a policy and of the reference controllers, and the normalized score."""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.experiments.settings import SettingsError, check_scenario
from gimbal_gym.sbx_learners import SBX_ALGOS
from gimbal_gym.seeds import SEED_RANGES

#: ``--algo`` names and the class each trains.
ALGOS = (
    "ppo",
    "sac",
    "td3",
    "recurrent-ppo",
    "tqc",
    "crossq",
    "ppo-lagrangian",
    "ppo-pid-lagrangian",
    "cma-es",
    "ars",
    # SBX's JAX versions of ppo, sac, td3, tqc and crossq (the [sbx] extra).
    *SBX_ALGOS,
)
#: The algorithms under a cost constraint (``--cost-limit``).
LAGRANGIANS = ("ppo-lagrangian", "ppo-pid-lagrangian")
#: The policy searches over the Rust MLP's weights (:mod:`gimbal_gym.search`), no torch.
SEARCH_ALGOS = ("cma-es", "ars")
#: ``--variant`` names: scenario overrides on top of the task.
VARIANTS: dict[str, dict[str, Any]] = {
    "plain": {},
    "residual": {"residual": "pid", "residual_scale": 0.1},
    "residual-integral": {"residual": "pid", "residual_scale": 0.1, "integral_error": True},
    "increment": {"action_mode": "increment"},
    # 0.3 u_max = +-3 V of authority over the tuned ADRC (the residual variant gives its
    # PID +-1 V).
    "residual-adrc": {"residual": "adrc", "residual_scale": 0.3},
    # residual-adrc with what the observation lacks at a zero crossing: the relative rate
    # x1 + w (where the friction acts), the ADRC observer's states (its estimate of the
    # total disturbance, friction included) and 4 past steps. 4 ms of history shows the
    # onset of a stick before the error can leave the 0.03 rad/s envelope (about 6.5 ms
    # into one) and spans several settling times of the tuned observer (its error
    # decays by exp(-omega_o dt) per step, far below 1 at the tuned omega_o), while the
    # observation stays small (15 + 2 + 6 + 4 x 14 = 79 values).
    "residual-adrc-obs": {
        "residual": "adrc",
        "residual_scale": 0.3,
        "relative_rate": True,
        "adrc_states": True,
        "history": 4,
    },
    # The same observation for an agent without a classical controller under it (the
    # ADRC states then come from an observer beside the task).
    "plain-obs": {"relative_rate": True, "adrc_states": True, "history": 4},
}
#: Budget checkpoints per run besides the start (``--checkpoints``): at k / CHECKPOINTS
#: of the budget, k = 1..CHECKPOINTS (:mod:`gimbal_gym.experiments.benchmark.budget`).
CHECKPOINTS = 8
#: Instances per training run unless ``--num-envs`` says otherwise; a run of another
#: size is named and tabulated apart (``RunSpec.name``, ``RunSpec.label``).
DEFAULT_NUM_ENVS = 16
#: Instance seeds of training run s: s * TRAIN_SEED_STRIDE + i, i < num_envs <= stride.
TRAIN_SEED_STRIDE = 2**16
#: Training seeds s must be below this, so every training instance seed is in the
#: training range (< 2**31).
MAX_TRAIN_SEED = SEED_RANGES["train"].end // TRAIN_SEED_STRIDE
#: First instance seed of the validation set (model selection only) and its size (or
#: the evaluation's, if that is smaller).
VALIDATION_SEED_BASE = SEED_RANGES["validation"].first
VALIDATION_INSTANCES = 200
#: First instance seed of the held-out evaluation set.
EVAL_SEED_BASE = SEED_RANGES["benchmark"].first
EVAL_INSTANCES = 1000
HYPERPARAMETERS_PATH = Path(__file__).resolve().parents[2] / "hyperparameters.toml"
REFERENCES = ("zero", "pid", "adrc", "pid-ff")
#: Their rows in the tables: the zero action and PID anchor the score, the other tuned
#: classical controllers are what a learned one has to beat.
REFERENCE_LABELS = {
    "zero": "zero action",
    "pid": "PID (tuned)",
    "adrc": "ADRC (tuned)",
    "pid-ff": "PID-FF (tuned)",
}
#: Bootstrap resamples of every confidence interval (rliable's default).
BOOTSTRAP_REPS = 50_000
#: The figures each evaluation reports (means over instances and axes).
FIGURES = ("late_breach_rate", "rmse", "rms_voltage")


def training_seeds(seed: int, num_envs: int) -> NDArray[np.uint64]:
    """Instance seeds of training run ``seed`` (the batch's seed and the algorithm's).

    Raises:
        SettingsError: ``seed`` outside [0, MAX_TRAIN_SEED) or ``num_envs`` outside
            [1, TRAIN_SEED_STRIDE]: then the ranges could overlap.
    """
    if not 0 <= seed < MAX_TRAIN_SEED:
        raise SettingsError(f"training seed must be in [0, {MAX_TRAIN_SEED}), got {seed}")
    if not 1 <= num_envs <= TRAIN_SEED_STRIDE:
        raise SettingsError(f"num_envs must be in [1, {TRAIN_SEED_STRIDE}], got {num_envs}")
    first = seed * TRAIN_SEED_STRIDE
    return np.arange(first, first + num_envs, dtype=np.uint64)


def evaluation_seeds(count: int = EVAL_INSTANCES, base: int = EVAL_SEED_BASE) -> NDArray[np.uint64]:
    """Instance seeds of the held-out evaluation (or, with VALIDATION_SEED_BASE, validation) set."""
    return np.arange(base, base + count, dtype=np.uint64)


def hyperparameters(
    algo: str, num_envs: int = DEFAULT_NUM_ENVS, path: Path = HYPERPARAMETERS_PATH
) -> dict[str, Any]:
    """The ``[algo]`` table of the hyperparameter file, with the values of its
    ``[batch.NUM_ENVS.algo]`` table (the settings scaled for that batch) in their place
    where the file has one."""
    with open(path, "rb") as f:
        table = tomllib.load(f)
    if algo not in table or algo == "batch":
        raise SettingsError(f"{path}: no [{algo}] table")
    scaled = table.get("batch", {}).get(str(num_envs), {}).get(algo, {})
    return {**table[algo], **scaled}


@dataclass(frozen=True)
class RunSpec:
    """One training run."""

    task: str
    algo: str
    variant: str
    seed: int
    timesteps: int
    num_envs: int
    cost_limit: float | None

    @property
    def name(self) -> str:
        return run_name(asdict(self))

    @property
    def label(self) -> str:
        """The algorithm as the tables name it: with its batch size where not the default."""
        return run_label(self.algo, self.num_envs)

    @property
    def overrides(self) -> dict[str, Any]:
        return dict(VARIANTS[self.variant])

    def meta(self) -> dict[str, Any]:
        """What decides the run's result (a stored run with other meta is redone)."""
        return {
            **asdict(self),
            "hyperparameters": hyperparameters(self.algo, self.num_envs),
            "overrides": self.overrides,
            "eval_seeds": [EVAL_SEED_BASE, EVAL_INSTANCES],
            "validation_seeds": [VALIDATION_SEED_BASE, VALIDATION_INSTANCES],
        }


@dataclass
class BenchmarkConfig:
    """What ``gimbal-gym benchmark`` does (see the module docs)."""

    tasks: list[str]
    algos: list[str]
    variants: list[str]
    seeds: int
    timesteps: int
    out: Path
    first_seed: int = 0
    num_envs: int = 16
    cost_limit: float | None = None
    eval_instances: int = EVAL_INSTANCES
    backend: str = "local"
    ray_address: str | None = None
    plots: bool = True
    #: Bootstrap resamples of the results' confidence intervals.
    bootstrap_reps: int = BOOTSTRAP_REPS
    command: str = "gimbal-gym benchmark"
    #: Budget checkpoints per run (0: none).
    checkpoints: int = CHECKPOINTS
    #: Your own controllers (``python:MODULE:NAME``, ``python:FILE.py:NAME``), evaluated
    #: by the protocol beside the reference rows.
    policies: tuple[str, ...] = ()


def run_name(meta: Mapping[str, Any]) -> str:
    """The directory name of the run that ``meta`` (a run record's) describes:
    ``TASK__ALGO__VARIANT__sSEED``, then ``__nNUM_ENVS`` where not the default."""
    size = "" if meta["num_envs"] == DEFAULT_NUM_ENVS else f"__n{meta['num_envs']}"
    return f"{meta['task']}__{meta['algo']}__{meta['variant']}__s{meta['seed']}{size}"


def run_label(algo: str, num_envs: int) -> str:
    """``algo``, or ``algo x1024`` for a run of 1024 instances (not the default)."""
    return algo if num_envs == DEFAULT_NUM_ENVS else f"{algo} x{num_envs}"


def evaluate_policy(
    policy: Callable[[NDArray[np.float32]], Any],
    task: str,
    overrides: Mapping[str, Any],
    eval_instances: int,
) -> dict[str, Any]:
    """One episode of ``policy`` on each evaluation instance and, in the same batch (the
    instances are independent), each validation instance: per set, the mean episode
    return J under the task's reward and the primary figures (means over instances and
    axes). The validation figures are under ``"validation"``."""
    validation = min(VALIDATION_INSTANCES, eval_instances)
    seeds = np.concatenate(
        [evaluation_seeds(eval_instances), evaluation_seeds(validation, VALIDATION_SEED_BASE)]
    )
    sets = [slice(0, eval_instances), slice(eval_instances, None)]
    held_out, selection = _figures(policy, task, overrides, seeds, sets)
    return {**held_out, "validation": selection}


def validation_figures(
    policy: Callable[[NDArray[np.float32]], Any],
    task: str,
    overrides: Mapping[str, Any],
    eval_instances: int,
) -> dict[str, Any]:
    """:func:`evaluate_policy`'s validation figures alone (the same instances): what a
    budget checkpoint measures, never the held-out set."""
    validation = min(VALIDATION_INSTANCES, eval_instances)
    seeds = evaluation_seeds(validation, VALIDATION_SEED_BASE)
    return _figures(policy, task, overrides, seeds, [slice(None)])[0]


def _figures(
    policy: Callable[[NDArray[np.float32]], Any],
    task: str,
    overrides: Mapping[str, Any],
    seeds: NDArray[np.uint64],
    sets: list[slice],
) -> list[dict[str, Any]]:
    """One episode of ``policy`` on each of ``seeds`` in one batch; per slice of
    ``sets``, the mean episode return J and the primary figures."""
    from gimbal_gym.agents import SIGNALS
    from gimbal_gym.experiments.stats import instance_metrics
    from gimbal_gym.policies import python_rollout

    returns = np.zeros(len(seeds))
    rollout = python_rollout(
        policy,
        task,
        seeds=seeds,
        num_threads=1,
        episode_return=returns,
        fields=SIGNALS,
        **overrides,
    )
    values = instance_metrics(rollout)

    def figures(rows: slice) -> dict[str, Any]:
        result: dict[str, Any] = {"J": float(returns[rows].mean()), "instances": len(returns[rows])}
        for key in FIGURES:
            result[key] = float(np.mean(values[key][rows]))
        late = values["late_breach_rate"][rows]
        result["breach_free_fraction"] = float(np.mean(np.all(late == 0, axis=1)))
        return result

    return [figures(rows) for rows in sets]


def _reference_policy(
    name: str, dt: float, task: str | None = None
) -> Callable[[NDArray[np.float32]], Any]:
    """A reference row's policy, with the gains tuned for ``task`` where it has its own."""
    if name == "zero":
        return lambda obs: np.zeros((len(obs), 2), dtype=np.float32)
    from gimbal_gym.policies import ADRC, PID, PIDFF, task_of

    cls = {"pid": PID, "adrc": ADRC, "pid-ff": PIDFF}[name]
    return cls(dt=dt, task=None if task is None else task_of(task))


def reference_record(task: str, instances: int) -> dict[str, Any]:
    """The reference controllers on the task's evaluation and validation instances."""
    scenario, _ = check_scenario(task, {})
    record: dict[str, Any] = {"task": task, "scenario_in_effect": scenario}
    for name in REFERENCES:
        policy = _reference_policy(name, float(scenario["dt"]), task)
        # PID-FF reads the privileged carrier rate; the plants and seeds stay the same.
        overrides = getattr(policy, "scenario_overrides", {})
        record[name] = evaluate_policy(policy, task, overrides, instances)
    return record


def normalized_score(j: float, reference: Mapping[str, Any]) -> float:
    """(J - J_zero) / (J_PID - J_zero)."""
    zero, pid = reference["zero"]["J"], reference["pid"]["J"]
    return (j - zero) / (pid - zero)
