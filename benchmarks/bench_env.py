"""Environment throughput benchmark for ``TerrainUnicycle-v0``.

Run on demand::

    python benchmarks/bench_env.py            # measure and update docs/performance.md
    python benchmarks/bench_env.py --no-write # print the table only
    python benchmarks/bench_env.py --quick    # fewer steps (smoke test)

Measured (best of ``--repeats`` runs, each after a warm-up; terrains are built beforehand):

* the single env through ``gymnasium.make`` (all default wrappers), random actions, with
  autoresets every 50 steps, for the ``"exact"`` and the ``"rk45"`` integrator;
* a "naive numpy" baseline: ``exact_step_arrays`` called on one (4,) state per step in a minimal
  Python loop, with the friction read by ``Terrain.friction_at`` (no env, no observation);
* the native vector env from ``gymnasium.make_vec`` at 1, 64, 1024 and 4096 sub-envs (env-steps/s
  = num_envs x steps/s), with autoresets.

The markdown table replaces the section between ``<!-- env-bench:start -->`` and
``<!-- env-bench:end -->`` in ``docs/performance.md`` (created if missing).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib.metadata
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import tradyn_env
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import short_commit
from tradyn_env.dynamics import RobotParams, exact_step_arrays
from tradyn_env.terrain import TRAIN_TERRAINS, builtin_terrain

SECTION = "env-bench"
DOC = Path(__file__).resolve().parents[1] / "docs" / "performance.md"
VECTOR_SIZES = (1, 64, 1024, 4096)


def best_rate(run: Callable[[], int], repeats: int) -> tuple[float, float]:
    """Run ``run`` (returns the number of env-steps it took) ``repeats`` times after one warm-up.

    Returns (best, median) env-steps per second.
    """
    run()  # warm-up
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = run()
        rates.append(n / (time.perf_counter() - t0))
    return max(rates), statistics.median(rates)


def single_env_runner(steps: int, integrator: str = "exact") -> Callable[[], int]:
    env = gym.make(tradyn_env.ENV_ID, integrator=integrator)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 2)).astype(np.float32)
    env.reset(seed=0)

    def run() -> int:
        env.reset(seed=0)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps

    return run


def naive_numpy_runner(steps: int) -> Callable[[], int]:
    terrain = builtin_terrain(0)
    params = RobotParams(2.0, 750.0, 0.5).as_array()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 2))
    start = np.array([0.5, 0.5, 0.0, 0.0])

    def run() -> int:
        state = start
        for t in range(steps):
            state = exact_step_arrays(state, actions[t], params, terrain.friction_at(state[:2]))
            if t % 50 == 49:
                state = start
        return steps

    return run


def vector_env_runner(num_envs: int, steps: int) -> Callable[[], int]:
    venv = gym.make_vec(tradyn_env.ENV_ID, num_envs=num_envs)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, num_envs, 2)).astype(np.float32)
    # Warm-up: put every training layout on the env's terrain stack (adding a map invalidates the
    # stack's concatenated lookup tables, which is a one-off cost, not the steady state).
    for j in range(0, len(TRAIN_TERRAINS), num_envs):
        venv.reset(options={"terrain": [TRAIN_TERRAINS[(j + k) % len(TRAIN_TERRAINS)] for k in range(num_envs)]})
    venv.reset(seed=0)

    def run() -> int:
        for a in actions:
            venv.step(a)
        return steps * num_envs

    return run


def machine_info() -> dict[str, str]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = os.cpu_count() or 0

    def version(pkg: str) -> str:
        try:
            return importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            return "not installed"

    return {
        "cpu": cpu,
        "nproc": str(affinity),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": version("torch"),
        "gymnasium": gym.__version__,
        "scipy": version("scipy"),
        "platform": platform.platform(),
    }


def load_average() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def fmt(rate: float) -> str:
    return f"{rate:,.0f}"


DEFAULT_NOTE = (
    "The load averages above say how busy the machine was; on a shared machine absolute rates "
    "are lower and noisier than on an idle one (the ratios are more meaningful than the absolute numbers)."
)


def run_benchmarks(quick: bool, repeats: int, note: str = DEFAULT_NOTE) -> str:
    scale = 0.1 if quick else 1.0
    info = machine_info()
    load_before = load_average()
    t_start = time.perf_counter()
    for i in TRAIN_TERRAINS:  # build every training layout before timing
        builtin_terrain(i)

    rows: list[tuple[str, str, str, str]] = []
    n_single = max(200, int(20_000 * scale))
    exact_best, exact_med = best_rate(single_env_runner(n_single, "exact"), repeats)
    rows.append(("single env, `gymnasium.make`, exact", f"{n_single:,}", fmt(exact_best), fmt(exact_med)))
    n_rk = max(50, int(300 * scale))
    rk_best, rk_med = best_rate(single_env_runner(n_rk, "rk45"), max(1, repeats - 1))
    rows.append(("single env, `gymnasium.make`, rk45", f"{n_rk:,}", fmt(rk_best), fmt(rk_med)))
    naive_best, naive_med = best_rate(naive_numpy_runner(n_single), repeats)
    rows.append(
        ("naive numpy loop (`exact_step_arrays` on one (4,) state)", f"{n_single:,}", fmt(naive_best), fmt(naive_med))
    )
    vector = {}
    for n in VECTOR_SIZES:
        steps = max(20, int(scale * max(200, 400_000 // n) if n > 1 else scale * 10_000))
        best, med = best_rate(vector_env_runner(n, steps), repeats)
        vector[n] = best
        rows.append((f"vector env, `gymnasium.make_vec`, {n} envs", f"{steps:,} x {n}", fmt(best), fmt(med)))
    elapsed = time.perf_counter() - t_start
    load_after = load_average()

    date = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    lines = [
        "## Environment",
        "",
        f"Measured by `python benchmarks/bench_env.py`{' --quick' if quick else ''} on {date} "
        f"({elapsed:.0f} s) at commit {short_commit()}. Env-steps per second, best and median of {repeats} timed runs after a "
        "warm-up; autoresets (every 50 steps) included; the 50 training layouts are built before timing.",
        "",
        "| Workload | Steps per run | Env-steps/s (best) | Env-steps/s (median) |",
        "|---|---:|---:|---:|",
        *(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows),
        "",
        f"- exact / rk45 speed ratio (single env): **{exact_best / rk_best:,.0f}x**",
        f"- single env (`gymnasium.make`, exact) vs the naive numpy loop: **{exact_best / naive_best:.1f}x**",
        f"- vector env at 4096 envs vs the single env: **{vector[4096] / exact_best:,.0f}x** env-steps/s",
        "",
        "Machine: "
        + ", ".join(f"{k} {v}" for k, v in info.items())
        + f"; load average (1/5/15 min) {load_before} before, {load_after} after.",
        "",
        note,
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke test, not a measurement)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per workload (default 3)")
    parser.add_argument("--no-write", action="store_true", help=f"print only; do not update {DOC.name}")
    parser.add_argument("--note", default=DEFAULT_NOTE, help="sentence about the machine's conditions for the doc")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    section = run_benchmarks(args.quick, args.repeats, args.note)
    print(section)
    if not args.no_write:
        write_marked_section(DOC, SECTION, section, title="# Performance")
        print(f"\nupdated {DOC}")


if __name__ == "__main__":
    main()
