"""Checks of scalar options, one message each, declared once per option.

A config dataclass declares each field's constraint in its annotation (``steps: PositiveInt =
5000``) and calls :func:`check_fields` in ``__post_init__``; the command line builds the config from
its options (``tradyn_agent.cli.configured``), and other argument types come from the same checks
(``tradyn_agent.infra.argtypes.check_arg``). So an option refuses the same values with the same
message wherever it is given: Python, the CLI, a recipe or a sweep file.

Each check raises ``ValueError`` (``TypeError`` for a value of the wrong kind) naming the option
and the value, and returns the value.
"""

from __future__ import annotations

import functools
import math
import numbers
import typing
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Annotated, Any


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def positive_int(name: str, value: Any) -> int:
    """``value`` as an ``int`` if it is an integer >= 1 (numpy integers included)."""
    if not _is_int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def nonneg_int(name: str, value: Any) -> int:
    """``value`` as an ``int`` if it is an integer >= 0 (numpy integers included)."""
    if not _is_int(value) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def nonneg_float(name: str, value: Any) -> float:
    """``value`` if it is a finite number >= 0."""
    if not _is_real(value) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return value


def fraction(name: str, value: Any) -> float:
    """``value`` if it is a number in [0, 1]."""
    if not _is_real(value) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return value


@dataclass(frozen=True)
class Check:
    """A constraint in a field's ``Annotated`` metadata: ``check(name, value)`` raises or returns the value."""

    check: Callable[[str, Any], Any]
    expected: str
    """What the check accepts, in words (for messages that quote it)."""
    kind: type
    """How a command line's text becomes a value (``int`` or ``float``) before the check."""

    def __call__(self, name: str, value: Any) -> Any:
        return self.check(name, value)


PositiveInt = Annotated[int, Check(positive_int, "a positive integer", int)]
NonNegInt = Annotated[int, Check(nonneg_int, "an integer >= 0", int)]
NonNegFloat = Annotated[float, Check(nonneg_float, "a finite number >= 0", float)]
Fraction = Annotated[float, Check(fraction, "a number in [0, 1]", float)]


def declared_check(annotation: Any) -> Check | None:
    """The :class:`Check` in the ``Annotated`` metadata of ``annotation`` (``PositiveInt``, ...), or None."""
    found = [m for m in getattr(annotation, "__metadata__", ()) if isinstance(m, Check)]
    return found[0] if found else None


@functools.cache
def field_checks(cls: type) -> dict[str, Check]:
    """The :class:`Check` of each field of the dataclass ``cls`` that declares one."""
    hints = typing.get_type_hints(cls, include_extras=True)
    checks = {f.name: declared_check(hints[f.name]) for f in fields(cls)}
    return {name: check for name, check in checks.items() if check is not None}


def check_fields(obj: Any) -> None:
    """Run every declared :class:`Check` of the dataclass instance ``obj`` on its field's value."""
    for name, check in field_checks(type(obj)).items():
        check(name, getattr(obj, name))
