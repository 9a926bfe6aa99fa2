"""How well a model predicts motion from rest at small throttle (the friction threshold).

For tasks of a tuning seed, the robot starts at rest at the task's start and holds a constant
throttle (steer 0) for 10 steps. Prints, per throttle, the true and predicted displacement
(median over tasks, cm), how often the robot truly stays within 1 mm while the model predicts
more than 5 mm, and the median predicted displacement in those stuck tasks.

    python scripts/stiction_check.py --seed 9 --tasks 150 [--model runs/x/best.safetensors]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.evaluation import make_env, make_tasks, model_policy_factory
from tradyn_agent.pretrained import load_model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=9)
    p.add_argument("--tasks", type=int, default=150)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--model", default="")
    args = p.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model or "tradyn")
    tasks = make_tasks(args.tasks, seed=args.seed)
    n = args.tasks
    print(f"model {args.model or 'shipped'}; {n} tasks of seed {args.seed}, {args.steps} steps from rest")
    print("throttle | true cm (median) | predicted cm (median) | stuck, predicted moving | predicted cm when stuck")
    env = make_env(n, max_episode_steps=args.steps + 1)
    obs, _ = env.reset(seed=0, options=tasks.options())
    policy = model_policy_factory(model, True, "fast", 0)(env)
    policy.calibrate(*tasks.calibration)
    for u in (0.1, 0.2, 0.3, 0.4, 0.5, 0.7):
        env.reset(seed=0, options=tasks.options())
        start = env.states[:, :2].copy()
        actions = np.tile(np.array([u, 0.0], dtype=np.float32), (n, 1))
        for _ in range(args.steps):
            env.step(actions)
        true = np.linalg.norm(env.states[:, :2] - start, axis=1)
        final = policy.predicted_positions(obs, np.repeat(actions[:, None], args.steps, 1))[:, -1]
        pred = np.linalg.norm(final - start, axis=1)
        stuck = true < 1e-3
        print(
            f"{u:.1f} | {100 * np.median(true):.2f} | {100 * np.median(pred):.2f} | "
            f"{int(np.sum(stuck & (pred > 5e-3)))} of {int(stuck.sum())} | "
            f"{100 * np.median(pred[stuck]) if stuck.any() else float('nan'):.2f}"
        )
    env.close()


if __name__ == "__main__":
    main()
