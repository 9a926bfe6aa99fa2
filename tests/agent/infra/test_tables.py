"""Cell formats shared by the markdown tables (tradyn_agent.infra.tables)."""

import pytest

from tradyn_agent.infra.tables import format_duration


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(None, "-"), (45.2, "45 s"), (119.0, "119 s"), (120.0, "2.0 min"), (750.0, "12.5 min"), (7200.0, "2.00 h")],
)
def test_format_duration_picks_the_unit(seconds, text):
    assert format_duration(seconds) == text
