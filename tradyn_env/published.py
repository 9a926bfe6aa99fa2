"""The benchmark's package data: the published table (docs/benchmarks.md) with a new agent's row
beside it, and the reference returns of :func:`tradyn_env.benchmark.normalized_score`.

``tradyn_env/data/published.json`` holds, for every agent of the table, its per-task success at
5 cm, throttle energy and return under the benchmark's objective (``reward_mode="terminal"``,
default weights) on the test/0 set (runs x tasks) and its cost cells, taken from the shipped
sweep results (``benchmarks/sweeps/results/final`` and ``mpc-curve-plan``) by ``tradyn
package-data published``, with the provenance line of docs/benchmarks.md. The score columns are
recomputed from the per-task data with :func:`tradyn_env.stats.score_summary`, the same function
as the sweep report's, so they equal the published ones.

``tradyn_env/data/reference_returns.json`` holds per-task returns of a random policy and of the
oracle planner on the sets test/0 and tuning/0 under ``reward_mode="terminal"`` with the env's
default weights (recorded with the data), made by ``tradyn package-data references``.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

import numpy as np

from tradyn_env.stats import Interval, format_interval, over_tasks, score_summary
from tradyn_env.task import EnvConfig, reward_settings

PUBLISHED_FILE = "published.json"
"""The table's data, in ``tradyn_env/data/``."""
REFERENCES_FILE = "reference_returns.json"
"""The reference returns, in ``tradyn_env/data/``."""
FORMAT = 1
"""The format of the reference returns."""
PUBLISHED_FORMAT = 2
"""The format of the published table's data (2: with per-task returns)."""
RETURN_COLUMNS = ("return IQM", "return mean")
"""The table's first score columns: the return under the benchmark's objective."""
REFERENCE_MODE = "terminal"
"""The reward mode of the reference returns and of normalised scores."""
REFERENCE_POLICIES = {
    "random": "uniform random actions in [-1, 1]^2 (tradyn_agent.baselines.RandomPolicy, seed 0)",
    "oracle": "OraclePolicy.from_env(env, preset='fast', cost='reward'): the planner on the true simulator",
}
"""Score 0 and score 100 of a normalised score."""


def reward_weights(config: EnvConfig | None = None) -> dict[str, Any]:
    """The reward settings of ``config`` under :data:`REFERENCE_MODE` (default: the env's defaults)."""
    if config is None:
        config = EnvConfig(reward_mode=REFERENCE_MODE)
    elif config.reward_mode != REFERENCE_MODE:
        raise ValueError(f"reward weights of the {REFERENCE_MODE!r} mode asked of a {config.reward_mode!r} config")
    return reward_settings(config)


def table_header(reference: str, leading: tuple[str, ...] = RETURN_COLUMNS) -> list[str]:
    """The header and alignment lines of the benchmark table, with ``reference``'s P columns and
    the score columns ``leading`` (default: the return's) before the success columns."""
    first = "".join(f"| {name} " for name in leading)
    return [
        "| agent | runs | env steps | training wall time | CPU-hours | decision time/step "
        f"{first}| success@5cm IQM | success@5cm mean | energy IQM | energy mean "
        f"| P({reference} better): success | P({reference} better): energy |",
        "|---|" + "---:|" * (11 + len(leading)),
    ]


def score_cells(summary: dict[str, Interval], runs: int, p_runs: int | None = None) -> list[str]:
    """The table's score cells from :func:`~tradyn_env.stats.score_summary`'s ``summary``: the
    return's two (when the summary has them), then success, energy and the P columns; intervals
    shown for ``runs >= 2``, those of the P columns for ``p_runs`` (default ``runs``) >= 2."""
    p_runs = runs if p_runs is None else p_runs

    def p(key: str) -> str:
        return "-" if key not in summary else format_interval(summary[key], p_runs)

    returns = [format_interval(summary[k], runs) for k in ("return_iqm", "return_mean") if k in summary]
    return [
        *returns,
        format_interval(summary["success_iqm"], runs, 100, 1, " %"),
        format_interval(summary["success_mean"], runs, 100, 1, " %"),
        format_interval(summary["energy_iqm"], runs),
        format_interval(summary["energy_mean"], runs),
        p("p_success"),
        p("p_energy"),
    ]


def check_published(data: Any) -> dict[str, Any]:
    """Validate the published table's data (a dict as in ``published.json``) and return it."""
    if not isinstance(data, dict) or data.get("format") != PUBLISHED_FORMAT:
        raise ValueError(f"published table data must be a dict of format {PUBLISHED_FORMAT}, got {str(data)[:80]!r}")
    names = [a["name"] for a in data["agents"]]
    if data["reference"] not in names:
        raise ValueError(f"the reference agent {data['reference']!r} is not among the agents {names}")
    n = data["task_set"]["n_tasks"]
    for agent in data["agents"]:
        for key in ("success", "energy", "returns"):
            shape = np.shape(agent.get(key))
            if len(shape) != 2 or shape[1] != n:
                raise ValueError(f"agent {agent['name']!r}: {key} must be (runs, {n}), got shape {shape}")
    return data


def check_references(data: Any) -> dict[str, Any]:
    """Validate reference-return data (a dict as in ``reference_returns.json``) and return it."""
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("reward_mode") != REFERENCE_MODE:
        raise ValueError(
            f"reference returns must be a dict of format {FORMAT} under reward_mode {REFERENCE_MODE!r}, "
            f"got {str(data)[:80]!r}"
        )
    for name, policies in data["sets"].items():
        unknown = set(policies) - set(REFERENCE_POLICIES)
        lengths = {len(v) for v in policies.values()}
        if unknown or len(lengths) != 1:
            raise ValueError(f"reference returns of {name}: policies {sorted(policies)}, task counts {sorted(lengths)}")
    return data


def _load(filename: str) -> Any:
    return json.loads(resources.files("tradyn_env").joinpath("data", filename).read_text())


@functools.cache
def load_references() -> dict[str, Any]:
    """The reference returns (``tradyn_env/data/reference_returns.json``), validated."""
    return check_references(_load(REFERENCES_FILE))


@functools.cache
def load_published() -> dict[str, Any]:
    """The published table's data (``tradyn_env/data/published.json``), validated."""
    return check_published(_load(PUBLISHED_FILE))


def _scores(agent: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    success, energy, returns = (np.asarray(agent[k], dtype=float) for k in ("success", "energy", "returns"))
    return success, energy, returns


def published_rows(data: dict[str, Any] | None = None) -> list[str]:
    """The published table's rows, recomputed from the per-task data (default: the package's)."""
    data = load_published() if data is None else data
    ref = next(_scores(a)[:2] for a in data["agents"] if a["name"] == data["reference"])
    rows = []
    for agent in data["agents"]:
        success, energy, returns = _scores(agent)
        is_ref = agent["name"] == data["reference"]
        summary = score_summary(
            success, energy, None if is_ref else ref, reps=data["reps"], seed=data["bootstrap_seed"], returns=returns
        )
        rows.append("| " + " | ".join([agent["name"], *agent["cells"], *score_cells(summary, len(success))]) + " |")
    return rows


def check_comparable(task_set: str, n_tasks: int, config: EnvConfig, data: dict[str, Any] | None = None) -> None:
    """Refuse an evaluation that is not on the published table's tasks and settings (ValueError)."""
    data = load_published() if data is None else data
    ts = data["task_set"]
    name = f"{ts['split']}/{ts['seed']}"
    if task_set != name or n_tasks != ts["n_tasks"]:
        raise ValueError(
            f"the published table is on the {ts['n_tasks']} tasks of {name}; this evaluation ran "
            f"{n_tasks} tasks of {task_set}: evaluate(policy) with the defaults"
        )
    changed = {
        k: getattr(config, k)
        for k in ("action_noise", "observation_noise", "map_noise", "terminate_on_success")
        if getattr(config, k)
    }
    if changed or config.integrator != "exact":
        raise ValueError(
            f"the published table is without noise, early termination or rk45; this evaluation ran with "
            f"{ {**changed, 'integrator': config.integrator} }"
        )


def beside_published(
    agents: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, float | None, bool]], data: dict[str, Any] | None = None
) -> str:
    """The published table (markdown) with a row per new agent, and the provenance.

    Args:
        agents: name -> ``(success (n,), energy (n,), returns (n,), decision time per task and
            step in s or None, batched)`` of one run on the table's ``n`` tasks (success at the
            table's 5 cm; energy: sum of u**2; returns: under ``reward_mode="terminal"`` with the
            default weights; batched: the tasks were decided in one call).
        data: the table's data (default: the package's).

    A new row is one run: its IQM and mean intervals are 95 % bootstrap intervals over tasks
    (:func:`tradyn_env.stats.over_tasks`), and P(reference better) compares it with the
    reference's per-task results of the table.
    """
    data = load_published() if data is None else data
    n, reps, seed = data["task_set"]["n_tasks"], data["reps"], data["bootstrap_seed"]
    ref = next(_scores(a)[:2] for a in data["agents"] if a["name"] == data["reference"])
    rows = []
    for name, (success, energy, returns, decision_s, batched) in agents.items():
        success, energy, returns = (np.asarray(v, dtype=float) for v in (success, energy, returns))
        if success.shape != (n,) or energy.shape != (n,) or returns.shape != (n,):
            raise ValueError(
                f"agent {name!r}: success, energy and returns must be per-task ({n},), got {success.shape}, "
                f"{energy.shape}, {returns.shape}"
            )
        summary = score_summary(success[None], energy[None], ref, reps=reps, seed=seed)
        for key, values in (("return", returns), ("success", success), ("energy", energy)):
            for agg, interval in over_tasks(values, reps, seed).items():
                summary[f"{key}_{agg}"] = interval
        decision = "-" if decision_s is None else f"{1000 * decision_s:.2f} ms" + (" (batched)" if batched else "")
        rows.append(
            "| " + " | ".join([f"**{name}**", "1", "-", "-", "-", decision, *score_cells(summary, 2, 1)]) + " |"
        )
    prov = data["provenance"]
    names = ", ".join(f"**{name}**" for name in agents)
    return "\n".join(
        [
            prov["docs_line"],
            "",
            *table_header(data["reference"]),
            *published_rows(data),
            *rows,
            "",
            f"{names}: one run each on the same {n} tasks; IQM and mean intervals: 95 % bootstrap intervals "
            f"over tasks ({reps} replicates); P({data['reference']} better) against {data['reference']}'s "
            f"per-task results. Published rows: {prov['note']}",
        ]
    )
