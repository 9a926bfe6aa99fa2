"""Argument types of the ``tradyn`` command line (each error names the bad value)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tradyn_env.checks import field_checks


def field_arg(cls: type, name: str) -> Callable[[str], Any]:
    """The argument type of the field ``name`` of the config dataclass ``cls``: the text parsed as
    its declared :class:`~tradyn_env.checks.Check` says, then checked by it, so that the command
    line refuses what the config refuses, in the same words."""
    check = field_checks(cls)[name]

    def convert(text: str) -> Any:
        try:
            value = check.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {check.expected}, got {text!r}") from None
        try:
            return check(name, value)
        except (TypeError, ValueError) as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = check.expected  # argparse quotes it in "invalid ... value"
    return convert


def _int_at_least(text: str, minimum: int, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def nonneg_int(text: str) -> int:
    return _int_at_least(text, 0, "an integer >= 0")


def nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {value}")
    return value


def terrain_arg(text: str) -> int | str:
    if text in ("train", "test"):
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'train', 'test' or a built-in index 0..99, got {text!r}") from None


def terrain_or_png_arg(text: str):
    """``'train'``, ``'test'``, a built-in index, or a PNG file read as a ``Terrain``."""
    if text in ("train", "test") or text.lstrip("-").isdigit():
        return terrain_arg(text)
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(
            f"expected 'train', 'test', a built-in index 0..99 or a PNG file, got {text!r} (no such file)"
        )
    from tradyn_env.terrain import InexactImageError, Terrain

    try:
        return Terrain.from_png(path)
    except InexactImageError as exc:  # no --allow-conversion here: convert the file once in Python
        converted = path.with_name(f"{path.stem}-rgb8.png")
        raise argparse.ArgumentTypeError(
            f"cannot use {text!r} as a terrain map: {exc.problem}. Save it as an 8-bit RGB PNG, e.g. with "
            f'python -c "from tradyn_env import Terrain; Terrain.from_png({text!r}, allow_conversion=True)'
            f'.to_png({str(converted)!r})"'
        ) from None
    except (ValueError, TypeError, OSError) as exc:
        raise argparse.ArgumentTypeError(f"cannot read {text!r} as a terrain map: {exc}") from None


def add_threads_arg(parser: argparse.ArgumentParser, kind: str) -> None:
    """``--threads`` with the default of ``kind`` (see :func:`tradyn_agent.runtime.default_threads`) in its help."""
    from tradyn_agent.runtime import available_cores, default_threads

    default = f"the free cores, now {default_threads(kind)} of {available_cores()}, for {kind} work"
    parser.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help=f"torch CPU threads (default: {default}; see docs/performance.md#threads)",
    )
