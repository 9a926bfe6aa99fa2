"""bf16 on this CPU: the bf16 kernels, bf16 products as rounded float32 products, and float32.

    python benchmarks/bench_bf16.py --repeats 6

Times, interleaved in one process (each repeat runs every way in turn; medians): one matrix
product (256x200 by 200x800, the planner's rollout size) and one MPC step of the ``fast`` preset
for one task with the shipped model ``tradyn``. The three ways (``tradyn_agent.infra.bf16``):

- ``native``: bf16 autocast with the CPU's bf16 kernels;
- ``emulated``: bf16 autocast with the products as float32 products rounded to bf16 (what
  ``MPCPolicy(bf16=True)`` and ``Trainer`` run on CPUs without bf16 matrix units);
- ``float32``: no autocast (planning's default).

The training step has its own benchmark (``bench_train_step.py --variants fused_adam emulated
float32``). Writes the section ``bench-bf16`` of docs/bf16.md.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
import warnings
from pathlib import Path
from unittest import mock

import gymnasium as gym
import torch
import torch.nn.functional as F

import tradyn_env  # noqa: F401 - registers the env
from tradyn_agent import MPCPolicy, bf16
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit
from tradyn_agent.infra.runtime import native_bf16_cpu

WAYS = {"native": (True, False), "emulated": (True, True), "float32": (False, False)}
"""name: (bf16, products as rounded float32 products)."""


def product_timer(autocast: bool, emulate: bool):
    g = torch.Generator().manual_seed(0)
    x, w = torch.randn(256, 200, generator=g), torch.randn(800, 200, generator=g)
    if autocast:
        x, w = x.bfloat16(), w.bfloat16()

    def once() -> float:
        with bf16.Bf16ProductsInFloat32() if emulate else contextlib.nullcontext():
            t = time.perf_counter()
            F.linear(x, w)
            return time.perf_counter() - t

    return once


def mpc_timer(autocast: bool, emulate: bool):
    env = gym.make("TerrainUnicycle-v0")
    obs, _ = env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the slow-bf16 warning: this benchmark measures it
        policy = MPCPolicy.from_pretrained(env, "tradyn", preset="fast", bf16=autocast, seed=0)

    def once() -> float:
        with mock.patch.object(bf16, "products_in_float32", lambda _device: emulate):
            t = time.perf_counter()
            policy.predict(obs, deterministic=True)
            return time.perf_counter() - t

    return once


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    commit = short_commit()  # as the run starts: the tree may change while it runs
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    rows = {}
    for what, make, repeats in (
        ("one product, 256x200 by 200x800", product_timer, 50),
        ("one MPC step, `fast`, 1 task", mpc_timer, args.repeats),
    ):
        timers = {name: make(*way) for name, way in WAYS.items()}
        for once in timers.values():
            once()  # warm-up (first-call allocation, the policy's first plan)
        times = {name: [] for name in timers}
        for _ in range(repeats):
            for name, once in timers.items():
                times[name].append(once())
        rows[what] = ({name: statistics.median(t) for name, t in times.items()}, repeats)
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        f"`python benchmarks/bench_bf16.py --repeats {args.repeats} --threads {args.threads}` at commit "
        f"{commit}; {machine_description()}, bf16 matrix units: {'yes' if native_bf16_cpu() else 'no'}, "
        f"torch {torch.__version__}, {args.threads} thread(s), load average (1/5/15 min) {' / '.join(load_before)} "
        f"before and {' / '.join(load_after)} after; medians of interleaved repeats.",
        "",
        "| workload | repeats | native bf16 | emulated bf16 | float32 | native / emulated | emulated / float32 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for what, (sec, repeats) in rows.items():
        lines.append(
            f"| {what} | {repeats} | {1e3 * sec['native']:.2f} ms | {1e3 * sec['emulated']:.2f} ms | "
            f"{1e3 * sec['float32']:.2f} ms | {sec['native'] / sec['emulated']:.1f}x | "
            f"{sec['emulated'] / sec['float32']:.2f}x |"
        )
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_marked_section(Path(__file__).resolve().parents[1] / "docs" / "bf16.md", "bench-bf16", body)


if __name__ == "__main__":
    main()
