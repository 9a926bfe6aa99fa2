"""The ``tradyn`` command: one subcommand per job. Run ``tradyn <command> --help`` for options."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence

from tradyn_agent.argtypes import nonneg_float as _nonneg_float
from tradyn_agent.argtypes import nonneg_int as _nonneg_int
from tradyn_agent.argtypes import positive_int as _positive_int
from tradyn_agent.argtypes import terrain_arg as _terrain_arg
from tradyn_agent.planning import PRESETS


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
        rest_fraction=args.rest_fraction,
        action_scale_min=args.action_scale_min,
        planned_fraction=args.planned_fraction,
        planned_perturbation=args.planned_perturbation,
        planned_model=args.planned_model,
    )
    t0 = time.time()
    ds = generate_dataset(cfg, progress=not args.quiet)
    path = save_dataset(ds, args.out)
    print(f"wrote {path}: {len(ds.train)} train + {len(ds.val)} val settings in {time.time() - t0:.1f} s")


def cmd_merge_data(args: argparse.Namespace) -> None:
    from tradyn_agent.data import load_dataset, merge_datasets, save_dataset

    repeats = args.repeat or [1] * len(args.inputs)
    ds = merge_datasets([load_dataset(p) for p in args.inputs], repeats)
    path = save_dataset(ds, args.out)
    print(f"wrote {path}: {len(ds.train)} train + {len(ds.val)} val settings")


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
        lr_final=args.lr_final,
        lr_decay_begin=args.lr_decay_begin,
        bf16=args.bf16,
        val_every=args.val_every,
        checkpoint_every=args.checkpoint_every,
        seed=args.seed,
        device=args.device,
        free_bits=args.free_bits,
        prior_free_bits=args.prior_free_bits,
        param_weight=args.param_weight,
        pretrain_context_steps=args.pretrain_context_steps,
        kl_warmup_steps=args.kl_warmup_steps,
        kl_warmup_start=args.kl_warmup_start,
        kl_warmup_begin=args.kl_warmup_begin,
        time_budget_s=args.time_budget_min * 60.0,
        init_from=args.init_from or "",
    )
    out = train(cfg, resume=args.resume, progress=not args.quiet)
    print(f"run folder: {out} (best weights: {out / 'best.safetensors'})")


def cmd_interpolate(args: argparse.Namespace) -> None:
    from tradyn_agent.model import TradynModel, interpolate_weights

    mixed = interpolate_weights(TradynModel.load(args.base), TradynModel.load(args.tuned), args.alpha)
    print(f"wrote {mixed.save(args.out)}: (1 - {args.alpha}) * {args.base} + {args.alpha} * {args.tuned}")


def _load_models(args: argparse.Namespace) -> dict:
    from tradyn_agent.model import TradynModel
    from tradyn_agent.pretrained import load_pretrained

    ensemble = getattr(args, "ensemble", False)
    if ensemble and not args.lookup_models:
        raise ValueError("--ensemble needs the members' files in --lookup-models (no ensemble ships)")
    lookup = [TradynModel.load(p) for p in args.lookup_models] if args.lookup_models else [load_pretrained("tradyn")]
    no_lookup = (
        [TradynModel.load(p) for p in args.no_lookup_models]
        if args.no_lookup_models
        else [load_pretrained("tradyn-no-lookup")]
    )
    for m in lookup:
        if not m.config.terrain_lookup:
            raise ValueError("a --lookup-models file holds a model without terrain lookup")
    for m in no_lookup:
        if m.config.terrain_lookup:
            raise ValueError("a --no-lookup-models file holds a model with terrain lookup")
    if ensemble:
        lookup = [lookup]  # one ensemble of the given lookup models
    return {"lookup": lookup, "no-lookup": no_lookup}


def _noise_kwargs(args: argparse.Namespace) -> dict:
    return {"action_noise": args.action_noise, "observation_noise": args.observation_noise, "map_noise": args.map_noise}


def cmd_evaluate_prediction(args: argparse.Namespace) -> None:
    import json

    from tradyn_agent.evaluation import evaluate_prediction

    _set_threads(args.threads)
    summary = evaluate_prediction(
        _load_models(args),
        args.out,
        n_tasks=args.tasks,
        horizon=args.horizon,
        seed=args.seed,
        split=args.split,
        **_noise_kwargs(args),
    )
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}/prediction.png, prediction.csv, prediction.json")


def _variant_list(text: str) -> list[str]:
    from tradyn_agent.evaluation import PLANNING_VARIANTS

    names = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in names if v not in PLANNING_VARIANTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown variants {bad or text!r}; choose from {', '.join(PLANNING_VARIANTS)}"
        )
    return names


def cmd_evaluate_planning(args: argparse.Namespace) -> None:
    import json

    from tradyn_agent.evaluation import evaluate_planning

    _set_threads(args.threads)
    summary = evaluate_planning(
        _load_models(args),
        args.out,
        n_tasks=args.tasks,
        seed=args.seed,
        split=args.split,
        preset=args.preset,
        include_oracle=not args.no_oracle,
        progress=not args.quiet,
        bf16=args.bf16,
        variants=args.variants,
        **_noise_kwargs(args),
    )
    for v, r in summary["variants"].items():
        f = r["failures"]
        print(
            f"{v:7s} failures 10/5/1 cm: {f['10cm']}/{f['5cm']}/{f['1cm']} of {r['runs']}   mean energy {r['mean_energy']:.3f}"
        )
    print(f"wrote {args.out}/planning.json, planning.csv and figures")
    if args.json:
        print(json.dumps(summary, indent=2))


def cmd_evaluate_noise(args: argparse.Namespace) -> None:
    import json

    from tradyn_agent.evaluation import noise_study

    _set_threads(args.threads)
    levels = {k: v for k, v in (("action", args.action), ("observation", args.observation), ("map", args.map)) if v}
    if not levels:
        raise ValueError("give at least one of --action, --observation, --map (noise levels)")
    init = args.init_from
    if init is None:
        from importlib import resources

        init = str(resources.files("tradyn_agent") / "pretrained" / "tradyn.safetensors")
    summary = noise_study(
        levels,
        args.out,
        init,
        finetune_steps=args.finetune_steps,
        n_train=args.n_train,
        n_val=args.n_val,
        n_tasks=args.tasks,
        seed=args.seed,
        split=args.split,
        progress=not args.quiet,
        bf16=args.bf16,
        param_weight=args.param_weight,
    )
    print(json.dumps(summary, indent=2))


def cmd_demo(args: argparse.Namespace) -> None:
    from pathlib import Path

    import gymnasium as gym

    import tradyn_env  # noqa: F401 - registers the env
    from tradyn_agent.policy import MPCPolicy, collect_calibration
    from tradyn_env.render import save_gif

    _set_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("TerrainUnicycle-v0", terrain=args.terrain, render_mode="rgb_array")
    obs, info = env.reset(seed=args.seed)
    policy = MPCPolicy.from_pretrained(env, name=args.model, online_calibration=False)
    policy.calibrate(*collect_calibration(env, 10, seed=args.seed))
    frames = [env.render()]
    done = False
    t0 = time.time()
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        frames.append(env.render())
        done = terminated or truncated
    save_gif(frames, out / "demo.gif")
    from PIL import Image

    Image.fromarray(frames[-1]).save(out / "demo.png")
    print(f"terrain {env.unwrapped.terrain_index}, robot {env.unwrapped.robot}")
    print(
        f"throttle energy {info['throttle_energy']:.3f}, final distance {info['distance'] * 100:.2f} cm, success (5 cm): {info['is_success']}"
    )
    print(f"planning took {time.time() - t0:.1f} s; wrote {out / 'demo.gif'} and {out / 'demo.png'}")


def _add_task_set_args(p: argparse.ArgumentParser) -> None:
    from tradyn_agent.tasksets import SPLITS

    p.add_argument(
        "--split",
        choices=SPLITS,
        default="test",
        help="task-set split: 'test' for final numbers, 'tuning' for choices (default: %(default)s)",
    )
    p.add_argument("--seed", type=_nonneg_int, default=0, help="task-set seed (default: %(default)s)")


def _add_model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--lookup-models", nargs="*", default=None, help="model files with terrain lookup (default: shipped 'tradyn')"
    )
    p.add_argument(
        "--no-lookup-models",
        nargs="*",
        default=None,
        help="model files without lookup (default: shipped 'tradyn-no-lookup')",
    )
    p.add_argument(
        "--tasks", type=_positive_int, default=150, help="evaluation tasks on the test terrains (default: %(default)s)"
    )
    _add_task_set_args(p)
    p.add_argument("--threads", type=_positive_int, default=None, help="torch CPU threads")
    p.add_argument("--action-noise", type=_nonneg_float, default=0.0)
    p.add_argument("--observation-noise", type=_nonneg_float, default=0.0)
    p.add_argument("--map-noise", type=_nonneg_float, default=0.0)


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
    p.add_argument(
        "--rest-fraction",
        type=_nonneg_float,
        default=0.0,
        help="fraction of trajectories starting at rest (default: 0)",
    )
    p.add_argument(
        "--action-scale-min",
        type=_nonneg_float,
        default=1.0,
        help="per-trajectory action noise scale drawn from [this, 1] (default: 1, the paper's data)",
    )
    p.add_argument(
        "--planned-fraction",
        type=_nonneg_float,
        default=0.0,
        help="fraction of settings driven by a planner to random goals (default: 0)",
    )
    p.add_argument(
        "--planned-perturbation",
        type=_nonneg_float,
        default=0.2,
        help="max std of the colored noise added to planned actions (default: %(default)s)",
    )
    p.add_argument(
        "--planned-model",
        default="",
        help="plan the planned settings with this model (shipped name or .safetensors) instead of the oracle",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate_data)

    p = sub.add_parser("merge-data", help="concatenate datasets, optionally repeating some training splits")
    p.add_argument("inputs", nargs="+", help="datasets from generate-data")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument(
        "--repeat",
        type=_positive_int,
        nargs="+",
        default=None,
        help="times each input's training settings appear (default: 1 each)",
    )
    p.set_defaults(func=cmd_merge_data)

    p = sub.add_parser("train", help="train a TRADYN model (resumable)")
    p.add_argument("--data", default="data/tradyn-data.npz", help="dataset from generate-data (default: %(default)s)")
    p.add_argument("--out", default="runs/tradyn", help="run folder (default: %(default)s)")
    p.add_argument("--no-lookup", action="store_true", help="train the ablation without terrain lookup")
    p.add_argument("--steps", type=_positive_int, default=5000)
    p.add_argument("--batch-size", type=_positive_int, default=128)
    p.add_argument("--lr", type=_nonneg_float, default=1e-3)
    p.add_argument(
        "--lr-final",
        type=_nonneg_float,
        default=None,
        help="cosine-decay the learning rate to this value at --steps (default: constant --lr)",
    )
    p.add_argument(
        "--lr-decay-begin", type=int, default=0, help="step at which the decay starts (e.g. where a resumed run is)"
    )
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for matrix products")
    p.add_argument("--val-every", type=_positive_int, default=250)
    p.add_argument("--checkpoint-every", type=_positive_int, default=100)
    p.add_argument("--free-bits", type=_nonneg_float, default=0.1, help="per-dimension floor of KL(q(b|C+D)||q(b|C))")
    p.add_argument(
        "--prior-free-bits", type=_nonneg_float, default=0.1, help="per-dimension floor of KL(q(b|{})||N(0,I))"
    )
    p.add_argument(
        "--param-weight",
        type=_nonneg_float,
        default=0.0,
        help="weight of the auxiliary robot-parameter loss on beta (not in the paper; 0 = off)",
    )
    p.add_argument(
        "--pretrain-context-steps",
        type=int,
        default=0,
        help="first train only the context path to give the robot parameters for this many steps (0 = off)",
    )
    p.add_argument(
        "--kl-warmup-steps", type=int, default=1500, help="linear KL-weight warm-up steps (0: off; default %(default)s)"
    )
    p.add_argument(
        "--kl-warmup-start", type=_nonneg_float, default=0.1, help="warm-up starts at this fraction of the KL weight"
    )
    p.add_argument("--kl-warmup-begin", type=int, default=0, help="step at which the warm-up starts (for resumed runs)")
    p.add_argument(
        "--time-budget-min", type=_nonneg_float, default=0.0, help="stop after this many minutes (0: no limit)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=_positive_int, default=None, help="torch CPU threads")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--init-from", default=None, help="start from these weights (fine-tuning) instead of a random init")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("interpolate", help="interpolate the weights of a model and its fine-tuned copy (WiSE-FT)")
    p.add_argument("--base", required=True, help="weights before fine-tuning (.safetensors)")
    p.add_argument("--tuned", required=True, help="fine-tuned weights (.safetensors)")
    p.add_argument("--alpha", type=float, default=0.5, help="weight of --tuned (default: %(default)s)")
    p.add_argument("--out", required=True, help="output .safetensors")
    p.set_defaults(func=cmd_interpolate)

    ev = sub.add_parser("evaluate", help="the paper's evaluation protocols").add_subparsers(
        dest="protocol", metavar="PROTOCOL", required=True
    )
    p = ev.add_parser("prediction", help="prediction error vs horizon for the four variants")
    _add_model_args(p)
    p.add_argument("--horizon", type=_positive_int, default=150)
    p.add_argument("--out", default="results/prediction")
    p.set_defaults(func=cmd_evaluate_prediction)
    p = ev.add_parser("planning", help="MPC success and energy for the four variants and the oracle (resumable)")
    _add_model_args(p)
    p.add_argument("--preset", default="fast", choices=sorted(PRESETS), help="planner preset (default: %(default)s)")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle planner")
    p.add_argument(
        "--variants",
        type=_variant_list,
        metavar="V1,V2",
        help="plan only these, comma-separated and attached with '=' since names start with '-' "
        "(e.g. --variants=-T+C,oracle; default: all); processes with disjoint sets can share one --out",
    )
    p.add_argument("--bf16", action="store_true", help="bfloat16 matrix products in planning")
    p.add_argument(
        "--ensemble",
        action="store_true",
        help="plan the lookup variants with one ensemble of the --lookup-models files",
    )
    p.add_argument("--out", default="results/planning")
    p.add_argument("--json", action="store_true", help="print the whole summary")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate_planning)
    p = ev.add_parser("noise", help="fine-tune on noisy data and plan in the noisy env (resumable)")
    p.add_argument("--action", type=_nonneg_float, nargs="*", default=[], help="action noise levels")
    p.add_argument("--observation", type=_nonneg_float, nargs="*", default=[], help="physical observation noise levels")
    p.add_argument("--map", type=_nonneg_float, nargs="*", default=[], help="terrain-map noise levels")
    p.add_argument("--init-from", default=None, help="model to fine-tune (default: the shipped 'tradyn')")
    p.add_argument("--finetune-steps", type=_positive_int, default=800)
    p.add_argument(
        "--param-weight", type=_nonneg_float, default=0.0, help="fine-tuning's auxiliary robot-parameter loss weight"
    )
    p.add_argument("--n-train", type=_positive_int, default=2000)
    p.add_argument("--n-val", type=_positive_int, default=500)
    p.add_argument("--tasks", type=_positive_int, default=50)
    _add_task_set_args(p)
    p.add_argument("--threads", type=_positive_int, default=None)
    p.add_argument("--bf16", action="store_true", help="bfloat16 matrix products in planning")
    p.add_argument("--out", default="results/noise")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate_noise)

    p = sub.add_parser("demo", help="plan with the shipped model on a test terrain; write a GIF and a PNG")
    p.add_argument("--out", default="demo", help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--terrain", type=_terrain_arg, default="test", help="'test', 'train' or a built-in index")
    p.add_argument("--model", default="tradyn", choices=["tradyn", "tradyn-no-lookup"])
    p.add_argument("--threads", type=_positive_int, default=None)
    p.set_defaults(func=cmd_demo)

    from tradyn_agent.baselines import register_cli as register_baselines
    from tradyn_agent.benchmarking import register_cli as register_benchmark
    from tradyn_agent.sweeps.cli import register_cli as register_sweep

    register_benchmark(sub)
    register_baselines(sub)
    register_sweep(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tradyn`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except (ValueError, TypeError, FileNotFoundError, FileExistsError, FloatingPointError) as exc:
        print(f"tradyn {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:  # optional extras: stable-baselines3 ([sb3]), matplotlib ([plot])
        print(
            f"tradyn {args.command}: error: {exc}; install the extras with: pip install 'tradyn[sb3,plot]'",
            file=sys.stderr,
        )
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
