"""Short training runs with the fused training step against the reference step, three seeds each.

    python benchmarks/bench_train_quality.py --steps 1000 --batch 32 --seeds 0 1 2

Both paths train from the same initial weights and batches per seed (bf16 autocast as shipped);
the fused path counts as equivalent when its validation errors lie within the spread of the
reference's seeds. Writes the section `bench-train-quality` of docs/performance.md.
"""

import argparse
import json
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from tradyn_agent.benchmarking import write_section
from tradyn_agent.data import DataConfig, generate_dataset
from tradyn_agent.train import TrainConfig, Trainer

METRICS = ("val_loss", "val_pos_err_calibrated", "val_pos_err_uncalibrated")


def final_row(out: Path) -> dict[str, float]:
    """The last validation row of a run's log.csv."""
    import csv

    with open(out / "log.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("val_loss")]
    return {k: float(rows[-1][k]) for k in METRICS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--settings", type=int, default=1000, help="training settings of the generated dataset")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ds = generate_dataset(DataConfig(n_train=args.settings, n_val=200), progress=False)
    results: dict[str, list[dict]] = {"reference": [], "fused": []}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for name in results:
                cfg = TrainConfig(
                    out=f"{tmp}/{name}-{seed}",
                    steps=args.steps,
                    batch_size=args.batch,
                    bf16=True,
                    fused_step=name == "fused",
                    seed=seed,
                    val_every=args.steps // 4,
                    val_size=200,
                    checkpoint_every=args.steps,
                )
                t = time.time()
                out = Trainer(replace(cfg), ds).run(progress=False)
                row = final_row(out) | {"seed": seed, "seconds": time.time() - t}
                results[name].append(row)
                print(name, json.dumps(row), flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    load = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        f"`python benchmarks/bench_train_quality.py --steps {args.steps} --batch {args.batch} --settings {args.settings} "
        f"--seeds {' '.join(map(str, args.seeds))}` at commit {commit} (2-core CPU, {args.threads} thread(s), "
        f"load average {' / '.join(load)} at the end): bf16 autocast, validation on 200 held-out settings after "
        f"{args.steps} steps. Per seed, reference / fused:",
        "",
        "| seed | " + " | ".join(METRICS) + " | wall time (s) |",
        "|---|" + "---|" * (len(METRICS) + 1),
    ]
    for ref, fused in zip(results["reference"], results["fused"], strict=True):
        cells = [f"{ref[k]:.4g} / {fused[k]:.4g}" for k in METRICS]
        lines.append(f"| {ref['seed']} | " + " | ".join(cells) + f" | {ref['seconds']:.0f} / {fused['seconds']:.0f} |")
    lines.append("")
    for k in METRICS:
        ref = np.array([r[k] for r in results["reference"]])
        fused = np.array([r[k] for r in results["fused"]])
        lines.append(
            f"- {k}: reference {ref.mean():.4g} (seeds {ref.min():.4g}..{ref.max():.4g}), "
            f"fused {fused.mean():.4g} (seeds {fused.min():.4g}..{fused.max():.4g}); "
            f"fused mean inside the reference's seed range: {bool(ref.min() <= fused.mean() <= ref.max())}"
        )
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section(Path(__file__).resolve().parents[1] / "docs" / "performance.md", "bench-train-quality", body)


if __name__ == "__main__":
    main()
