"""The ``tradyn sweep run|status`` subcommands.

Exit codes: 0 when every job is done, 1 when some failed (``status``: failed or pending), 2 for
bad input (argparse errors and the ValueError/TypeError that ``tradyn``'s main turns into 2).
"""

from __future__ import annotations

import argparse
import sys

from tradyn_agent.argtypes import positive_int
from tradyn_agent.sweeps.executors import EXECUTORS
from tradyn_agent.sweeps.runner import JobStatus, run_sweep, sweep_status


def _report(statuses: list[JobStatus]) -> None:
    """Print one line per job, the failures' errors, and exit 1 unless every job is done."""
    width = max(len(s.name) for s in statuses)
    for s in statuses:
        print(f"{s.name:<{width}}  {s.kind:<9} {s.status}")
    counts = {state: sum(s.status == state for s in statuses) for state in ("done", "failed", "pending")}
    print(", ".join(f"{n} {state}" for state, n in counts.items()) + f" of {len(statuses)} jobs")
    for s in statuses:
        if s.error is not None:
            print(f"\n{s.name} failed: {s.error['type']}: {s.error['message']}\n  traceback: {s.folder / 'error.json'}")
    if counts["done"] != len(statuses):
        raise SystemExit(1)


def _cmd_run(args: argparse.Namespace) -> None:
    try:
        statuses = run_sweep(
            args.sweep, args.out, args.executor, args.workers, args.threads, args.address, progress=not args.quiet
        )
    except ImportError as exc:  # the ray extra; main's generic hint names other extras
        print(f"tradyn sweep: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    _report(statuses)


def _cmd_status(args: argparse.Namespace) -> None:
    _report(sweep_status(args.out))


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sweep run`` and ``sweep status`` to an argparse ``add_subparsers()`` object."""
    p = subparsers.add_parser("sweep", help="run sweeps of jobs (baselines, planning) locally or on Ray")
    sub = p.add_subparsers(dest="sweep_command", metavar="ACTION", required=True)

    r = sub.add_parser("run", help="run (or resume) the jobs of a sweep file into an output folder")
    r.add_argument("sweep", help="sweep file (TOML)")
    r.add_argument("--out", required=True, help="output folder (shared storage on a cluster)")
    r.add_argument("--executor", choices=EXECUTORS, default="local", help="default: %(default)s")
    r.add_argument("--workers", type=positive_int, default=1, help="jobs at once (default: %(default)s)")
    r.add_argument("--threads", type=positive_int, default=1, help="torch threads per job (default: %(default)s)")
    r.add_argument("--address", default=None, help="Ray cluster address (ray; default: RAY_ADDRESS, else local)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("status", help="done / failed / pending per job of a sweep output folder")
    s.add_argument("out", help="the sweep's output folder")
    s.set_defaults(func=_cmd_status)
