"""The ``tradyn sweep run|status|report`` subcommands.

Exit codes: 0 when every job is done, 1 when some failed (``status``: failed or pending), 2 for
bad input (argparse errors and the ValueError/TypeError that ``tradyn``'s main turns into 2).
``report`` exits 0 once it has written the report, also of a sweep with failed or pending jobs
(it counts them and leaves them out).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tradyn_agent.configs import COST_NAMES
from tradyn_agent.infra.argtypes import positive_int
from tradyn_agent.sweeps.executors import EXECUTORS
from tradyn_agent.sweeps.runner import JobStatus, run_sweep, sweep_status

DEFAULT_REPORT = "sweep-report.md"
"""Where ``tradyn sweep report`` writes without ``--out-md``: the current folder (never into the
results it reads, which may be a tracked folder), the figure beside it."""
DEFAULT_TUNE_REPORT = "tune-report.md"
"""The same for a tune sweep's study summary."""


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
            args.sweep,
            args.out,
            args.executor,
            args.workers,
            args.threads,
            args.address,
            progress=not args.quiet,
            only=args.jobs,
        )
    except ImportError as exc:  # the ray extra; main's generic hint names other extras
        print(f"tradyn sweep: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    _report(statuses)


def _cmd_status(args: argparse.Namespace) -> None:
    _report(sweep_status(args.out))


def _cmd_report(args: argparse.Namespace) -> None:
    from tradyn_agent.reports.benchmark import load_results, write_sweep_report
    from tradyn_agent.reports.tuning import tune_studies

    if any(tune_studies(out) for out in args.out):
        if len(args.out) > 1:
            raise ValueError(f"a tune sweep's studies are reported one folder at a time, got {args.out}")
        _tune_report(args)
        return
    results = load_results(args.out, random=not args.no_random)
    counts = results.counts
    print(
        f"{counts['done']} of {sum(counts.values())} jobs done; left out: {counts['failed']} failed, "
        f"{counts['pending']} pending"
    )
    for why in results.left_out:
        print(f"left out (incomplete): {why}")
    if args.write_docs:
        md, figure = Path("docs") / "benchmarks.md", Path("docs") / "img" / "benchmarks-learning-curves.png"
        if not md.is_file():
            raise FileNotFoundError("--write-docs writes docs/benchmarks.md: run it from the repository's root")
    else:
        md = Path(args.out_md) if args.out_md else Path(DEFAULT_REPORT)
        figure = md.with_name(f"{md.stem}-learning-curves.png")
    md, png = write_sweep_report(results, md, figure, args.reps)
    runs = {name: agent.success.shape[0] for name, agent in results.agents.items()}
    print(", ".join(f"{name} ({n} run{'s' * (n != 1)})" for name, n in runs.items()))
    print("wrote " + ", ".join(str(p) for p in (md, png) if p is not None))
    if args.planning_tables:
        from tradyn_agent.evaluation.summary_text import planning_summary_text
        from tradyn_agent.reports.planning_tables import planning_tables

        summary = planning_tables(results, args.planning_tables, args.planning_cost)
        split, seed, n_tasks = results.tasks
        print(f"planning tables on {n_tasks} tasks ({split} split, seed {seed}), cost {args.planning_cost}:")
        print(planning_summary_text(summary))
        print(f"wrote {args.planning_tables}/planning.json, planning.csv and figures")


def _tune_report(args: argparse.Namespace) -> None:
    """The study summary of a folder of ``tune`` jobs: docs/benchmarks.md's tune section, or a file."""
    from tradyn_agent.infra.files import write_marked_section
    from tradyn_agent.reports.tuning import tune_report_markdown

    md = Path("docs") / "benchmarks.md" if args.write_docs else Path(args.out_md or DEFAULT_TUNE_REPORT)
    if args.write_docs and not md.is_file():
        raise FileNotFoundError("--write-docs writes docs/benchmarks.md: run it from the repository's root")
    block = tune_report_markdown(args.out[0])
    write_marked_section(md, "tune", block.split("\n", 1)[1].rsplit("\n", 1)[0], title="# Tuning")
    print(block)
    print(f"wrote {md}")


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sweep run``, ``sweep status`` and ``sweep report`` to an argparse ``add_subparsers()`` object."""
    p = subparsers.add_parser("sweep", help="run sweeps of jobs (baselines, planning) locally or on Ray")
    sub = p.add_subparsers(dest="sweep_command", metavar="ACTION", required=True)

    r = sub.add_parser("run", help="run (or resume) the jobs of a sweep file into an output folder")
    r.add_argument("sweep", help="sweep file (TOML)")
    r.add_argument("--out", required=True, help="output folder (shared storage on a cluster)")
    r.add_argument("--executor", choices=EXECUTORS, default="local", help="default: %(default)s")
    r.add_argument("--workers", type=positive_int, default=1, help="jobs at once (default: %(default)s)")
    r.add_argument("--threads", type=positive_int, default=1, help="torch threads per job (default: %(default)s)")
    r.add_argument("--address", default=None, help="Ray cluster address (ray; default: RAY_ADDRESS, else local)")
    r.add_argument(
        "--jobs", nargs="+", default=None, metavar="PATTERN", help="run only the jobs matching these names ('plan*')"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("status", help="done / failed / pending per job of a sweep output folder")
    s.add_argument("out", help="the sweep's output folder")
    s.set_defaults(func=_cmd_status)

    rep = sub.add_parser(
        "report", help="the table and learning curves of a baselines sweep's output folder, or a tune sweep's studies"
    )
    rep.add_argument(
        "out", nargs="+", help="the sweep's output folder, or several that make one comparison (final, mpc-curve)"
    )
    where = rep.add_mutually_exclusive_group()
    where.add_argument(
        "--write-docs", action="store_true", help="write docs/benchmarks.md and docs/img/ (from the repository root)"
    )
    where.add_argument(
        "--out-md",
        default=None,
        help=f"markdown file (default: ./{DEFAULT_REPORT}, or ./{DEFAULT_TUNE_REPORT} for studies; figure next to it)",
    )
    rep.add_argument("--reps", type=positive_int, default=2000, help="bootstrap replicates (default: %(default)s)")
    rep.add_argument("--no-random", action="store_true", help="do not evaluate a random policy on the task set")
    rep.add_argument(
        "--planning-tables",
        metavar="DIR",
        default=None,
        help="also write the paper's planning tables (planning.json, planning.csv, figures) of the planning "
        "jobs into DIR, as `tradyn evaluate planning` does",
    )
    rep.add_argument(
        "--planning-cost",
        choices=COST_NAMES,
        default="paper",
        help="the cost of the planning jobs those tables take (default: %(default)s)",
    )
    rep.set_defaults(func=_cmd_report)
