"""Local sweep executor: 4 equal CPU-bound jobs on 2 worker processes against 1 worker.

    python benchmarks/bench_sweeps.py            # 4 planning jobs (+T+C, `fast`), 4 tasks each

Each job plans the same test tasks with the shipped model (its own planner seed), one torch
thread per worker. Wall times include starting the workers (spawn, imports), as a user sees them.
The runs go in the order 1, 2, 2, 1 workers (a drift of the machine's load hits both equally) and
the ratio is of the summed wall times. The workers' CPU time (user + system) says whether the
runs did equal work. Writes the section `bench-sweeps` of docs/performance.md.
"""

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit
from tradyn_agent.sweeps import run_sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEP = """
[[grid]]
kind = "planning"
name = "job{{planner_seed}}"
variant = "+T+C"
preset = "fast"
n_tasks = {tasks}
vary = {{ planner_seed = [0, 1, 2, 3] }}
"""


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=4, help="tasks per job")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    load_before = _load()
    seconds = {1: 0.0, 2: 0.0}
    cpu = {1: 0.0, 2: 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        sweep = Path(tmp) / "bench.toml"
        sweep.write_text(SWEEP.format(tasks=args.tasks))
        for run, workers in enumerate((1, 2, 2, 1)):
            out = Path(tmp) / f"out{run}"
            before = os.times()
            t0 = time.perf_counter()
            statuses = run_sweep(sweep, out, workers=workers, threads=1, progress=False)
            wall = time.perf_counter() - t0
            after = os.times()  # the pool's workers have been joined: their times are in children_*
            used = after.children_user + after.children_system - before.children_user - before.children_system
            failed = [s.name for s in statuses if s.status != "done"]
            if failed:
                raise RuntimeError(f"jobs {failed} did not finish; see {out}")
            seconds[workers] += wall
            cpu[workers] += used
            print(f"{workers} worker(s): {wall:.1f} s wall, {used:.1f} s CPU in the workers, load {_load()}")
    ratio = seconds[2] / seconds[1]
    print(f"ratio 2 workers / 1 worker: {ratio:.2f}")
    body = "\n".join(
        [
            "## Sweeps",
            "",
            f"Measured with `python benchmarks/bench_sweeps.py --tasks {args.tasks}` at commit {short_commit()}: 4 equal "
            f"planning jobs (+T+C, `fast` preset, {args.tasks} test tasks each), local executor, 1 torch thread per "
            "worker; wall time of the whole `run_sweep` call, worker start-up included, summed over two "
            "runs each (order 1, 2, 2, 1 workers).",
            "",
            "| workers | wall time, 2 runs (s) | workers' CPU time, 2 runs (s) |",
            "|---:|---:|---:|",
            f"| 1 | {seconds[1]:.1f} | {cpu[1]:.1f} |",
            f"| 2 | {seconds[2]:.1f} | {cpu[2]:.1f} |",
            "",
            f"- 2 workers / 1 worker wall time: **{ratio:.2f}**",
            "",
            f"Machine: {machine_description()}, python "
            f"{platform.python_version()}; load average (1/5/15 min) {load_before} before, {_load()} after "
            f"(measured {time.strftime('%Y-%m-%d %H:%M')}).",
        ]
    )
    if not args.no_write:
        write_marked_section(ROOT / "docs" / "performance.md", "bench-sweeps", body)


if __name__ == "__main__":
    main()
