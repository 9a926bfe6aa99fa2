"""The models shipped inside the package (see ``docs/training.md`` for how they were trained).

Importing this module does not load torch: :func:`read_model_header` reads a model's header
without it (``tradyn info``), and the loaders import the model when they load one.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING

from tradyn_agent.model.modelfile import read_header

if TYPE_CHECKING:
    import torch

    from tradyn_agent.model.network import TradynModel

PRETRAINED: dict[str, str] = {
    "tradyn": "tradyn.safetensors",
    "tradyn-no-lookup": "tradyn-no-lookup.safetensors",
}
"""Shipped model names and their files in ``tradyn_agent/model/pretrained/``."""


def load_pretrained(name: str = "tradyn", device: torch.device | str = "cpu") -> TradynModel:
    """Load a shipped model: ``"tradyn"`` (terrain lookup) or ``"tradyn-no-lookup"`` (ablation)."""
    from tradyn_agent.model.network import TradynModel

    with _shipped_file(name) as path:
        model = TradynModel.load(path, device=device)
    model.source["name"] = name
    return model


def load_model(name_or_path: str | PathLike, device: torch.device | str = "cpu") -> TradynModel:
    """A shipped model by name (see :data:`PRETRAINED`) or a model file written by ``TradynModel.save``."""
    if isinstance(name_or_path, str) and name_or_path in PRETRAINED:
        return load_pretrained(name_or_path, device)
    from tradyn_agent.model.network import TradynModel

    return TradynModel.load(_model_file(name_or_path), device)


def read_model_header(name_or_path: str | PathLike) -> dict[str, str]:
    """The header of a shipped model (by name) or a model file, found as :func:`load_model` finds
    them and read without torch (:func:`tradyn_agent.model.modelfile.read_header`)."""
    if isinstance(name_or_path, str) and name_or_path in PRETRAINED:
        with _shipped_file(name_or_path) as path:
            return read_header(path)
    return read_header(_model_file(name_or_path))


@contextmanager
def _shipped_file(name: str) -> Iterator[Path]:
    """The file of the shipped model ``name`` on disk, while the context lasts."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained model {name!r}; shipped: {_shipped_names(name)}")
    path = resources.files("tradyn_agent.model") / "pretrained" / PRETRAINED[name]
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped model file {PRETRAINED[name]} is missing from the installed package ({path})"
        )
    with resources.as_file(path) as p:
        yield p


def _model_file(name_or_path: str | PathLike) -> Path:
    """``name_or_path`` as an existing file path; the error for a name lists the shipped ones."""
    if not isinstance(name_or_path, (str, PathLike)):
        raise TypeError(f"expected a shipped model name or a model file path, got {type(name_or_path).__name__}")
    if not Path(name_or_path).exists():
        raise FileNotFoundError(
            f"{str(name_or_path)!r} is neither a shipped model ({_shipped_names(name_or_path)}) "
            "nor an existing model file"
        )
    return Path(name_or_path)


def _shipped_names(name: str | PathLike) -> str:
    """The shipped names, then the one closest to ``name`` if one is close:
    ``tradyn, tradyn-no-lookup; did you mean 'tradyn'?``."""
    close = difflib.get_close_matches(str(name), list(PRETRAINED), n=1)
    return ", ".join(PRETRAINED) + (f"; did you mean {close[0]!r}?" if close else "")
