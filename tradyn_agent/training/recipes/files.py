"""Recipe files, and what a model's header says about the recipe it was made from (no torch).

A model made by a recipe (:func:`tradyn_agent.training.recipes.run_recipe`) records ``recipe`` (the
recipe's name), ``recipe_sha256`` (of the recipe file's bytes), ``seed`` and ``torch_threads`` in
its header. :func:`rebuild_command` turns them into the command that trains the model again, and
:func:`recipe_check` compares the recorded hash with the recipe of that name in this package.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

SHIPPED_RECIPES = ("tradyn", "tradyn-no-lookup")
"""Recipes that ship in ``tradyn_agent/training/recipes/`` (one per shipped model)."""


def recipe_path(name_or_file: str | Path) -> Path:
    """The file of a shipped recipe name, or ``name_or_file`` itself if it is a file."""
    if isinstance(name_or_file, str) and name_or_file in SHIPPED_RECIPES:
        return Path(str(resources.files("tradyn_agent.training") / "recipes" / f"{name_or_file}.toml"))
    path = Path(name_or_file)
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a folder; a recipe is a .toml file or one of {list(SHIPPED_RECIPES)}")
    if not path.is_file():
        raise FileNotFoundError(f"{str(name_or_file)!r} is neither a shipped recipe {list(SHIPPED_RECIPES)} nor a file")
    return path


def rebuild_command(metadata: Mapping[str, str]) -> str | None:
    """The ``tradyn train --recipe`` command that trains the model of a header again, or None
    where the header records no recipe.

    ``metadata`` is a model file's header (``TradynModel.metadata``,
    :func:`tradyn_agent.model.pretrained.read_model_header`). A recipe that does not ship appears as
    ``RECIPE.toml``, since the header records its name and hash but not its file. The command
    sets the recorded seed and, where the run used one thread count, that count.
    """
    recipe = metadata.get("recipe")
    if not recipe or "recipe_sha256" not in metadata:
        return None
    words = ["tradyn", "train", "--recipe", recipe if recipe in SHIPPED_RECIPES else "RECIPE.toml"]
    if "seed" in metadata:
        words += ["--seed", metadata["seed"]]
    threads = metadata.get("torch_threads", "").split()
    if len(threads) == 1:
        words += ["--threads", threads[0]]
    return " ".join(words)


def recipe_check(metadata: Mapping[str, str]) -> str:
    """Whether the recipe a header names is, in this package, still the file the model was made
    from (same sha256), in one line; see :func:`rebuild_command` for ``metadata``."""
    recipe, recorded = metadata.get("recipe"), metadata.get("recipe_sha256")
    if not recipe or not recorded:
        return "no recipe recorded"
    if recipe not in SHIPPED_RECIPES:
        return f"recipe {recipe!r} does not ship with this package; rebuild from its file, sha256 {recorded[:12]}"
    now = hashlib.sha256(recipe_path(recipe).read_bytes()).hexdigest()
    if now == recorded:
        return f"matches: the package's recipe {recipe} has the recorded sha256 {recorded[:12]}"
    return (
        f"differs: the package's recipe {recipe} has sha256 {now[:12]}, the model records {recorded[:12]}; "
        "the rebuild command trains on the package's recipe"
    )
