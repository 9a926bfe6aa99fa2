"""Is the model's travel bias its own, or does it come from the planner choosing the actions?

`scripts/motion_bias.py` replays the actions the model's own planner executed. This script
instead replays actions the model did not choose: oracle-planned episodes
(`DataConfig.planned_fraction=1`, no perturbation) of an unseen data seed. Each model is
calibrated with the first 10 transitions of the setting's other trajectory and predicts 10 steps
open loop from the true state at each start step. Prints, per start step, the ratio of predicted
travel (along the true direction) to true travel, and the mean true travel.

    python scripts/bias_on_oracle_actions.py [--seed 99] [--settings 300] tradyn runs/x/best.safetensors
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.data import DataConfig, generate_dataset
from tradyn_agent.lookup import TerrainTable
from tradyn_agent.pretrained import load_model
from tradyn_env import builtin_terrain

STARTS = (0, 5, 10, 20, 30, 35, 40)
STEPS = 10
N_CONTEXT = 10


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("models", nargs="+", help="shipped names or .safetensors files")
    p.add_argument("--seed", type=int, default=99)
    p.add_argument("--settings", type=int, default=300)
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = DataConfig(
        n_train=args.settings, n_val=0, n_steps=50, seed=args.seed, planned_fraction=1.0, planned_perturbation=0.0
    )
    ds = generate_dataset(cfg, progress=False).train
    table = TerrainTable([builtin_terrain(t) for t in range(int(ds.terrain.max()) + 1)])
    ids = torch.as_tensor(ds.terrain)
    print("model | " + " | ".join(f"start {t}" for t in STARTS))
    for name in args.models:
        m = load_model(name)
        cells = []
        with torch.inference_mode():
            ctx = ds.obs[:, 1, :N_CONTEXT], ds.actions[:, 1, :N_CONTEXT], ds.obs[:, 1, 1 : N_CONTEXT + 1]
            beta = m.context_belief(*ctx)[0]
            for t0 in STARTS:
                x0 = torch.as_tensor(ds.obs[:, 0, t0])
                u = torch.as_tensor(ds.actions[:, 0, t0 : t0 + STEPS])
                mean, _ = m.predict(x0, u, beta, table, ids, return_var=False)
                xy = (mean[:, -1, :2] * m.state_scale[:2] + m.state_offset[:2]).numpy()
                start, true = ds.obs[:, 0, t0, :2], ds.obs[:, 0, t0 + STEPS, :2]
                d = true - start
                dist = np.linalg.norm(d, axis=1)
                along = ((xy - start) * d).sum(1) / np.maximum(dist, 1e-9)
                cells.append(f"{along.mean() / dist.mean():.2f} ({100 * dist.mean():.1f} cm)")
        print(f"{name} | " + " | ".join(cells))


if __name__ == "__main__":
    main()
