"""Where does the throttle energy go: how much is spent once the robot is already near its goal?

Plans tasks of a tuning seed with lookup + calibration (``fast``, bf16) and with the oracle,
records each step's throttle and distance to the goal, and prints the mean energy per task spent
while the robot was within 1 / 2 / 5 cm of its goal (before the step), the rest, and the mean
number of steps spent within 1 cm.

    python scripts/endgame_energy.py --seed 8 --tasks 40 [--model runs/x/best.safetensors]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.evaluation import make_env, make_tasks, model_policy_factory, oracle_factory
from tradyn_agent.model import TradynModel
from tradyn_agent.pretrained import load_pretrained

RADII_M = (0.01, 0.02, 0.05)


def episode(factory, taskset, calibrate: bool, steps: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Per-step throttle (n, steps) and distance to the goal before each step (n, steps), in m."""
    n = len(taskset.tasks)
    env = make_env(n, max_episode_steps=steps)
    obs, _ = env.reset(seed=0, options=taskset.options())
    policy = factory(env)
    if calibrate:
        policy.calibrate(*taskset.calibration)
    start = np.ones(n, dtype=bool)
    throttle, dist = np.zeros((n, steps)), np.zeros((n, steps))
    for t in range(steps):
        dist[:, t] = env.distance()
        actions, _ = policy.predict(obs, episode_start=start)
        start[:] = False
        throttle[:, t] = actions[:, 0]
        obs, *_ = env.step(actions)
    return throttle, dist


def _online(factory):
    def with_online(env):
        policy = factory(env)
        policy.online_calibration = True
        return policy

    return with_online


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=8)
    p.add_argument("--tasks", type=int, default=40)
    p.add_argument("--model", default="")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--n-calibration", type=int, default=10, help="calibration transitions per task")
    p.add_argument("--online", action="store_true", help="also add the episode's own transitions to the context")
    args = p.parse_args()
    if args.seed == 0:
        raise ValueError("seed 0 holds the test tasks; use a tuning seed")
    torch.set_num_threads(args.threads)
    taskset = make_tasks(args.tasks, seed=args.seed, n_calibration=args.n_calibration)
    model = TradynModel.load(args.model) if args.model else load_pretrained("tradyn")
    factory = model_policy_factory(model, True, "fast", args.seed, bf16=True)
    if args.online:
        factory = _online(factory)
    runs = {
        "+T+C": episode(factory, taskset, True),
        "oracle": episode(oracle_factory("fast", args.seed), taskset, False),
    }
    head = " | ".join(f"within {r * 100:.0f} cm" for r in RADII_M)
    print(
        f"{args.tasks} tasks of seed {args.seed}, {args.n_calibration} calibration transitions"
        f"{' + online' if args.online else ''}; mean throttle energy per task"
    )
    print(f"variant | total | {head} | farther than 5 cm | steps within 1 cm")
    for name, (u, d) in runs.items():
        e = u**2
        near = [float((e * (d < r)).sum(1).mean()) for r in RADII_M]
        far = float((e * (d >= RADII_M[-1])).sum(1).mean())
        cells = " | ".join(f"{x:.3f}" for x in near)
        print(f"{name} | {e.sum(1).mean():.3f} | {cells} | {far:.3f} | {(d < RADII_M[0]).sum(1).mean():.1f}")


if __name__ == "__main__":
    main()
