"""Data generation, training and planning benchmarks, written into ``docs/performance.md``.

Run on demand from the repository root::

    python benchmarks/bench_core.py                 # all: data, training, training-memory, planning
    python benchmarks/bench_core.py planning        # one benchmark
    python benchmarks/bench_core.py --no-write      # print only

The benchmarks are ``tradyn_agent.evaluation.speed``'s (``tradyn benchmark`` runs them without
writing docs); this script puts each one's table between its ``<!-- bench-NAME:start -->`` /
``<!-- bench-NAME:end -->`` markers of the page, with the date, threads, commit, models and CPU.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from tradyn_agent.evaluation.speed import BENCHMARKS, flatten, results_table, run_benchmarks
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit

DOCS = Path(__file__).resolve().parents[1] / "docs" / "performance.md"


def _unit(measure: str) -> str:
    """The unit a measure's name ends in (``ms_per_step`` -> ms, ``seconds`` -> s, ...)."""
    name = measure.rsplit(".", 1)[-1]
    if name.startswith("ms_") or name.endswith("_ms"):
        return "ms"
    if name.endswith("_mb"):
        return "MB"
    if name.endswith("_per_s"):
        return "1/s"
    if name.endswith("_s") or name == "seconds":
        return "s"
    return ""


def _markdown(results: dict) -> str:
    """A benchmark's results as a markdown table: case, measure, value (4 significant digits), unit."""
    lines = ["| case | measure | value | unit |", "|---|---|---:|---|"]
    for measure, value in flatten(results):
        case, _, name = measure.rpartition(".")
        lines.append(f"| {case or '-'} | {name} | {float(value):,.4g} | {_unit(name)} |")
    return "\n".join(lines)


def _threads_in_words() -> str:
    n = torch.get_num_threads()
    return f"{n} thread{'s' if n != 1 else ''}"


def _models_used(benchmark: str) -> str:
    """``, shipped `tradyn` (recipe ...)`` for the benchmarks that run a shipped model, else ``""``."""
    if benchmark != "planning":
        return ""
    from tradyn_agent.infra.provenance import model_origin
    from tradyn_agent.model.pretrained import load_pretrained

    return f", shipped `tradyn` ({model_origin(load_pretrained('tradyn').metadata)})"


def write_sections(page: Path, results: dict, provenance: dict) -> None:
    """Each benchmark's table between its markers of ``page``."""
    stamp = time.strftime("%Y-%m-%d")
    for name, res in results.items():
        write_marked_section(
            page,
            f"bench-{name}",
            f"Measured {stamp}, `python benchmarks/bench_core.py {name}`, {_threads_in_words()}, commit "
            f"{short_commit(provenance['commit'])}{_models_used(name)}, {machine_description()}.\n\n" + _markdown(res),
        )
    print(f"updated {page}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("which", nargs="?", default="all", choices=["all", *BENCHMARKS])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: each benchmark's)")
    parser.add_argument("--page", type=Path, default=DOCS, help="markdown page (default: docs/performance.md)")
    parser.add_argument("--no-write", action="store_true", help="print the results only")
    args = parser.parse_args(argv)
    results, provenance = run_benchmarks(args.which, args.threads)
    print(results_table(results))
    if not args.no_write:
        write_sections(args.page, results, provenance)


if __name__ == "__main__":
    main()
