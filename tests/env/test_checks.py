"""tradyn_env.checks: one message per constraint, declared in a dataclass's annotations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from tradyn_env.checks import Fraction, NonNegFloat, NonNegInt, PositiveInt, check_fields, field_checks


@dataclass(frozen=True)
class Options:
    count: PositiveInt = 1
    offset: NonNegInt = 0
    scale: NonNegFloat = 1.0
    share: Fraction = 0.5
    name: str = "x"

    def __post_init__(self) -> None:
        check_fields(self)


def test_declared_checks_accept_and_refuse_with_one_message_each():
    assert set(field_checks(Options)) == {"count", "offset", "scale", "share"}
    Options(count=np.int64(3), offset=0, scale=0, share=1)  # numpy integers and ints as floats pass
    for kwargs, message in [
        ({"count": 0}, "count must be a positive integer, got 0"),
        ({"count": True}, "count must be a positive integer, got True"),
        ({"count": 2.0}, "count must be a positive integer, got 2.0"),
        ({"offset": -1}, "offset must be an integer >= 0, got -1"),
        ({"scale": float("inf")}, "scale must be finite and >= 0, got inf"),
        ({"scale": "1"}, "scale must be finite and >= 0, got '1'"),
        ({"share": 1.5}, "share must be in [0, 1], got 1.5"),
    ]:
        with pytest.raises(ValueError) as info:
            Options(**kwargs)
        assert str(info.value) == message
