"""Does the model over- or under-predict how far the robot travels, and in which phase of an episode?

Runs lookup + calibration (`fast`, bf16) on tasks of a tuning seed, then replays the executed
actions: from the true observation at step t, the model predicts the next K steps open loop.
Prints, per start step, the mean true travel, the mean predicted travel along the true direction
and the mean position error (cm), and the mean throttle energy of the episodes.

    python scripts/motion_bias.py --seed 8 --tasks 40 [--model runs/x/best.safetensors]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.argtypes import tuning_seed
from tradyn_agent.evaluation import make_env, make_tasks, model_policy_factory
from tradyn_agent.pretrained import load_model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=tuning_seed, default=8)
    p.add_argument("--tasks", type=int, default=40)
    p.add_argument("--window", type=int, default=10, help="open-loop steps K")
    p.add_argument("--model", default="")
    args = p.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model or "tradyn")
    n, k, steps = args.tasks, args.window, 50
    tasks = make_tasks(n, seed=args.seed)
    env = make_env(n, max_episode_steps=steps)
    obs, _ = env.reset(seed=0, options=tasks.options())
    policy = model_policy_factory(model, True, "fast", args.seed, bf16=True)(env)
    policy.calibrate(*tasks.calibration)
    observations, actions, positions = [obs], [], [env.states[:, :2].copy()]
    start = np.ones(n, dtype=bool)
    for _ in range(steps):
        a, _ = policy.predict(obs, episode_start=start)
        start[:] = False
        obs, _, _, _, info = env.step(a)
        observations.append(obs)
        actions.append(a)
        positions.append(env.states[:, :2].copy())
    o, u, xy = np.stack(observations, 1), np.stack(actions, 1), np.stack(positions, 1)
    print(
        f"model {args.model or 'shipped'}; {n} tasks of seed {args.seed}; energy {info['throttle_energy'].mean():.3f}"
    )
    print(f"start step | true travel in {k} steps (cm) | predicted along it (cm) | ratio | position error (cm)")
    for t in range(0, steps - k + 1, 5):
        pred = policy.predicted_positions(o[:, t], u[:, t : t + k])[:, -1]
        moved = xy[:, t + k] - xy[:, t]
        travel = np.linalg.norm(moved, axis=1)
        along = ((pred - xy[:, t]) * moved).sum(1) / np.maximum(travel, 1e-9)
        err = np.linalg.norm(pred - xy[:, t + k], axis=1)
        print(
            f"{t} | {100 * travel.mean():.2f} | {100 * along.mean():.2f} | {along.mean() / travel.mean():.2f} | "
            f"{100 * err.mean():.2f}"
        )
    env.close()


if __name__ == "__main__":
    main()
