"""The header of a model file, read without torch.

A model file (:meth:`TradynModel.save <tradyn_agent.model.network.TradynModel.save>`) is a safetensors
file: 8 bytes that give the header's length (little-endian), the header (JSON), then the weights.
The header's ``__metadata__`` (str -> str) holds ``format``, ``format_version``, ``config`` (the
model's config as JSON) and the provenance a recipe run writes (``recipe``, ``recipe_sha256``,
``seed``, ...). :func:`read_header` reads it; ``tradyn info`` prints it.
"""

from __future__ import annotations

import json
import struct
from os import PathLike
from pathlib import Path

FORMAT_NAME = "tradyn-model"
FORMAT_VERSION = 1
RESERVED_KEYS = ("format", "format_version", "config")
"""Header entries of the file format; the others are the model's metadata (provenance)."""
_MAX_HEADER = 100 << 20  # safetensors' own limit on the header's size


def check_header(meta: dict[str, str], path: str | PathLike) -> None:
    """Raise ``ValueError`` naming ``path`` unless ``meta`` is the header of a model file this tradyn reads."""
    if meta.get("format") != FORMAT_NAME:
        raise ValueError(f"{path} is not a tradyn model (format {meta.get('format')!r})")
    if meta.get("format_version") != str(FORMAT_VERSION):
        raise ValueError(
            f"{path} has model format version {meta.get('format_version')!r}; this tradyn reads {FORMAT_VERSION}"
        )


def read_header(path: str | PathLike) -> dict[str, str]:
    """The ``__metadata__`` of a model file, checked by :func:`check_header` (the weights are not read).

    Raises:
        FileNotFoundError: no file at ``path``.
        IsADirectoryError: ``path`` is a folder.
        ValueError: the file is not a safetensors file, or not a model file this tradyn reads.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder; expected a .safetensors model file")
    if not path.exists():
        raise FileNotFoundError(f"model file not found: {path}")
    with open(path, "rb") as f:
        size = f.read(8)
        length = struct.unpack("<Q", size)[0] if len(size) == 8 else -1
        if not 0 < length <= min(_MAX_HEADER, path.stat().st_size - 8):
            raise ValueError(f"{path} is not a readable safetensors model file: no valid header length")
        try:
            header = json.loads(f.read(length).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"{path} is not a readable safetensors model file: its header is not JSON ({exc})"
            ) from None
    meta = header.get("__metadata__") if isinstance(header, dict) else None
    if not isinstance(meta, dict):
        raise ValueError(f"{path} is not a tradyn model (its safetensors header has no metadata)")
    check_header(meta, path)
    return meta
