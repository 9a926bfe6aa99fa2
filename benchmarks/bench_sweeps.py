"""Local sweep executor: 4 equal CPU-bound jobs on 2 worker processes against 1 worker.

    python benchmarks/bench_sweeps.py            # 4 planning jobs (+T+C, `fast`), 6 tasks each

Each job plans the same 6 test tasks with the shipped model (its own planner seed), one torch
thread per worker. Wall times include starting the workers (spawn, imports), as a user sees them.
Writes the section `bench-sweeps` of docs/performance.md.
"""

import argparse
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

from tradyn_agent.benchmarking import write_section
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


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=6, help="tasks per job")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    load_before = _load()
    seconds = {}
    with tempfile.TemporaryDirectory() as tmp:
        sweep = Path(tmp) / "bench.toml"
        sweep.write_text(SWEEP.format(tasks=args.tasks))
        for workers in (1, 2):
            t0 = time.perf_counter()
            statuses = run_sweep(sweep, Path(tmp) / f"out{workers}", workers=workers, threads=1, progress=False)
            seconds[workers] = time.perf_counter() - t0
            failed = [s.name for s in statuses if s.status != "done"]
            if failed:
                raise RuntimeError(f"jobs {failed} did not finish; see {Path(tmp) / f'out{workers}'}")
            print(f"{workers} worker(s): {seconds[workers]:.1f} s")
    ratio = seconds[2] / seconds[1]
    print(f"ratio 2 workers / 1 worker: {ratio:.2f}")
    body = "\n".join(
        [
            "## Sweeps",
            "",
            f"Measured with `python benchmarks/bench_sweeps.py --tasks {args.tasks}` at commit {_commit()}: 4 equal "
            f"planning jobs (+T+C, `fast` preset, {args.tasks} test tasks each), local executor, 1 torch thread per "
            "worker; wall time of the whole `run_sweep` call, worker start-up included.",
            "",
            "| workers | wall time (s) |",
            "|---:|---:|",
            f"| 1 | {seconds[1]:.1f} |",
            f"| 2 | {seconds[2]:.1f} |",
            "",
            f"- 2 workers / 1 worker wall time: **{ratio:.2f}**",
            "",
            f"Machine: {platform.processor() or platform.machine()}, nproc {os.cpu_count()}, python "
            f"{platform.python_version()}; load average (1/5/15 min) {load_before} before, {_load()} after "
            f"(measured {time.strftime('%Y-%m-%d %H:%M')}).",
        ]
    )
    if not args.no_write:
        write_section(ROOT / "docs" / "performance.md", "bench-sweeps", body)


if __name__ == "__main__":
    main()
