"""The markdown table and bar plot of ``tradyn baselines evaluate`` (:func:`write_report`) and the
benchmark table's markers."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tradyn_agent.baselines.hyperparams import EPISODE_STEPS, REWARD_MODE
from tradyn_agent.infra.files import markers, write_marked_section
from tradyn_agent.infra.provenance import git_commit, machine_description, package_version
from tradyn_agent.infra.tables import format_duration

if TYPE_CHECKING:
    pass


MARKER_START, MARKER_END = markers("baselines")
_REPORT_KEYS = ("return", "success_rate", "energy", "final_distance", "decision_time_s")


def _fmt_steps(steps: int | None) -> str:
    return "-" if steps is None else f"{steps:,}"


def _plot(results: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    """Bars of success, energy and final distance per agent, with 95 % intervals over the tasks
    (Wilson for the success rate, mean +- 1.96 standard errors for the others)."""
    from matplotlib.figure import Figure

    from tradyn_agent.infra.plots import wilson_interval

    names = list(results)
    panels = (
        ("success_rate", "success", "success within 5 cm [%]", 100.0),
        ("energy", "energy", "throttle energy [sum of u^2]", 1.0),
        ("final_distance", "final_distance", "final distance to goal [cm]", 100.0),
    )
    fig = Figure(figsize=(4.5 + 1.2 * len(names), 4.0), layout="constrained")
    for ax, (key, episode_key, label, scale) in zip(fig.subplots(1, len(panels)), panels, strict=True):
        means, low, high = [], [], []
        for n in names:
            values = np.asarray(results[n].get("per_episode", {}).get(episode_key, [results[n][key]]), dtype=float)
            mean = float(results[n][key])
            if key == "success_rate":
                lo, hi = wilson_interval(values.sum(), len(values))
            else:
                half = 1.96 * values.std(ddof=1) / math.sqrt(len(values)) if len(values) > 1 else 0.0
                lo, hi = mean - half, mean + half
            means.append(mean * scale)
            low.append((mean - float(lo)) * scale)
            high.append((float(hi) - mean) * scale)
        ax.bar(range(len(names)), means, color="tab:blue", yerr=[low, high], capsize=3, ecolor="black")
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel(label)
        if key == "success_rate":
            ax.set_ylim(0, 105)
        else:
            ax.set_ylim(bottom=0)
    first = next(iter(results.values()))
    fig.suptitle(
        f"{first.get('episodes', '?')} tasks per agent ({first.get('split', '?')} split, seed {first.get('seed', '?')}), "
        f"{EPISODE_STEPS} steps each; bars: 95 % intervals over tasks",
        fontsize=9,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def write_report(results: Mapping[str, Mapping[str, Any]], path: str | Path) -> tuple[Path, Path]:
    """Write the results table between the baselines markers of ``path`` and a bar plot in ``img/``.

    ``results`` is the output of :func:`evaluate_agents`. The file is created if missing; an
    existing block between ``<!-- baselines:start -->`` and ``<!-- baselines:end -->`` is replaced
    (else the block is appended). Returns ``(markdown path, png path)``.
    """
    if not isinstance(results, Mapping) or not results:
        raise ValueError("results must be a non-empty mapping of agent name -> metrics (from evaluate_agents)")
    for name, metrics in results.items():
        missing = [k for k in _REPORT_KEYS if k not in metrics]
        if missing:
            raise ValueError(f"results[{name!r}] lacks {missing}")
    md = Path(path)
    png = md.parent / "img" / f"{md.stem}-baselines.png"
    _plot(results, png)
    first = next(iter(results.values()))
    lines = [
        MARKER_START,
        f"Task set {first.get('split', '?')}/{first.get('seed', '?')} (test terrains), {first.get('episodes', '?')} "
        f"tasks per agent (the same for every agent), {EPISODE_STEPS} steps, no early termination. "
        f"Return: the undiscounted episode return under `reward_mode={first.get('reward_mode', REWARD_MODE)!r}` "
        "(default weights), the objective every agent is asked for. "
        "Energy: sum of squared throttle per episode. MPC agents plan with the shipped `tradyn` model; "
        f"commit {git_commit() or 'unknown'}, tradyn {package_version()}, {time.strftime('%Y-%m-%d')}, "
        f"{machine_description()}.",
        "",
        "| agent | return | success@5cm | energy | final distance | training env steps | training wall time | decision time/step |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in results.items():
        lines.append(
            f"| {name} | {m['return']:.3f} | {100 * m['success_rate']:.1f} % | {m['energy']:.2f} | {100 * m['final_distance']:.1f} cm | "
            f"{_fmt_steps(m.get('train_env_steps'))} | {format_duration(m.get('train_wall_time_s'))} | "
            f"{1000 * m['decision_time_s']:.2f} ms |"
        )
    rel = Path(os.path.relpath(png, md.parent)).as_posix()
    lines += [
        "",
        "Training columns: SB3 baselines on the training terrains (random robot per episode); '-' for agents",
        "without online training (MPC plans with a dynamics model trained offline, see docs/training.md).",
        "",
        f"![baselines vs MPC]({rel})",
        MARKER_END,
    ]
    write_between_markers(md, "\n".join(lines))
    return md, png


def write_between_markers(path: str | Path, block: str) -> Path:
    """Put ``block`` (which starts with :data:`MARKER_START` and ends with :data:`MARKER_END`) in
    the markdown file ``path`` in place of its block between the markers, else append it.

    A missing file is created with a ``# Benchmarks`` title; a file with one marker only, or the
    end marker first, is refused.
    """
    if not (block.startswith(MARKER_START + "\n") and block.endswith("\n" + MARKER_END)):
        raise ValueError(f"block must start with {MARKER_START} and end with {MARKER_END}")
    body = block[len(MARKER_START) + 1 : -len(MARKER_END) - 1]
    return write_marked_section(path, "baselines", body, title="# Benchmarks")
