"""Plan for your own objective: keep the robot out of a disc on the terrain.

python examples/plan_with_cost.py --out results/cost-example

A cost is a callable ``cost(actions, states, goal) -> (tasks, candidates)`` over the planner's
candidate plans (``tradyn_agent.planning.costs``). This one adds a keep-out penalty to the paper's
objective and plans the same task with and without it; with ``--out`` it writes one GIF of each.
"""

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from PIL import Image, ImageDraw

import tradyn_env  # noqa: F401
from tradyn_agent import MPCPolicy
from tradyn_agent.planning.costs import PaperCost
from tradyn_agent.planning.optimizer import PlannerConfig
from tradyn_env.render import save_gif

TASK = {"state": [0.2, 0.5, 0.0, 0.0], "goal": [0.8, 0.5]}
CENTRE, RADIUS = (0.5, 0.5), 0.12  # m: a disc across the straight path from start to goal


class KeepOut:
    """The paper's objective plus ``weight`` per step spent inside the disc, by depth.

    The paper's distance term is z-scored over a task's candidates (a spread of about 1) and its
    energy term is ``0.5 * sum u^2`` (about 0.2-1 per episode), so a penalty of a few units is
    decisive without drowning the goal term: here ``weight * sum_t depth_t``, with the depth in
    [0, 1] (0 at the rim, 1 at the centre).
    """

    def __init__(self, centre: tuple[float, float], radius: float, weight: float = 1.0) -> None:
        self.centre, self.radius, self.weight = torch.tensor(centre), radius, weight
        self.paper = PaperCost()

    def __call__(self, actions: torch.Tensor, states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        gap = torch.linalg.vector_norm(states[..., :2] - self.centre.to(states), dim=-1)  # (tasks, candidates, H + 1)
        depth = (1.0 - gap / self.radius).clamp_min(0.0)
        return self.paper(actions, states, goal) + self.weight * depth.sum(-1)


def run(cost, tiny: bool, record: bool) -> tuple[dict, list[np.ndarray]]:
    """One episode of TASK with ``cost``; returns the last info and (if ``record``) the frames."""
    env = gym.make("TerrainUnicycle-v0", terrain=60, robot=(2.0, 750.0, 0.5), render_mode="rgb_array")
    preset = PlannerConfig(method="icem", horizon=8, population=16, elites=4, iterations=1) if tiny else "fast"
    policy = MPCPolicy.from_pretrained(env, preset=preset, cost=cost)
    obs, info = env.reset(seed=0, options=TASK)
    frames = [with_disc(env.render())] if record else []
    inside, done = 0, False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        inside += int(np.hypot(obs[0] - CENTRE[0], obs[1] - CENTRE[1]) < RADIUS)
        if record:
            frames.append(with_disc(env.render()))
        done = terminated or truncated
    return {**info, "steps_inside": inside}, frames


def with_disc(frame: np.ndarray) -> np.ndarray:
    """The frame with the keep-out disc outlined (x right, y up, 1 m = the frame's width)."""
    img = Image.fromarray(frame)
    size = frame.shape[1]
    x, y, r = CENTRE[0] * size, (1 - CENTRE[1]) * size, RADIUS * size
    ImageDraw.Draw(img).ellipse([x - r, y - r, x + r, y + r], outline=(220, 30, 30), width=3)
    return np.asarray(img).copy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for paper.gif and keep-out.gif")
    parser.add_argument("--tiny", action="store_true", help="a tiny planner budget (for tests)")
    parser.add_argument("--weight", type=float, default=1.0, help="the keep-out penalty per step at full depth")
    args = parser.parse_args()
    for name, cost in (("paper", "paper"), ("keep-out", KeepOut(CENTRE, RADIUS, args.weight))):
        info, frames = run(cost, args.tiny, record=args.out is not None)
        print(
            f"{name}: distance {100 * info['distance']:.1f} cm, energy {info['throttle_energy']:.2f}, "
            f"steps inside the disc {info['steps_inside']}"
        )
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            save_gif(frames, args.out / f"{name}.gif")


if __name__ == "__main__":
    main()
