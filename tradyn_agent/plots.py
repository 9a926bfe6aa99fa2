"""Figures of the evaluation protocols (matplotlib, the ``[plot]`` extra)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tradyn_env.render import terrain_image  # noqa: E402

COLORS = {"-T-C": "tab:blue", "-T+C": "tab:orange", "+T-C": "tab:green", "+T+C": "tab:red", "oracle": "black"}


def plot_prediction(curves: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """Error vs horizon (mean with 20/80 % bands) for position, velocity and angle."""
    titles = {
        "position_m": "position error [m]",
        "velocity_mps": "velocity error [m/s]",
        "angle_deg": "angle error [deg]",
    }
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (metric, title) in zip(axes, titles.items(), strict=True):
        for v, c in curves.items():
            arr = c[metric]
            t = np.arange(1, arr.shape[1] + 1)
            ax.plot(t, arr.mean(0), color=COLORS.get(v), label=v)
            q20, q80 = np.quantile(arr, [0.2, 0.8], axis=0)
            ax.fill_between(t, q20, q80, color=COLORS.get(v), alpha=0.15)
        ax.set_xlabel("prediction horizon [steps]")
        ax.set_title(title)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectories(results: dict, taskset, path: Path, n_examples: int = 4) -> None:
    """Example paths of every variant (model seed 0) drawn on the task's terrain."""
    n_examples = min(n_examples, len(taskset.tasks))
    fig, axes = plt.subplots(1, n_examples, figsize=(4 * n_examples, 4.2))
    for k, ax in enumerate(np.atleast_1d(axes)):
        task = taskset.tasks[k]
        ax.imshow(np.asarray(terrain_image(task.terrain, 460)), extent=(0, 1, 0, 1), origin="upper")
        for (variant, seed), r in sorted(results.items()):
            if seed == 0:
                p = r["positions"][k]
                ax.plot(p[:, 0], p[:, 1], color=COLORS.get(variant), lw=1.6, label=f"{variant} E={r['energy'][k]:.2f}")
        ax.plot(*task.state[:2], "s", color="white", mec="black")
        ax.plot(*task.goal, "*", color="yellow", mec="black", ms=14)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_title(f"task {k}")
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_comparison(comparison: dict, path: Path) -> None:
    """Matrix of median energy differences (row minus column); bold where row < column (p < 0.05)."""
    names = list(comparison)
    n = len(names)
    med = np.full((n, n), np.nan)
    fig, ax = plt.subplots(figsize=(1.6 * n + 1.5, 1.3 * n + 1))
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if a == b:
                continue
            c = comparison[a][b]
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
    lim = np.nanmax(np.abs(med)) if np.isfinite(med).any() else 1.0
    ax.imshow(med, cmap="coolwarm", vmin=-lim, vmax=lim)
    ax.set_xticks(range(n), names)
    ax.set_yticks(range(n), names)
    ax.set_title("energy difference (row - column): q20 / median / q80\nbold: row < column, Wilcoxon p < 0.05")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_noise(summary: dict, path: Path) -> None:
    """Success rate (5 cm) against noise level, one panel per noise kind."""
    kinds = list(summary)
    fig, axes = plt.subplots(1, len(kinds), figsize=(4 * len(kinds), 3.4), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        levels = sorted(summary[kind], key=float)
        x = [float(lv) for lv in levels]
        # Hollow large markers under small filled ones: equal success rates stay visible.
        for v, style in (("+T-C", {"marker": "o", "ms": 11, "mfc": "none"}), ("+T+C", {"marker": "o", "ms": 5})):
            ax.plot(x, [summary[kind][lv].get(v, np.nan) for lv in levels], "-", color=COLORS[v], label=v, **style)
        ax.set_xlim(0, 1.25 * max(x))
        ax.set_xlabel(f"{kind} noise level")
        ax.set_ylabel("success rate (5 cm)")
        ax.set_ylim(-0.02, 1.06)
        ax.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
