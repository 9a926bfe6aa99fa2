"""Score planner settings on the tuning split (the test split is never used): energy and failures.

Usage: python scripts/tune_planner.py --seed 7 --tasks 150 --variant oracle \
    --set warm_std=0.05 --set explore_fraction=0.1
Each ``--set key=value`` overrides a field of the ``fast`` preset (or ``--base``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch

from tradyn_agent.argtypes import nonneg_int
from tradyn_agent.evaluation import failure_counts, make_tasks, model_policy_factory, oracle_factory, run_planning
from tradyn_agent.planning import get_preset
from tradyn_agent.pretrained import load_model


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=nonneg_int, required=True, help="tuning-split task-set seed")
    p.add_argument("--tasks", type=int, default=150)
    p.add_argument("--variant", choices=["oracle", "+T+C"], default="oracle")
    p.add_argument("--base", default="fast")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--model", default="", help="model weights for +T+C (default: the shipped lookup model)")
    p.add_argument("--fp32", action="store_true", help="plan +T+C in float32 instead of bf16")
    p.add_argument("--dump", default="", help="write per-task energy and final distance to this .npz")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    overrides = dict(kv.split("=", 1) for kv in args.set)
    cfg = dataclasses.replace(get_preset(args.base), **{k: _value(v) for k, v in overrides.items()})
    tasks = make_tasks(args.tasks, seed=args.seed, split="tuning")
    if args.variant == "oracle":
        factory, cal = oracle_factory(cfg, args.seed), False
    else:
        model = load_model(args.model or "tradyn")
        factory, cal = model_policy_factory(model, True, cfg, args.seed, bf16=not args.fp32), True
    r = run_planning(factory, tasks, calibrate=cal, progress=False)
    out = {
        "variant": args.variant,
        "split": "tuning",
        "seed": args.seed,
        "tasks": args.tasks,
        "overrides": overrides,
        "model": args.model or "shipped",
        "fp32": args.fp32,
        "rollouts": cfg.evaluations(),
        "energy": round(float(np.mean(r["energy"])), 4),
        "failures": failure_counts(r["final_distance"]),
        "seconds": round(float(r["seconds"]), 1),
    }
    print(json.dumps(out))
    if args.dump:
        np.savez(args.dump, energy=r["energy"], final_distance=r["final_distance"])


if __name__ == "__main__":
    main()
