"""Executors: where a sweep's jobs run. Both call :func:`~tradyn_agent.sweeps.jobs.run_job` with
a job's kind, name, config, absolute folder and thread count (plain JSON data: no env or model
is ever pickled), and yield each job's outcome as it finishes.

- :func:`run_local`: worker processes of a ``ProcessPoolExecutor`` (spawn context).
- :func:`run_ray`: one Ray task per job, requesting ``threads`` CPUs; joins a cluster at
  ``address`` (or ``RAY_ADDRESS``), else starts Ray on this machine.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tradyn_agent.sweeps.jobs import ERROR_FILE, run_job, write_json
from tradyn_agent.sweeps.spec import JobSpec

EXECUTORS = ("local", "ray")
RAY_HINT = 'the ray executor needs Ray: pip install "tradyn[ray]"'


def _crashed(job: JobSpec, folder: Path, exc: BaseException) -> dict[str, Any]:
    """Outcome of a job whose worker died (run_job itself never raises)."""
    error = {
        "type": type(exc).__name__,
        "message": f"the worker process running the job died: {exc}",
        "traceback": "".join(traceback.format_exception(exc)),
    }
    folder.mkdir(parents=True, exist_ok=True)  # the worker may have died before it made the folder
    write_json(folder / ERROR_FILE, error | {"job": job.name})
    return {"job": job.name, "status": "failed", "error": error}


def run_local(jobs: Sequence[tuple[JobSpec, Path]], workers: int, threads: int) -> Iterator[dict[str, Any]]:
    """Run ``(job, folder)`` pairs on ``workers`` spawned processes, ``threads`` torch threads each
    (``run_job`` calls ``torch.set_num_threads``)."""
    ctx = multiprocessing.get_context("spawn")  # no fork of a driver that holds torch threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures: dict[Future, tuple[JobSpec, Path]] = {
            pool.submit(run_job, job.kind, job.name, job.config, str(folder), threads): (job, folder)
            for job, folder in jobs
        }
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in done:
                job, folder = futures.pop(future)
                exc = future.exception()
                yield future.result() if exc is None else _crashed(job, folder, exc)


def import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_HINT) from exc
    return ray


def run_ray(
    jobs: Sequence[tuple[JobSpec, Path]], workers: int, threads: int, address: str | None = None
) -> Iterator[dict[str, Any]]:
    """Run each ``(job, folder)`` as a Ray task with ``num_cpus=threads``.

    Uses the running Ray instance if this process already called ``ray.init``; else joins the
    cluster at ``address`` or ``RAY_ADDRESS``; else starts Ray here with ``workers * threads``
    CPUs (and shuts it down at the end). On a cluster, the job folders must be on storage that
    every node sees at the same path.
    """
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        address = address or os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers * threads, include_dashboard=False)
    try:
        remote = ray.remote(num_cpus=threads, max_retries=0)(run_job)
        refs = {
            remote.remote(job.kind, job.name, job.config, str(folder), threads): (job, folder) for job, folder in jobs
        }
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                job, folder = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a dead worker fails its job only
                    yield _crashed(job, folder, exc)
    finally:
        if started:
            ray.shutdown()
