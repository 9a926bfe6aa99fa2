"""The recipes' other seeds, tracked under benchmarks/sweeps/results/recipes/ (the paper's five per variant).

Each is its shipped recipe (same sha256) at the seed its job is named for, loadable by path; the
shipped seed-0 files stay the default (``load_model("tradyn")``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tradyn_agent.model import load_model, read_model_header
from tradyn_agent.training.recipes.spec import load_recipe
from tradyn_env import builtin_terrain

ROOT = Path(__file__).resolve().parents[3]
JOBS = ROOT / "benchmarks" / "sweeps" / "results" / "recipes" / "jobs"
SEED_MODELS = sorted(JOBS.glob("*-seed*/run/model.safetensors"))


def test_the_recipes_sweep_ships_other_seeds():
    assert SEED_MODELS, f"no model files under {JOBS}"


@pytest.mark.parametrize("path", SEED_MODELS, ids=lambda p: p.parents[1].name)
def test_a_shipped_seed_is_its_recipe_at_its_seed_and_loads_by_path(path):
    recipe, seed = path.parents[1].name.rsplit("-seed", 1)
    header, spec = read_model_header(path), load_recipe(recipe)
    assert (header["recipe"], header["seed"]) == (recipe, seed)
    assert header["recipe_sha256"] == spec.sha256
    assert seed != read_model_header(recipe)["seed"] == "0"  # the default stays seed 0
    assert int(header["train_steps"]) == spec.train_steps()
    model = load_model(path)
    assert model.config.terrain_lookup == (recipe == "tradyn")
    obs = np.zeros((2, 8), dtype=np.float32)
    obs[:, :2] = 0.5
    obs[:, 3] = 1.0
    mean, var = model.rollout(obs, np.zeros((2, 5, 2), dtype=np.float32), builtin_terrain(50))
    assert mean.shape == (2, 5, 5) and torch.isfinite(mean).all() and (var > 0).all()
