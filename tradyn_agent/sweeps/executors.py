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
import signal
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tradyn_agent.infra.interrupts import stop_on_signals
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


_worker_stop: dict[str, Any] = {"event": None}


def _init_worker(stop_event) -> None:
    """Worker initializer. A Ctrl-C reaches the whole process group and a SIGTERM may come while a
    worker waits for work: only the driver acts on them (see :func:`run_local`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _worker_stop["event"] = stop_event


def _run_job_in_worker(kind: str, name: str, config: dict[str, Any], folder: str, threads: int) -> dict[str, Any]:
    """``run_job`` unless the sweep is stopping. The SIGTERM handler goes in before the check:
    the driver sets the stop event before it sends SIGTERM, so either the check sees the event
    or the handler sees the signal."""
    with stop_on_signals((signal.SIGTERM,)):
        if _worker_stop["event"].is_set():
            return {"job": name, "status": "stopped", "error": None, "message": f"job {name} not started"}
        return run_job(kind, name, config, folder, threads)


def run_local(
    jobs: Sequence[tuple[JobSpec, Path]],
    workers: int,
    threads: int,
    stop: Callable[[], bool] = lambda: False,
    grace_s: float = 60.0,
) -> Iterator[dict[str, Any]]:
    """Run ``(job, folder)`` pairs on ``workers`` spawned processes, ``threads`` torch threads each
    (``run_job`` calls ``torch.set_num_threads``).

    Once ``stop()`` returns true (polled twice a second), jobs not yet started are dropped and
    each running job gets a SIGTERM: it stops at its next checkpoint and yields status
    ``"stopped"``. However this generator ends (exhausted, closed, or by an exception such as a
    second Ctrl-C), no worker outlives it: those still running a job get SIGTERM, and SIGKILL
    ``grace_s`` seconds later.
    """
    ctx = multiprocessing.get_context("spawn")  # no fork of a driver that holds torch threads
    stop_event = ctx.Event()
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(stop_event,))
    futures: dict[Future, tuple[JobSpec, Path]] = {}
    finished = False
    try:
        for job, folder in jobs:
            future = pool.submit(_run_job_in_worker, job.kind, job.name, job.config, str(folder), threads)
            futures[future] = (job, folder)
        while futures:
            if not stop_event.is_set() and stop():
                stop_event.set()
                for future in [f for f in futures if f.cancel()]:
                    del futures[future]  # never dispatched to a worker: pending on rerun
                _signal_workers(_workers(pool, before))
            done, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in done:
                job, folder = futures.pop(future)
                exc = future.exception()
                yield future.result() if exc is None else _crashed(job, folder, exc)
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            stop_event.set()
            workers_left = _workers(pool, before)  # before shutdown, which drops the pool's record
            pool.shutdown(wait=False, cancel_futures=True)  # idle workers exit once no job runs
            _signal_workers(workers_left)
            deadline = time.monotonic() + grace_s
            for process in workers_left:
                process.join(max(deadline - time.monotonic(), 0.0))
                if process.is_alive():
                    process.kill()
                    process.join()


def _workers(pool: ProcessPoolExecutor, before: set) -> set[multiprocessing.process.BaseProcess]:
    """The pool's worker processes: its own record of them, and every child started since ``before``."""
    return set((getattr(pool, "_processes", None) or {}).values()) | (set(multiprocessing.active_children()) - before)


def _signal_workers(processes: set[multiprocessing.process.BaseProcess]) -> None:
    """One SIGTERM to each live process (a worker waiting for work ignores it)."""
    for process in processes:
        if process.is_alive():
            try:
                os.kill(process.pid, signal.SIGTERM)
            except ProcessLookupError:  # it exited since is_alive()
                pass


def import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_HINT) from exc
    return ray


def run_ray(
    jobs: Sequence[tuple[JobSpec, Path]],
    workers: int,
    threads: int,
    address: str | None = None,
    stop: Callable[[], bool] = lambda: False,
) -> Iterator[dict[str, Any]]:
    """Run each ``(job, folder)`` as a Ray task with ``num_cpus=threads``.

    Uses the running Ray instance if this process already called ``ray.init``; else joins the
    cluster at ``address`` or ``RAY_ADDRESS``; else starts Ray here with ``workers * threads``
    CPUs (and shuts it down at the end). On a cluster, the job folders must be on storage that
    every node sees at the same path. Once ``stop()`` returns true, every task is cancelled
    (``ray.cancel``): a running job ends where it is and keeps what it last checkpointed; each
    yields status ``"stopped"``.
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
        stopping = False
        while refs:
            if not stopping and stop():
                stopping = True
                for ref in refs:
                    ray.cancel(ref)
            done, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
            for ref in done:
                job, folder = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a dead worker fails its job only
                    if stopping and isinstance(exc, (ray.exceptions.TaskCancelledError, ray.exceptions.RayTaskError)):
                        yield {
                            "job": job.name,
                            "status": "stopped",
                            "error": None,
                            "message": f"job {job.name} cancelled",
                        }
                    else:
                        yield _crashed(job, folder, exc)
    finally:
        if started:
            ray.shutdown()
