"""How much energy does the oracle lose when its simulator has the robot or the friction wrong?

Plans tasks of a tuning seed with the oracle (``fast``) whose internal simulator uses
``k_throttle`` or the friction map scaled by the given factors (the env itself is unchanged), and
prints the mean throttle energy and the failures at 10 / 5 / 1 cm for each. A learned model whose
only error were such a consistent parameter error would cost what these rows cost.

    python scripts/oracle_sensitivity.py --seed 8 --tasks 100 --scales 0.9 0.95 1.05 1.1
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from tradyn_agent.argtypes import tuning_seed
from tradyn_agent.evaluation import THRESHOLDS_M, failure_counts, make_tasks, run_planning
from tradyn_agent.policy import OraclePolicy
from tradyn_env.terrain import Terrain


def misinformed_oracle(k_throttle_scale: float, friction_scale: float, seed: int):
    """A :func:`run_planning` factory: the oracle with ``k_throttle`` and friction scaled in its model."""

    def factory(env):
        scaled: dict[int, Terrain] = {}

        def friction_scaled(terrain: Terrain) -> Terrain:
            if id(terrain) not in scaled:
                wrong = copy.copy(terrain)
                wrong.friction = terrain.friction * friction_scale
                scaled[id(terrain)] = wrong
            return scaled[id(terrain)]

        def source():
            out = []
            for i, task in enumerate(env.tasks):
                params = task.robot.as_array()
                params[1] *= k_throttle_scale
                out.append((env.states[i].copy(), params, friction_scaled(task.terrain)))
            return out

        return OraclePolicy(source, preset="fast", seed=seed)

    return factory


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=tuning_seed, default=8)
    p.add_argument("--tasks", type=int, default=100)
    p.add_argument("--scales", type=float, nargs="+", default=[0.9, 0.95, 1.05, 1.1])
    args = p.parse_args()
    if any(not np.isfinite(s) or s <= 0 for s in args.scales):
        raise ValueError(f"scales must be positive, got {args.scales}")
    taskset = make_tasks(args.tasks, seed=args.seed)
    rows = [(1.0, 1.0)] + [(s, 1.0) for s in args.scales] + [(1.0, s) for s in args.scales]
    print(f"{args.tasks} tasks of seed {args.seed}; oracle (`fast`) with a wrong simulator")
    print(
        "k_throttle x | friction x | mean energy | failures "
        + " / ".join(f"{100 * t:.0f}" for t in THRESHOLDS_M)
        + " cm"
    )
    for k, mu in rows:
        r = run_planning(misinformed_oracle(k, mu, args.seed), taskset, calibrate=False, progress=False)
        fails = " / ".join(str(v) for v in failure_counts(r["final_distance"]).values())
        print(f"{k:g} | {mu:g} | {r['energy'].mean():.3f} | {fails}")


if __name__ == "__main__":
    main()
