"""Argument types of the ``tradyn`` command line (each error names the bad value)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tradyn_env.checks import Check, NonNegFloat, NonNegInt, PositiveInt, declared_check


def check_arg(check: Check) -> Callable[[str], Any]:
    """An argument type from a :class:`~tradyn_env.checks.Check`: the text parsed as the check's
    ``kind``, then checked by it; an error reads ``expected <what the check accepts>, got <value>``."""

    def convert(text: str) -> Any:
        try:
            value = check.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {check.expected}, got {text!r}") from None
        try:
            return check("value", value)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {check.expected}, got {value}") from None

    convert.__name__ = check.expected  # argparse quotes it in "invalid ... value"
    return convert


positive_int = check_arg(declared_check(PositiveInt))
nonneg_int = check_arg(declared_check(NonNegInt))
nonneg_float = check_arg(declared_check(NonNegFloat))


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
    """``--threads`` with the default of ``kind`` (see :func:`tradyn_agent.infra.runtime.default_threads`) in its help."""
    from tradyn_agent.infra.runtime import available_cores, default_threads

    default = f"the free cores, now {default_threads(kind)} of {available_cores()}, for {kind} work"
    parser.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help=f"torch CPU threads (default: {default}; see docs/performance.md#threads)",
    )
