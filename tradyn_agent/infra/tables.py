"""Plain-text tables for the CLI's printed results (aligned columns, units in the headers) and the
cell formats the markdown tables share."""

from __future__ import annotations

from collections.abc import Sequence


def text_table(headers: Sequence[str], rows: Sequence[Sequence[object]], left: int = 1) -> str:
    """``headers`` and ``rows`` (cells already formatted or plain values) as aligned text columns:
    the first ``left`` columns left-aligned (names), the others right-aligned (numbers)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(row: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))
        )

    return "\n".join([line(cells[0]), "  ".join("-" * w for w in widths), *(line(r) for r in cells[1:])])


def format_duration(seconds: float | None) -> str:
    """A wall time for a table cell: ``"45 s"`` below 2 minutes, ``"12.5 min"`` below 2 hours,
    else ``"3.40 h"``; ``"-"`` for None."""
    if seconds is None:
        return "-"
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.2f} h"
