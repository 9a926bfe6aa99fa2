"""Sweeps: many jobs from one TOML file, run by local worker processes or on a Ray cluster.

- :mod:`~tradyn_agent.sweeps.spec`: sweep files, checking and grid expansion (:func:`load_sweep`).
- :mod:`~tradyn_agent.sweeps.jobs`: job kinds (``baseline``, ``planning``; :func:`register_kind`).
- :mod:`~tradyn_agent.sweeps.executors`: the ``local`` and ``ray`` executors.
- :mod:`~tradyn_agent.sweeps.runner`: :func:`run_sweep` (resumable) and :func:`sweep_status`.
- :mod:`~tradyn_agent.reports.benchmark`: the table and learning curves of a baselines sweep
  (:func:`~tradyn_agent.reports.benchmark.load_results`, ``write_sweep_report``).
- :mod:`~tradyn_agent.cli.sweep`: ``tradyn sweep run|status|report``.
"""

from tradyn_agent.sweeps.jobs import KINDS, Field, JobKind, register_kind, strip_timings
from tradyn_agent.sweeps.runner import JobStatus, run_sweep, sweep_status
from tradyn_agent.sweeps.spec import JobSpec, Sweep, load_sweep

__all__ = [
    "KINDS",
    "Field",
    "JobKind",
    "JobSpec",
    "JobStatus",
    "Sweep",
    "load_sweep",
    "register_kind",
    "run_sweep",
    "strip_timings",
    "sweep_status",
]
