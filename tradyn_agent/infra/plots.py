"""Figures of the evaluation protocols (matplotlib, the ``[plot]`` extra).

Figures are ``matplotlib.figure.Figure`` objects saved through the Agg canvas, so importing this
module never changes the pyplot backend of the caller's session. Each figure names its task set
(``caption``: task count, split and seeds) and draws spreads where there are several tasks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from tradyn_env.render import terrain_image

NOISE_ARGS = {"action": "action_noise", "observation": "observation_noise", "map": "map_noise"}
COLORS = {"-T-C": "tab:blue", "-T+C": "tab:orange", "+T-C": "tab:green", "+T+C": "tab:red", "oracle": "black"}


def taskset_caption(taskset, model_seeds: int | None = None) -> str:
    """``"150 tasks (test split, seed 0), 1 model seed"`` for a :class:`~tradyn_env.tasks.TaskSet`."""
    text = f"{len(taskset.tasks)} tasks ({taskset.split} split, seed {taskset.seed})"
    if model_seeds:
        text += f", {model_seeds} model seed{'s' if model_seeds > 1 else ''}"
    return text


def wilson_interval(successes: np.ndarray | float, n: int, z: float = 1.96) -> tuple[np.ndarray, np.ndarray]:
    """95 % Wilson score interval ``(low, high)`` of a success rate from ``successes`` of ``n`` trials."""
    k = np.asarray(successes, dtype=float)
    p = k / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return centre - half, centre + half


def plot_prediction(curves: dict[str, dict[str, np.ndarray]], path: Path, caption: str = "") -> None:
    """Error vs horizon (mean, with a band from the 20 % to the 80 % quantile over tasks) for
    position, velocity and angle."""
    titles = {
        "position_m": ("position error", "m"),
        "velocity_mps": ("velocity error", "m/s"),
        "angle_deg": ("heading error", "deg"),
    }
    fig = Figure(figsize=(13, 3.9), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, (metric, (title, unit)) in zip(axes, titles.items(), strict=True):
        for v, c in curves.items():
            arr = c[metric]
            t = np.arange(1, arr.shape[1] + 1)
            ax.plot(t, arr.mean(0), color=COLORS.get(v), label=f"{v} mean")
            q20, q80 = np.quantile(arr, [0.2, 0.8], axis=0)
            ax.fill_between(t, q20, q80, color=COLORS.get(v), alpha=0.15, lw=0)
        ax.set_xlabel("prediction horizon [steps of 0.01 s]")
        ax.set_ylabel(f"{title} [{unit}]")
        ax.set_xlim(1, max(arr.shape[1] for c in curves.values() for arr in c.values()))
        ax.set_ylim(bottom=0)
        ax.set_title(title)
    axes[0].legend(title="band: 20-80 % of tasks", fontsize=8, title_fontsize=8)
    fig.suptitle(f"open-loop prediction error{': ' + caption if caption else ''}", fontsize=10)
    fig.savefig(path, dpi=120)


def plot_trajectories(results: dict, taskset, path: Path, n_examples: int = 4, success_radius: float = 0.05) -> None:
    """Example paths of every variant (model seed 0) drawn on the task's terrain, with start,
    goal and success ring."""
    n_examples = min(n_examples, len(taskset.tasks))
    fig = Figure(figsize=(4 * n_examples, 4.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n_examples))
    for k, ax in enumerate(axes):
        task = taskset.tasks[k]
        ax.imshow(np.asarray(terrain_image(task.terrain, 460)), extent=(0, 1, 0, 1), origin="upper")
        for (variant, seed), r in sorted(results.items()):
            if seed == 0:
                p = r["positions"][k]
                ax.plot(p[:, 0], p[:, 1], color="white", lw=3.0, solid_capstyle="round")
                ax.plot(
                    p[:, 0], p[:, 1], color=COLORS.get(variant), lw=1.6, label=f"{variant}: E = {r['energy'][k]:.2f}"
                )
        ax.plot(*task.state[:2], "s", color="tab:blue", mec="white", mew=1.5, ms=9, label="start")
        ax.plot(*task.goal, "*", color="yellow", mec="black", ms=14, label="goal")
        ring = np.linspace(0, 2 * math.pi, 100)
        gx, gy = task.goal
        ax.plot(gx + success_radius * np.cos(ring), gy + success_radius * np.sin(ring), color="white", lw=2.2)
        ax.plot(
            gx + success_radius * np.cos(ring),
            gy + success_radius * np.sin(ring),
            color="black",
            lw=1.0,
            label=f"{100 * success_radius:g} cm ring",
        )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if k == 0 else "")
        ax.set_title(f"task {k}, layout {task.terrain_index}", fontsize=9)
        ax.legend(fontsize=6.5, loc="lower left", framealpha=0.85)
    fig.suptitle(
        f"paths of the first {n_examples} of {taskset_caption(taskset)}; E: throttle energy (sum of u^2)", fontsize=10
    )
    fig.savefig(path, dpi=110)


def plot_comparison(comparison: dict, path: Path, caption: str = "") -> None:
    """Matrix of median energy differences (row minus column) with a colour bar; bold where
    row < column (one-sided Wilcoxon p < 0.05); the number of tasks compared in the title."""
    names = list(comparison)
    n = len(names)
    med = np.full((n, n), np.nan)
    fig = Figure(figsize=(1.6 * n + 2.8, 1.3 * n + 1.6), layout="constrained")
    ax = fig.subplots()
    counts = set()
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if a == b:
                continue
            c = comparison[a][b]
            counts.add(c["n"])
            med[i, j] = c["median"]
            weight = "bold" if c["p_less"] < 0.05 else "normal"
            ax.text(
                j,
                i,
                f"{c['q20']:.2f}\n{c['median']:.2f}\n{c['q80']:.2f}",
                ha="center",
                va="center",
                fontsize=8,
                fontweight=weight,
            )
    lim = np.nanmax(np.abs(med)) if np.isfinite(med).any() and np.nanmax(np.abs(med)) > 0 else 1.0
    im = ax.imshow(med, cmap="coolwarm", vmin=-lim, vmax=lim)
    cbar = fig.colorbar(im, ax=ax, shrink=0.85)
    cbar.set_label("median energy difference [sum of u^2]")
    ax.set_xticks(range(n), names)
    ax.set_yticks(range(n), names)
    ax.set_xlabel("column variant")
    ax.set_ylabel("row variant")
    n_tasks = ", ".join(str(c) for c in sorted(counts))
    ax.set_title(
        f"energy difference (row - column) on the {n_tasks} tasks every variant solved (5 cm)"
        f"{'; ' + caption if caption else ''}\ncells: q20 / median / q80; bold: row < column, Wilcoxon p < 0.05",
        fontsize=9,
    )
    fig.savefig(path, dpi=120)


def plot_noise(summary: dict, path: Path, n_tasks: int | None = None, caption: str = "") -> None:
    """Success rate (5 cm) against noise level, one panel per noise kind; with ``n_tasks``, 95 %
    Wilson intervals as error bars."""
    kinds = [k for k in summary if k != "provenance"]
    fig = Figure(figsize=(4 * len(kinds), 3.8), layout="constrained")
    axes = fig.subplots(1, len(kinds), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        levels = sorted(summary[kind], key=float)
        x = np.array([float(lv) for lv in levels])
        # Hollow large markers under small filled ones: equal success rates stay visible.
        for v, style in (("+T-C", {"marker": "o", "ms": 11, "mfc": "none"}), ("+T+C", {"marker": "o", "ms": 5})):
            y = np.array([summary[kind][lv].get(v, np.nan) for lv in levels])
            yerr = None
            if n_tasks:
                low, high = wilson_interval(np.round(y * n_tasks), n_tasks)
                yerr = np.vstack([y - low, high - y])
            ax.errorbar(x, y, yerr=yerr, fmt="-", color=COLORS[v], label=v, capsize=3, **style)
        ax.set_xlim(0, 1.25 * max(x.max(), 1e-9))
        ax.set_xlabel(f"noise level (the env's {NOISE_ARGS.get(kind, kind)})")
        ax.set_ylabel("success rate within 5 cm")
        ax.set_ylim(-0.02, 1.06)
        ax.legend(loc="lower left", title="bars: 95 % Wilson" if n_tasks else None, fontsize=8, title_fontsize=8)
    fig.suptitle(f"planning in noisy envs{': ' + caption if caption else ''}", fontsize=10)
    fig.savefig(path, dpi=120)
