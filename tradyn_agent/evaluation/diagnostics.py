"""Diagnostics a user runs on a model or planner (``tradyn diagnose ...``).

- :func:`context_probe`: what the context belief knows about the robot (linear-probe R^2).
- :func:`throttle_test`: predicted against true travel of three robots under one throttle.
- :func:`validation_errors` (from :mod:`tradyn_agent.training.train`): 50-step prediction errors on a dataset.
- :func:`score_planner`: energy and failures of planner settings on the tuning split (never the test split).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from tradyn_agent.evaluation.protocols import failure_counts, model_policy_factory, oracle_factory, run_planning
from tradyn_agent.infra.argtypes import nonneg_int, positive_int
from tradyn_agent.model.network import OBS_DIM, TradynModel
from tradyn_agent.planning.optimizer import PlannerConfig, get_preset
from tradyn_agent.training.data import Split
from tradyn_agent.training.train import validation_errors
from tradyn_env.dynamics import RobotParams
from tradyn_env.noise import colored_noise_actions
from tradyn_env.tasks import check_tuning_split, draw_tasks, make_tasks, record_calibration, task_options
from tradyn_env.vector import TerrainUnicycleVectorEnv

__all__ = ["context_probe", "register_cli", "score_planner", "throttle_test", "validation_errors"]

PROBE_ROBOTS = {
    125: RobotParams(4.0, 500.0, 0.5),
    333: RobotParams(2.4, 800.0, 0.5),
    1000: RobotParams(1.0, 1000.0, 0.5),
}
"""Robots of :func:`throttle_test`, keyed by their ``k_throttle / mass`` (N/kg)."""


@torch.no_grad()
def context_probe(
    model: TradynModel, split: Split, n: int = 3000, k: int = 10, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Held-out R^2 of least-squares linear probes from the context to each robot quantity.

    ``k`` transitions of each of the first ``n`` settings' context trajectory are encoded; probes
    from the belief mean (16) and from the aggregated code (128) are fitted on the first two
    thirds of the settings and scored on the rest. Returns ``{feature: {quantity: R^2}}``.
    """
    n = min(int(n), len(split))
    if n < 6:
        raise ValueError(f"context_probe needs at least 6 settings, got {n}")
    rng = np.random.default_rng(seed)
    obs, act, par = split.obs[:n], split.actions[:n], split.params[:n]
    idx = rng.integers(act.shape[2], size=(n, k))
    o = np.take_along_axis(obs[:, 1, :-1], idx[..., None], 1)
    no = np.take_along_axis(obs[:, 1, 1:], idx[..., None], 1)
    a = np.take_along_axis(act[:, 1], idx[..., None], 1)
    code = model.aggregate(model.transition_codes(*(torch.as_tensor(x, device=model.device) for x in (o, a, no))))
    mean = model.belief_from_code(code)[0]
    targets = {
        "log(k_throttle/mass)": np.log(par[:, 1] / par[:, 0]),
        "k_steer": par[:, 2],
        "log mass": np.log(par[:, 0]),
        "log k_throttle": np.log(par[:, 1]),
    }
    fit, test = slice(0, 2 * n // 3), slice(2 * n // 3, None)
    out: dict[str, dict[str, float]] = {}
    for feature, x in (("belief mean", mean.cpu().numpy()), ("code", code.cpu().numpy())):
        x1 = np.column_stack([x, np.ones(n)]).astype(np.float64)
        out[feature] = {}
        for name, y in targets.items():
            w = np.linalg.lstsq(x1[fit], y[fit], rcond=None)[0]
            out[feature][name] = float(1 - ((x1[test] @ w - y[test]) ** 2).mean() / y[test].var())
    return out


@torch.no_grad()
def throttle_test(
    model: TradynModel, n_tasks: int = 30, throttle: float = 0.3, steps: int = 8, seed: int = 0
) -> dict[int, dict[str, float]]:
    """Mean travel (m) of the :data:`PROBE_ROBOTS` under ``steps`` steps of ``throttle`` (steer 0)
    from the starts of tuning-split tasks: ``true``, predicted ``calibrated`` (10 colored-noise
    transitions of the same robot from the same start) and predicted with an ``empty`` context."""
    if not model.config.terrain_lookup:
        raise ValueError("throttle_test needs a model with terrain lookup (it reads the map along the path)")
    tasks = draw_tasks(n_tasks, seed=seed, split="tuning")
    n = len(tasks)
    u = np.tile(np.array([throttle, 0.0], np.float32), (n, steps, 1))
    rng = np.random.default_rng([seed, 17])
    cal_actions = colored_noise_actions(rng, 10, (n,)).astype(np.float32)
    out = {}
    for ratio, robot in PROBE_ROBOTS.items():
        env = TerrainUnicycleVectorEnv(num_envs=n, terrain="test", max_episode_steps=10 + steps + 1)
        obs, _ = env.reset(seed=seed, options={**task_options(tasks), "robot": [robot] * n})
        # 10 transitions from each start (the model reads the observations without the goal),
        # after which the env is back at the starts
        context = tuple(c[..., :OBS_DIM] for c in record_calibration(env, obs, cal_actions))
        start = env.states[:, :2].copy()
        for k in range(steps):
            env.step(u[:, k])
        true = np.linalg.norm(env.states[:, :2] - start, axis=1)
        terrains = [t.terrain for t in tasks]
        row = {"true": float(true.mean())}
        for key, c in (("calibrated", context), ("empty", None)):
            mean, _ = model.rollout(obs[:, :OBS_DIM], u, terrains, context=c)
            row[key] = float(np.linalg.norm(mean[:, -1, :2].cpu().numpy() - obs[:, :2], axis=1).mean())
        out[ratio] = row
        env.close()
    return out


def score_planner(
    planner: str | PlannerConfig,
    n_tasks: int = 150,
    seed: int = 0,
    split: str = "tuning",
    model: TradynModel | None = None,
    bf16: bool = True,
    progress: bool = False,
) -> dict:
    """Energy and failures of a planner on a tuning task set: the oracle (``model=None``) or +T+C
    with ``model``. The test split is refused: it is held out for final numbers."""
    check_tuning_split(split)
    cfg = get_preset(planner)
    tasks = make_tasks(n_tasks, seed, split)
    if model is None:
        factory, calibrate = oracle_factory(cfg, seed), False
    else:
        factory, calibrate = model_policy_factory(model, True, cfg, seed, bf16=bf16), True
    r = run_planning(factory, tasks, calibrate=calibrate, progress=progress)
    return {
        **tasks.describe(),
        "variant": "oracle" if model is None else "+T+C",
        "rollouts_per_plan": cfg.evaluations(),
        "mean_energy": float(np.mean(r["energy"])),
        "failures": failure_counts(r["final_distance"]),
        "seconds": float(r["seconds"]),
        "per_task": {"energy": r["energy"].tolist(), "final_distance_m": r["final_distance"].tolist()},
    }


# -- CLI --------------------------------------------------------------------------------------


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _overrides(pairs: Sequence[str]) -> dict:
    out = {}
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"--set takes KEY=VALUE, got {pair!r}")
        if key not in fields:
            raise ValueError(f"--set {key!r} is not a PlannerConfig field; fields: {sorted(fields)}")
        out[key] = _value(value)
    return out


def _cmd_context(args: argparse.Namespace) -> None:
    from tradyn_agent.model.pretrained import load_model
    from tradyn_agent.training.data import load_dataset

    val = load_dataset(args.data).val
    for name in args.models:
        model = load_model(name)
        print(f"{name}: linear-probe R^2 on held-out validation settings ({min(args.settings, len(val))} settings)")
        for feature, scores in context_probe(model, val, n=args.settings).items():
            print(f"  from the {feature:11s}: " + ", ".join(f"{k} {v:.2f}" for k, v in scores.items()))
        if model.config.terrain_lookup:
            print(f"  travel under throttle 0.3 for 8 steps, {args.tasks} tuning tasks (cm): true / calibrated / empty")
            for ratio, d in throttle_test(model, n_tasks=args.tasks).items():
                print(
                    f"    k_throttle/mass {ratio:4d} N/kg: {100 * d['true']:5.1f} / {100 * d['calibrated']:5.1f} / "
                    f"{100 * d['empty']:5.1f}"
                )


def _cmd_validation(args: argparse.Namespace) -> None:
    from tradyn_agent.model.pretrained import load_model
    from tradyn_agent.training.data import load_dataset

    dataset = load_dataset(args.data)
    print(f"50-step final-position error (cm), {args.split} split of {args.data}, 10 context transitions")
    print(f"{'model':40s} {'calibrated':>10s} {'uncalibrated':>12s}")
    for name in args.models:
        errs = validation_errors(load_model(name), dataset, n_settings=args.settings, split=args.split)
        print(f"{name:40s} {100 * errs['pos_err_calibrated']:10.2f} {100 * errs['pos_err_uncalibrated']:12.2f}")


def _cmd_planner(args: argparse.Namespace) -> None:
    from tradyn_agent.model.pretrained import load_model

    cfg = dataclasses.replace(get_preset(args.base), **_overrides(args.set))
    model = None if args.variant == "oracle" else load_model(args.model)
    r = score_planner(cfg, n_tasks=args.tasks, seed=args.seed, model=model, bf16=not args.fp32, progress=not args.quiet)
    f = r["failures"]
    print(
        f"{r['variant']} on tuning/{args.seed} ({args.tasks} tasks), {r['rollouts_per_plan']} rollouts per plan: "
        f"mean energy {r['mean_energy']:.4f}, failures 10/5/1 cm {f['10cm']}/{f['5cm']}/{f['1cm']}, {r['seconds']:.0f} s"
    )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(r | {"base": args.base, "overrides": _overrides(args.set)}, indent=2) + "\n")


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``diagnose context|validation|planner`` to an argparse ``add_subparsers()`` object."""
    p = subparsers.add_parser("diagnose", help="diagnostics of models and planner settings (tuning data only)")
    sub = p.add_subparsers(dest="diagnose_command", metavar="WHAT", required=True)

    c = sub.add_parser("context", help="what the context belief knows about the robot (probes, throttle test)")
    c.add_argument("models", nargs="+", help="shipped model names or .safetensors files")
    c.add_argument("--data", default="data/tradyn-data.npz", help="dataset whose validation split is probed")
    c.add_argument("--settings", type=positive_int, default=3000, help="validation settings (default: %(default)s)")
    c.add_argument("--tasks", type=positive_int, default=30, help="tuning tasks of the throttle test")
    c.set_defaults(func=_cmd_context)

    v = sub.add_parser("validation", help="50-step prediction error on a dataset, with and without context")
    v.add_argument("data", help="dataset .npz from generate-data")
    v.add_argument("models", nargs="+", help="shipped model names or .safetensors files")
    v.add_argument("--split", choices=["train", "val"], default="val", help="dataset split (default: %(default)s)")
    v.add_argument("--settings", type=positive_int, default=2000, help="first settings used (default: %(default)s)")
    v.set_defaults(func=_cmd_validation)

    q = sub.add_parser("planner", help="energy and failures of planner settings on the tuning split")
    q.add_argument("--seed", type=nonneg_int, default=0, help="tuning-split task-set seed (default: %(default)s)")
    q.add_argument("--tasks", type=positive_int, default=150, help="tasks (default: %(default)s)")
    q.add_argument("--variant", choices=["oracle", "+T+C"], default="oracle", help="(default: %(default)s)")
    q.add_argument("--base", default="fast", help="preset the --set values change (default: %(default)s)")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlannerConfig field")
    q.add_argument("--model", default="tradyn", help="model of +T+C: shipped name or file (default: %(default)s)")
    q.add_argument("--fp32", action="store_true", help="plan +T+C in float32 instead of bf16")
    q.add_argument("--json", default=None, help="also write the result (with per-task numbers) to this file")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(func=_cmd_planner)
