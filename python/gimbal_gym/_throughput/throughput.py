"""``gimbal-gym bench``: environment steps per second of gimbal_gym and its peers, one run.

One step = one instance, both axes, one 1 ms control period (for CartPole: one instance,
one 20 ms step). Every configuration steps pre-generated random actions (64 batches,
cycled) for a fixed wall time per repeat, after a warm-up; the figure is the median of the
repeats. All rows are measured in the same run, one after another; the table says which
machine it was. On a shared host the machine's speed drifts between rows measured minutes
apart, so the configurations that the throughput targets compare (:data:`SIDE_BY_SIDE`) are
measured once more, all alive at once, in turn for several rounds: the ratios of one round
share one moment of the machine.

Rows (the peers of docs/design.md section 6):

* gimbal_gym vector env, ``gym.make_vec(..., vectorization_mode="vector_entry_point")``;
* the same env's ``EnvBatch`` stepped directly (the kernel through one binding call);
* the same with PPC computed in Rust on each step's observation;
* the single env from ``gym.make`` (num_envs 1) and the SB3 ``GimbalSB3VecEnv``;
* :mod:`gimbal_gym._throughput.numpy_gimbal`: the same dynamics in numpy with plain RK4 at 1 ms;
* Gymnasium's numpy CartPole vector env, and SyncVectorEnv over CartPole-v1;
* EnvPool's CartPole-v1 in sync mode with the same thread count;
* the Rust kernels alone (criterion, ``cargo bench -p gimbal-core --bench step``):
  ``EnvBatch::step`` (the task step the Python API calls) and ``Batch::step`` (physics).
  These need a source checkout and cargo; :func:`checkout` finds the checkout.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shutil
import statistics
import subprocess
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import GimbalError, provenance
from gimbal_gym.figures import pyplot

NUM_ENVS = (1, 16, 256, 4096, 16384)
THREADS = (1, 2)
ACTION_BATCHES = 64
SCENARIO = "paper-step"
COUPLED_SCENARIO = "coupled-step-dr"
VECTOR = "gimbal_gym vector env (make_vec)"
KERNEL_CALL = "gimbal_gym EnvBatch.step (the kernel: one binding call, no copies)"
COUPLED = f"gimbal_gym vector env, coupled gimbal ({COUPLED_SCENARIO})"
SINGLE = "gimbal_gym single env (gym.make)"
CARTPOLE_VECTOR = "Gymnasium CartPole vector env (numpy)"
CARTPOLE_SINGLE = "Gymnasium CartPole-v1 (gym.make)"
ENVPOOL = "EnvPool CartPole-v1 (sync)"
#: The configurations (row name, threads, num_envs) that the throughput targets compare.
SIDE_BY_SIDE = (
    (VECTOR, 1, 4096),
    (VECTOR, 2, 4096),
    (KERNEL_CALL, 2, 4096),
    (COUPLED, 2, 4096),
    (CARTPOLE_VECTOR, None, 4096),
    (ENVPOOL, 1, 4096),
    (ENVPOOL, 2, 4096),
    (SINGLE, None, 1),
    (CARTPOLE_SINGLE, None, 1),
)


@dataclass(frozen=True)
class Row:
    """One implementation at one thread count (None: single-threaded by nature)."""

    name: str
    threads: int | None
    num_envs: tuple[int, ...]
    make: Callable[[int], Callable[[int], object]]
    """num_envs -> a function that performs step k (k = 0, 1, ...)."""
    needs: tuple[str, ...] = ()
    """The optional modules the row imports."""


def _make_vec(n: int, threads: int, scenario: str) -> tuple[Any, np.ndarray]:
    """A reset ``make_vec`` env of ``scenario`` and its first observation."""
    import gymnasium as gym

    import gimbal_gym  # noqa: F401  (registers the environment)

    env = gym.make_vec(
        "gimbal_gym/Gimbal-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        num_threads=threads,
    )
    return env, env.reset(seed=0)[0]


def _gimbal_vector(
    threads: int, policy: str | None = None, scenario: str = SCENARIO
) -> Callable[[int], Callable[[int], object]]:
    def make(n: int) -> Callable[[int], object]:
        from gimbal_gym.policies import PPC

        env, obs = _make_vec(n, threads, scenario)
        if policy == "ppc":
            ppc = PPC(n)
            state = {"obs": obs}

            def step(k: int) -> None:
                state["obs"] = env.step(ppc(state["obs"]))[0]

            return step
        actions = _actions(n, (2,), np.float32)
        return lambda k: env.step(actions[k % ACTION_BATCHES])

    return make


def _kernel_call(threads: int) -> Callable[[int], Callable[[int], object]]:
    """The make_vec env's own ``EnvBatch`` stepped directly: the Rust step and one binding
    call (~1 µs), with no copies and no Gymnasium: the kernel's rate inside the rounds, so
    that the Python API's share of it shares one moment of the machine."""

    def make(n: int) -> Callable[[int], object]:
        env, _ = _make_vec(n, threads, SCENARIO)
        batch = env.unwrapped._batch
        actions = _actions(n, (2,), np.float32)
        return lambda k: batch.step(actions[k % ACTION_BATCHES])

    return make


def _gimbal_single(n: int) -> Callable[[int], object]:
    import gymnasium as gym

    import gimbal_gym  # noqa: F401

    env = gym.make("gimbal_gym/Gimbal-v0", scenario=SCENARIO)
    env.reset(seed=0)
    actions = _actions(1, (2,), np.float32)[:, 0]
    return _single_env_loop(env, actions)


def _sb3(threads: int) -> Callable[[int], Callable[[int], object]]:
    def make(n: int) -> Callable[[int], object]:
        from gimbal_gym.sb3 import GimbalSB3VecEnv

        env = GimbalSB3VecEnv(SCENARIO, num_envs=n, seed=0, num_threads=threads)
        env.reset()
        actions = _actions(n, (2,), np.float32)
        return lambda k: env.step(actions[k % ACTION_BATCHES])

    return make


def _numpy_rk4(n: int) -> Callable[[int], object]:
    from gimbal_gym._throughput.numpy_gimbal import NumpyGimbal

    sim = NumpyGimbal(n)
    actions = _actions(n, (2,), np.float64)
    return lambda k: sim.step(actions[k % ACTION_BATCHES])


def _cartpole_vector(n: int) -> Callable[[int], object]:
    import gymnasium as gym

    env = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    actions = _discrete_actions(n)
    return lambda k: env.step(actions[k % ACTION_BATCHES])


def _cartpole_sync(n: int) -> Callable[[int], object]:
    import gymnasium as gym

    env = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync")
    env.reset(seed=0)
    actions = _discrete_actions(n)
    return lambda k: env.step(actions[k % ACTION_BATCHES])


def _cartpole_single(n: int) -> Callable[[int], object]:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    return _single_env_loop(env, _discrete_actions(1)[:, 0])


def _envpool(threads: int) -> Callable[[int], Callable[[int], object]]:
    def make(n: int) -> Callable[[int], object]:
        import warnings

        import envpool

        # EnvPool's own float64 -> float32 Box bounds warn when its spaces are first built,
        # at the first reset (they are cached after).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            env = envpool.make(
                "CartPole-v1",
                env_type="gymnasium",
                num_envs=n,
                batch_size=n,
                num_threads=threads,
                seed=0,
            )
            env.reset()
        actions = _discrete_actions(n)
        return lambda k: env.step(actions[k % ACTION_BATCHES])

    return make


def _single_env_loop(env: Any, actions: np.ndarray) -> Callable[[int], object]:
    """A plain Gymnasium loop: reset when the episode ends."""

    def step(k: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions[k % ACTION_BATCHES])
        if terminated or truncated:
            env.reset()

    return step


def _actions(n: int, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    rng = np.random.default_rng(12345)
    return rng.uniform(-1.0, 1.0, (ACTION_BATCHES, n, *shape)).astype(dtype)


def _discrete_actions(n: int) -> np.ndarray:
    return np.random.default_rng(12345).integers(0, 2, (ACTION_BATCHES, n))


def rows() -> list[Row]:
    """Every configuration, in table order."""
    out = []
    for t in THREADS:
        out.append(Row(VECTOR, t, NUM_ENVS, _gimbal_vector(t)))
    for t in THREADS:
        out.append(Row(KERNEL_CALL, t, NUM_ENVS, _kernel_call(t)))
    for t in THREADS:
        out.append(Row(COUPLED, t, NUM_ENVS, _gimbal_vector(t, scenario=COUPLED_SCENARIO)))
    for t in THREADS:
        out.append(
            Row("gimbal_gym vector env + PPC in Rust", t, NUM_ENVS, _gimbal_vector(t, "ppc"))
        )
    out.append(Row(SINGLE, None, (1,), _gimbal_single))
    for t in THREADS:
        out.append(
            Row("gimbal_gym SB3 GimbalSB3VecEnv", t, NUM_ENVS, _sb3(t), ("stable_baselines3",))
        )
    out.append(Row("numpy RK4 1 ms", None, NUM_ENVS, _numpy_rk4))
    out.append(Row(CARTPOLE_VECTOR, None, NUM_ENVS, _cartpole_vector))
    out.append(Row("Gymnasium SyncVectorEnv CartPole", None, NUM_ENVS, _cartpole_sync))
    out.append(Row(CARTPOLE_SINGLE, None, (1,), _cartpole_single))
    for t in THREADS:
        out.append(Row(ENVPOOL, t, NUM_ENVS, _envpool(t), ("envpool",)))
    return out


def measure(step: Callable[[int], object], seconds: float, repeats: int) -> list[float]:
    """Calls per second of ``step`` in each of ``repeats`` windows of ``seconds``."""
    k = 0
    warm_until = time.perf_counter() + min(seconds, 0.2)
    while time.perf_counter() < warm_until or k < 3:
        step(k)
        k += 1
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        calls = 0
        while True:
            step(k)
            k += 1
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds and calls >= 3:
                break
        rates.append(calls / elapsed)
    return rates


def side_by_side(
    rows: list[Row],
    rounds: int,
    seconds: float,
    progress: Callable[[str], None],
) -> list[dict[str, Any]]:
    """The :data:`SIDE_BY_SIDE` configurations among ``rows``, all made first, then each
    measured for one window of ``seconds`` in turn, ``rounds`` times over: one result per
    configuration and round."""
    configs = [(row.name, row.threads, n, row.make(n)) for row, n in _paired(rows)]
    out = []
    for k in range(rounds if configs else 0):
        progress(f"side by side, round {k + 1} of {rounds}")
        for name, threads, n, step in configs:
            [rate] = measure(step, seconds, 1)
            out.append(
                {
                    "implementation": name,
                    "threads": "" if threads is None else threads,
                    "num_envs": n,
                    "round": k + 1,
                    "steps_per_s": rate * n,
                }
            )
    return out


def _paired(rows: list[Row]) -> list[tuple[Row, int]]:
    """The :data:`SIDE_BY_SIDE` configurations among ``rows``: each row with its size."""
    return [
        (row, n)
        for name, threads, n in SIDE_BY_SIDE
        for row in rows
        if (row.name, row.threads) == (name, threads) and n in row.num_envs
    ]


def side_by_side_markdown(results: list[dict[str, Any]]) -> str:
    """Each side-by-side configuration's median, min and max over the rounds."""
    rounds = max(int(r["round"]) for r in results)
    lines = [
        f"Side by side: the targets' configurations, all alive at once, measured in turn "
        f"for {rounds} rounds (steps/s over the rounds).",
        "",
        "| implementation | threads | num_envs | median | min | max |",
        "|---|---|---|---|---|---|",
    ]
    keys = dict.fromkeys((r["implementation"], r["threads"], r["num_envs"]) for r in results)
    for name, threads, n in keys:
        rates = [
            float(r["steps_per_s"])
            for r in results
            if (r["implementation"], r["threads"], r["num_envs"]) == (name, threads, n)
        ]
        cells = [_si(statistics.median(rates)), _si(min(rates)), _si(max(rates))]
        lines.append(f"| {name} | {threads or '-'} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def checkout() -> Path | None:
    """The root of the source checkout this package runs from (an editable install), or
    None (an installed wheel): where the criterion benchmark is."""
    root = Path(__file__).resolve().parents[3]
    return root if (root / "crates/gimbal-core/benches/step.rs").is_file() else None


def kernel_rows(quick: bool, progress: Callable[[str], None], log: Path) -> list[dict[str, Any]]:
    """Runs the criterion groups ``env_step`` and ``batch_step`` of the source checkout
    (their output goes to ``log``); one result per configuration."""
    root = checkout()
    if root is None:
        raise GimbalError(
            "the Rust kernel rows run criterion in a source checkout; this gimbal_gym is "
            f"installed at {Path(__file__).resolve().parents[1]} (pass --no-kernel)"
        )
    cargo = shutil.which("cargo")
    if cargo is None:
        raise GimbalError("the Rust kernel rows need cargo on PATH (or pass --no-kernel)")
    timing = ["--warm-up-time", "0.2", "--measurement-time", "0.5"] if quick else []
    timing += ["--sample-size", "10" if quick else "30"]
    progress("criterion: cargo bench -p gimbal-core --bench step (env_step, batch_step)")
    with open(log, "w") as output:
        done = subprocess.run(
            [cargo, "bench", "-p", "gimbal-core", "--bench", "step", "--", "_step/", *timing],
            cwd=root,
            stdout=output,
            stderr=subprocess.STDOUT,
        )
    if done.returncode != 0:
        raise GimbalError(f"cargo bench failed (exit {done.returncode}); its output: {log}")
    out = []
    names = {
        "env_step": "Rust kernel: EnvBatch::step (criterion)",
        "batch_step": "Rust kernel: Batch::step, physics only (criterion)",
    }
    for group, name in names.items():
        for threads in THREADS:
            for n in NUM_ENVS:
                path = root / "target/criterion" / group / f"threads{threads}" / str(n)
                estimates = json.loads((path / "new/estimates.json").read_text())
                seconds = estimates["median"]["point_estimate"] * 1e-9
                out.append(_result(name, threads, n, [n / seconds]))
    return out


def _result(name: str, threads: int | None, n: int, rates: list[float]) -> dict[str, Any]:
    return {
        "implementation": name,
        "threads": "" if threads is None else threads,
        "num_envs": n,
        "steps_per_s": statistics.median(rates),
        "min": min(rates),
        "max": max(rates),
        "repeats": len(rates),
    }


def machine() -> str:
    """CPU model and the cores this process may use."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    system = f"{platform.system()} {platform.release()}"
    return f"{model}, {cores} cores, {system}, Python {platform.python_version()}"


def selected(only: Iterable[str] | None = None) -> list[Row]:
    """The rows whose name contains one of ``only`` (all rows if None)."""
    keep = None if only is None else list(only)
    return [r for r in rows() if keep is None or any(s in r.name for s in keep)]


def count(kernel: bool, only: Iterable[str] | None = None, quick: bool = False) -> int:
    """How many times :func:`run` calls ``progress``."""
    rows = selected(only)
    rounds = _rounds(quick) if _paired(rows) else 0
    return sum(len(r.num_envs) for r in rows) + rounds + int(kernel)


def _rounds(quick: bool) -> int:
    """Rounds of the side-by-side measurement."""
    return 2 if quick else 7


#: Wall time of one configuration's window in a side-by-side round, s: that of
#: benchmarks/outside_harness.py, a check that shares no code with this module. Short
#: windows (the rows' 0.3 s) put a ratio's two figures into whatever the other processes
#: of a shared host do in that fraction of a second.
ROUND_SECONDS = 1.5


def run(
    out: Path,
    quick: bool = False,
    kernel: bool = True,
    only: Iterable[str] | None = None,
    progress: Callable[[str], None] = print,
    command: str = "gimbal-gym bench",
) -> Path:
    """Measures every row into ``out`` (results.csv, results.md, throughput.png), and the
    side-by-side rounds (side_by_side.csv, also in results.md).

    ``only``: substrings of row names to keep (all rows if None); ``progress`` is called
    with a label before each configuration; ``command`` is recorded in results.md and in
    each CSV's provenance sidecar.
    """
    out.mkdir(parents=True, exist_ok=True)
    # Other processes' load shifts every row, the multi-threaded ones most: say what it was.
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    seconds, repeats = (0.02, 2) if quick else (0.3, 5)
    results = []
    rows = selected(only)
    for row in rows:
        for n in row.num_envs:
            label = f"{row.name}" + (f", {row.threads} threads" if row.threads else "")
            progress(f"{label}, num_envs {n}")
            step = row.make(n)
            rates = [r * n for r in measure(step, seconds, repeats)]
            results.append(_result(row.name, row.threads, n, rates))
            del step
    paired = side_by_side(rows, _rounds(quick), seconds if quick else ROUND_SECONDS, progress)
    if kernel:
        results += kernel_rows(quick, progress, out / "criterion.log")
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(results[0]))
        writer.writeheader()
        writer.writerows(results)
    provenance.write_sidecar(out / "results.csv", command)
    header = machine()
    busy = header
    if load is not None:
        end = os.getloadavg()[0]
        busy += f". Load average (1 min) {load:.1f} at the start, {end:.1f} at the end"
    table = markdown(results, busy, quick) + "\n" + provenance.line(command) + "\n"
    if paired:
        with open(out / "side_by_side.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(paired[0]))
            writer.writeheader()
            writer.writerows(paired)
        provenance.write_sidecar(out / "side_by_side.csv", command)
        table += "\n" + side_by_side_markdown(paired)
    (out / "results.md").write_text(table)
    plot(results, out / "throughput.png", header)
    return out / "results.md"


def markdown(results: list[dict[str, Any]], header: str, quick: bool) -> str:
    """Steps/s (medians) as a table: one line per implementation and thread count."""
    lines = [
        f"Environment steps per second (median of repeats){' — quick run' if quick else ''}.",
        f"Machine: {header}.",
        "",
        "| implementation | threads | " + " | ".join(f"N={n}" for n in NUM_ENVS) + " |",
        "|---|---|" + "---|" * len(NUM_ENVS),
    ]
    keys = list(dict.fromkeys((r["implementation"], r["threads"]) for r in results))
    for name, threads in keys:
        cells = []
        for n in NUM_ENVS:
            hit = [
                r
                for r in results
                if (r["implementation"], r["threads"], r["num_envs"]) == (name, threads, n)
            ]
            cells.append(_si(hit[0]["steps_per_s"]) if hit else "")
        lines.append(f"| {name} | {threads or '-'} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _si(x: float) -> str:
    for scale, suffix in ((1e9, " G"), (1e6, " M"), (1e3, " k")):
        if x >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def plot(results: list[dict[str, Any]], path: Path, header: str) -> None:
    """Log-log steps/s against num_envs, one line per implementation and thread count."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 6.5))
    keys = list(dict.fromkeys((r["implementation"], r["threads"]) for r in results))
    colors = plt.get_cmap("tab20").colors
    for index, (name, threads) in enumerate(keys):
        pts = sorted(
            (int(r["num_envs"]), float(r["steps_per_s"]))
            for r in results
            if (r["implementation"], r["threads"]) == (name, threads)
        )
        xs, ys = zip(*pts, strict=True)
        label = name + (f", {threads} thr" if threads else "")
        ours = "gimbal" in name.lower() or "Rust" in name
        style = ("-" if ours else "--") + ("o" if ours else "s")
        ax.plot(xs, ys, style, label=label, markersize=4, color=colors[index % len(colors)])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("num_envs")
    ax.set_ylabel("environment steps / s")
    ax.set_title(f"Throughput (median)\n{header}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
