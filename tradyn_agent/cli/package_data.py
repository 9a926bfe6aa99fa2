"""The benchmark data that ships in ``tradyn_env/data/`` (``tradyn package-data published|references``).

- :func:`published_data`: the published table of docs/benchmarks.md as data: every agent's
  per-task success and energy from a baselines sweep's output folder, its cost cells and the
  docs' provenance line (:mod:`tradyn_env.published` reads it).
- :func:`reference_returns`: per-task returns of a random policy (and, with a planner cost
  ``"reward"``, the oracle planner) on a task set, for :func:`tradyn_env.benchmark.normalized_score`.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tradyn_agent.baselines import MARKER_START, RandomPolicy
from tradyn_agent.infra.argtypes import add_threads_arg
from tradyn_agent.infra.provenance import git_commit, machine_description, package_version
from tradyn_agent.reports.benchmark import REFERENCE, SUCCESS_RADIUS_M, cost_cells, load_results
from tradyn_env.benchmark import N_TASKS, evaluate, make_env
from tradyn_env.published import (
    FORMAT,
    PUBLISHED_FILE,
    PUBLISHED_FORMAT,
    REFERENCE_MODE,
    REFERENCE_POLICIES,
    REFERENCES_FILE,
    check_published,
    check_references,
    reward_weights,
)

PACKAGE_DATA = Path(__file__).resolve().parents[2] / "tradyn_env" / "data"
"""Where the package data is written by default (this checkout's ``tradyn_env/data``)."""


def _table_block(docs: str | Path) -> list[str]:
    """The lines of ``docs`` after the benchmark table's start marker."""
    lines = Path(docs).read_text().splitlines()
    if MARKER_START not in lines:
        raise ValueError(f"{docs} has no benchmark table (no {MARKER_START} line)")
    return lines[lines.index(MARKER_START) + 1 :]


def docs_provenance_line(docs: str | Path) -> str:
    """The provenance line of the benchmark table in ``docs`` (the line after the start marker)."""
    return _table_block(docs)[0]


def docs_cost_cells(docs: str | Path) -> dict[str, list[str]]:
    """The cells before the scores (runs, env steps, wall time, CPU-hours, decision time) of each
    row of the benchmark table in ``docs`` (the block's first table), by agent name."""
    block = _table_block(docs)
    first = next((i for i, line in enumerate(block) if line.startswith("| ")), len(block))
    cells = {}
    for line in block[first + 2 :]:  # after the header and its alignment line
        if not line.startswith("| "):
            break
        parts = [p.strip() for p in line.strip().strip("|").split("|")]
        cells[parts[0]] = parts[1:6]
    return cells


PUBLISHED_SWEEPS = ("benchmarks/sweeps/results/final", "benchmarks/sweeps/results/mpc-curve-plan")
"""The sweep output folders of the published table (docs/benchmarks.md's)."""


def published_data(sweep: str | Path | Sequence[str | Path], docs: str | Path, reps: int = 2000) -> dict[str, Any]:
    """The published table's data from the sweep output folder ``sweep`` (or several that make one
    comparison, as ``tradyn sweep report`` takes them) and the page ``docs``.

    Scores are those the sweep report tabulates (:func:`tradyn_agent.reports.benchmark.load_results`,
    a random policy included); the score columns are left to :mod:`tradyn_env.published`. The cost
    cells are the page's, so the package's table is the page's (the random policy's decision time
    is measured anew by every report); a page whose rows are missing or differ from the sweep's
    is refused.
    """
    results = load_results(sweep)
    published = docs_cost_cells(docs)
    missing = [name for name in results.agents if name not in published]
    if missing:
        raise ValueError(
            f"{docs} has no rows for the agents {missing} of {sweep}: write the page from this sweep first"
        )
    for name, agent in results.agents.items():
        kept = 4 if name == "random" else 5  # all but the random policy's decision time, measured anew
        if published[name][:kept] != cost_cells(agent)[:kept]:
            raise ValueError(
                f"{docs}'s row {name!r} has the cells {published[name]}, the sweep {cost_cells(agent)}: "
                "write the page from this sweep first"
            )
    split, seed, n_tasks = results.tasks
    sources = []
    for folder, record in zip(results.outs, results.sweeps, strict=True):
        try:
            name = folder.relative_to(Path.cwd()).as_posix()
        except ValueError:
            name = folder.name
        sources.append(f"{name} (sweep sha256 {str(record.get('sha256', '?'))[:12]})")
    data = {
        "format": PUBLISHED_FORMAT,
        "task_set": {"split": split, "seed": seed, "n_tasks": n_tasks},
        "reference": REFERENCE,
        "success_radius_m": SUCCESS_RADIUS_M,
        "reps": reps,
        "bootstrap_seed": 0,
        "provenance": {
            "docs_line": docs_provenance_line(docs),
            "note": (
                f"the table of docs/benchmarks.md, recomputed from the per-task results of the sweep output "
                f"{' + '.join(sources)}, packaged by "
                f"`tradyn package-data published` at commit {git_commit() or 'unknown'}, {machine_description()}."
            ),
            "jobs": sorted(job for agent in results.agents.values() for job in agent.jobs),
        },
        "agents": [
            {
                "name": agent.name,
                "cells": published[agent.name],
                "success": agent.success.astype(int).tolist(),
                "energy": agent.energy.tolist(),
                "returns": agent.returns.tolist(),
            }
            for agent in results.agents.values()
        ],
    }
    return check_published(data)


REFERENCE_SETS = (("test", 0), ("tuning", 0))
"""The task sets whose reference returns ship."""


def reference_policy(name: str, env: Any) -> Any:
    """The reference policy ``name`` (:data:`~tradyn_env.published.REFERENCE_POLICIES`) for ``env``:
    uniform random actions (seed 0), or the oracle planner (``fast`` preset) on the env's reward."""
    if name == "random":
        return RandomPolicy(env.single_action_space, seed=0)
    if name == "oracle":
        from tradyn_agent.planning.policy import OraclePolicy

        return OraclePolicy.from_env(env, preset="fast", cost="reward")
    raise ValueError(f"reference policy must be one of {list(REFERENCE_POLICIES)}, got {name!r}")


def reference_returns(split: str, seed: int, policy: str, n_tasks: int = N_TASKS) -> tuple[np.ndarray, float]:
    """Per-task returns (n_tasks,) of a reference policy on ``split``/``seed`` under
    ``reward_mode="terminal"`` with the env's default weights, and the seconds it took."""
    env = make_env(split, seed, n_tasks, reward_mode=REFERENCE_MODE)
    t0 = time.perf_counter()
    result = evaluate(reference_policy(policy, env), split, seed, n_tasks, env=env, reps=1)
    return result.returns[REFERENCE_MODE], time.perf_counter() - t0


def references_data(policies: tuple[str, ...] = REFERENCE_POLICIES) -> dict[str, Any]:
    """The reference returns of ``policies`` on every set of :data:`REFERENCE_SETS`, with the
    reward settings they were made with and their provenance."""
    import torch

    sets: dict[str, dict[str, list[float]]] = {}
    seconds: dict[str, float] = {}
    for split, seed in REFERENCE_SETS:
        name = f"{split}/{seed}"
        sets[name] = {}
        for policy in policies:
            returns, seconds[f"{name} {policy}"] = reference_returns(split, seed, policy)
            sets[name][policy] = returns.tolist()
    data = {
        "format": FORMAT,
        "reward_mode": REFERENCE_MODE,
        "weights": reward_weights(),
        "policies": {p: REFERENCE_POLICIES[p] for p in policies},
        "sets": sets,
        "provenance": {
            "made_by": "tradyn package-data references",
            "commit": git_commit() or "unknown",
            "tradyn_version": package_version(),
            "torch_version": torch.__version__,
            "machine": machine_description(),
            "seconds": seconds,
        },
    }
    return check_references(data)


def _write(data: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, separators=(",", ":")) + "\n")
    return path


def _cmd_published(args: argparse.Namespace) -> None:
    path = _write(published_data(args.sweep, args.docs), Path(args.out))
    print(f"wrote {path}")


def _cmd_references(args: argparse.Namespace) -> None:
    from tradyn_agent.infra.runtime import set_threads

    set_threads(args.threads, "single")
    data = references_data(tuple(args.policies))
    path = _write(data, Path(args.out))
    print(f"wrote {path}: " + ", ".join(f"{k} {v:.1f} s" for k, v in data["provenance"]["seconds"].items()))


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``package-data published`` and ``package-data references`` to an argparse ``add_subparsers()``."""
    p = subparsers.add_parser("package-data", help="make the benchmark data that ships in tradyn_env/data")
    sub = p.add_subparsers(dest="package_data_command", metavar="WHAT", required=True)
    pub = sub.add_parser("published", help="the published benchmark table from the sweep results it was written from")
    pub.add_argument(
        "--sweep",
        nargs="+",
        default=list(PUBLISHED_SWEEPS),
        help="sweep output folders, as given to `tradyn sweep report` (default: %(default)s)",
    )
    pub.add_argument("--docs", default="docs/benchmarks.md", help="page with the published table")
    pub.add_argument("--out", default=str(PACKAGE_DATA / PUBLISHED_FILE), help="output JSON (default: %(default)s)")
    pub.set_defaults(func=_cmd_published)
    ref = sub.add_parser("references", help="per-task reference returns (random, oracle) for normalized_score")
    ref.add_argument("--policies", nargs="+", choices=list(REFERENCE_POLICIES), default=list(REFERENCE_POLICIES))
    ref.add_argument("--out", default=str(PACKAGE_DATA / REFERENCES_FILE), help="output JSON (default: %(default)s)")
    add_threads_arg(ref, "single")
    ref.set_defaults(func=_cmd_references)
