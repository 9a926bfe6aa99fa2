"""Torch CPU threads: 1 against 2 (or more) for the demo, one MPC step, batched planning and training,
on the machine as it is and beside one competing CPU-bound process.

    python benchmarks/bench_threads.py                 # prints the table
    python benchmarks/bench_threads.py --write-docs    # also writes the `bench-threads` section of docs/performance.md

Each measurement is kept in ``--cache`` (JSON) as soon as it is taken and reused by the next run
(``--fresh`` starts over): on a busy machine a full run takes long, and an interrupted one resumes.

The competing process (``python -c "while True: pass"``) is started before and killed after each
loaded measurement. The load average (``os.getloadavg``) before each measurement is recorded: on
a shared machine "idle" means "as it is", and the table says how busy it was.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import tradyn_env  # noqa: F401 - registers the env
from tradyn_agent import MPCPolicy, collect_calibration, load_pretrained
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import short_commit
from tradyn_agent.infra.runtime import available_cores, default_threads
from tradyn_agent.model.network import TradynModel
from tradyn_agent.training.data import DataConfig, generate_dataset, sample_batch
from tradyn_agent.training.train import TrainConfig, batch_to_torch, elbo_loss

BATCH_TASKS = 50


def run_demo() -> float:
    """The whole ``tradyn demo`` episode (50 planned steps with rendering), seconds."""
    env = gym.make("TerrainUnicycle-v0", terrain="test", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    policy = MPCPolicy.from_pretrained(env, online_calibration=False)
    policy.calibrate(*collect_calibration(env, 10, seed=0))
    env.render()
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        env.render()
        done = terminated or truncated
    return time.perf_counter() - t


def _step_timer(n_envs: int, repeats: int) -> Callable[[], float]:
    def run() -> float:
        env = gym.make_vec("TerrainUnicycle-v0", num_envs=n_envs, terrain="test") if n_envs > 1 else None
        env = env or gym.make("TerrainUnicycle-v0", terrain="test")
        policy = MPCPolicy.from_pretrained(env, online_calibration=False)
        obs, _ = env.reset(seed=0)
        policy.calibrate(*collect_calibration(env, 10, seed=0))
        action, _ = policy.predict(obs)  # warm-up: terrain table, kernels
        times = []
        for _ in range(repeats):
            obs, *_ = env.step(action)
            t = time.perf_counter()
            action, _ = policy.predict(obs)
            times.append(time.perf_counter() - t)
        return statistics.median(times)

    return run


def _train_timer(repeats: int) -> Callable[[], float]:
    cfg = TrainConfig(data="", out="")
    data: list = []  # generated on first use (not at all when every cell is cached)

    def run() -> float:
        if not data:
            data.append(generate_dataset(DataConfig(n_train=200, n_val=20, n_steps=100, seed=0), progress=False))
        dataset = data[0]
        torch.manual_seed(0)
        model = TradynModel()
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        rng = np.random.default_rng(0)
        gen = torch.Generator().manual_seed(0)
        times = []
        for step in range(repeats + 1):
            batch = batch_to_torch(sample_batch(dataset.train, rng, cfg.batch_size, cfg.window, cfg.max_context), "cpu")
            t = time.perf_counter()
            loss, _ = elbo_loss(model, batch, cfg, gen, step=step)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if step:  # the first step allocates
                times.append(time.perf_counter() - t)
        return statistics.median(times)

    return run


def measure(fn: Callable[[], float], threads: int, loaded: bool) -> tuple[float, float]:
    """(seconds, 1-minute load average just before) for ``fn`` at ``threads``, maybe beside a busy process."""
    torch.set_num_threads(threads)
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if loaded else None
    try:
        if hog is not None:
            time.sleep(1.0)  # let it get going
        load = os.getloadavg()[0]
        return fn(), load
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed MPC or training steps per measurement (median)")
    parser.add_argument("--threads", type=int, nargs="+", default=sorted({1, 2, available_cores()}))
    parser.add_argument("--only", nargs="+", default=None, help="run only these workloads")
    parser.add_argument("--write-docs", action="store_true", help="write the table into docs/performance.md")
    parser.add_argument("--cache", default="results/bench_threads.json", help="measurements kept between runs")
    parser.add_argument("--fresh", action="store_true", help="ignore the cache's measurements")
    args = parser.parse_args()
    load_pretrained("tradyn")  # file access out of the timings
    workloads = {
        "demo (whole episode)": ("single", run_demo),
        "one MPC step (1 task)": ("single", _step_timer(1, args.repeats)),
        f"one MPC step ({BATCH_TASKS} tasks)": ("batched", _step_timer(BATCH_TASKS, args.repeats)),
        "training step (batch 128)": ("training", _train_timer(args.repeats)),
    }
    if args.only:
        workloads = {k: v for k, v in workloads.items() if any(o in k for o in args.only)}
    cache_path = Path(args.cache)
    cache = {} if args.fresh or not cache_path.exists() else json.loads(cache_path.read_text())
    rows = []
    for name, (kind, fn) in workloads.items():
        cells = {}
        for loaded in (False, True):
            for n in args.threads:
                key = f"{name}|{'loaded' if loaded else 'as is'}|{n}"
                if key not in cache:
                    seconds, load = measure(fn, n, loaded)
                    cache[key] = {
                        "seconds": seconds,
                        "load": load,
                        "repeats": args.repeats,
                        "time": time.strftime("%H:%M"),
                        "commit": short_commit(),
                    }
                    cache_path.parent.mkdir(parents=True, exist_ok=True)
                    cache_path.write_text(json.dumps(cache, indent=1))
                cells[(loaded, n)] = (cache[key]["seconds"], cache[key]["load"])
                print(f"{key}: {cells[(loaded, n)][0]:.3f} s (load {cells[(loaded, n)][1]:.2f})", flush=True)
        rows.append((name, kind, cells))
    used = [cache[f"{name}|{c}|{n}"] for name in workloads for c in ("as is", "loaded") for n in args.threads]
    loads = [c["load"] for c in used]
    commits = sorted({c["commit"] for c in used})

    head = (
        " | ".join(f"{n} thr, as is" for n in args.threads)
        + " | "
        + " | ".join(f"{n} thr, +1 busy" for n in args.threads)
    )
    lines = [
        f"| workload | default (kind) | {head} |",
        "|---|---|" + "---|" * (2 * len(args.threads)),
    ]
    for name, kind, cells in rows:
        vals = [cells[(loaded, n)] for loaded in (False, True) for n in args.threads]
        reps = sorted({cache[f"{name}|{c}|{n}"]["repeats"] for c in ("as is", "loaded") for n in args.threads})
        label = name if name.startswith("demo") else f"{name}, median of {'/'.join(map(str, reps))}"
        lines.append(
            f"| {label} | {default_threads(kind)} ({kind}) | "
            + " | ".join(f"{s:.3g} s (load {ld:.1f})" for s, ld in vals)
            + " |"
        )
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    body = "\n".join(
        [
            "## Threads",
            "",
            f"Measured with `python benchmarks/bench_threads.py` at commit(s) "
            f"{', '.join(commits)} on {available_cores()} cores of {cpu}, torch {torch.__version__}. Seconds "
            "(medians of the given number of steps for the step rows; one run for the demo), with the 1-minute load "
            "average just before each measurement: the machine is shared, so 'as is' is not idle when the load "
            f"is above 0 (here {min(loads):.1f} to {max(loads):.1f}). '+1 busy' runs beside one "
            '`python -c "while True: pass"`.',
            "",
            *lines,
            "",
            "Defaults (`tradyn_agent.infra.runtime.default_threads`): for every kind, the cores "
            "free when the command starts (available cores minus the rounded 1-minute load average, at least 1; "
            f"{default_threads('batched')} of {available_cores()} when this table was written).",
        ]
    )
    print(body)
    if args.write_docs:
        write_marked_section(Path(__file__).resolve().parents[1] / "docs" / "performance.md", "bench-threads", body)


if __name__ == "__main__":
    main()
