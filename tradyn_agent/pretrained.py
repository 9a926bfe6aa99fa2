"""The models shipped inside the package (see ``docs/training.md`` for how they were trained)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import torch

from tradyn_agent.model import TradynModel

PRETRAINED: dict[str, str] = {
    "tradyn": "tradyn.safetensors",
    "tradyn-no-lookup": "tradyn-no-lookup.safetensors",
    "tradyn-onpolicy": "tradyn-onpolicy.safetensors",
    "tradyn-planned": "tradyn-planned.safetensors",
}
"""Shipped model names and their files in ``tradyn_agent/pretrained/``."""

ENSEMBLES: dict[str, tuple[str, ...]] = {
    "tradyn-ensemble": ("tradyn", "tradyn-onpolicy", "tradyn-planned"),
}
"""Shipped ensembles: names of their members in :data:`PRETRAINED` (all with terrain lookup)."""


def load_pretrained(name: str = "tradyn", device: torch.device | str = "cpu") -> TradynModel:
    """Load a shipped model: ``"tradyn"`` (terrain lookup), ``"tradyn-no-lookup"`` (ablation), or
    one of the fine-tuned members of ``"tradyn-ensemble"``."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained model {name!r}; available: {sorted(PRETRAINED)}")
    path = resources.files("tradyn_agent") / "pretrained" / PRETRAINED[name]
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped model file {PRETRAINED[name]} is missing from the installed package ({path})"
        )
    with resources.as_file(path) as p:
        return TradynModel.load(p, device=device)


def load_ensemble(name: str = "tradyn-ensemble", device: torch.device | str = "cpu") -> list[TradynModel]:
    """Load a shipped ensemble's members (see :data:`ENSEMBLES`), for ``MPCPolicy(models, ...)``."""
    if name not in ENSEMBLES:
        raise ValueError(f"unknown pretrained ensemble {name!r}; available: {sorted(ENSEMBLES)}")
    return [load_pretrained(member, device) for member in ENSEMBLES[name]]


def load_model(name_or_path: str, device: torch.device | str = "cpu") -> TradynModel:
    """A shipped model by name (see :data:`PRETRAINED`) or a model file written by ``TradynModel.save``."""
    if name_or_path in PRETRAINED:
        return load_pretrained(name_or_path, device)
    if not Path(name_or_path).is_file():
        raise FileNotFoundError(f"{name_or_path!r} is neither a shipped model {sorted(PRETRAINED)} nor a model file")
    return TradynModel.load(name_or_path, device)
