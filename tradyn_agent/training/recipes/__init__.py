"""Recipes: one TOML file per shipped model that rebuilds it from nothing (``tradyn train --recipe``).

- :func:`load_recipe` reads and checks a recipe (a shipped name or a file);
- :func:`run_recipe` runs it end to end, resumably, into a run folder and writes
  ``model.safetensors`` with its provenance (:func:`provenance`) in the file's header;
- :func:`rebuild_command` and :func:`recipe_check` say, from a model's header, how to rebuild the
  model and whether the package's recipe is still the one it was made from.

The names load their modules on first use: ``tradyn_agent.training.recipes.files`` (recipe files, the
header checks) runs without torch, ``spec`` and ``runner`` load it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tradyn_agent.training.recipes.files import SHIPPED_RECIPES, rebuild_command, recipe_check, recipe_path
    from tradyn_agent.training.recipes.runner import data_fingerprint, provenance, run_recipe
    from tradyn_agent.training.recipes.spec import (
        InterpolateStage,
        Recipe,
        TrainStage,
        load_recipe,
        model_recipe,
        override_recipe,
    )

_HOMES = {
    "SHIPPED_RECIPES": "files",
    "InterpolateStage": "spec",
    "Recipe": "spec",
    "TrainStage": "spec",
    "data_fingerprint": "runner",
    "load_recipe": "spec",
    "model_recipe": "spec",
    "override_recipe": "spec",
    "provenance": "runner",
    "rebuild_command": "files",
    "recipe_check": "files",
    "recipe_path": "files",
    "run_recipe": "runner",
}
"""Each public name and the module of ``tradyn_agent.training.recipes`` it comes from."""

__all__ = [
    "SHIPPED_RECIPES",
    "InterpolateStage",
    "Recipe",
    "TrainStage",
    "data_fingerprint",
    "load_recipe",
    "model_recipe",
    "override_recipe",
    "provenance",
    "rebuild_command",
    "recipe_check",
    "recipe_path",
    "run_recipe",
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'tradyn_agent.training.recipes' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"tradyn_agent.training.recipes.{_HOMES[name]}"), name)
    globals()[name] = value  # later lookups skip this function
    return value
