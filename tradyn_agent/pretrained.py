"""The models shipped inside the package (see ``docs/training.md`` for how they were trained)."""

from __future__ import annotations

import difflib
from importlib import resources
from os import PathLike
from pathlib import Path

import torch

from tradyn_agent.model import TradynModel

PRETRAINED: dict[str, str] = {
    "tradyn": "tradyn.safetensors",
    "tradyn-no-lookup": "tradyn-no-lookup.safetensors",
}
"""Shipped model names and their files in ``tradyn_agent/pretrained/``."""


def load_pretrained(name: str = "tradyn", device: torch.device | str = "cpu") -> TradynModel:
    """Load a shipped model: ``"tradyn"`` (terrain lookup) or ``"tradyn-no-lookup"`` (ablation)."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained model {name!r}; shipped: {_shipped_names(name)}")
    path = resources.files("tradyn_agent") / "pretrained" / PRETRAINED[name]
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped model file {PRETRAINED[name]} is missing from the installed package ({path})"
        )
    with resources.as_file(path) as p:
        model = TradynModel.load(p, device=device)
    model.source["name"] = name
    return model


def _shipped_names(name: str | PathLike) -> str:
    """The shipped names, then the one closest to ``name`` if one is close:
    ``tradyn, tradyn-no-lookup; did you mean 'tradyn'?``."""
    close = difflib.get_close_matches(str(name), list(PRETRAINED), n=1)
    return ", ".join(PRETRAINED) + (f"; did you mean {close[0]!r}?" if close else "")


def load_model(name_or_path: str | PathLike, device: torch.device | str = "cpu") -> TradynModel:
    """A shipped model by name (see :data:`PRETRAINED`) or a model file written by ``TradynModel.save``."""
    if isinstance(name_or_path, str) and name_or_path in PRETRAINED:
        return load_pretrained(name_or_path, device)
    if not isinstance(name_or_path, (str, PathLike)):
        raise TypeError(f"expected a shipped model name or a model file path, got {type(name_or_path).__name__}")
    if not Path(name_or_path).exists():
        raise FileNotFoundError(
            f"{str(name_or_path)!r} is neither a shipped model ({_shipped_names(name_or_path)}) "
            "nor an existing model file"
        )
    return TradynModel.load(name_or_path, device)
