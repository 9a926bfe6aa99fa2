"""Recipes: one TOML file per shipped model that rebuilds it from nothing (``tradyn train --recipe``).

- :func:`load_recipe` reads and checks a recipe (a shipped name or a file);
- :func:`run_recipe` runs it end to end, resumably, into a run folder and writes
  ``model.safetensors`` with its provenance (:func:`provenance`) in the file's header.
"""

from tradyn_agent.recipes.runner import data_fingerprint, provenance, run_recipe
from tradyn_agent.recipes.spec import SHIPPED_RECIPES, InterpolateStage, Recipe, TrainStage, load_recipe, recipe_path

__all__ = [
    "SHIPPED_RECIPES",
    "InterpolateStage",
    "Recipe",
    "TrainStage",
    "data_fingerprint",
    "load_recipe",
    "provenance",
    "recipe_path",
    "run_recipe",
]
