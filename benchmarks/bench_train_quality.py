"""Short training runs per way of computing the bf16 step, three seeds each, same data.

    python benchmarks/bench_train_quality.py --steps 1000 --batch 32 --seeds 0 1 2 --variants emulated float32

Variants (``tradyn_agent.infra.bf16``):

- ``native``: bf16 autocast with the CPU's bf16 kernels (slow on CPUs without bf16 units);
- ``emulated``: bf16 autocast with the products as float32 products rounded to bf16 (what
  ``Trainer`` runs on CPUs without bf16 units);
- ``float32``: no autocast.

Per seed, every variant starts from the same initial weights and draws the same batches. A
variant counts as equivalent to another when its mean validation errors lie within the other's
seed range. Writes the section ``bench-train-quality`` (or ``--section``) of docs/bf16.md.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from tradyn_agent.infra import bf16
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit
from tradyn_agent.training.data import DataConfig, generate_dataset
from tradyn_agent.training.train import TrainConfig, Trainer

METRICS = ("val_loss", "val_pos_err_calibrated", "val_pos_err_uncalibrated")
VARIANTS = {"native": (True, False), "emulated": (True, True), "float32": (False, False)}
"""name: (bf16 autocast, products as rounded float32 products)."""


def final_row(out: Path) -> dict[str, float]:
    """The last validation row of a run's log.csv."""
    with open(out / "log.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("val_loss")]
    return {k: float(rows[-1][k]) for k in METRICS}


def train_once(ds, out: str, variant: str, seed: int, steps: int, batch: int) -> dict[str, float]:
    autocast, emulate = VARIANTS[variant]
    cfg = TrainConfig(
        out=out,
        steps=steps,
        batch_size=batch,
        bf16=autocast,
        seed=seed,
        val_every=steps // 4,
        val_size=200,
        checkpoint_every=steps,
    )
    t = time.time()
    with mock.patch.object(bf16, "products_in_float32", lambda _device: emulate):
        Trainer(cfg, ds).run(progress=False)
    return final_row(Path(out)) | {"seed": seed, "seconds": time.time() - t}


@functools.cache
def _dataset(settings: int):
    """The generated dataset of ``settings`` training settings (deterministic; once per process)."""
    return generate_dataset(DataConfig(n_train=settings, n_val=200), progress=False)


def _job(settings: int, variant: str, seed: int, steps: int, batch: int, threads: int) -> dict[str, float]:
    """One run in a worker process: its own threads, the shared dataset regenerated there."""
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory() as tmp:
        return train_once(_dataset(settings), f"{tmp}/{variant}-{seed}", variant, seed, steps, batch)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--settings", type=int, default=1000, help="training settings of the generated dataset")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--variants", nargs="+", default=["emulated", "float32"], choices=list(VARIANTS))
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--jobs", type=int, default=1, help="runs at once, each in its own process")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--section", default="bench-train-quality", help="docs/bf16.md section to write")
    args = parser.parse_args()
    if args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    commit = short_commit()  # as the run starts: the tree may change while it runs
    # The slowest variant first, so that the runs at once finish close together.
    order = sorted(
        ((v, seed) for seed in args.seeds for v in args.variants), key=lambda vs: list(VARIANTS).index(vs[0])
    )
    results: dict[str, dict[int, dict]] = {v: {} for v in args.variants}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
        futures = {
            pool.submit(_job, args.settings, v, seed, args.steps, args.batch, args.threads): (v, seed)
            for v, seed in order
        }
        for future, (name, seed) in futures.items():
            row = future.result()
            results[name][seed] = row
            print(name, json.dumps(row), flush=True)
    results = {v: [results[v][seed] for seed in args.seeds] for v in args.variants}
    load = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        f"`python benchmarks/bench_train_quality.py --steps {args.steps} --batch {args.batch} --settings "
        f"{args.settings} --seeds {' '.join(map(str, args.seeds))} --variants {' '.join(args.variants)} --jobs "
        f"{args.jobs}` at commit {commit}; {machine_description()}, torch {torch.__version__}, {args.threads} "
        f"thread(s) per run, {args.jobs} run(s) at once, load average "
        f"{' / '.join(load)} at the end. Validation on 200 held-out settings after {args.steps} steps. Per seed, "
        + " / ".join(args.variants)
        + ":",
        "",
        "| seed | " + " | ".join(METRICS) + " | wall time (s) |",
        "|---|" + "---|" * (len(METRICS) + 1),
    ]
    for i, seed in enumerate(args.seeds):
        cells = [" / ".join(f"{results[v][i][k]:.4g}" for v in args.variants) for k in METRICS]
        secs = " / ".join(f"{results[v][i]['seconds']:.0f}" for v in args.variants)
        lines.append(f"| {seed} | " + " | ".join(cells) + f" | {secs} |")
    lines.append("")
    for k in METRICS:
        parts = []
        for v in args.variants:
            x = np.array([r[k] for r in results[v]])
            parts.append(f"{v} {x.mean():.4g} (seeds {x.min():.4g}..{x.max():.4g})")
        lines.append(f"- {k}: " + "; ".join(parts))
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_marked_section(Path(__file__).resolve().parents[1] / "docs" / "bf16.md", args.section, body)


if __name__ == "__main__":
    main()
