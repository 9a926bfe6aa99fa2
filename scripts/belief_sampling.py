"""Does planning over samples of the context belief, instead of its mean, save energy?

The planner's optimism (it picks the candidates whose predicted progress is too good) is the
usual target of ensembles. This experiment builds the ensemble from one model: member 0 plans
with the belief's mean, member i > 0 with ``mean + scale * std * eps_i`` (eps_i fixed standard
normal draws), and the cost's distance term is the members' mean, as for ``tradyn-ensemble``.
Lookup + calibration, ``fast``, bf16, tasks of a tuning seed.

    python scripts/belief_sampling.py --seed 8 --tasks 40 --members 3 --scale 1.0
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from tradyn_agent.argtypes import tuning_seed
from tradyn_agent.evaluation import failure_counts, make_tasks, run_planning
from tradyn_agent.policy import MPCPolicy
from tradyn_agent.pretrained import load_model


class BeliefSamplingMPC(MPCPolicy):
    """``MPCPolicy`` whose ensemble members are one model at fixed offsets from the belief mean."""

    def __init__(self, model, terrain, members: int, scale: float, **kwargs) -> None:
        super().__init__([model] * members, terrain, **kwargs)
        eps = torch.randn(members, model.config.beta_dim, generator=torch.Generator().manual_seed(123))
        eps[0] = 0.0
        self._offsets = eps * scale

    def belief(self, rows: np.ndarray, member: int = 0) -> torch.Tensor:
        mean, var = self.belief_distribution(rows, member)
        return mean + var.sqrt() * self._offsets[member].to(mean)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=tuning_seed, required=True)
    p.add_argument("--tasks", type=int, default=40)
    p.add_argument("--members", type=int, default=3)
    p.add_argument("--scale", type=float, default=1.0, help="offset in belief standard deviations")
    args = p.parse_args()
    torch.set_num_threads(1)
    tasks = make_tasks(args.tasks, seed=args.seed)
    model = load_model("tradyn")

    def factory(env):
        return BeliefSamplingMPC(
            model, lambda: env.agent_terrains, args.members, args.scale, seed=args.seed, calibrate=True, bf16=True
        )

    r = run_planning(factory, tasks, calibrate=True, progress=False)
    out = {
        "seed": args.seed,
        "tasks": args.tasks,
        "members": args.members,
        "scale": args.scale,
        "energy": round(float(np.mean(r["energy"])), 4),
        "failures": {k: int(v) for k, v in failure_counts(r["final_distance"]).items()},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
