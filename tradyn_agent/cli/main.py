"""The ``tradyn`` command: one subcommand per job. Run ``tradyn <command> --help`` for options.

Importing this module does not load torch: the commands import what they run, and ``tradyn
info`` (a model file's header) and ``tradyn sweep status`` (JSON records) never load it
(:data:`LIGHT_COMMANDS`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from tradyn_agent.cli.configured import COMMANDS as CONFIGURED
from tradyn_agent.cli.configured import parse as parse_configured
from tradyn_agent.infra.argtypes import add_threads_arg as _add_threads_arg
from tradyn_agent.infra.argtypes import nonneg_float as _nonneg_float
from tradyn_agent.infra.argtypes import nonneg_int as _nonneg_int
from tradyn_agent.infra.argtypes import positive_int as _positive_int
from tradyn_agent.infra.argtypes import terrain_or_png_arg as _terrain_or_png_arg
from tradyn_agent.infra.runtime import set_threads as _set_threads


def cmd_merge_data(args: argparse.Namespace) -> None:
    from tradyn_agent.training.data import load_dataset, merge_datasets, save_dataset

    repeats = args.repeat or [1] * len(args.inputs)
    ds = merge_datasets([load_dataset(p) for p in args.inputs], repeats)
    path = save_dataset(ds, args.out)
    print(f"wrote {path}: {len(ds.train)} train + {len(ds.val)} val settings")


def cmd_info(args: argparse.Namespace) -> None:
    """Print a model's config and provenance from its file's header, without loading torch."""
    import json

    from tradyn_agent.model.modelfile import RESERVED_KEYS
    from tradyn_agent.model.pretrained import read_model_header
    from tradyn_agent.training.recipes.files import rebuild_command, recipe_check

    header = read_model_header(args.model)
    metadata = {k: v for k, v in header.items() if k not in RESERVED_KEYS}
    rows = {"model": args.model} | {f"config.{k}": v for k, v in json.loads(header["config"]).items()}
    rows |= metadata or {"provenance": "none recorded (the file has no recipe metadata)"}
    rows["rebuild"] = rebuild_command(metadata) or "no command: the file records no recipe"
    rows["recipe_check"] = recipe_check(metadata)
    width = max(len(k) for k in rows)
    for key, value in rows.items():
        print(f"{key:<{width}}  {value}")


def cmd_interpolate(args: argparse.Namespace) -> None:
    from tradyn_agent.model.network import TradynModel, interpolate_weights

    _set_threads(args.threads, "single")
    mixed = interpolate_weights(TradynModel.load(args.base), TradynModel.load(args.tuned), args.alpha)
    print(f"wrote {mixed.save(args.out)}: (1 - {args.alpha}) * {args.base} + {args.alpha} * {args.tuned}")


def _load_models(args: argparse.Namespace) -> dict:
    from tradyn_agent.model.network import TradynModel
    from tradyn_agent.model.pretrained import load_pretrained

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


def _reward_kwargs(args: argparse.Namespace) -> dict:
    """The env's reward settings given on the command line (none: the env's defaults)."""
    return {} if args.reward_mode is None else {"reward_mode": args.reward_mode}


def _noise_kwargs(args: argparse.Namespace) -> dict:
    return {"action_noise": args.action_noise, "observation_noise": args.observation_noise, "map_noise": args.map_noise}


_PREDICTION_UNITS = {
    "position_m": ("position", "cm", 100.0),
    "velocity_mps": ("velocity", "m/s", 1.0),
    "angle_deg": ("heading", "deg", 1.0),
}


def prediction_table(summary: dict) -> str:
    """The mean prediction errors of :func:`~tradyn_agent.evaluation.protocols.evaluate_prediction` as a text
    table: one row per variant, one column per metric with the values at each reported horizon."""
    from tradyn_agent.infra.tables import text_table

    keys = [k for k, value in next(iter(summary.values()), {}).items() if isinstance(value, float)]
    metrics = list(dict.fromkeys(k.rsplit("_at_", 1)[0] for k in keys))
    horizons = list(dict.fromkeys(k.rsplit("_at_", 1)[1] for k in keys))
    headers = ["variant"]
    for m in metrics:
        label, unit, _ = _PREDICTION_UNITS.get(m, (m, "", 1.0))
        headers.append(f"{label} [{unit}] at {'/'.join(horizons)} steps")
    rows = []
    for v, r in summary.items():
        cells = [v]
        for m in metrics:
            scale = _PREDICTION_UNITS.get(m, (m, "", 1.0))[2]
            spread = r.get("range_over_seeds", {})
            cells.append(" / ".join(_with_range(r[f"{m}_at_{h}"], spread.get(f"{m}_at_{h}"), scale) for h in horizons))
        rows.append(cells)
    return text_table(headers, rows)


def _with_range(mean: float, low_high: list[float] | None, scale: float) -> str:
    """``"2.10"``, or with a range over model seeds ``"2.10 (1.95-2.31)"``."""
    text = f"{mean * scale:.2f}"
    return text if low_high is None else f"{text} ({low_high[0] * scale:.2f}-{low_high[1] * scale:.2f})"


def cmd_evaluate_prediction(args: argparse.Namespace) -> None:
    from tradyn_agent.evaluation.protocols import evaluate_prediction

    _set_threads(args.threads, "batched")
    summary = evaluate_prediction(
        _load_models(args),
        args.out,
        n_tasks=args.tasks,
        horizon=args.horizon,
        seed=args.seed,
        split=args.split,
        **_noise_kwargs(args),
    )
    print(f"mean prediction error on {args.tasks} tasks ({args.split} split, seed {args.seed}):")
    print(prediction_table(summary))
    print(f"wrote {args.out}/prediction.png, prediction.csv, prediction.json")


def _variant_list(text: str) -> list[str]:
    from tradyn_agent.evaluation.protocols import PLANNING_VARIANTS

    names = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in names if v not in PLANNING_VARIANTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown variants {bad or text!r}; choose from {', '.join(PLANNING_VARIANTS)}"
        )
    return names


def cmd_evaluate_planning(args: argparse.Namespace) -> None:
    import json

    from tradyn_agent.configs import COST_PRESETS
    from tradyn_agent.evaluation.protocols import evaluate_planning
    from tradyn_agent.evaluation.summary_text import planning_summary_text

    _set_threads(args.threads, "batched")
    runs = Path(args.out) / "runs"
    before = set(runs.glob("*.npz")) if runs.is_dir() else set()
    preset = args.preset or COST_PRESETS[args.cost]
    summary = evaluate_planning(
        _load_models(args),
        args.out,
        n_tasks=args.tasks,
        seed=args.seed,
        split=args.split,
        preset=preset,
        include_oracle=not args.no_oracle,
        progress=not args.quiet,
        bf16=args.bf16,
        variants=args.variants,
        cost=args.cost,
        ensemble_std_weight=args.ensemble_std_weight,
        **_noise_kwargs(args),
        **_reward_kwargs(args),
    )
    print(f"planning on {args.tasks} tasks ({args.split} split, seed {args.seed}), preset {preset}:")
    print(planning_summary_text(summary))
    if before and set(runs.glob("*.npz")) == before:
        print(f"nothing left to plan: every run was already in {runs}; the summary was rebuilt from them")
    print(f"wrote {args.out}/planning.json, planning.csv and figures")
    if args.json:
        print(json.dumps(summary, indent=2))


def cmd_evaluate_noise(args: argparse.Namespace) -> None:
    from tradyn_agent.evaluation.protocols import noise_study

    _set_threads(args.threads, "batched")
    levels = {k: v for k, v in (("action", args.action), ("observation", args.observation), ("map", args.map)) if v}
    if not levels:
        raise ValueError("give at least one of --action, --observation, --map (noise levels)")
    init = args.init_from
    if init is None:
        from importlib import resources

        init = str(resources.files("tradyn_agent.model") / "pretrained" / "tradyn.safetensors")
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
    from tradyn_agent.infra.tables import text_table

    rows = [
        [kind, level, f"{100 * r.get('+T-C', float('nan')):.0f}", f"{100 * r.get('+T+C', float('nan')):.0f}"]
        + [f"{r['mean_energy_+T+C']:.3f}"]
        for kind, levels in summary.items()
        for level, r in levels.items()
    ]
    headers = ["noise", "level", "success +T-C [%]", "success +T+C [%]", "energy +T+C [sum u^2]"]
    print(f"noise study on {args.tasks} tasks ({args.split} split, seed {args.seed}), success within 5 cm:")
    print(text_table(headers, rows))
    print(f"wrote {args.out}/noise.json and noise.png")


def _model_list(text: str) -> str | list[str]:
    """``--model``: a shipped name, a model file, or comma-separated ones (an ensemble)."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(
            f"expected a shipped model name, a model file or a comma-separated list, got {text!r}"
        )
    return names[0] if len(names) == 1 else names


def cmd_demo(args: argparse.Namespace) -> None:
    import gymnasium as gym
    import numpy as np

    import tradyn_env  # noqa: F401 - registers the env
    from tradyn_agent.planning.calibration import collect_calibration
    from tradyn_agent.planning.policy import MPCPolicy
    from tradyn_env.dynamics import DT
    from tradyn_env.render import draw_annotated_frame, save_gif

    _set_threads(args.threads, "single")
    out = Path(args.out)
    env = gym.make("TerrainUnicycle-v0", terrain=args.terrain, render_mode="rgb_array")
    obs, info = env.reset(seed=args.seed)
    policy = MPCPolicy.from_pretrained(env, model=args.model, online_calibration=False)
    out.mkdir(parents=True, exist_ok=True)
    policy.calibrate(*collect_calibration(env, 10, seed=args.seed))
    u = env.unwrapped
    fps = 50  # GIF viewers slow down shorter frame delays than 20 ms
    title = f"MPC with '{args.model}', terrain {u.terrain_index}, seed {args.seed} (GIF at {fps * DT:g}x real time)"
    trail = [u.state[:2].copy()]

    def frame(step: int) -> np.ndarray:
        return draw_annotated_frame(
            u.agent_terrain,
            u.state,
            u.goal,
            np.array(trail),
            u.config.success_radius,
            title=title,
            step=step,
            distance=float(np.hypot(*(u.state[:2] - u.goal))),
            energy=float(info.get("throttle_energy", 0.0)),
            dt=DT,
        )

    frames = [frame(0)]
    done = False
    t0 = time.time()
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        trail.append(u.state[:2].copy())
        frames.append(frame(len(frames)))
        done = terminated or truncated
    save_gif(frames, out / "demo.gif", fps=fps)
    from PIL import Image

    Image.fromarray(frames[-1]).save(out / "demo.png")
    base = env.unwrapped
    where = f"terrain {base.terrain_index}" if base.terrain_index is not None else f"terrain {base.terrain.name}"
    print(f"{where}, robot {base.robot}, model {args.model}")
    print(
        f"throttle energy {info['throttle_energy']:.3f}, final distance {info['distance'] * 100:.2f} cm, success (5 cm): {info['is_success']}"
    )
    print(f"planning took {time.time() - t0:.1f} s; wrote {out / 'demo.gif'} and {out / 'demo.png'}")


def _add_task_set_args(p: argparse.ArgumentParser) -> None:
    from tradyn_env.tasks import SPLITS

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
    _add_threads_arg(p, "batched")
    p.add_argument("--action-noise", type=_nonneg_float, default=0.0)
    p.add_argument("--observation-noise", type=_nonneg_float, default=0.0)
    p.add_argument("--map-noise", type=_nonneg_float, default=0.0)


def _add_info_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="print a model's config and provenance (recipe, seed, version, data, errors), "
        "the command that rebuilds it and whether the package's recipe still matches",
    )
    p.add_argument("model", help="a shipped model name or a .safetensors file")
    p.set_defaults(func=cmd_info)


def _add_sweep_command(subparsers: argparse._SubParsersAction) -> None:
    from tradyn_agent.cli.sweep import register_cli

    register_cli(subparsers)


LIGHT_COMMANDS: dict[str, Callable[[argparse._SubParsersAction], None]] = {
    "info": _add_info_command,
    "sweep": _add_sweep_command,
}
"""Commands whose parser loads no torch, each with the function that adds it to the parser:
``main`` parses them without building the other commands, some of whose parsers come from modules
that load torch. ``tradyn sweep status`` then reads its JSON files without torch."""


def _root_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    parser = argparse.ArgumentParser(
        prog="tradyn", description="TRADYN: terrain- and robot-aware dynamics models and MPC on TerrainUnicycle-v0."
    )
    return parser, parser.add_subparsers(dest="command", metavar="COMMAND", required=True)


def build_parser() -> argparse.ArgumentParser:
    from tradyn_agent.configs import COST_NAMES, PRESETS
    from tradyn_env import REWARD_MODES

    parser, sub = _root_parser()

    for name, command in CONFIGURED.items():  # listed here, parsed by tyro in main()
        sub.add_parser(name, help=command.help, add_help=False)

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

    _add_info_command(sub)

    p = sub.add_parser("interpolate", help="interpolate the weights of a model and its fine-tuned copy (WiSE-FT)")
    p.add_argument("--base", required=True, help="weights before fine-tuning (.safetensors)")
    p.add_argument("--tuned", required=True, help="fine-tuned weights (.safetensors)")
    p.add_argument("--alpha", type=float, default=0.5, help="weight of --tuned (default: %(default)s)")
    p.add_argument("--out", required=True, help="output .safetensors")
    _add_threads_arg(p, "single")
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
    p.add_argument(
        "--preset",
        default=None,
        choices=sorted(PRESETS),
        help="planner preset (default: the cost's own, fast for --cost paper and fast-reward for --cost reward)",
    )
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
        "--cost",
        default="paper",
        choices=list(COST_NAMES),
        help="planning cost: the paper's objective, or minus the env's return (default: %(default)s)",
    )
    p.add_argument(
        "--reward-mode",
        default=None,
        choices=list(REWARD_MODES),
        help="the env's reward_mode, with its default weights (default: the env's, 'distance')",
    )
    p.add_argument(
        "--ensemble",
        action="store_true",
        help="plan the lookup variants with one ensemble of the --lookup-models files",
    )
    p.add_argument(
        "--ensemble-std-weight",
        type=_nonneg_float,
        default=0.0,
        metavar="K",
        help="an ensemble's pessimistic cost: the members' mean plus K times their standard deviation "
        "(default: %(default)s, the mean)",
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
    _add_threads_arg(p, "batched")
    p.add_argument("--bf16", action="store_true", help="bfloat16 matrix products in planning")
    p.add_argument("--out", default="results/noise")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate_noise)

    p = sub.add_parser(
        "demo", help="plan one episode with a model (shipped, a file or an ensemble); write a GIF and a PNG"
    )
    p.add_argument("--out", default="results/demo", help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--terrain",
        type=_terrain_or_png_arg,
        default="test",
        help="'test' or 'train' (a random map of that set), a built-in index 0..99, or a PNG file (default: %(default)s)",
    )
    p.add_argument(
        "--model",
        type=_model_list,
        default="tradyn",
        help="a shipped model (tradyn, tradyn-no-lookup), a .safetensors file, or comma-separated ones "
        "planned as an ensemble (default: %(default)s)",
    )
    _add_threads_arg(p, "single")
    p.set_defaults(func=cmd_demo)

    from tradyn_agent.baselines import register_cli as register_baselines
    from tradyn_agent.cli.package_data import register_cli as register_package_data
    from tradyn_agent.evaluation.diagnostics import register_cli as register_diagnose
    from tradyn_agent.evaluation.speed import register_cli as register_benchmark

    register_benchmark(sub)
    register_baselines(sub)
    register_diagnose(sub)
    _add_sweep_command(sub)
    register_package_data(sub)
    return parser


def _prog() -> str:
    """How this process was started: ``tradyn`` or ``python -m tradyn_agent.cli``."""
    return "python -m tradyn_agent.cli" if Path(sys.argv[0]).name in ("main.py", "__main__.py") else "tradyn"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tradyn`` console script; returns the exit code (130 / 143 when a
    long job stopped on SIGINT / SIGTERM after its checkpoint)."""
    from tradyn_agent.infra.interrupts import JobInterrupted, resume_command

    argv = list(sys.argv[1:] if argv is None else argv)
    prog = _prog() if argv == sys.argv[1:] else "tradyn"
    run: Callable[[], None]
    if argv and argv[0] in CONFIGURED:
        command, configured = argv[0], CONFIGURED[argv[0]]
        options = parse_configured(command, argv[1:], prog)
        run, resume_flags = (lambda: configured.run(options)), configured.resume_flags
    else:
        if argv and argv[0] in LIGHT_COMMANDS:
            parser, sub = _root_parser()
            LIGHT_COMMANDS[argv[0]](sub)
        else:
            parser = build_parser()
        args = parser.parse_args(argv)
        command, resume_flags = args.command, getattr(args, "resume_flags", ())
        run = lambda: args.func(args)  # noqa: E731
    try:
        run()
    except JobInterrupted as exc:
        again = resume_command(argv, prog, add=resume_flags)
        print(f"tradyn {command}: {exc.message}; resume with: {again}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"tradyn {command}: interrupted (nothing saved since the last checkpoint)", file=sys.stderr)
        return 130
    except (ValueError, TypeError, FileNotFoundError, FileExistsError, IsADirectoryError, FloatingPointError) as exc:
        print(f"tradyn {command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:  # optional extras: stable-baselines3 ([sb3]), matplotlib ([plot])
        print(
            f"tradyn {command}: error: {exc}; install the extras with: pip install 'tradyn[sb3,plot]'",
            file=sys.stderr,
        )
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
