"""One ``fast`` control step of ``MPCPolicy``, this tree's rollout against another commit's.

    python benchmarks/bench_planning_step.py --tasks 1 150 --threads 1 2 --repeats 6 --profile

A control step is ``MPCPolicy.predict`` on warm-started plans (the policy of
``MPCPolicy.from_pretrained`` with the shipped ``tradyn``, calibrated from the task set's 10
transitions, online calibration on): one task on the test terrain, or ``--tasks`` tasks of the
tuning set in one native vector env. Variants, each with its own env and policy, timed
interleaved in one process (in every repeat each variant plans and steps its env in turn; medians):

- ``baseline``: the ``TradynModel`` methods (the rollout) of ``--baseline`` (a commit), float32;
- ``baseline_bf16``: the same under bf16 autocast;
- ``float32``: this tree's rollout, ``bf16=False``;
- ``default``: this tree's ``MPCPolicy`` as it is built by default (bf16 where
  ``runtime.native_bf16_cpu()``).

``--profile`` records the matrix products of two steps of ``default`` and replays them back to
back (same ops, shapes, strides and dtypes, as ``bench_train_step.py --profile`` does from its
profile): the step's product limit, the time it would take if everything but its products were
free. A dispatch mode records them: the profiler's events of a 150-task step (about a million)
took 20 GB. Writes the section ``bench-planning-step`` of docs/performance.md.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import statistics
import subprocess
import sys
import time
import types
import warnings
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

import tradyn_env  # noqa: F401 - registers the env
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit
from tradyn_agent.infra.runtime import native_bf16_cpu
from tradyn_agent.model.network import TradynModel
from tradyn_agent.model.pretrained import load_pretrained
from tradyn_agent.planning.policy import MPCPolicy
from tradyn_env.streams import single_task_options
from tradyn_env.tasks import make_env, make_tasks

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("baseline", "baseline_bf16", "float32", "default")
FORMER_MODEL_FILES = (
    ("tradyn_agent/model/network.py", {}),
    ("tradyn_agent/model.py", {"tradyn_agent.lookup": "tradyn_agent.model.lookup"}),
)
"""Where the model module lay, newest first, and the imports its older copies need renamed."""


def _model_source(commit: str) -> tuple[str, str]:
    """The path and source of ``commit``'s model module (the first of :data:`FORMER_MODEL_FILES`
    it has), its moved imports renamed."""
    for path, imports in FORMER_MODEL_FILES:
        show = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True, text=True)
        if show.returncode == 0:
            src = show.stdout
            for old, new in imports.items():
                src = src.replace(f"from {old} import", f"from {new} import")
            return path, src
    raise ValueError(f"commit {commit!r} has none of {[p for p, _ in FORMER_MODEL_FILES]}: {show.stderr.strip()}")


def baseline_class(commit: str) -> type[TradynModel]:
    """``TradynModel`` with the methods (``predict_normalised`` and its helpers) that the model
    module of ``commit`` defines (``tradyn_agent/model/network.py``, or ``tradyn_agent/model.py``
    before the subpackages); they read that file's module constants."""
    path, src = _model_source(commit)
    name = f"_baseline_model_{commit}"
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
    sys.modules[name] = module  # dataclasses look their module up
    exec(compile(src, f"{commit}:{path}", "exec"), module.__dict__)
    methods = {k: v for k, v in vars(module.TradynModel).items() if isinstance(v, types.FunctionType)}
    return type(f"TradynModel_{commit}", (TradynModel,), methods)


_aten = torch.ops.aten
PRODUCTS = {_aten.linear.default, _aten.addmm.default, _aten.mm.default, _aten.matmul.default, _aten.bmm.default}


class ProductRecorder(TorchDispatchMode):
    """Records every matrix product that runs inside it as (op, args), tensors as (shape, strides,
    dtype); under ``torch.inference_mode`` ``linear`` arrives undecomposed."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in PRODUCTS:
            spec = tuple((a.shape, a.stride(), a.dtype) if isinstance(a, torch.Tensor) else a for a in args)
            self.calls.append((func, spec))
        return func(*args, **(kwargs or {}))


def _is_tensor(x) -> bool:
    return isinstance(x, tuple) and len(x) == 3 and isinstance(x[2], torch.dtype)


def _flops(func, spec: tuple) -> float:
    """2 x the multiply-adds of a recorded product."""
    tensors = [x for x in spec if _is_tensor(x)]
    if func is _aten.linear.default:  # (..., K) by (N, K)
        return 2.0 * float(np.prod(tensors[0][0])) * tensors[1][0][0]
    a, b = tensors[-2:]  # addmm's bias first; (..., M, K) by (..., K, N)
    return 2.0 * float(np.prod(a[0])) * b[0][-1]


def replay(calls: list[tuple], repeats: int = 3) -> tuple[float, dict[str, float]]:
    """Seconds the recorded products take back to back (median of ``repeats``), and per op and
    operand shapes their seconds."""
    operands: dict[tuple, torch.Tensor] = {}

    def operand(shape, stride, dtype) -> torch.Tensor:
        key = (tuple(shape), tuple(stride), dtype)
        if key not in operands:
            extent = 1 + sum((n - 1) * st for n, st in zip(shape, stride, strict=True) if n > 0)
            operands[key] = torch.randn(extent).to(dtype).as_strided(shape, stride)
        return operands[key]

    ready = []
    for func, spec in calls:
        args = [
            operand(*x) if isinstance(x, tuple) and len(x) == 3 and isinstance(x[2], torch.dtype) else x for x in spec
        ]
        shapes = " @ ".join(
            "x".join(map(str, x[0])) for x in spec if isinstance(x, tuple) and len(x) == 3 and len(x[0]) > 1
        )
        ready.append((func, args, f"{func.__name__.split('.')[0]} {shapes}"))
    per_call = np.zeros((repeats, len(ready)))
    with torch.inference_mode():
        for r in range(repeats):
            for i, (func, args, _) in enumerate(ready):
                t = time.perf_counter()
                func(*args)
                per_call[r, i] = time.perf_counter() - t
    groups: dict[str, float] = {}
    for (_, _, sig), sec in zip(ready, np.median(per_call, axis=0), strict=True):
        groups[sig] = groups.get(sig, 0.0) + float(sec)
    return float(np.median(per_call.sum(axis=1))), groups


def make_stepper(variant: str, n_tasks: int, baseline: type[TradynModel]) -> tuple[MPCPolicy, Callable[[], None]]:
    """A policy and a function that plans one control step and steps the env with its actions."""
    model: TradynModel = copy.deepcopy(load_pretrained("tradyn"))
    if variant.startswith("baseline"):
        model.__class__ = baseline
    kwargs = {} if variant == "default" else {"bf16": variant == "baseline_bf16"}
    tasks = make_tasks(n_tasks, seed=0, split="tuning")
    env = make_env(n_tasks) if n_tasks > 1 else gym.make("TerrainUnicycle-v0", terrain="test")
    options = tasks.options() if n_tasks > 1 else single_task_options(tasks.tasks[0])
    obs, _ = env.reset(seed=tasks.env_seed, options=options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bf16 without bf16 units: this benchmark measures it
        policy = MPCPolicy.from_pretrained(env, model, preset="fast", seed=0, **kwargs)
    policy.calibrate(*tasks.calibration if n_tasks > 1 else (c[0] for c in tasks.calibration))
    state = {"obs": obs}

    def step() -> None:
        actions, _ = policy.predict(state["obs"])
        state["obs"], *_ = env.step(actions)

    return policy, step


def run(n_tasks: int, threads: int, repeats: int, baseline: type[TradynModel], profiled: bool) -> dict:
    torch.set_num_threads(threads)
    steppers = {v: make_stepper(v, n_tasks, baseline) for v in VARIANTS}
    for _, step in steppers.values():
        step()  # warm-up: terrain table, first allocations, an unwarmed first plan
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for _ in range(repeats):
        for v, (_, step) in steppers.items():
            t = time.perf_counter()
            step()
            times[v].append(time.perf_counter() - t)
    out = {"tasks": n_tasks, "threads": threads, "seconds": {v: statistics.median(t) for v, t in times.items()}}
    out["bf16"] = steppers["default"][0].bf16
    if profiled:
        _, step = steppers["default"]
        with ProductRecorder() as recorder:
            step()
            step()
        limit_s, groups = replay(recorder.calls)
        gflop = sum(_flops(f, spec) for f, spec in recorder.calls) / 1e9 / 2
        out["profile"] = {
            "product_limit_s": limit_s / 2,
            "gflop": gflop,
            "groups": {k: v / 2 for k, v in groups.items()},
        }
    return out


def report(args: argparse.Namespace, results: list[dict], commit: str, loads: tuple[list[str], list[str]]) -> str:
    flags = f"--tasks {' '.join(map(str, args.tasks))} --threads {' '.join(map(str, args.threads))} "
    flags += f"--repeats {args.repeats} --baseline {args.baseline}" + (" --profile" if args.profile else "")
    lines = [
        f"`python benchmarks/bench_planning_step.py {flags}` at commit {commit}; {machine_description()}, "
        f"bf16 matrix units: {'yes' if native_bf16_cpu() else 'no'}, torch {torch.__version__}, load average "
        f"(1/5/15 min) {' / '.join(loads[0])} before and {' / '.join(loads[1])} after. One warm-started `fast` "
        "control step (`MPCPolicy.predict` and the env step), shipped `tradyn`, calibrated, median of the "
        "interleaved repeats; `default` plans in "
        f"{'bf16' if results[0]['bf16'] else 'float32'} on this CPU.",
        "",
        "| tasks | threads | " + " | ".join(f"{v} (ms)" for v in VARIANTS) + " | baseline / default | "
        "baseline_bf16 / default | baseline / float32 |",
        "|---:|---:|" + "---:|" * (len(VARIANTS) + 3),
    ]
    for r in results:
        s = r["seconds"]
        cells = " | ".join(f"{1e3 * s[v]:.1f}" for v in VARIANTS)
        ratios = (s["baseline"] / s["default"], s["baseline_bf16"] / s["default"], s["baseline"] / s["float32"])
        lines.append(f"| {r['tasks']} | {r['threads']} | {cells} | " + " | ".join(f"{x:.2f}x" for x in ratios) + " |")
    profiled = [r for r in results if "profile" in r]
    if profiled:
        lines += [
            "",
            "| tasks | threads | GFLOP / step | product limit (ms) | default (ms) | share of the limit | "
            "largest product (replayed share) |",
            "|---:|---:|---:|---:|---:|---:|---|",
        ]
    for r in profiled:
        p, sec = r["profile"], r["seconds"]["default"]
        total = sum(p["groups"].values())
        sig, g_sec = max(p["groups"].items(), key=lambda kv: kv[1])
        lines.append(
            f"| {r['tasks']} | {r['threads']} | {p['gflop']:.1f} | {1e3 * p['product_limit_s']:.1f} | "
            f"{1e3 * sec:.1f} | {100 * p['product_limit_s'] / sec:.0f} % | `{sig}` ({100 * g_sec / total:.0f} %) |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, nargs="+", default=[1, 150])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=6, help="timed steps per variant (at most 18: horizon 30)")
    parser.add_argument("--baseline", default="211291d", help="commit whose rollout is the baseline")
    parser.add_argument("--profile", action="store_true", help="also the product limit of `default`")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--section", default="bench-planning-step", help="docs/performance.md section to write")
    args = parser.parse_args()
    if not 1 <= args.repeats <= 18:
        raise ValueError("--repeats must be in 1..18: later steps plan over a shorter horizon")
    commit = short_commit()  # as the run starts: the tree may change while it runs
    baseline = baseline_class(args.baseline)
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    results = []
    for n in args.tasks:
        for threads in args.threads:
            results.append(run(n, threads, args.repeats, baseline, args.profile))
            print(n, threads, {k: f"{1e3 * v:.1f} ms" for k, v in results[-1]["seconds"].items()}, flush=True)
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    body = report(args, results, commit, (load_before, load_after))
    print(body)
    if not args.no_write:
        write_marked_section(ROOT / "docs" / "performance.md", args.section, body)


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
