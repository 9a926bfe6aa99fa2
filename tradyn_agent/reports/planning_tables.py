"""The paper's planning tables from a sweep's planning jobs.

``tradyn evaluate planning`` plans the four variants and the oracle on one machine and writes
their summary (:func:`~tradyn_agent.evaluation.protocols.summarize_planning`: failures at
10 / 5 / 1 cm, the pairwise energy comparison over model seeds, the +T+C / oracle energy ratio
per seed and pooled). A sweep plans the same runs as jobs (locally or on Ray), one shard of one
model each; :func:`planning_tables` joins them by :func:`~tradyn_agent.reports.benchmark.load_results`
(the seeds of one recipe are the runs of one row) and writes the same summary from them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tradyn_agent.reports.benchmark import SweepResults, planning_name
from tradyn_env.task import EPISODE_STEPS


def planning_runs(results: SweepResults, cost: str = "paper") -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """The runs of each planning variant with its shipped default's recipe and ``cost``, as
    :func:`~tradyn_agent.evaluation.protocols.summarize_planning` takes them:
    ``(variant, model seed) -> {"final_distance", "energy", "returns": (tasks,), "seconds",
    "evaluations_per_step"}``. A run whose job recorded no model seed gets its index in the row.

    Raises ValueError when no model variant was planned with ``cost``, or when two runs of a
    variant hold one model seed (e.g. the shipped model beside a recipe run of its seed 0).
    """
    from tradyn_agent.configs import COST_NAMES
    from tradyn_agent.evaluation.protocols import PLANNING_VARIANTS

    if cost not in COST_NAMES:
        raise ValueError(f"cost must be one of {list(COST_NAMES)}, got {cost!r}")
    n_tasks = results.tasks[2]
    runs: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    for variant in PLANNING_VARIANTS:
        row = results.agents.get(planning_name(variant, cost))
        if row is None:
            continue
        seeds = [i if s is None else s for i, s in enumerate(row.model_seeds)]
        repeated = sorted({s for s in seeds if seeds.count(s) > 1})
        if repeated:
            raise ValueError(
                f"{row.name}: runs of jobs {list(row.jobs)} share model seeds {repeated}; plan each seed's model once"
            )
        for i, seed in enumerate(seeds):
            runs[(variant, seed)] = {
                "final_distance": row.final_distance[i],
                "energy": row.energy[i],
                "returns": row.returns[i],
                "seconds": np.array(row.decision_time_s * n_tasks * EPISODE_STEPS),
                "evaluations_per_step": np.array(row.evaluations_per_step),
            }
    if not any(variant != "oracle" for variant, _ in runs):
        planned = [name for name, a in results.agents.items() if a.final_distance is not None]
        raise ValueError(
            f"no planning variant with its shipped model's recipe and cost {cost!r} is complete "
            f"in {[str(o) for o in results.outs]}; complete planning rows: {planned}"
        )
    return runs


def planning_tables(results: SweepResults, out: str | Path, cost: str = "paper") -> dict:
    """Write ``planning.json``, ``planning.csv`` and figures into ``out`` from the sweep's planning
    runs (:func:`planning_runs`), as ``tradyn evaluate planning`` does; returns the summary."""
    from tradyn_agent.evaluation.protocols import make_tasks, summarize_planning
    from tradyn_agent.infra.provenance import run_metadata

    runs = planning_runs(results, cost)
    split, seed, n_tasks = results.tasks
    taskset = make_tasks(n_tasks, seed, split)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    provenance = {**run_metadata(taskset=taskset), "cost": cost, "sweeps": [str(o) for o in results.outs]}
    return summarize_planning(runs, out, taskset, provenance)
