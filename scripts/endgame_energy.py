"""Where does the throttle energy go: how much is spent once the robot is already near its goal?

Plans tasks of a tuning seed with lookup + calibration (``fast``, bf16) and with the oracle,
records each step's throttle and distance to the goal, and prints the mean energy per task spent
while the robot was within 1 / 2 / 5 cm of its goal (before the step), the rest, and the mean
number of steps spent within 1 cm. A second table splits the energy by time (5-step blocks) and
gives the part spent on steps where the robot was at rest before and after the step (throttle
below the friction threshold, which moves nothing).

    python scripts/endgame_energy.py --seed 8 --tasks 40 [--model runs/x/best.safetensors]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.argtypes import tuning_seed
from tradyn_agent.evaluation import make_tasks, model_policy_factory, oracle_factory, run_planning
from tradyn_agent.pretrained import load_model

RADII_M = (0.01, 0.02, 0.05)


def throttle_and_distance(result: dict, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step throttle (n, steps) and distance to the goal before each step (n, steps), in m."""
    return result["actions"][..., 0], np.linalg.norm(result["positions"][:, :-1] - goals[:, None], axis=-1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=tuning_seed, default=8)
    p.add_argument("--tasks", type=int, default=40)
    p.add_argument("--model", default="tradyn", help="shipped name or .safetensors file")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--n-calibration", type=int, default=10, help="calibration transitions per task")
    p.add_argument("--online", action="store_true", help="also add the episode's own transitions to the context")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    taskset = make_tasks(args.tasks, seed=args.seed, n_calibration=args.n_calibration)
    goals = np.stack([t.goal for t in taskset.tasks])
    factory = model_policy_factory(
        load_model(args.model), True, "fast", args.seed, bf16=True, online_calibration=args.online
    )
    runs = {
        "+T+C": run_planning(factory, taskset, calibrate=True, progress=False),
        "oracle": run_planning(oracle_factory("fast", args.seed), taskset, calibrate=False, progress=False),
    }
    head = " | ".join(f"within {r * 100:.0f} cm" for r in RADII_M)
    print(
        f"{args.tasks} tasks of seed {args.seed}, {args.n_calibration} calibration transitions"
        f"{' + online' if args.online else ''}; mean throttle energy per task"
    )
    print(f"variant | total | {head} | farther than 5 cm | steps within 1 cm")
    for name, result in runs.items():
        u, d = throttle_and_distance(result, goals)
        e = u**2
        near = [float((e * (d < r)).sum(1).mean()) for r in RADII_M]
        far = float((e * (d >= RADII_M[-1])).sum(1).mean())
        cells = " | ".join(f"{x:.3f}" for x in near)
        print(f"{name} | {e.sum(1).mean():.3f} | {cells} | {far:.3f} | {(d < RADII_M[0]).sum(1).mean():.1f}")
    print("variant | energy per 5-step block | travel per block (cm) | energy at rest that moved nothing")
    for name, result in runs.items():
        e = result["actions"][..., 0] ** 2
        step = np.linalg.norm(np.diff(result["positions"], axis=1), axis=-1)  # (n, steps) m
        before = np.concatenate([np.zeros_like(step[:, :1]), step[:, :-1]], axis=1)
        stuck = (step < 1e-6) & (before < 1e-6)
        blocks = " ".join(f"{x:.3f}" for x in e.mean(0).reshape(-1, 5).sum(1))
        travel = " ".join(f"{100 * x:.1f}" for x in step.mean(0).reshape(-1, 5).sum(1))
        print(f"{name} | {blocks} | {travel} | {(e * stuck).sum(1).mean():.3f}")


if __name__ == "__main__":
    main()
