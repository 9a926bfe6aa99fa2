"""Draw the pictures of the documentation into ``docs/img/``.

    python docs/make_figures.py            # all pictures
    python docs/make_figures.py --only frame

Needs matplotlib (the ``[plot]`` extra). Everything is seeded, so reruns give the same pictures.
None of them depends on the shipped model weights (the rendered frame uses the oracle planner).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure  # Figure objects draw through Agg without touching pyplot's backend
from matplotlib.lines import Line2D
from PIL import Image

import tradyn_env  # also registers TerrainUnicycle-v0
from tradyn_env import RobotParams, builtin_terrain, colored_noise_actions
from tradyn_env.task import noisy_map

IMG = Path(__file__).resolve().parent / "img"
EXTENT = (0.0, 1.0, 0.0, 1.0)  # imshow: row 0 of a map is y = 1 m (origin="upper")
MU_NORM = LogNorm(vmin=0.1, vmax=10.0)
MU_CMAP = "viridis"
MU_TICKS = [0.1, 0.3, 1, 3, 10]
COLORS = ("tab:blue", "tab:orange", "tab:green")


def _show_map(ax, image, **kwargs):
    """A map over [0, 1] m x [0, 1] m with the y axis pointing up."""
    im = ax.imshow(image, extent=EXTENT, origin="upper", interpolation="nearest", **kwargs)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xticks([0, 0.5, 1])
    ax.set_yticks([0, 0.5, 1])
    ax.tick_params(labelsize=7)
    return im


def _colorbar(fig, im, axes):
    cbar = fig.colorbar(im, ax=axes, shrink=0.9, pad=0.02)
    cbar.set_ticks(MU_TICKS, labels=[f"{t:g}" for t in MU_TICKS])
    cbar.set_label("friction coefficient $\\mu$")
    return cbar


def terrains(path: Path, layouts=(0, 1, 2, 50, 51, 52)) -> None:
    """Built-in layouts: the RGB map the agent sees above the friction map the simulator uses."""
    n_cols = 3
    groups = [layouts[i : i + n_cols] for i in range(0, len(layouts), n_cols)]
    fig = Figure(figsize=(8.2, 5.3 * len(groups)), layout="constrained")
    axes = fig.subplots(2 * len(groups), n_cols, squeeze=False)
    for g, group in enumerate(groups):
        rgb_row, mu_row = axes[2 * g], axes[2 * g + 1]
        for k, index in enumerate(group):
            t = builtin_terrain(index)
            split = "train" if index in tradyn_env.TRAIN_TERRAINS else "test"
            _show_map(rgb_row[k], t.rgb)
            rgb_row[k].set_title(f"layout {index} ({split}): RGB", fontsize=9)
            im = _show_map(mu_row[k], t.friction, cmap=MU_CMAP, norm=MU_NORM)
            mu_row[k].set_title(f"layout {index}: $\\mu$", fontsize=9)
        _colorbar(fig, im, list(mu_row))
        for ax in mu_row:
            ax.set_xlabel("x (m)", fontsize=8)
        rgb_row[0].set_ylabel("y (m)", fontsize=8)
        mu_row[0].set_ylabel("y (m)", fontsize=8)
    fig.savefig(path, dpi=110)


def map_noise(path: Path, index: int = 1, levels=(0.0, 0.1, 0.3)) -> None:
    """The agent's map of one layout under terrain-map noise (``map_noise``) and the friction it implies."""
    t = builtin_terrain(index)
    fig = Figure(figsize=(8.2, 5.3), layout="constrained")
    axes = fig.subplots(2, len(levels), squeeze=False)
    for k, sigma in enumerate(levels):
        noisy = noisy_map(t, sigma, key=0, layout_key=index)
        _show_map(axes[0, k], noisy.features)
        axes[0, k].set_title(f"map_noise = {sigma:g}: RGB", fontsize=9)
        im = _show_map(axes[1, k], noisy.friction, cmap=MU_CMAP, norm=MU_NORM)
        axes[1, k].set_title(f"map_noise = {sigma:g}: implied $\\mu$", fontsize=9)
        axes[1, k].set_xlabel("x (m)", fontsize=8)
    axes[0, 0].set_ylabel("y (m)", fontsize=8)
    axes[1, 0].set_ylabel("y (m)", fontsize=8)
    _colorbar(fig, im, list(axes[1]))
    fig.savefig(path, dpi=80)  # per-pixel noise does not compress: keep the file small


ROBOTS = {
    "low inertia": RobotParams(mass=1.0, k_throttle=1000.0, k_steer=math.pi / 4),
    "medium": RobotParams(mass=2.5, k_throttle=750.0, k_steer=3 * math.pi / 16),
    "high inertia": RobotParams(mass=4.0, k_throttle=500.0, k_steer=math.pi / 8),
}


def rollouts(path: Path, index: int = 2, n_sequences: int = 3, steps: int = 50, seed: int = 0) -> None:
    """Colored-noise rollouts from the centre, the same action sequences for every robot (paper, Fig. 3)."""
    actions = colored_noise_actions(np.random.default_rng(seed), steps, (n_sequences,))
    env = gym.make("TerrainUnicycle-v0", terrain=index)
    terrain = builtin_terrain(index)
    fig = Figure(figsize=(10.5, 3.9), layout="constrained")
    axes = fig.subplots(1, len(ROBOTS))
    for ax, (label, robot) in zip(axes, ROBOTS.items(), strict=True):
        _show_map(ax, terrain.rgb)
        for k in range(n_sequences):
            env.reset(seed=seed, options={"state": [0.5, 0.5, 0.0, 0.0], "robot": robot})
            xy = [env.unwrapped.state[:2]]
            for t in range(steps):
                env.step(actions[k, t])
                xy.append(env.unwrapped.state[:2])
            xy = np.array(xy)
            ax.plot(xy[:, 0], xy[:, 1], color="white", lw=3.2, solid_capstyle="round")
            ax.plot(xy[:, 0], xy[:, 1], color=COLORS[k], lw=1.8, solid_capstyle="round")
            ax.plot(*xy[-1], "o", color=COLORS[k], mec="black", ms=6, zorder=4)
        ax.plot(0.5, 0.5, "x", color="black", ms=9, mew=2, zorder=3)
        ax.set_title(
            f"{label}: m = {robot.mass:g} kg,\n"
            f"$k_{{throttle}}$ = {robot.k_throttle:g} N, $k_{{steer}}$ = {robot.k_steer:.3f} rad",
            fontsize=8.5,
        )
        ax.set_xlabel("x (m)", fontsize=8)
    axes[0].set_ylabel("y (m)", fontsize=8)
    keys = [
        Line2D([], [], color="black", marker="x", ls="", ms=8, mew=2, label="start (0.5, 0.5) m"),
        Line2D([], [], color="gray", marker="o", mec="black", ls="", label="end after 0.5 s"),
    ] + [Line2D([], [], color=COLORS[k], lw=1.8, label=f"action sequence {k + 1}") for k in range(n_sequences)]
    axes[-1].legend(handles=keys, fontsize=7, loc="lower right", framealpha=0.85)
    fig.suptitle(
        f"{n_sequences} colored-noise action sequences of {steps} steps (seed {seed}) on layout {index}, "
        "the same for every robot",
        fontsize=9,
    )
    env.close()
    fig.savefig(path, dpi=110)


def frame(path: Path, seed: int = 3, annotated: bool = False) -> None:
    """One ``render_mode="rgb_array"`` frame at the end of an episode planned by the oracle (with
    ``annotated``: the :func:`~tradyn_env.render.draw_annotated_frame` the demo writes)."""
    from tradyn_agent import OraclePolicy
    from tradyn_env.dynamics import DT
    from tradyn_env.render import draw_annotated_frame

    env = gym.make("TerrainUnicycle-v0", terrain="test", render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    policy = OraclePolicy.from_env(env, preset="fast")
    trail, done = [base.state[:2].copy()], False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        trail.append(base.state[:2].copy())
        done = terminated or truncated
    if annotated:
        picture = draw_annotated_frame(
            base.agent_terrain,
            base.state,
            base.goal,
            np.array(trail),
            base.config.success_radius,
            title=f"oracle planner, layout {base.terrain_index}, reset seed {seed}",
            step=len(trail) - 1,
            distance=info["distance"],
            energy=info["throttle_energy"],
            dt=DT,
        )
    else:
        picture = env.render()
    Image.fromarray(picture).save(path)
    print(
        f"frame: layout {base.terrain_index}, {base.robot}, distance {100 * info['distance']:.1f} cm, "
        f"energy {info['throttle_energy']:.2f}"
    )
    env.close()


FIGURES = {
    "terrains": (terrains, "terrains.png"),
    "map-noise": (map_noise, "map-noise.png"),
    "rollouts": (rollouts, "rollouts.png"),
    "frame": (frame, "env-frame.png"),
    "annotated-frame": (lambda path: frame(path, annotated=True), "env-frame-annotated.png"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(FIGURES), nargs="*", default=None, help="draw only these")
    parser.add_argument("--out", default=str(IMG), help="output folder (default: docs/img)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.only or FIGURES:
        draw, filename = FIGURES[name]
        draw(out / filename)
        print(f"wrote {out / filename}")


if __name__ == "__main__":
    main()
