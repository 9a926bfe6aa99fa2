"""Atomic file writes: a killed process leaves the old file or the new one, never half of one."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; it replaces ``path`` when the block ends
    without an error and is deleted when it raises. The temporary name keeps the suffix (numpy
    and torch writers look at it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON with sorted keys to ``path`` atomically; returns ``path``."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def markers(name: str) -> tuple[str, str]:
    """The start and end markers of the marked section ``name`` of a markdown page."""
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def write_marked_section(path: str | Path, name: str, body: str, title: str = "") -> Path:
    """Put ``body`` between the markers of section ``name`` (:func:`markers`) of the markdown file
    ``path``, in place of what is there, or append the marked section; atomically.

    A missing file is created with ``title`` as its first line; a file with one marker only, or
    the end marker first, is refused (ValueError naming the file and the markers).
    """
    md = Path(path)
    start, end = markers(name)
    text = md.read_text() if md.is_file() else (f"{title}\n" if title else "")
    has_start, has_end = start in text, end in text
    if has_start != has_end or (has_start and text.index(start) > text.index(end)):
        raise ValueError(f"{md} has a broken pair of markers {start} / {end}")
    block = f"{start}\n{body}\n{end}"
    if has_start:
        text = text[: text.index(start)] + block + text[text.index(end) + len(end) :]
    else:
        text = (text.rstrip("\n") + "\n\n" if text.strip() else "") + block + "\n"
    md.parent.mkdir(parents=True, exist_ok=True)
    return write_text(md, text)
