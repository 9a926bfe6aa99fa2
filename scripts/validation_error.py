"""Calibrated and uncalibrated 50-step final-position error of models on a dataset's validation split.

    python scripts/validation_error.py data/tradyn-data.npz tradyn runs/x/best.safetensors [--split train]

Models are shipped names (``tradyn``, ``tradyn-no-lookup``) or ``.safetensors`` files; 2,000
validation settings (fixed draw; all if fewer), 10 calibration transitions from each setting's
other trajectory. ``--split train`` reads the training split instead (e.g. of a small on-policy
dataset, to see how well a model fits what it was fine-tuned on).
"""

import argparse

import numpy as np
import torch

from tradyn_agent.data import load_dataset
from tradyn_agent.lookup import TerrainTable
from tradyn_agent.pretrained import load_model
from tradyn_agent.train import prediction_errors
from tradyn_env import builtin_terrain


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", help="dataset .npz")
    p.add_argument("models", nargs="+", help="shipped names or .safetensors files")
    p.add_argument("--split", choices=["train", "val"], default="val")
    args = p.parse_args()
    torch.set_num_threads(1)
    val = getattr(load_dataset(args.data), args.split)
    table = TerrainTable([builtin_terrain(t) for t in range(int(val.terrain.max()) + 1)])
    settings = np.random.default_rng(11).choice(len(val), min(2000, len(val)), replace=False)
    for name in args.models:
        model = load_model(name)
        errs = prediction_errors(model, val, table, settings, 50, 10, seed=1)
        print(name, {k: round(v, 4) for k, v in errs.items()})


if __name__ == "__main__":
    main()
