"""The ``tradyn`` command: one subcommand per job. Run ``tradyn <command> --help`` for options."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {value}")
    return value


def _set_threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def cmd_generate_data(args: argparse.Namespace) -> None:
    from tradyn_agent.data import DataConfig, generate_dataset, save_dataset

    cfg = DataConfig(
        n_train=args.n_train,
        n_val=args.n_val,
        n_steps=args.n_steps,
        seed=args.seed,
        action_noise=args.action_noise,
        observation_noise=args.observation_noise,
        map_noise=args.map_noise,
    )
    t0 = time.time()
    ds = generate_dataset(cfg, progress=not args.quiet)
    path = save_dataset(ds, args.out)
    print(f"wrote {path}: {len(ds.train)} train + {len(ds.val)} val settings in {time.time() - t0:.1f} s")


def cmd_train(args: argparse.Namespace) -> None:
    from tradyn_agent.train import TrainConfig, train

    _set_threads(args.threads)
    cfg = TrainConfig(
        data=args.data,
        out=args.out,
        terrain_lookup=not args.no_lookup,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        bf16=args.bf16,
        val_every=args.val_every,
        checkpoint_every=args.checkpoint_every,
        seed=args.seed,
        device=args.device,
        free_bits=args.free_bits,
        prior_free_bits=args.prior_free_bits,
        time_budget_s=args.time_budget_min * 60.0,
    )
    out = train(cfg, resume=args.resume, progress=not args.quiet)
    print(f"run folder: {out} (best weights: {out / 'best.safetensors'})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tradyn", description="TRADYN: terrain- and robot-aware dynamics models and MPC on TerrainUnicycle-v0."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("generate-data", help="generate a training/validation dataset through the vector env")
    p.add_argument("--out", default="data/tradyn-data.npz", help="output .npz file (default: %(default)s)")
    p.add_argument("--n-train", type=_positive_int, default=10_000, help="training settings (default: %(default)s)")
    p.add_argument("--n-val", type=_positive_int, default=5_000, help="validation settings (default: %(default)s)")
    p.add_argument("--n-steps", type=_positive_int, default=100, help="actions per trajectory (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--action-noise", type=_nonneg_float, default=0.0, help="std of action noise in the dynamics")
    p.add_argument("--observation-noise", type=_nonneg_float, default=0.0, help="physical observation noise level")
    p.add_argument("--map-noise", type=_nonneg_float, default=0.0, help="terrain-map noise level")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate_data)

    p = sub.add_parser("train", help="train a TRADYN model (resumable)")
    p.add_argument("--data", default="data/tradyn-data.npz", help="dataset from generate-data (default: %(default)s)")
    p.add_argument("--out", default="runs/tradyn", help="run folder (default: %(default)s)")
    p.add_argument("--no-lookup", action="store_true", help="train the ablation without terrain lookup")
    p.add_argument("--steps", type=_positive_int, default=5000)
    p.add_argument("--batch-size", type=_positive_int, default=128)
    p.add_argument("--lr", type=_nonneg_float, default=1e-3)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for matrix products")
    p.add_argument("--val-every", type=_positive_int, default=250)
    p.add_argument("--checkpoint-every", type=_positive_int, default=100)
    p.add_argument("--free-bits", type=_nonneg_float, default=0.1, help="per-dimension floor of KL(q(b|C+D)||q(b|C))")
    p.add_argument(
        "--prior-free-bits", type=_nonneg_float, default=0.1, help="per-dimension floor of KL(q(b|{})||N(0,I))"
    )
    p.add_argument(
        "--time-budget-min", type=_nonneg_float, default=0.0, help="stop after this many minutes (0: no limit)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=_positive_int, default=None, help="torch CPU threads")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tradyn`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except (ValueError, TypeError, FileNotFoundError, FileExistsError) as exc:
        print(f"tradyn {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
