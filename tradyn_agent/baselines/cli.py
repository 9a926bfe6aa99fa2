"""The ``tradyn baselines train|evaluate`` subcommands (:func:`register_cli`)."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from tradyn_agent.baselines.agents import _MODEL_FILE, Agent, RandomPolicy, load_sb3_agents, mpc_agent, oracle_agent
from tradyn_agent.baselines.evaluation import evaluate_agents
from tradyn_agent.baselines.hyperparams import ALGOS, ENV_ID, EPISODE_STEPS, REWARD_MODE, PolicyLike
from tradyn_agent.baselines.report import write_report
from tradyn_agent.baselines.training import (
    _latest_checkpoint,
    _read_record,
    planned_env_steps,
    rollout_steps,
    run_name,
    train_baseline,
)
from tradyn_agent.configs import COST_PRESETS, PRESETS
from tradyn_agent.infra.argtypes import add_threads_arg, positive_int
from tradyn_agent.infra.provenance import describe_file, run_metadata
from tradyn_agent.infra.tables import text_table
from tradyn_env.published import REFERENCE_MODE, beside_published, load_published
from tradyn_env.task import REWARD_MODES
from tradyn_env.tasks import SPLITS

if TYPE_CHECKING:
    pass


def _cmd_train(args: argparse.Namespace) -> None:
    from tradyn_agent.infra.runtime import set_threads

    set_threads(args.threads, "training")
    out, prefix = Path(args.out), run_name(args.algo, args.seed)
    latest = _latest_checkpoint(out, prefix) if out.is_dir() else None
    start = 0 if latest is None else latest[0]
    if start >= args.timesteps:
        print(f"nothing left to do: {prefix} in {out} is at {start:,} env steps, --timesteps is {args.timesteps:,}")
    planned = planned_env_steps(args.algo, args.timesteps, start)
    if planned != args.timesteps and start < args.timesteps:
        unit = rollout_steps(args.algo)
        print(
            f"{args.algo} collects {unit:,} env steps per rollout: training runs from {start:,} to {planned:,} "
            f"env steps (--timesteps {args.timesteps:,} rounded up)"
        )
    path = train_baseline(
        args.algo,
        args.timesteps,
        args.seed,
        args.out,
        progress=not args.quiet,
        checkpoint_every=args.checkpoint_every,
        reward_mode=args.reward_mode,
    )
    record = _read_record(path.with_suffix(".json")) or {}
    print(f"wrote {path}: {record.get('env_steps')} env steps, {record.get('wall_time_s', math.nan):.1f} s in all")


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from tradyn_agent.infra.runtime import set_threads

    set_threads(args.threads, "single")  # one episode at a time: single-task planning
    sb3 = load_sb3_agents(args.agents_dir)
    agents: dict[str, Agent | PolicyLike] = dict(sb3)
    if not args.no_mpc:
        agents["mpc (calibrated)"] = mpc_agent(calibrate=True, preset=args.preset, cost=args.cost)
        agents["mpc (uncalibrated)"] = mpc_agent(calibrate=False, preset=args.preset, cost=args.cost)
        agents["oracle"] = oracle_agent(preset=args.preset, cost=args.cost)
    agents["random"] = RandomPolicy(gym.make(ENV_ID).action_space, seed=args.seed)
    results = evaluate_agents(agents, args.episodes, args.seed, args.split, args.reward_mode)
    out = Path(args.out)
    written = list(write_report(results, Path(args.out_md) if args.out_md else out / "benchmarks.md"))
    raw = Path(args.out_json) if args.out_json else out / "baselines.json"
    raw.parent.mkdir(parents=True, exist_ok=True)
    sb3_files = [describe_file(p) for p in sorted(Path(args.agents_dir).glob("*.zip")) if _MODEL_FILE.fullmatch(p.name)]
    if args.no_mpc:
        mpc = []
    else:
        from tradyn_agent.model.pretrained import load_pretrained

        mpc = [load_pretrained("tradyn")]
    provenance = run_metadata(
        {"mpc": mpc, "sb3": sb3_files},
        preset=None if args.no_mpc else args.preset or COST_PRESETS[args.cost],
        tasks={"split": args.split, "seed": args.seed, "n_tasks": args.episodes},
        reward_mode=args.reward_mode,
        cost=None if args.no_mpc else args.cost,
    )
    raw.write_text(json.dumps({**results, "provenance": provenance}, indent=2) + "\n")
    written.append(raw)
    beside = _beside_published({name: results[name] for name in sb3}, args)
    if beside is not None:
        path = out / "beside-published.md"
        path.write_text(beside + "\n")
        written.append(path)
    print(f"{args.episodes} tasks per agent ({args.split} split, seed {args.seed}), {EPISODE_STEPS} steps each:")
    print(results_table(results))
    print("wrote " + ", ".join(str(p) for p in written))


def _beside_published(results: Mapping[str, Mapping[str, Any]], args: argparse.Namespace) -> str | None:
    """The SB3 agents' rows beside the published table, in its format, when they ran its tasks."""
    ts = load_published()["task_set"]
    if not results:
        return None
    if (args.split, args.seed, args.episodes) != (ts["split"], ts["seed"], ts["n_tasks"]):
        print(
            f"(rows beside the published table need its tasks: --split {ts['split']} --seed {ts['seed']} "
            f"--episodes {ts['n_tasks']})"
        )
        return None
    if args.reward_mode != REFERENCE_MODE:
        print(f"(rows beside the published table need its returns: --reward-mode {REFERENCE_MODE})")
        return None
    table = beside_published(
        {
            name: (
                np.array(m["per_episode"]["success"]),
                np.array(m["per_episode"]["energy"]),
                np.array(m["per_episode"]["return"]),
                m["decision_time_s"],
                False,
            )
            for name, m in results.items()
        }
    )
    print(table)
    return table


def results_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """The results of :func:`evaluate_agents` as a text table with units."""
    headers = ["agent", "return", "success @5 cm [%]", "energy [sum u^2]", "final distance [cm]", "decision [ms/step]"]
    rows = [
        [
            name,
            f"{m['return']:.3f}",
            f"{100 * m['success_rate']:.1f}",
            f"{m['energy']:.2f}",
            f"{100 * m['final_distance']:.1f}",
        ]
        + [f"{1000 * m['decision_time_s']:.2f}"]
        for name, m in results.items()
    ]
    return text_table(headers, rows)


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``baselines train`` and ``baselines evaluate`` to an argparse ``add_subparsers()`` object.

    Each leaf parser sets ``func`` to a callable taking the parsed Namespace.
    """
    p = subparsers.add_parser("baselines", help="train and evaluate SB3 baselines against MPC")
    sub = p.add_subparsers(dest="baselines_command", metavar="ACTION", required=True)

    t = sub.add_parser("train", help="train one SB3 baseline on the training terrains (resumable)")
    t.add_argument("--algo", choices=ALGOS, required=True)
    t.add_argument("--timesteps", type=positive_int, default=100_000, help="env steps in all (default: %(default)s)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs/baselines", help="output folder (default: %(default)s)")
    t.add_argument("--checkpoint-every", type=positive_int, default=None, help="env steps between checkpoints")
    t.add_argument(
        "--reward-mode", choices=REWARD_MODES, default=REWARD_MODE, help="training reward (default: %(default)s)"
    )
    add_threads_arg(t, "training")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("evaluate", help="evaluate trained baselines, MPC, the oracle and a random policy")
    e.add_argument(
        "--agents-dir", default="runs/baselines", help="folder of <algo>_seed<seed>.zip (default: %(default)s)"
    )
    e.add_argument("--episodes", type=positive_int, default=50, help="test tasks per agent (default: %(default)s)")
    e.add_argument("--seed", type=int, default=0, help="task-set seed (default: %(default)s)")
    e.add_argument("--split", choices=SPLITS, default="test", help="task-set split (default: %(default)s)")
    e.add_argument(
        "--out",
        default="results/baselines",
        help="folder for benchmarks.md, img/ and baselines.json (default: %(default)s)",
    )
    e.add_argument("--out-md", default=None, help="markdown report instead of OUT/benchmarks.md")
    e.add_argument("--out-json", default=None, help="raw results instead of OUT/baselines.json")
    e.add_argument("--no-mpc", action="store_true", help="skip the MPC agents (calibrated, uncalibrated, oracle)")
    e.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="planner preset for the MPC agents (default: the cost's own, fast-reward for --cost reward)",
    )
    e.add_argument(
        "--reward-mode", choices=REWARD_MODES, default=REWARD_MODE, help="reward scored (default: %(default)s)"
    )
    e.add_argument(
        "--cost",
        choices=("reward", "paper"),
        default="reward",
        help="planning cost of the MPC agents and the oracle (default: %(default)s, the scored reward)",
    )
    add_threads_arg(e, "single")
    e.set_defaults(func=_cmd_evaluate)
