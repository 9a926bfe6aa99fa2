"""The report of a baselines sweep: the table and the learning curves of docs/benchmarks.md.

:func:`load_results` reads the done jobs of a sweep output folder (``tradyn sweep run ... --out
DIR``): ``baseline`` jobs grouped by algorithm (one run per seed), ``planning`` shards joined per
variant into full task sets. Every agent is scored per task of one final task set (success: final
distance below :data:`SUCCESS_RADIUS_M`; throttle energy); :func:`summarize` aggregates the runs
with :mod:`tradyn_env.stats` (IQM, mean, 95 % stratified bootstrap intervals over runs, the
probability that MPC +T+C improves on each agent); :func:`write_sweep_report` writes the table
between the baselines markers of a markdown file and the learning-curve figure.
"""

from __future__ import annotations

import heapq
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from tradyn_agent.baselines import (
    ENV_ID,
    EPISODE_STEPS,
    MARKER_END,
    MARKER_START,
    RandomPolicy,
    evaluate_agents,
    write_between_markers,
)
from tradyn_agent.infra.provenance import git_commit, machine_description, short_commit
from tradyn_agent.infra.tables import format_duration
from tradyn_agent.model.pretrained import PRETRAINED
from tradyn_agent.sweeps.jobs import DEFAULT_MODELS, RESULT_FILE
from tradyn_agent.sweeps.runner import SWEEP_RECORD, sweep_status
from tradyn_env.benchmark import terminal_return
from tradyn_env.checks import positive_int
from tradyn_env.published import RETURN_COLUMNS, score_cells, table_header
from tradyn_env.stats import Interval, format_interval, iqm, mean, score_summary, stratified_bootstrap_ci
from tradyn_env.task import EnvConfig
from tradyn_env.tasks import make_tasks

SUCCESS_RADIUS_M = EnvConfig.success_radius
"""Success: final distance to the goal below this (m), the env's ``is_success``."""
REFERENCE = "MPC +T+C"
"""The agent whose probability of improving on each other agent the table gives (where a sweep
has it with the paper's cost only, that row: :func:`reference_name`)."""


def reference_name(agents: dict[str, Any]) -> str:
    """:data:`REFERENCE`, or its paper-cost row where the sweep planned +T+C with that cost only."""
    paper = f"{REFERENCE} (paper cost)"
    return paper if REFERENCE not in agents and paper in agents else REFERENCE


def recipe_env_steps(model: str) -> int | None:
    """Env steps of every dataset the recipe of ``model`` generates (its training interaction):
    a shipped model's name or a model file whose recipe is known
    (:func:`tradyn_agent.training.recipes.model_recipe`); None otherwise."""
    from tradyn_agent.training.recipes import model_recipe

    recipe = model_recipe(model)
    return None if recipe is None else recipe.env_steps


_PLANNING_KEYS = ("planner", "split", "seed", "bf16")
"""What the shards of one planning row share."""
_ADDED_PLANNING_KEYS = {"bf16": False}
"""Keys of :data:`_PLANNING_KEYS` that planning results gained later, with what a result that
records none did (bf16: made before planning jobs had the field, in float32); the others are required."""


def _shared_value(result: dict[str, Any], key: str) -> Any:
    """``result[key]`` of a planning shard, or its default for a key added later."""
    return result.get(key, _ADDED_PLANNING_KEYS[key]) if key in _ADDED_PLANNING_KEYS else result[key]


@dataclass(frozen=True)
class AgentRuns:
    """One agent's scores on the final task set and its costs (one row of the table).

    Attributes:
        name: e.g. ``"ppo"``, ``"MPC +T+C"``, ``"oracle"``, ``"random"``.
        success: (runs, tasks) 1.0 where the final distance is below :data:`SUCCESS_RADIUS_M`.
        energy: (runs, tasks) sum of squared throttle per episode.
        returns: (runs, tasks) episode return under the benchmark's objective
            (``reward_mode="terminal"``, default weights; :func:`~tradyn_env.benchmark.terminal_return`).
        jobs: the sweep jobs the scores come from.
        env_steps: training env steps per run (empty: no online training).
        dataset_env_steps: env steps of the dataset its dynamics model was trained on (MPC).
        train_wall_time_s: training wall time per run (s).
        cpu_seconds: sum over its jobs of job wall time x threads (None: threads not recorded).
        decision_time_s: mean time of one decision per step and task (s).
        batched: the decision time is a batched planner's: shard wall time / (tasks x steps).
        family: for planning rows, the name without the model's label (rows of one family differ
            only in their model: points of one curve over dataset sizes); None for others.
        final_distance: (runs, tasks) final distance to the goal (m); planning rows only.
        model_seeds: planning rows: each run's model seed (from the model file; None where the
            job did not record it), in the runs' order.
        evaluations_per_step: planning rows: model evaluations per control step, mean over jobs.
        reward_mode: baselines: the reward they trained on (``"terminal"``, the objective, or
            ``"distance"``); None for others.
        cost: planning rows: the cost they planned with (``"reward"`` or ``"paper"``; None: not
            recorded, made before planning jobs had the field, with the paper's cost).
        selected: baselines whose final model is the checkpoint of highest tuning-split return
            (``select_tasks``): per run ``(env steps of that checkpoint, tuning tasks)``; empty:
            the final model is the run's last.
    """

    name: str
    success: np.ndarray
    energy: np.ndarray
    returns: np.ndarray
    jobs: tuple[str, ...] = ()
    env_steps: tuple[int, ...] = ()
    dataset_env_steps: int | None = None
    train_wall_time_s: tuple[float, ...] = ()
    cpu_seconds: float | None = None
    decision_time_s: float | None = None
    batched: bool = False
    family: str | None = None
    final_distance: np.ndarray | None = None
    model_seeds: tuple[int | None, ...] = ()
    evaluations_per_step: float | None = None
    reward_mode: str | None = None
    cost: str | None = None
    selected: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class Curve:
    """A baseline's learning curve: ``env_steps`` (checkpoints,) mean over seeds, and per-task
    ``success`` / ``energy`` / ``returns`` of shape (checkpoints, seeds, tasks)."""

    algo: str
    env_steps: np.ndarray
    success: np.ndarray
    energy: np.ndarray
    returns: np.ndarray


@dataclass
class SweepResults:
    """What :func:`load_results` read from a sweep output folder.

    Attributes:
        outs: the output folders.
        sweeps: their ``sweep.json`` records (``sha256``, ``source``), in the same order.
        counts: jobs per state (``done``, ``failed``, ``pending``).
        tasks: the final task set ``(split, seed, n_tasks)``.
        curve_tasks: tasks of each checkpoint evaluation (the first ones of the set); None: no baselines.
        agents: name -> :class:`AgentRuns`, in the sweep's order (random last).
        curves: algorithm -> :class:`Curve`.
        left_out: why agents with done jobs are not in the table (incomplete planning variants).
        job_provenance: the distinct ``(commit, tradyn version, machine)`` the done jobs recorded.
        threads: the distinct thread counts the done jobs ran with.
        presets: the distinct planner presets of the planning jobs.
        job_cpu_s: done job name -> its wall time x threads (CPU-seconds); None where the job
            recorded no thread count.
    """

    outs: tuple[Path, ...]
    sweeps: tuple[dict[str, Any], ...]
    counts: dict[str, int]
    tasks: tuple[str, int, int]
    curve_tasks: int | None
    agents: dict[str, AgentRuns]
    curves: dict[str, Curve]
    left_out: list[str] = field(default_factory=list)
    job_provenance: list[tuple[str, str, str]] = field(default_factory=list)
    threads: list[int] = field(default_factory=list)
    presets: list[str] = field(default_factory=list)
    job_cpu_s: dict[str, float | None] = field(default_factory=dict)


def cluster_hours(job_seconds: list[float], cores: int) -> float:
    """Wall time (h) of jobs of the given lengths (s, one core each) on ``cores`` cores, each
    next-longest job going to the first free core (longest-processing-time-first packing: at
    most 4/3 of the shortest possible, and never below the longest job)."""
    positive_int("cores", cores)
    if any(not np.isfinite(t) or t < 0 for t in job_seconds):
        raise ValueError(f"job times must be finite and >= 0 s, got {job_seconds!r}")
    free = [0.0] * cores  # a heap of the times at which each core is next free
    for t in sorted(job_seconds, reverse=True):
        heapq.heapreplace(free, free[0] + t)
    return max(free) / 3600.0


CLUSTER_CORES = (2, 4, 8, 16, 32)
"""Core counts the report's cost note extrapolates to (2: a machine like the 2-core one here)."""


def _success(distance: Any) -> np.ndarray:
    return (np.asarray(distance, dtype=float) < SUCCESS_RADIUS_M).astype(float)


def start_distances(split: str, seed: int, n_tasks: int) -> np.ndarray:
    """(n_tasks,) distance from start to goal (m) of the first ``n_tasks`` tasks of ``split``/``seed``."""
    tasks = make_tasks(n_tasks, seed, split).tasks
    return np.array([np.hypot(*(np.asarray(t.state[:2], dtype=float) - t.goal)) for t in tasks])


def _returns(distance: Any, energy: Any, start: np.ndarray) -> np.ndarray:
    """Returns under the benchmark's objective of episodes (..., tasks) from the first tasks of a set."""
    distance = np.asarray(distance, dtype=float)
    return terminal_return(start[: distance.shape[-1]], distance, energy)


def _cpu_seconds(records: list[dict[str, Any]]) -> float | None:
    if any("threads" not in r for r in records):
        return None
    return float(sum(_job_cpu_seconds(r) for r in records))


def _job_cpu_seconds(record: dict[str, Any]) -> float:
    """A job's CPU time over all its attempts (``cpu_time_s``; results written before it was
    recorded: this attempt's wall time x threads)."""
    return float(record.get("cpu_time_s", record["wall_time_s"] * record["threads"]))


def _baseline(algo: str, records: list[dict[str, Any]]) -> tuple[AgentRuns, Curve, tuple[str, int, int], int]:
    """The row and curve of one algorithm's runs; also its final task set and its curve's task count."""
    names = [r["job"] for r in records]
    for r in records:
        if r["result"]["final"] is None:
            raise ValueError(f"baseline job {r['job']!r} has no final evaluation: set final_tasks in the sweep file")
    first = records[0]["result"]
    budgets = [c["budget"] for c in first["checkpoints"]]
    for r in records[1:]:
        other = [c["budget"] for c in r["result"]["checkpoints"]]
        if other != budgets:
            raise ValueError(
                f"{algo} runs {names[0]!r} and {r['job']!r} have different checkpoint budgets ({budgets} and {other})"
            )
    curve_tasks = {c["n_tasks"] for r in records for c in r["result"]["checkpoints"]}
    if len(curve_tasks) != 1:
        raise ValueError(f"the checkpoints of {algo} ({names}) are evaluated on different task counts {curve_tasks}")
    final = [r["result"]["final"] for r in records]
    tasksets = {
        (r["result"]["eval"]["split"], r["result"]["eval"]["seed"], f["n_tasks"])
        for r, f in zip(records, final, strict=True)
    }
    if len(tasksets) != 1:
        raise ValueError(f"the final evaluations of {algo} ({names}) use different task sets {sorted(tasksets)}")
    # Results written before jobs recorded the reward trained on the only reward there was then.
    modes = {r["result"].get("reward_mode", "distance") for r in records}
    if len(modes) != 1:
        raise ValueError(f"the runs of {algo} ({names}) trained on different rewards {sorted(modes)}")
    # A selecting run's costs are the whole run's, its last model's record (``final_last``).
    spent = [r["result"].get("final_last", f) for r, f in zip(records, final, strict=True)]
    split, seed, n_tasks = next(iter(tasksets))
    start = start_distances(split, seed, n_tasks)
    distance = np.array([f["per_task"]["final_distance"] for f in final], dtype=float)
    energy = np.array([f["per_task"]["energy"] for f in final], dtype=float)
    row = AgentRuns(
        name=algo,
        success=_success(distance),
        energy=energy,
        returns=_returns(distance, energy, start),
        jobs=tuple(names),
        env_steps=tuple(int(f["env_steps"]) for f in spent),
        train_wall_time_s=tuple(float(f["wall_time_s"]) for f in spent),
        cpu_seconds=_cpu_seconds(records),
        decision_time_s=float(np.mean([f["decision_time_s"] for f in final])),
        reward_mode=modes.pop(),
        selected=_selections(algo, records),
    )

    def per_task(key: str) -> np.ndarray:
        points = [r["result"]["checkpoints"] for r in records]
        values = [[point[k]["per_task"][key] for point in points] for k in range(len(budgets))]
        return np.array(values, dtype=float)

    curve = Curve(
        algo,
        np.mean([[c["env_steps"] for c in r["result"]["checkpoints"]] for r in records], axis=0),
        _success(per_task("final_distance")),
        per_task("energy"),
        _returns(per_task("final_distance"), per_task("energy"), start),
    )
    return row, curve, tasksets.pop(), curve_tasks.pop()


def _selections(algo: str, records: list[dict[str, Any]]) -> tuple[tuple[int, int], ...]:
    """Per run, ``(env steps, tuning tasks)`` of the checkpoint its final model is (empty: none
    selected); the runs of one algorithm select all or none."""
    chosen = [r["result"].get("selection") for r in records]
    if all(c is None for c in chosen):
        return ()
    if any(c is None for c in chosen):
        names = [r["job"] for r, c in zip(records, chosen, strict=True) if c is None]
        raise ValueError(f"the {algo} runs {names} report their last model, the other {algo} runs a selected one")
    return tuple((int(c["env_steps"]), int(c["n_tasks"])) for c in chosen)


def _planning(variant: str, records: list[dict[str, Any]]) -> tuple[AgentRuns | None, tuple[str, int, int], str | None]:
    """A variant's row from its shards, one run per model (the seeds of one recipe are runs of one
    row); None when some model's shards do not cover the task set, with the reason."""
    first = records[0]
    for r in records[1:]:
        for key in _PLANNING_KEYS:
            mine, theirs = _shared_value(first["result"], key), _shared_value(r["result"], key)
            if theirs != mine:
                raise ValueError(
                    f"planning shards {first['job']!r} and {r['job']!r} of variant {variant!r} differ in "
                    f"{key!r} ({mine!r} and {theirs!r}); one variant is one evaluation"
                )
        if r["config"]["n_tasks"] != first["config"]["n_tasks"]:
            raise ValueError(
                f"planning shards {first['job']!r} and {r['job']!r} of variant {variant!r} are taken from task sets "
                f"of {first['config']['n_tasks']} and {r['config']['n_tasks']} tasks"
            )
    n_tasks = int(first["config"]["n_tasks"])
    taskset = (first["result"]["split"], int(first["result"]["seed"]), n_tasks)
    by_model: dict[Any, list[dict[str, Any]]] = {}
    for r in records:
        model = r["result"]["model"]
        by_model.setdefault(tuple(model) if isinstance(model, list) else model, []).append(r)
    models = [shards[0]["result"]["model"] for shards in by_model.values()]
    weight = first["result"].get("ensemble_std_weight", 0.0)
    recorded = first["result"].get("model_recipe")  # None: recorded without one, or none known
    recipe_name = recorded["name"] if recorded else None
    shown = next((m for m in models if m == DEFAULT_MODELS.get(variant[:2])), models[0])  # a run's model names the row
    name = planning_name(variant, first["result"].get("cost"), shown, recipe_name, weight)
    distance, energy = np.full((len(by_model), n_tasks), np.nan), np.full((len(by_model), n_tasks), np.nan)
    for run, shards in enumerate(by_model.values()):
        owner: dict[int, str] = {}
        for r in shards:
            res = r["result"]
            for i, d, e in zip(res["task_indices"], res["final_distance"], res["energy"], strict=True):
                if i in owner:
                    raise ValueError(
                        f"planning shards {owner[i]!r} and {r['job']!r} of variant {variant!r} both hold task {i} "
                        "with one model; shards of a variant must not overlap"
                    )
                owner[i] = r["job"]
                distance[run, i], energy[run, i] = d, e
        if len(owner) != n_tasks:
            done = [r["job"] for r in shards]
            return None, taskset, f"{name}: its done shards {done} cover {len(owner)} of {n_tasks} tasks"
    row = AgentRuns(
        name=name,
        family=_planning_family(variant, first["result"].get("cost"), _members(shown), weight),
        success=_success(distance),
        energy=energy,
        returns=_returns(distance, energy, start_distances(*taskset)),
        jobs=tuple(r["job"] for r in records),
        dataset_env_steps=recorded["env_steps"]
        if recorded
        else (recipe_env_steps(shown) if isinstance(shown, str) else None),
        cpu_seconds=_cpu_seconds(records),
        decision_time_s=sum(r["result"]["seconds"] for r in records) / (len(by_model) * n_tasks * EPISODE_STEPS),
        batched=True,
        final_distance=distance,
        model_seeds=tuple(shards[0]["result"].get("model_seed") for shards in by_model.values()),
        evaluations_per_step=float(np.mean([r["result"]["evaluations_per_step"] for r in records])),
        cost=first["result"].get("cost"),
    )
    return row, taskset, None


def _run_group(result: dict[str, Any]) -> Any:
    """What makes planning runs the runs of one row: one model's recipe (its seeds are runs), or
    else the model (a file of unknown recipe, or an ensemble's members)."""
    model, recorded = result["model"], result.get("model_recipe")
    if isinstance(model, list):
        return tuple(model)
    return ("recipe", recorded["sha256"]) if recorded else model


def _members(model: str | list[str] | None) -> int:
    """How many models a planning job planned with (a list: an ensemble; None: the oracle, 0)."""
    return len(model) if isinstance(model, list) else int(model is not None)


def planning_name(
    variant: str,
    cost: str | None,
    model: str | list[str] | None = None,
    recipe: str | None = None,
    std_weight: float = 0.0,
) -> str:
    """The table's name of a planning variant: the reward cost is the benchmark's; the paper
    cost gets a tag (MPC with ``cost="paper"`` is a row of its own). Results that record no cost
    (made before jobs had the field; they planned with the paper's) keep the variant's name. A
    model other than the variant's shipped default is named in brackets: its recipe's name, or
    else its file. An ensemble (``model`` a list) is named with its size and, for a pessimistic
    cost, its std weight."""
    label = None
    if isinstance(model, list):
        label = recipe or ", ".join(_model_label(m) for m in model)
    elif model is not None and model != DEFAULT_MODELS.get(variant[:2]):
        label = recipe or _model_label(model)
    return _planning_family(variant, cost, _members(model), std_weight, label)


def _planning_family(variant: str, cost: str | None, members: int, std_weight: float, label: str | None = None) -> str:
    """:func:`planning_name` of ``members`` models, with ``label`` in brackets when given; without
    it, the name of the rows that share a curve (one variant, cost and ensemble size)."""
    name = "oracle" if variant == "oracle" else f"MPC {variant}"
    if members > 1:
        name += f" ensemble of {members}" + (f" (mean + {std_weight:g} std)" if std_weight else "")
    if label:
        name += f" [{label}]"
    return f"{name} (paper cost)" if cost == "paper" else name


def _model_label(model: str) -> str:
    """A shipped model's name, or a model file's last three path parts."""
    return model if model in PRETRAINED else "/".join(Path(model).parts[-3:])


def _read(reader: Callable[[str, list[dict[str, Any]]], Any], group: str, records: list[dict[str, Any]]) -> Any:
    """``reader(group, records)``, a result.json without an expected entry named in a ValueError."""
    try:
        return reader(group, records)
    except KeyError as exc:
        jobs = [r.get("job") for r in records]
        raise ValueError(
            f"the result.json of jobs {jobs} ({group}) lacks the entry {exc}: not a sweep's result"
        ) from None


def random_agent(tasks: tuple[str, int, int], seed: int = 0) -> AgentRuns:
    """:class:`~tradyn_agent.baselines.RandomPolicy` scored on the task set ``(split, seed, n_tasks)``."""
    split, task_seed, n_tasks = tasks
    env = gym.make(ENV_ID)
    policy = RandomPolicy(env.action_space, seed=seed)
    env.close()
    m = evaluate_agents({"random": policy}, n_tasks, seed=task_seed, split=split)["random"]
    distance, energy = m["per_episode"]["final_distance"], m["per_episode"]["energy"]
    return AgentRuns(
        name="random",
        success=_success(distance)[None],
        energy=np.array(energy, dtype=float)[None],
        returns=_returns(distance, energy, start_distances(split, task_seed, n_tasks))[None],
        decision_time_s=m["decision_time_s"],
    )


def load_results(out: str | Path | Sequence[str | Path], random: bool = True) -> SweepResults:
    """Read the done jobs of one sweep output folder, or of several that make one comparison
    (e.g. ``final`` and ``mpc-curve``), leaving failed and pending jobs counted and out; with
    ``random``, also score a random policy on the same final task set.

    Raises ValueError for results that do not make one comparison: overlapping or inconsistent
    planning shards, baselines without a final evaluation, agents on different task sets, a job
    name in two folders, two planning evaluations with one row name.
    """
    outs = [Path(out).resolve()] if isinstance(out, (str, Path)) else [Path(o).resolve() for o in out]
    if not outs:
        raise ValueError("no sweep output folder given")
    counts = {"done": 0, "failed": 0, "pending": 0}
    records: list[dict[str, Any]] = []
    folder_of: dict[str, Path] = {}
    for folder in outs:
        for status in sweep_status(folder):
            counts[status.status] += 1
            if status.name in folder_of:
                raise ValueError(
                    f"job {status.name!r} is in both {folder_of[status.name]} and {folder}: one comparison names "
                    "each job once"
                )
            folder_of[status.name] = folder
            if status.status == "done":
                records.append(json.loads((status.folder / RESULT_FILE).read_text()))
    baselines: dict[str, list[dict]] = {}
    planning: dict[tuple, list[dict]] = {}  # a cost, a model or an ensemble's aggregation is a row of its own
    for r in records:
        if r["kind"] == "baseline":
            baselines.setdefault(r["result"]["algo"], []).append(r)
        elif r["kind"] == "planning":
            res = r["result"]
            key = (res["variant"], res.get("cost"), _run_group(res), res.get("ensemble_std_weight", 0.0))
            planning.setdefault(key, []).append(r)
    if not baselines and not planning:
        described = ", ".join(str(o) for o in outs)
        raise ValueError(f"{described} has no done baseline or planning job ({counts})")
    agents: dict[str, AgentRuns] = {}
    curves: dict[str, Curve] = {}
    tasksets: dict[tuple[str, int, int], list[str]] = {}
    curve_tasks: dict[int, list[str]] = {}
    left_out = []
    for algo, runs in baselines.items():
        row, curves[algo], taskset, n_curve = _read(_baseline, algo, runs)
        agents[algo] = row
        tasksets.setdefault(taskset, []).append(algo)
        curve_tasks.setdefault(n_curve, []).append(algo)
    for (variant, *_), shards in planning.items():
        row, taskset, why = _read(_planning, variant, shards)
        if row is None:
            left_out.append(why)
            continue
        if row.name in agents:
            raise ValueError(
                f"planning jobs {list(agents[row.name].jobs)} and {list(row.jobs)} are different evaluations that "
                f"share the row name {row.name!r} (models of unknown recipe with the same file name, or a recipe "
                "name given to two recipes); one comparison names each row once"
            )
        agents[row.name] = row
        tasksets.setdefault(taskset, []).append(row.name)
    if len(tasksets) > 1:
        described = "; ".join(f"{split}/{seed}, {n} tasks: {names}" for (split, seed, n), names in tasksets.items())
        raise ValueError(f"the agents are evaluated on different final task sets ({described})")
    if len(curve_tasks) > 1:
        raise ValueError(f"the learning curves use different task counts per checkpoint: {curve_tasks}")
    if not agents:
        raise ValueError(f"{', '.join(map(str, outs))} has no agent with a complete evaluation: {'; '.join(left_out)}")
    (tasks,) = tasksets
    if random:
        agents["random"] = random_agent(tasks)
    presets = sorted({r["config"]["preset"] for r in records if r["kind"] == "planning"})
    provenance = {
        (
            r.get("provenance", {}).get("commit") or "unknown",
            r.get("provenance", {}).get("tradyn_version", "unknown"),
            r.get("provenance", {}).get("machine", "unknown"),
        )
        for r in records
    }
    return SweepResults(
        outs=tuple(outs),
        sweeps=tuple(json.loads((o / SWEEP_RECORD).read_text()) for o in outs),
        counts=counts,
        tasks=tasks,
        curve_tasks=next(iter(curve_tasks)) if curve_tasks else None,
        agents=agents,
        curves=curves,
        left_out=left_out,
        job_provenance=sorted(provenance),
        threads=sorted({r["threads"] for r in records if "threads" in r}),
        presets=presets,
        job_cpu_s={r["job"]: _job_cpu_seconds(r) if "threads" in r else None for r in records},
    )


# ---------------------------------------------------------------------------------------------
# Aggregates
# ---------------------------------------------------------------------------------------------


def summarize(agent: AgentRuns, reference: AgentRuns | None, reps: int = 2000, seed: int = 0) -> dict[str, Interval]:
    """:func:`tradyn_env.stats.score_summary` of ``agent``: IQM and mean of success and energy
    with 95 % stratified bootstrap intervals over runs, and the probability that ``reference``
    (when given and not ``agent``) improves on it (keys ``p_success``, ``p_energy``); and the
    same IQM and mean of the return (``return_iqm``, ``return_mean``)."""
    ref = None if reference is None or reference is agent else (reference.success, reference.energy)
    return score_summary(agent.success, agent.energy, ref, reps=reps, seed=seed, returns=agent.returns)


# ---------------------------------------------------------------------------------------------
# Table
# ---------------------------------------------------------------------------------------------


def _fmt_steps(agent: AgentRuns) -> str:
    if agent.env_steps:
        low, high = min(agent.env_steps), max(agent.env_steps)
        return f"{low:,}" if low == high else f"{low:,}-{high:,}"
    return "-" if agent.dataset_env_steps is None else f"{agent.dataset_env_steps:,} (dataset)"


def cost_cells(agent: AgentRuns) -> list[str]:
    """The table's cells of ``agent`` before the scores: runs, env steps, training wall time,
    CPU-hours and decision time per step."""
    wall = format_duration(float(np.mean(agent.train_wall_time_s)) if agent.train_wall_time_s else None)
    cpu = "-" if agent.cpu_seconds is None else f"{agent.cpu_seconds / 3600:.2f}"
    decision = "-" if agent.decision_time_s is None else f"{1000 * agent.decision_time_s:.2f} ms"
    return [
        str(agent.success.shape[0]),
        _fmt_steps(agent),
        wall,
        cpu,
        decision + (" (batched)" if agent.batched else ""),
    ]


def _row(agent: AgentRuns, s: dict[str, Interval]) -> str:
    return "| " + " | ".join([agent.name, *cost_cells(agent), *score_cells(s, agent.success.shape[0])]) + " |"


def _provenance(results: SweepResults, commit: str | None = None) -> str:
    named = []
    for sweep in results.sweeps:
        source = Path(str(sweep.get("source", "?")))
        try:
            source_text = source.relative_to(Path.cwd()).as_posix()
        except ValueError:
            source_text = source.name
        named.append(f"`{source_text}` (sha256 {str(sweep.get('sha256', '?'))[:12]})")
    split, seed, n_tasks = results.tasks
    counts = results.counts
    skipped = counts["failed"] + counts["pending"]
    jobs = f"{counts['done']} of {sum(counts.values())} jobs done" + (
        f" ({counts['failed']} failed, {counts['pending']} pending: left out)" if skipped else ""
    )
    made = "; ".join(f"commit {short_commit(c)}, tradyn {v}, {m}" for c, v, m in results.job_provenance)
    threads = "/".join(str(t) for t in results.threads) or "not recorded"
    parts = [
        f"*{'Sweep' if len(named) == 1 else 'Sweeps'} {' + '.join(named)} · {jobs}",
        f"jobs ran at {made}, {threads} thread(s) per job",
        f"task set {split}/{seed}, {n_tasks} tasks"
        + ("" if results.curve_tasks is None else f" (learning curves: the first {results.curve_tasks})"),
    ]
    if results.presets:
        parts.append("planner preset " + ", ".join(f"`{p}`" for p in results.presets))
    parts.append(
        f"report by `tradyn sweep report` at commit {short_commit(commit)}, {machine_description()} · "
        f"{time.strftime('%Y-%m-%d')}.*"
    )
    return " · ".join(parts)


def report_markdown(
    results: SweepResults, reps: int = 2000, figure: str | None = None, commit: str | None = None
) -> str:
    """The block between the baselines markers: provenance line, table, notes, figure link.

    Args:
        results: from :func:`load_results`.
        reps: bootstrap replicates of every interval.
        figure: path of the learning-curve figure relative to the markdown file (None: no figure).
        commit: the commit the report names as its own (None: this checkout's, now).
    """
    name = reference_name(results.agents)
    reference = results.agents.get(name)
    split, seed, n_tasks = results.tasks
    lines = [
        MARKER_START,
        _provenance(results, commit),
        "",
        *table_header(name, RETURN_COLUMNS),
    ]
    lines += [_row(agent, summarize(agent, reference, reps)) for agent in results.agents.values()]
    notes = [
        f"Every agent on the same {n_tasks} tasks of the {split}/{seed} set, {EPISODE_STEPS} steps, no early "
        "termination. Return: the undiscounted episode return under the benchmark's objective, "
        '`reward_mode="terminal"` with its default weights (25 x the decrease of the distance to the goal, in m, '
        f"minus 0.5 x the throttle energy; higher is better): {_objective_note(results)}. "
        f"Success: final distance below {100 * SUCCESS_RADIUS_M:.0f} cm; energy: sum of squared "
        "throttle per episode (lower is better). A run is one training seed (baselines: the final model); "
        f"MPC, oracle and random have one run. IQM and mean over runs x tasks, with 95 % stratified bootstrap "
        f"intervals over runs ({reps} replicates; none for one run). "
        f"P({name} better): the probability that {name} does better than a run of the agent on a "
        "task (ties count half; energy: lower), averaged over tasks (rliable's probability of improvement), "
        "with its interval.",
        "",
        "Env steps: those of training (baselines), the final checkpoint's; for MPC, the "
        "transitions of the datasets its model's recipe generates (for `tradyn`: the paper's dataset and the "
        "from-rest dataset, each (10,000 + 5,000 settings) x 2 trajectories x 100 steps). "
        "Training wall time: mean per run. CPU-hours: the sum over the agent's jobs of job wall time "
        "(training and every evaluation) x torch threads ('-': threads not recorded). Decision time: mean `predict` time per step; "
        "batched: a planning shard's wall time / (tasks x steps), its tasks planned in one batch.",
    ]
    selection = _selection_note(results)
    if selection:
        notes += ["", selection]
    cost = _cost_note(results)
    if cost:
        notes += ["", cost]
    if reference is None:
        notes += ["", f"No {name} evaluation is complete: no probabilities of improvement."]
    if results.left_out:
        notes += ["", "Left out (incomplete): " + "; ".join(results.left_out) + "."]
    lines += ["", *notes]
    equal = equal_steps_markdown(results, reps)
    if equal:
        lines += ["", *equal]
    from tradyn_agent.reports.oracle_gap import oracle_gap_markdown  # it imports this module

    gap = oracle_gap_markdown(results, reps)
    if gap:
        lines += ["", *gap]
    if figure is not None:
        lines += ["", f"![learning curves]({figure})", "", _caption(results)]
    lines.append(MARKER_END)
    return "\n".join(lines)


def _selection_note(results: SweepResults) -> str:
    """Which baselines report a selected checkpoint instead of their last model, and where it was."""
    parts = []
    for agent in results.agents.values():
        if agent.selected:
            steps = ", ".join(f"{s:,}" for s, _ in agent.selected)
            tasks = sorted({n for _, n in agent.selected})
            parts.append(
                f"{agent.name}: the checkpoint of highest mean return on the first "
                f"{'/'.join(str(n) for n in tasks)} tasks of the tuning split, at {steps} env steps "
                "(one per run); its env steps count the whole run"
            )
    if not parts:
        return ""
    return (
        "Final model by selection (rl-zoo3's EvalCallback habit, scored on tasks the table never uses): "
        + "; ".join(parts)
        + ". Every other baseline reports its last model."
    )


def _objective_note(results: SweepResults) -> str:
    """What the rows were asked for, as the results record it: the reward each baseline trained on
    and the cost each planner planned with, against the objective the return scores."""
    modes = sorted({a.reward_mode for a in results.agents.values() if a.reward_mode is not None})
    costs = {a.cost for a in results.agents.values() if a.batched}
    parts = []
    if modes == ["terminal"]:
        parts.append("the baselines train on it")
    elif modes:
        trained = " and ".join(f'`reward_mode="{m}"`' for m in modes)
        parts.append(f"the baselines trained on {trained} and are scored under it")
    if "reward" in costs:
        parts.append('MPC and the oracle plan with `cost="reward"` for it')
    if "paper" in costs:
        parts.append('rows marked "paper cost" plan with the paper\'s cost')
    if None in costs:
        parts.append(
            "the planning rows without a cost tag planned with the paper's cost (their results predate the field)"
        )
    return ", ".join(parts) or "every row is scored under it"


EQUAL_STEPS_FACTOR = 1.5
"""A baseline checkpoint counts as "at equal env steps" with an MPC model when their env steps
differ by at most this factor (the nearest checkpoint on a log scale)."""


def model_points(results: SweepResults) -> list[AgentRuns]:
    """The rows of the reference's family (:func:`reference_name`) that know their model's
    dataset env steps, by env steps: MPC's points against interaction."""
    family = reference_name(results.agents)
    rows = [a for a in results.agents.values() if a.family == family and a.dataset_env_steps is not None]
    return sorted(rows, key=lambda a: a.dataset_env_steps)


def equal_steps_markdown(results: SweepResults, reps: int = 2000) -> list[str]:
    """The table "at equal env steps": each MPC point of :func:`model_points` beside every
    baseline checkpoint within :data:`EQUAL_STEPS_FACTOR` of its env steps, scored on the
    curves' tasks (the first ``curve_tasks`` of the set). Empty without both."""
    points, curve_tasks = model_points(results), results.curve_tasks
    if not points or not results.curves:
        return []
    lines = [
        f"At equal env steps (the first {curve_tasks} tasks of the learning curves; baselines: the checkpoint "
        f"nearest the model's dataset, within a factor {EQUAL_STEPS_FACTOR}; IQM and mean over runs x tasks, "
        "95 % stratified bootstrap intervals over runs):",
        "",
        "| MPC's env steps | agent | runs | env steps | return IQM | success@5cm mean | energy IQM |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]

    def cells(returns: np.ndarray, success: np.ndarray, energy: np.ndarray) -> list[str]:
        runs = returns.shape[0]
        return [
            format_interval(stratified_bootstrap_ci(iqm, returns, reps=reps), runs),
            format_interval(stratified_bootstrap_ci(mean, success, reps=reps), runs, 100, 1, " %"),
            format_interval(stratified_bootstrap_ci(iqm, energy, reps=reps), runs),
        ]

    for point in points:
        steps = point.dataset_env_steps
        first = slice(0, curve_tasks)
        row = [point.returns[:, first], point.success[:, first], point.energy[:, first]]
        lines.append(
            f"| {steps:,} | {point.name} | {point.success.shape[0]} | {steps:,} (dataset) | "
            + " | ".join(cells(*row))
            + " |"
        )
        for curve in results.curves.values():
            k = int(np.argmin(np.abs(np.log(curve.env_steps / steps))))
            if max(curve.env_steps[k], steps) / min(curve.env_steps[k], steps) > EQUAL_STEPS_FACTOR:
                continue
            scores = [curve.returns[k], curve.success[k], curve.energy[k]]
            lines.append(
                f"| {steps:,} | {curve.algo} | {scores[0].shape[0]} | {int(round(curve.env_steps[k])):,} | "
                + " | ".join(cells(*scores))
                + " |"
            )
    return lines


def _cost_note(results: SweepResults) -> str:
    """The sweep's measured CPU time and its extrapolated wall time on clusters of
    :data:`CLUSTER_CORES` cores ('' when some job recorded no thread count)."""
    if not results.job_cpu_s or any(t is None for t in results.job_cpu_s.values()):
        return ""
    times = list(results.job_cpu_s.values())
    longest = max(results.job_cpu_s, key=results.job_cpu_s.get)
    on = ", ".join(f"{c} cores {cluster_hours(times, c):.1f} h" for c in CLUSTER_CORES)
    return (
        f"Cost: the {len(times)} done jobs took {sum(times) / 3600:.1f} CPU-hours (job wall time x threads); "
        f"the longest, `{longest}`, {results.job_cpu_s[longest] / 3600:.2f} h. These job times packed longest "
        f"first onto free cores, one job per core (`--workers N --threads 1` locally, or a Ray cluster): {on} "
        "(`tradyn_agent.reports.benchmark.cluster_hours`; cores as fast as those the jobs ran on)."
    )


def _caption(results: SweepResults) -> str:
    split, seed, _ = results.tasks
    return (
        f"*Learning curves: return, success at {100 * SUCCESS_RADIUS_M:.0f} cm and throttle energy of each checkpoint on "
        f"the first {results.curve_tasks} tasks of the {split}/{seed} set against training env steps (log axis); "
        "lines: IQM over seeds x tasks, bands: 95 % stratified bootstrap intervals over seeds. "
        f"{reference_name(results.agents)}: one point per model at the env steps of the datasets its recipe "
        "generates (`tradyn_agent.reports.benchmark.recipe_env_steps`), IQM on the same tasks.*"
    )


# ---------------------------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------------------------


def plot_learning_curves(results: SweepResults, path: str | Path, reps: int = 2000) -> Path:
    """Return, success and energy against env steps (log x): IQM over seeds with 95 % stratified bootstrap
    bands per algorithm, and MPC +T+C as one point per model at its datasets' env steps
    (:func:`model_points`). Returns ``path``."""
    if not results.curves:
        raise ValueError("no baseline results: nothing to plot")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14.0, 4.0), layout="constrained")
    panels = (
        ("returns", 'return (reward_mode="terminal")', 1.0),
        ("success", f"success within {100 * SUCCESS_RADIUS_M:.0f} cm [%]", 100.0),
        ("energy", "throttle energy [sum of u^2]", 1.0),
    )
    name = reference_name(results.agents)
    for ax, (metric, label, scale) in zip(fig.subplots(1, len(panels)), panels, strict=True):
        for curve in results.curves.values():
            values = (
                np.array([stratified_bootstrap_ci(iqm, scores, reps=reps) for scores in getattr(curve, metric)]) * scale
            )
            (line,) = ax.plot(curve.env_steps, values[:, 0], marker="o", markersize=3, label=curve.algo)
            ax.fill_between(curve.env_steps, values[:, 1], values[:, 2], color=line.get_color(), alpha=0.2)
        points = [p for p in model_points(results) if results.curve_tasks <= p.success.shape[1]]
        if points:  # the checkpoints' tasks
            values = [scale * iqm(getattr(p, metric)[:, : results.curve_tasks]) for p in points]
            ax.plot([p.dataset_env_steps for p in points], values, "k*-", markersize=12, label=name)
        ax.set_xscale("log")
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if metric == "success":
            ax.set_ylim(-2, 102)
            ax.legend(fontsize=8)
        elif metric == "energy":
            ax.set_ylim(bottom=0)
    split, seed, _ = results.tasks
    fig.suptitle(
        f"first {results.curve_tasks} tasks of {split}/{seed}; IQM over seeds, 95 % bootstrap bands", fontsize=9
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def write_sweep_report(
    results: SweepResults, md: str | Path, figure: str | Path | None, reps: int = 2000
) -> tuple[Path, Path | None]:
    """Write the table block between the baselines markers of ``md`` (created if missing) and the
    learning curves to ``figure`` (skipped when None or when there are no baselines).

    Returns ``(markdown path, figure path or None)``.
    """
    md = Path(md)
    commit = git_commit() or "unknown"  # before writing: the report's own outputs are not a change
    png = None
    if figure is not None and results.curves:
        png = plot_learning_curves(results, figure, reps)
    rel = None if png is None else Path(os.path.relpath(png.resolve(), md.resolve().parent)).as_posix()
    write_between_markers(md, report_markdown(results, reps, rel, commit))
    return md, png
