"""The oracle gap of a sweep's planning rows: failures, energy against the oracle and against the
reference row, with bootstrap intervals over tasks and model seeds.

The sweep table (:func:`~tradyn_agent.reports.benchmark.report_markdown`) scores every agent by
return, success and energy; planning choices (ensembles of model seeds, their aggregation, presets)
are made on what this module adds: how much more throttle energy a planner with a learned model
spends than the oracle planner on the true simulator, on tasks both solve, and the failures at
the paper's 10 / 5 / 1 cm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tradyn_agent.evaluation.protocols import THRESHOLDS_M, failure_counts, ratio_of_means_ci
from tradyn_agent.reports.benchmark import SUCCESS_RADIUS_M, AgentRuns, SweepResults, planning_name, reference_name


@dataclass(frozen=True)
class Ratio:
    """``mean(energy) / mean(other's energy)`` on ``n_tasks`` tasks both solved, with its 95 %
    bootstrap interval (:func:`~tradyn_agent.evaluation.protocols.ratio_of_means_ci`); NaN where
    no task was solved by both."""

    ratio: float
    low: float
    high: float
    n_tasks: int


@dataclass(frozen=True)
class GapRow:
    """One planning row's gap: ``runs`` model seeds, ``failures`` of runs x tasks at
    :data:`~tradyn_agent.evaluation.protocols.THRESHOLDS_M`, ``mean_energy``, and its energy
    against the oracle row of its cost and against the reference row (None: none to compare)."""

    name: str
    runs: int
    failures: dict[str, int]
    mean_energy: float
    vs_oracle: Ratio | None
    vs_reference: Ratio | None
    decision_time_s: float | None


def energy_ratio(agent: AgentRuns, other: AgentRuns, reps: int = 10_000) -> Ratio:
    """``agent``'s energy over ``other``'s on the tasks every run of both solved (the rows'
    ``success``: closer than :data:`~tradyn_agent.reports.benchmark.SUCCESS_RADIUS_M`); tasks and
    each row's runs resampled."""
    if agent.energy.shape[1] != other.energy.shape[1]:
        raise ValueError(
            f"{agent.name!r} and {other.name!r} hold {agent.energy.shape[1]} and {other.energy.shape[1]} tasks; "
            "compare rows of one task set"
        )
    both = (agent.success == 1).all(0) & (other.success == 1).all(0)
    if not both.any():
        return Ratio(math.nan, math.nan, math.nan, 0)
    return Ratio(*ratio_of_means_ci(agent.energy[:, both], other.energy[:, both], reps=reps), int(both.sum()))


def oracle_gap(results: SweepResults, reps: int = 10_000) -> list[GapRow]:
    """A :class:`GapRow` for each model-based planning row of ``results`` (empty without an oracle
    row): its energy against the oracle row planned with the same cost, and against the table's
    reference row (:func:`~tradyn_agent.reports.benchmark.reference_name`; none for itself)."""
    planning = {n: a for n, a in results.agents.items() if a.final_distance is not None}
    oracles = {a.cost: a for n, a in planning.items() if n == planning_name("oracle", a.cost)}
    if not oracles:
        return []
    reference = planning.get(reference_name(results.agents))
    rows = []
    for name, agent in planning.items():
        if name == planning_name("oracle", agent.cost):
            continue
        oracle = oracles.get(agent.cost)
        rows.append(
            GapRow(
                name=name,
                runs=agent.energy.shape[0],
                failures=failure_counts(agent.final_distance.ravel()),
                mean_energy=float(agent.energy.mean()),
                vs_oracle=None if oracle is None else energy_ratio(agent, oracle, reps),
                vs_reference=None if reference is None or reference is agent else energy_ratio(agent, reference, reps),
                decision_time_s=agent.decision_time_s,
            )
        )
    return rows


def _ratio_cell(r: Ratio | None) -> str:
    if r is None:
        return "-"
    if r.n_tasks == 0:
        return "no task solved by both"
    return f"{r.ratio:.3f} ({r.low:.3f}-{r.high:.3f}) [{r.n_tasks}]"


def oracle_gap_markdown(results: SweepResults, reps: int = 10_000) -> list[str]:
    """The table of :func:`oracle_gap` with its legend; empty without an oracle row."""
    rows = oracle_gap(results, reps)
    if not rows:
        return []
    reference = reference_name(results.agents)
    n_tasks = results.tasks[2]
    cm = " / ".join(f"{round(100 * t)}" for t in THRESHOLDS_M)
    lines = [
        f"Oracle gap of the planning rows. Failures: final distances above {cm} cm, of runs x {n_tasks} tasks. "
        f"Energy ratios: mean throttle energy over the other row's on the tasks both solved with every run "
        f"(closer than {100 * SUCCESS_RADIUS_M:.0f} cm), their 95 % bootstrap interval over tasks and each row's "
        f"model seeds ({reps} replicates) in parentheses, the tasks in brackets; the oracle is the one planned "
        "with the row's cost, '-' where there is none.",
        "",
        f"| agent | runs | failures at {cm} cm | energy mean | energy / oracle | energy / {reference} | decision time |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        failures = " / ".join(str(v) for v in r.failures.values())
        decision = "-" if r.decision_time_s is None else f"{1000 * r.decision_time_s:.2f} ms"
        lines.append(
            f"| {r.name} | {r.runs} | {failures} of {r.runs * n_tasks} | {r.mean_energy:.3f} | "
            f"{_ratio_cell(r.vs_oracle)} | {_ratio_cell(r.vs_reference)} | {decision} |"
        )
    return lines
