"""Sweep files (TOML): parsing, checking and grid expansion into jobs.

A sweep file holds ``[[job]]`` tables (one job each) and ``[[grid]]`` tables (one job per
combination of the arrays in their ``vary`` table, the last array varying fastest). The jobs are
the ``[[job]]`` tables in file order, then each grid's jobs. Every job has a ``kind`` (a
registered :class:`~tradyn_agent.sweeps.jobs.JobKind`), an optional ``name`` (a template filled
in with the job's config, e.g. ``"ppo-seed{seed}"``; default ``<kind>-<index>``) and the kind's
fields::

    [[job]]
    kind = "planning"
    name = "oracle"
    variant = "oracle"
    n_tasks = 3

    [[grid]]
    kind = "baseline"
    name = "{algo}-seed{seed}"
    algo = "ppo"
    total_timesteps = 3000000
    vary = { seed = [0, 1, 2, 3, 4] }

Everything is checked when the file is read (:func:`load_sweep`), before anything runs.
"""

from __future__ import annotations

import hashlib
import itertools
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tradyn_agent.sweeps.jobs import KINDS, check_config

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+=-]*")
_TOP_LEVEL = {"job", "grid"}


@dataclass(frozen=True)
class JobSpec:
    """One job: its unique ``name`` (also its folder name), ``kind`` and checked ``config``."""

    name: str
    kind: str
    config: dict[str, Any]


@dataclass(frozen=True)
class Sweep:
    """A checked sweep: its jobs in file order, the file's path and the SHA-256 of its bytes."""

    jobs: list[JobSpec]
    path: Path
    sha256: str


def _entries(data: dict[str, Any], key: str) -> list[dict[str, Any]]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ValueError(f"'{key}' must be an array of tables ([[{key}]]), got {type(value).__name__}")
    return value


def _expand_grid(index: int, table: dict[str, Any]) -> list[dict[str, Any]]:
    """The job tables of grid ``index``: one per combination of its ``vary`` arrays."""
    where = f"grid {index}" + (f" ({table['name']!r})" if isinstance(table.get("name"), str) else "")
    vary = table.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise ValueError(f"{where}: needs a non-empty 'vary' table of arrays, e.g. vary = {{ seed = [0, 1] }}")
    for key, values in vary.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: vary.{key} must be a non-empty array, got {values!r}")
        if key in table:
            raise ValueError(f"{where}: field {key!r} is both fixed and in 'vary'")
    fixed = {k: v for k, v in table.items() if k != "vary"}
    return [fixed | dict(zip(vary, combo, strict=True)) for combo in itertools.product(*vary.values())]


def _job_name(table: dict[str, Any], kind: str, index: int, where: str) -> str:
    template = table.get("name", f"{kind}-{index}")
    if not isinstance(template, str):
        raise TypeError(f"{where}: 'name' must be a string, got {template!r}")
    try:
        name = template.format(**table)
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(
            f"{where}: name template {template!r} cannot be filled in from the job's fields ({exc})"
        ) from None
    if not _NAME.fullmatch(name):
        raise ValueError(f"{where}: job name {name!r} must be letters, digits and ._+=- (it names the job's folder)")
    return name


def parse_sweep(data: dict[str, Any], base_dir: Path) -> list[JobSpec]:
    """Check the parsed TOML ``data`` and expand it into jobs (relative paths against ``base_dir``)."""
    unknown = sorted(set(data) - _TOP_LEVEL)
    if unknown:
        raise ValueError(f"unknown top-level key(s) {unknown}; a sweep file has [[job]] and [[grid]] tables")
    tables = [(f"job {i}", t) for i, t in enumerate(_entries(data, "job"))]
    for i, grid in enumerate(_entries(data, "grid")):
        tables += [(f"grid {i} job {j}", t) for j, t in enumerate(_expand_grid(i, grid))]
    if not tables:
        raise ValueError("the sweep has no jobs: add [[job]] or [[grid]] tables")
    jobs: list[JobSpec] = []
    seen: dict[str, str] = {}
    for index, (where, table) in enumerate(tables):
        kind_name = table.get("kind")
        if kind_name is None:
            raise ValueError(f"{where}: missing field 'kind' (one of {sorted(KINDS)})")
        if kind_name not in KINDS:
            raise ValueError(f"{where}: unknown job kind {kind_name!r}; known kinds are {sorted(KINDS)}")
        name = _job_name(table, kind_name, index, where)
        if name in seen:
            raise ValueError(f"job name {name!r} of {where} is also the name of {seen[name]}; job names must be unique")
        seen[name] = where
        kind = KINDS[kind_name]
        config = check_config(kind, {k: v for k, v in table.items() if k not in ("kind", "name")}, name)
        if kind.prepare is not None:
            try:
                config = kind.prepare(config, base_dir)
            except (ValueError, TypeError) as exc:
                raise type(exc)(f"job {name!r} (kind {kind_name!r}): {exc}") from None
        jobs.append(JobSpec(name, kind_name, config))
    return jobs


def load_sweep(path: str | Path) -> Sweep:
    """Read and check the sweep file ``path``; raises ValueError/TypeError naming the job and field."""
    path = Path(path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {str(path)!r} does not exist")
    raw = path.read_bytes()
    try:
        data = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid TOML: {exc}") from None
    return Sweep(parse_sweep(data, path.parent), path, hashlib.sha256(raw).hexdigest())
