"""The paper's evaluation protocols: prediction error curves, planning success and energy, statistics.

Tasks (paper protocol): test terrains, robot parameters from the paper's ranges, start and goal
uniform in [0.1, 0.9)^2, ``v0 = 0``, heading uniform. Calibration: 10 colored-noise transitions
from the task's start state (other actions than the evaluated ones). Everything is batched over
tasks through the vector env, and seeded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from scipy.stats import wilcoxon
from tqdm.auto import tqdm

from tradyn_agent.infra.files import atomic_path
from tradyn_agent.infra.interrupts import JobInterrupted, raise_if_stopped, stop_on_signals, stop_requested, stop_signal
from tradyn_agent.infra.provenance import model_fingerprint, run_metadata
from tradyn_agent.model.network import OBS_DIM, TradynModel
from tradyn_agent.planning.costs import default_preset, resolve_cost
from tradyn_agent.planning.optimizer import PlannerConfig, get_preset
from tradyn_agent.planning.policy import MPCPolicy, OraclePolicy
from tradyn_env import MAX_EPISODE_STEPS
from tradyn_env.noise import colored_noise_actions
from tradyn_env.tasks import (
    SPLITS,
    TaskSet,
    check_split,
    make_env,
    make_tasks,
    record_calibration,
    task_options,
    task_stream,
)
from tradyn_env.vector import TerrainUnicycleVectorEnv

__all__ = [
    "PLANNING_VARIANTS",
    "SPLITS",
    "THRESHOLDS_M",
    "VARIANTS",
    "TaskSet",
    "compare_energies",
    "evaluate_planning",
    "evaluate_prediction",
    "failure_counts",
    "make_env",
    "make_tasks",
    "model_fingerprint",
    "model_policy_factory",
    "noise_study",
    "oracle_factory",
    "record_calibration",
    "run_planning",
    "task_options",
]

THRESHOLDS_M = (0.10, 0.05, 0.01)


def _plot(name: str, *args) -> None:
    """Call ``tradyn_agent.infra.plots.<name>`` if matplotlib (the ``[plot]`` extra) is installed."""
    try:
        from tradyn_agent.infra import plots
    except ImportError:
        return
    getattr(plots, name)(*args)


def _caption(taskset: TaskSet, model_seeds: int = 1) -> str:
    """A figure caption naming the task set and the number of model seeds."""
    return (
        f"{len(taskset.tasks)} tasks ({taskset.split} split, seed {taskset.seed}), "
        f"{model_seeds} model seed{'s' if model_seeds != 1 else ''}"
    )


VARIANTS = ("-T-C", "-T+C", "+T-C", "+T+C")
PLANNING_VARIANTS = VARIANTS + ("oracle",)
"""What ``evaluate_planning(variants=...)`` accepts: the model variants and the oracle."""
"""Model variants: with/without terrain lookup (T) and calibration (C)."""


# ---------------------------------------------------------------------------------------------
# Planning
# ---------------------------------------------------------------------------------------------


def run_planning(
    policy_factory: Callable[[TerrainUnicycleVectorEnv], MPCPolicy | OraclePolicy],
    taskset: TaskSet,
    calibrate: bool,
    episode_steps: int = MAX_EPISODE_STEPS,
    progress: bool = True,
    desc: str = "plan",
    **env_kwargs,
) -> dict[str, np.ndarray]:
    """Run every task for ``episode_steps`` steps (no early stop) with one batched policy.

    Returns arrays over tasks: ``final_distance`` (m), ``energy`` (sum of throttle^2),
    ``returns`` (the summed env rewards, under ``env_kwargs``' reward settings),
    ``positions`` (n, steps + 1, 2), executed ``actions`` (n, steps, 2), ``seconds`` (wall time),
    ``evaluations_per_step``. Inside :func:`~tradyn_agent.infra.interrupts.stop_on_signals`, a stop
    request ends the run after the current control step with
    :class:`~tradyn_agent.infra.interrupts.JobInterrupted` (the unfinished run is not returned).
    """
    n = len(taskset.tasks)
    env = make_env(n, max_episode_steps=episode_steps, **env_kwargs)
    obs, _ = env.reset(seed=taskset.env_seed, options=taskset.options())
    policy = policy_factory(env)
    if calibrate and isinstance(policy, MPCPolicy):
        policy.calibrate(*taskset.calibration)
    positions = [env.states[:, :2].copy()]
    executed = []
    returns = np.zeros(n)
    start = np.ones(n, dtype=bool)
    t0 = time.time()
    for t in tqdm(range(episode_steps), desc=desc, unit="step", disable=not progress, leave=False):
        if stop_requested():
            raise JobInterrupted(stop_signal(), f"{desc} stopped at control step {t} of {episode_steps}")
        actions, _ = policy.predict(obs, episode_start=start)
        start[:] = False
        obs, reward, _, _, info = env.step(actions)
        returns += reward
        positions.append(env.states[:, :2].copy())
        executed.append(actions)
    return {
        "final_distance": info["distance"].copy(),
        "energy": info["throttle_energy"].copy(),
        "returns": returns,
        "positions": np.stack(positions, 1),
        "actions": np.stack(executed, 1).astype(np.float32),
        "seconds": np.array(time.time() - t0),
        "evaluations_per_step": np.array(policy.evaluations / (n * episode_steps)),
    }


def failure_counts(final_distance: np.ndarray, thresholds: Sequence[float] = THRESHOLDS_M) -> dict[str, int]:
    """Tasks whose final distance exceeds each threshold, keyed like ``"10cm"``."""
    return {f"{round(t * 100)}cm": int(np.sum(final_distance > t)) for t in thresholds}


def compare_energies(energies: dict[str, np.ndarray], solved: np.ndarray) -> dict[str, dict[str, dict[str, float]]]:
    """Pairwise comparison on tasks every variant solved (paper's figure).

    For each ordered pair (a, b): 20 % / median / 80 % quantiles of ``E_a - E_b`` and the p-value
    of a one-sided Wilcoxon signed-rank test of ``E_a < E_b``.
    """
    out: dict[str, dict[str, dict[str, float]]] = {}
    for a, ea in energies.items():
        out[a] = {}
        for b, eb in energies.items():
            if a == b:
                continue
            diff = ea[solved] - eb[solved]
            if diff.size == 0:
                out[a][b] = {"q20": math.nan, "median": math.nan, "q80": math.nan, "p_less": math.nan, "n": 0}
                continue
            p = float(wilcoxon(ea[solved], eb[solved], alternative="less").pvalue) if np.any(diff != 0) else 1.0
            q20, med, q80 = np.quantile(diff, [0.2, 0.5, 0.8])
            out[a][b] = {"q20": float(q20), "median": float(med), "q80": float(q80), "p_less": p, "n": int(diff.size)}
    return out


def ratio_of_means_ci(a: np.ndarray, b: np.ndarray, reps: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """``mean(a) / mean(b)`` over paired tasks, with a 95 % bootstrap interval: ``(ratio, low, high)``.

    Args:
        a: (n,) values per task, or (seeds, n) per model seed and task (e.g. one planner's energy
            with each of several models).
        b: the reference's values on the same tasks: (n,), or (seeds, n) with its own seeds.
        reps, seed: bootstrap replicates and their random seed.

    The tasks are resampled with their pairs kept together and, for a 2-d ``a`` or ``b``, the
    seeds of each are resampled too, independently (a two-level bootstrap over tasks and seeds);
    a 1-d array and a (1, n) one give the same interval.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    rows, ref = (a if a.ndim == 2 else a[None]), (b if b.ndim == 2 else b[None])
    if (
        a.ndim not in (1, 2)
        or b.ndim not in (1, 2)
        or 0 in rows.shape
        or 0 in ref.shape
        or rows.shape[1] != ref.shape[1]
    ):
        raise ValueError(
            f"a and b must be (n,) or (seeds, n) with n > 0 equal tasks, got shapes {a.shape} and {b.shape}"
        )
    rng = np.random.default_rng(seed)
    n = ref.shape[1]
    idx = rng.integers(0, n, (reps, n))

    def resampled_means(values: np.ndarray) -> np.ndarray:
        if values.shape[0] == 1:
            return values[0][idx].mean(axis=1)
        seeds = rng.integers(0, values.shape[0], (reps, values.shape[0]))
        return values[seeds[:, :, None], idx[:, None, :]].mean(axis=(1, 2))

    numerators = resampled_means(rows)  # drawn first: a 1-d b keeps the intervals it always had
    low, high = np.quantile(numerators / resampled_means(ref), [0.025, 0.975])
    return float(rows.mean() / ref.mean()), float(low), float(high)


def model_policy_factory(
    model: TradynModel | Sequence[TradynModel],
    calibrate: bool,
    preset: str | PlannerConfig,
    seed: int,
    bf16: bool = False,
    online_calibration: bool = False,
    cost: str = "paper",
    ensemble_std_weight: float = 0.0,
):
    """A factory for :func:`run_planning` that plans with ``model`` on each sub-env's agent map
    (``online_calibration``: see :class:`MPCPolicy`; ``cost``: a name of
    :data:`~tradyn_agent.planning.costs.COST_NAMES`, ``"reward"`` under the env's reward settings;
    ``ensemble_std_weight``: the cost's ensemble aggregation, see :class:`~tradyn_agent.planning.costs.PaperCost`)."""

    def factory(env: TerrainUnicycleVectorEnv) -> MPCPolicy:
        return MPCPolicy(
            model,
            lambda: env.agent_terrains,
            preset=preset,
            seed=seed,
            use_context=calibrate,
            online_calibration=online_calibration,
            bf16=bf16,
            cost=resolve_cost(cost, env.config, ensemble_std_weight),
        )

    return factory


def oracle_factory(preset: str | PlannerConfig, seed: int, cost: str = "paper"):
    """A factory for :func:`run_planning` with the oracle planner (``cost`` as for :func:`model_policy_factory`)."""
    return lambda env: OraclePolicy.from_env(env, preset=preset, seed=seed, cost=cost)


def evaluate_planning(
    models: dict[str, Sequence[TradynModel]],
    out: str | Path,
    n_tasks: int = 150,
    seed: int = 0,
    split: str = "test",
    preset: str | PlannerConfig | None = None,
    include_oracle: bool = True,
    progress: bool = True,
    bf16: bool = False,
    variants: Sequence[str] | None = None,
    cost: str = "paper",
    ensemble_std_weight: float = 0.0,
    **env_kwargs,
) -> dict:
    """The planning protocol for the four variants (+ oracle); resumable per (variant, model seed).

    Each run is stored with a fingerprint of what made it (model weights, preset, tasks, noise);
    resuming with anything else is an error, not a silent reuse. On SIGINT/SIGTERM the current
    control step finishes, the unfinished run is dropped (the stored ones are kept) and
    :class:`~tradyn_agent.infra.interrupts.JobInterrupted` is raised; the same call resumes.

    Args:
        models: ``{"lookup": [models...], "no-lookup": [models...]}`` (one per model seed; an
            entry may be a list of models, planned with as one ensemble).
        out: folder for ``runs/*.npz``, ``planning.csv``, ``planning.json`` and figures.
        n_tasks, seed, split: the task set (:func:`make_tasks`); final numbers on ``split="test"``.
        variants: plan only these (e.g. ``["+T+C", "oracle"]``; None: all); runs of the others
            already in ``out`` are still summarised, so several processes can share one folder.
        cost: the planning cost of every variant, ``"paper"`` or ``"reward"`` (minus the return
            under the env's reward settings, e.g. ``reward_mode="terminal"`` in ``env_kwargs``).
        preset: the planner; None: the cost's own (``"fast"``, or ``"fast-reward"`` for ``"reward"``).
        ensemble_std_weight: ``k`` of the ensembles' pessimistic cost, the members' mean plus
            ``k`` times their standard deviation (:class:`~tradyn_agent.planning.costs.PaperCost`,
            :class:`~tradyn_agent.planning.costs.RewardCost`); 0: the mean. Single models ignore it.
        env_kwargs: the env's noise levels and reward settings.

    Returns:
        The summary written to ``planning.json`` (:func:`summarize_planning`): per variant the
        failures and means over all runs (tasks x model seeds) and ``per_seed`` rows; the energy
        comparison and the +T+C / oracle ratio over the seeds (docs/reproduce.md).
    """
    if variants is not None:
        unknown = sorted(set(variants) - set(PLANNING_VARIANTS))
        if unknown:
            raise ValueError(f"unknown variants {unknown}; choose from {list(PLANNING_VARIANTS)}")
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    taskset = make_tasks(n_tasks, seed, split, **env_kwargs)
    if preset is None:
        preset = default_preset(cost)
    cfg = get_preset(preset)
    resolve_cost(cost, ensemble_std_weight=ensemble_std_weight)  # a bad name or weight fails here, before any planning
    # the weight is recorded only where set, so runs stored before it existed still match
    weight = {"ensemble_std_weight": float(ensemble_std_weight)} if ensemble_std_weight else {}
    common = {**taskset.describe(), "preset": dataclasses.asdict(cfg), "env": env_kwargs, "cost": cost, **weight}
    jobs: list[tuple[str, int, Callable, bool, dict]] = []
    for key, tag in (("no-lookup", "-T"), ("lookup", "+T")):
        for i, model in enumerate(models.get(key, [])):
            meta = common | {"model": model_fingerprint(model), "bf16": bf16}
            for cal in (False, True):
                factory = model_policy_factory(
                    model, cal, preset, seed + i, bf16, cost=cost, ensemble_std_weight=ensemble_std_weight
                )
                jobs.append((f"{tag}{'+' if cal else '-'}C", i, factory, cal, meta))
    if include_oracle:
        jobs.append(("oracle", 0, oracle_factory(preset, seed, cost), False, common))
    results: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    asked = [(v, i) for v, i, *_ in jobs if variants is None or v in variants]  # what a stop message counts
    with stop_on_signals():
        for variant, i, factory, cal, meta in jobs:
            path = out / "runs" / f"{variant}_seed{i}.npz"
            key = json.dumps(meta, sort_keys=True, default=str)
            if path.exists():
                results[(variant, i)] = _stored_run(path, key)
                continue
            if variants is not None and variant not in variants:
                continue
            stored = f"{sum(job in results for job in asked)} of {len(asked)} runs stored in {out / 'runs'}"
            raise_if_stopped(f"planning stopped before {variant} seed {i}; {stored}")
            try:
                res = run_planning(factory, taskset, cal, progress=progress, desc=f"{variant} seed {i}", **env_kwargs)
            except JobInterrupted as exc:
                raise JobInterrupted(exc.signum, f"planning {exc.message} (run dropped); {stored}") from None
            with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a run file is complete or absent
                np.savez(f, config=np.array(key), **res)
            results[(variant, i)] = res
    provenance = run_metadata(models, taskset, preset, env=env_kwargs, bf16=bf16, cost=cost, **weight)
    return summarize_planning(results, out, taskset, provenance)


def _stored_run(path: Path, key: str) -> dict[str, np.ndarray]:
    """The arrays of a stored planning run, checked against the fingerprint ``key`` of this call."""
    with np.load(path) as f:
        stored = str(f["config"]) if "config" in f.files else None
        if stored != key:
            raise ValueError(
                f"{path} was planned with another model, preset, task set or noise than this call "
                "(or by an older version); pass a new out folder or delete the file"
            )
        return {k: f[k] for k in f.files if k != "config"}


def summarize_planning(
    results: dict[tuple[str, int], dict[str, np.ndarray]], out: Path, taskset: TaskSet, provenance: dict | None = None
) -> dict:
    """Write ``planning.csv`` (per task), ``planning.json`` (summary, with ``provenance`` from
    :func:`~tradyn_agent.infra.provenance.run_metadata`) and figures (the trajectories' only where
    every run holds its ``positions``); returns the summary."""
    import csv

    variants = sorted(
        {v for v, _ in results}, key=lambda v: PLANNING_VARIANTS.index(v) if v in PLANNING_VARIANTS else 99
    )
    with open(out / "planning.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "model_seed", "task", "final_distance_m", "throttle_energy"])
        for (v, i), r in sorted(results.items()):
            for k, (d, e) in enumerate(zip(r["final_distance"], r["energy"], strict=True)):
                w.writerow([v, i, k, f"{d:.6f}", f"{e:.6f}"])
    summary: dict = {**taskset.describe(), "variants": {}}
    energies, distances = {}, {}  # variant -> (model seeds, tasks)
    model_seeds = {}  # variant -> its model seeds, in the rows' order
    for v in variants:
        seeds = [(i, r) for (vv, i), r in sorted(results.items()) if vv == v]
        model_seeds[v] = [i for i, _ in seeds]
        if len({len(r["final_distance"]) for _, r in seeds}) > 1:
            raise ValueError(f"the runs of variant {v!r} hold different task counts; plan every seed on one task set")
        d = np.stack([r["final_distance"] for _, r in seeds])
        e = np.stack([r["energy"] for _, r in seeds])
        energies[v], distances[v] = e, d
        summary["variants"][v] = {
            "runs": d.size,
            "failures": failure_counts(d.ravel()),
            "mean_energy": float(e.mean()),
            "mean_return": float(np.mean(np.concatenate([r["returns"] for _, r in seeds]))),
            "median_final_distance_m": float(np.median(d)),
            "mean_final_distance_m": float(d.mean()),
            "seconds_per_run": float(np.mean([float(r["seconds"]) for _, r in seeds])),
            "evaluations_per_control_step": float(np.mean([float(r["evaluations_per_step"]) for _, r in seeds])),
            "per_seed": [
                {
                    "model_seed": i,
                    "failures": failure_counts(r["final_distance"]),
                    "mean_energy": float(np.mean(r["energy"])),
                    "mean_return": float(np.mean(r["returns"])),
                }
                for i, r in seeds
            ],
        }
    model_variants = [v for v in variants if v != "oracle"]
    if model_variants and len({energies[v].shape for v in model_variants}) == 1:
        # tasks every variant solved with every model seed; energies compared as per-task means over the seeds
        solved = np.all([(distances[v] <= 0.05).all(0) for v in model_variants], axis=0)
        summary["solved_by_all"] = int(solved.sum())
        summary["comparison"] = compare_energies({v: energies[v].mean(0) for v in model_variants}, solved)
    if "oracle" in energies and "+T+C" in energies and energies["oracle"].shape[1] == energies["+T+C"].shape[1]:
        mpc, mpc_d = energies["+T+C"], distances["+T+C"]
        oracle, oracle_ok = energies["oracle"][0], distances["oracle"][0] <= 0.05
        both = (mpc_d <= 0.05).all(0) & oracle_ok  # solved by the oracle and with every model seed
        if both.any():
            ratio, low, high = ratio_of_means_ci(mpc[:, both], oracle[both])
            summary["energy_vs_oracle_+T+C"] = {"ratio": ratio, "ci95": [low, high], "n_tasks": int(both.sum())}
            if len(mpc) > 1:
                per_seed = []
                for i, e, d in zip(model_seeds["+T+C"], mpc, mpc_d, strict=True):
                    own = (d <= 0.05) & oracle_ok
                    r, lo, hi = ratio_of_means_ci(e[own], oracle[own]) if own.any() else (math.nan,) * 3
                    per_seed.append({"model_seed": i, "ratio": r, "ci95": [lo, hi], "n_tasks": int(own.sum())})
                summary["energy_vs_oracle_+T+C"]["per_seed"] = per_seed
    summary["provenance"] = provenance if provenance is not None else run_metadata(taskset=taskset)
    (out / "planning.json").write_text(json.dumps(summary, indent=2))
    if all("positions" in r for r in results.values()):  # runs joined from sweep jobs keep no trajectories
        _plot("plot_trajectories", results, taskset, out / "planning_trajectories.png")
    if "comparison" in summary:
        seeds = len({i for _, i in results})
        _plot("plot_comparison", summary["comparison"], out / "planning_comparison.png", _caption(taskset, seeds))
    return summary


# ---------------------------------------------------------------------------------------------
# Prediction
# ---------------------------------------------------------------------------------------------


def prediction_trajectories(
    n_tasks: int = 150, horizon: int = 150, seed: int = 0, split: str = "test", **env_kwargs
) -> tuple[TaskSet, np.ndarray, np.ndarray]:
    """Trajectories from the tasks of ``split``/``seed``: the task set (with calibration),
    observations (n, T + 1, 10) and colored-noise actions (n, T, 2)."""
    taskset = make_tasks(n_tasks, seed, split, **env_kwargs)
    env = make_env(n_tasks, max_episode_steps=horizon + 1, **env_kwargs)
    obs, _ = env.reset(seed=taskset.env_seed + n_tasks, options=taskset.options())
    rng = np.random.default_rng(task_stream(split, seed, "prediction"))
    actions = colored_noise_actions(rng, horizon, (n_tasks,)).astype(np.float32)
    traj = [obs]
    for t in range(horizon):
        obs, *_ = env.step(actions[:, t])
        traj.append(obs)
    return taskset, np.stack(traj, 1), actions


@torch.no_grad()
def prediction_errors_per_step(
    model: TradynModel, taskset: TaskSet, obs: np.ndarray, actions: np.ndarray, calibrate: bool
) -> dict[str, np.ndarray]:
    """Per task and step: position error (m), |velocity error| (m/s), wrapped angle error (deg)."""
    terrains = [t.terrain for t in taskset.tasks]
    ctx = tuple(c[..., :OBS_DIM] if c.shape[-1] == 10 else c for c in taskset.calibration) if calibrate else None
    mean, _ = model.rollout(obs[:, 0, :OBS_DIM], actions, terrains, context=ctx)
    mean = mean.cpu().numpy()
    true = obs[:, 1:, :5]
    pos = np.linalg.norm(mean[..., :2] - true[..., :2], axis=-1)
    vel = np.abs(mean[..., 2] - true[..., 2])
    ang_pred = np.arctan2(mean[..., 4], mean[..., 3])
    ang_true = np.arctan2(true[..., 4], true[..., 3])
    ang = np.degrees(np.abs((ang_pred - ang_true + np.pi) % (2 * np.pi) - np.pi))
    return {"position_m": pos, "velocity_mps": vel, "angle_deg": ang}


def evaluate_prediction(
    models: dict[str, Sequence[TradynModel]],
    out: str | Path,
    n_tasks: int = 150,
    horizon: int = 150,
    seed: int = 0,
    split: str = "test",
    **env_kwargs,
) -> dict:
    """The prediction protocol for the four variants on the tasks of ``split``/``seed``; writes
    ``prediction.csv``/``.json``/``.png``.

    Returns:
        ``{variant: {"<metric>_at_<steps>": mean error}}`` over tasks and model seeds; with several
        models per variant also ``"seeds"`` and ``"range_over_seeds"``: ``{"<metric>_at_<steps>":
        [lowest, highest]}`` of the seeds' mean errors.
    """
    import csv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    taskset, obs, actions = prediction_trajectories(n_tasks, horizon, seed, split, **env_kwargs)
    curves: dict[str, dict[str, np.ndarray]] = {}
    per_seed: dict[str, list[dict[str, np.ndarray]]] = {}
    for key, tag in (("no-lookup", "-T"), ("lookup", "+T")):
        for cal in (False, True):
            errs = [prediction_errors_per_step(m, taskset, obs, actions, cal) for m in models.get(key, [])]
            if errs:
                variant = f"{tag}{'+' if cal else '-'}C"
                curves[variant] = {k: np.concatenate([e[k] for e in errs]) for k in errs[0]}
                per_seed[variant] = errs
    with open(out / "prediction.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "metric", "step", "mean", "q20", "q80"])
        for v, c in curves.items():
            for metric, arr in c.items():
                for t in range(arr.shape[1]):
                    q20, q80 = np.quantile(arr[:, t], [0.2, 0.8])
                    w.writerow([v, metric, t + 1, f"{arr[:, t].mean():.6f}", f"{q20:.6f}", f"{q80:.6f}"])
    summary = {
        v: {
            f"{metric}_at_{h}": float(arr[:, h - 1].mean())
            for metric, arr in c.items()
            for h in (50, 100, horizon)
            if h <= horizon
        }
        for v, c in curves.items()
    }
    for v, errs in per_seed.items():
        if len(errs) > 1:
            spread = {}
            for key in summary[v]:
                metric, steps = key.rsplit("_at_", 1)
                seed_means = [float(e[metric][:, int(steps) - 1].mean()) for e in errs]
                spread[key] = [min(seed_means), max(seed_means)]
            summary[v] |= {"seeds": len(errs), "range_over_seeds": spread}
    provenance = run_metadata(models, taskset, horizon_steps=horizon, env=env_kwargs)
    (out / "prediction.json").write_text(json.dumps(summary | {"provenance": provenance}, indent=2))
    seeds = max(len(models.get(k, [])) for k in ("lookup", "no-lookup"))
    _plot("plot_prediction", curves, out / "prediction.png", _caption(taskset, seeds))
    return summary


# ---------------------------------------------------------------------------------------------
# Noise study
# ---------------------------------------------------------------------------------------------

NOISE_KINDS = {"action": "action_noise", "observation": "observation_noise", "map": "map_noise"}


def noise_study(
    levels: dict[str, Sequence[float]],
    out: str | Path,
    init_from: str | Path,
    finetune_steps: int = 800,
    n_train: int = 2000,
    n_val: int = 500,
    n_tasks: int = 50,
    seed: int = 0,
    split: str = "test",
    preset: str | PlannerConfig = "fast",
    progress: bool = True,
    bf16: bool = False,
    param_weight: float = 0.0,
) -> dict:
    """Train lookup models on noisy data and plan in the equally noisy env, with and without calibration.

    For each noise kind (``"action"``, ``"observation"``, ``"map"``) and level, a dataset is
    generated at that noise level and a model is fine-tuned from ``init_from`` for
    ``finetune_steps`` steps (a smaller budget than the shipped models'; resumable), then
    evaluated with the planning protocol on the first ``n_tasks`` tasks of ``split``/``seed``
    (``seed`` also seeds the data). ``param_weight`` is the fine-tuning's
    auxiliary robot-parameter loss weight (``TrainConfig.param_weight``). Writes ``noise.json`` and
    ``noise.png``; returns the summary ``{kind: {level: {"+T+C": success, "+T-C": success}}}``.
    On SIGINT/SIGTERM the fine-tuning or planning in progress stops after its checkpoint and
    :class:`~tradyn_agent.infra.interrupts.JobInterrupted` is raised; the same call resumes.
    """
    from tradyn_agent.training.data import DataConfig, generate_dataset
    from tradyn_agent.training.train import TrainConfig, train

    check_split(split)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {}
    with stop_on_signals():
        for kind, values in levels.items():
            if kind not in NOISE_KINDS:
                raise ValueError(f"unknown noise kind {kind!r}; choose from {sorted(NOISE_KINDS)}")
            for level in values:
                tag = f"{kind}-{level:g}"
                env_kwargs = {NOISE_KINDS[kind]: float(level)}
                run = out / tag / "train"
                raise_if_stopped(f"noise study stopped before {tag}; the finished levels are stored in {out}")
                if _unfinished(run, finetune_steps):
                    data = generate_dataset(
                        DataConfig(n_train=n_train, n_val=n_val, seed=seed, **env_kwargs), progress=progress
                    )
                    raise_if_stopped(f"noise study stopped after generating the {tag} data (not kept)")
                    # Fine-tuning a trained model: no KL warm-up (it would start at a tenth of the
                    # weight) and a lower learning rate than from scratch.
                    cfg = TrainConfig(
                        out=str(run),
                        init_from=str(init_from),
                        steps=finetune_steps,
                        lr=3e-4,
                        kl_warmup_steps=0,
                        bf16=True,
                        seed=seed,
                        val_every=max(1, finetune_steps // 4),
                        val_size=256,
                        param_weight=param_weight,
                    )
                    train(cfg, resume=(run / "last.pt").exists(), progress=progress, dataset=data)
                model = TradynModel.load(run / "best.safetensors")
                result = evaluate_planning(
                    {"lookup": [model]},
                    out / tag,
                    n_tasks=n_tasks,
                    seed=seed,
                    split=split,
                    preset=preset,
                    include_oracle=False,
                    progress=progress,
                    bf16=bf16,
                    **env_kwargs,
                )
                summary.setdefault(kind, {})[f"{level:g}"] = {
                    v: 1.0 - r["failures"]["5cm"] / r["runs"] for v, r in result["variants"].items()
                } | {"mean_energy_+T+C": result["variants"]["+T+C"]["mean_energy"]}
    provenance = run_metadata(
        [TradynModel.load(init_from)],
        preset=preset,
        tasks={"split": split, "seed": seed, "n_tasks": n_tasks},
        finetune_steps=finetune_steps,
        n_train=n_train,
        n_val=n_val,
        data_seed=seed,
        param_weight=param_weight,
        bf16=bf16,
    )
    (out / "noise.json").write_text(json.dumps(summary | {"provenance": provenance}, indent=2))
    caption = f"{n_tasks} tasks ({split} split, seed {seed}), fine-tuned {finetune_steps} steps"
    _plot("plot_noise", summary, out / "noise.png", n_tasks, caption)
    return summary


def _unfinished(run: Path, steps: int) -> bool:
    """Whether the training run in ``run`` has not yet reached ``steps``."""
    if not (run / "last.pt").exists() or not (run / "best.safetensors").exists():
        return True
    state = torch.load(run / "last.pt", map_location="cpu", weights_only=True)
    return int(state["step"]) < steps
