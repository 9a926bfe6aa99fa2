"""The `fast` (iCEM) against the `paper` (CEM) planner preset on the same tasks.

    python benchmarks/bench_presets.py --tasks 10                      # shipped model, +T+C
    python benchmarks/bench_presets.py --tasks 150 --dynamics oracle   # the true simulator

The oracle run separates the planner from the model: both presets plan on the exact dynamics.
Writes the section `bench-presets` (model) or `bench-presets-oracle` of docs/performance.md.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from tradyn_agent import load_pretrained
from tradyn_agent.evaluation.protocols import (
    SPLITS,
    failure_counts,
    make_tasks,
    model_policy_factory,
    oracle_factory,
    run_planning,
)
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, model_origin, short_commit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="task-set seed")
    parser.add_argument("--split", choices=SPLITS, default="test", help="task-set split")
    parser.add_argument("--bf16", action="store_true")
    parser.add_argument("--dynamics", choices=["model", "oracle"], default="model")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    oracle = args.dynamics == "oracle"
    model = None if oracle else load_pretrained("tradyn")
    tasks = make_tasks(args.tasks, args.seed, args.split)
    rows = {}
    for preset in ("fast", "paper"):
        t = time.time()
        factory = (
            oracle_factory(preset, args.seed)
            if oracle
            else model_policy_factory(model, True, preset, args.seed, bf16=args.bf16)
        )
        res = run_planning(factory, tasks, calibrate=not oracle, desc=preset)
        rows[preset] = {
            "evaluations_per_control_step": float(res["evaluations_per_step"]),
            "failures_5cm": failure_counts(res["final_distance"])["5cm"],
            "failures_1cm": failure_counts(res["final_distance"])["1cm"],
            "mean_energy": float(np.mean(res["energy"])),
            "seconds": time.time() - t,
        }
        print(preset, json.dumps(rows[preset]))
    threads = torch.get_num_threads()
    ratio = rows["paper"]["evaluations_per_control_step"] / rows["fast"]["evaluations_per_control_step"]
    energy = rows["fast"]["mean_energy"] / rows["paper"]["mean_energy"]
    body = [
        f"Measured {time.strftime('%Y-%m-%d')} with `python benchmarks/bench_presets.py --tasks {args.tasks}"
        f"{' --bf16' if args.bf16 else ''}{' --dynamics oracle' if oracle else ''}` ({threads} thread{'s' if threads != 1 else ''}), "
        f"{'the oracle (exact dynamics)' if oracle else f'lookup + calibration, shipped `tradyn` ({model_origin(model.metadata)})'}, "
        f"the same {args.tasks} "
        f"tasks of task set {args.split}/{args.seed}, commit {short_commit()}, "
        f"{machine_description()}.",
        "",
        "| preset | model evaluations / control step | failures at 5 cm | failures at 1 cm | mean energy (sum u_throttle^2) | wall time (s) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, r in rows.items():
        body.append(
            f"| {name} | {r['evaluations_per_control_step']:,.0f} | {r['failures_5cm']} | {r['failures_1cm']} | {r['mean_energy']:.3f} | {r['seconds']:,.0f} |"
        )
    body += [
        "",
        f"`paper` uses {ratio:.0f}x the model evaluations of `fast`; `fast` energy / `paper` energy = {energy:.3f}.",
    ]
    if not args.no_write:
        write_marked_section(
            Path(__file__).resolve().parents[1] / "docs" / "performance.md",
            "bench-presets-oracle" if oracle else "bench-presets",
            "\n".join(body),
        )


if __name__ == "__main__":
    main()
