"""Running a sweep into an output folder, resuming it, and reading its status.

The output folder holds ``sweep.toml`` (a copy of the sweep file), ``sweep.json`` (its SHA-256,
source path and the expanded jobs) and ``jobs/<name>/`` per job. A job whose ``result.json``
exists is done and skipped on rerun; failed (``error.json``) and pending jobs run again. An
edited sweep file may take over the folder while none of its jobs is done (a fixed typo).
"""

from __future__ import annotations

import fnmatch
import json
from collections.abc import Iterator, Sequence
from contextlib import closing
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from tradyn_agent.infra.interrupts import JobInterrupted, stop_on_signals, stop_requested, stop_signal
from tradyn_agent.sweeps.executors import EXECUTORS, import_ray, run_local, run_ray
from tradyn_agent.sweeps.jobs import ERROR_FILE, KINDS, RESULT_FILE, write_json
from tradyn_agent.sweeps.spec import JobSpec, load_sweep
from tradyn_env.checks import positive_int

SWEEP_RECORD = "sweep.json"


@dataclass(frozen=True)
class JobStatus:
    """A job's state in an output folder: ``"done"``, ``"failed"`` (with ``error``) or ``"pending"``."""

    name: str
    kind: str
    status: str
    folder: Path
    error: dict[str, Any] | None = None


def job_folder(out: Path, name: str) -> Path:
    """The folder of job ``name`` in the output folder ``out``."""
    return out / "jobs" / name


def _claim(out: Path, sweep_path: Path, sha256: str, jobs: list[JobSpec]) -> None:
    """Record the sweep in ``out``, or check that ``out`` was made from the same sweep file (or
    from an earlier version of it whose done jobs the new one keeps unchanged: :func:`_check_reclaim`)."""
    record = out / SWEEP_RECORD
    if record.is_file():
        previous = json.loads(record.read_text())
        if previous.get("sha256") == sha256:
            return
        _check_reclaim(out, previous, sweep_path, sha256, jobs)
    elif out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty and holds no {SWEEP_RECORD}: use a new or empty --out folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.toml").write_bytes(sweep_path.read_bytes())
    write_json(
        record,
        {"sha256": sha256, "source": str(sweep_path), "jobs": [asdict(job) for job in jobs]},
    )


def _check_reclaim(out: Path, previous: dict[str, Any], sweep_path: Path, sha256: str, jobs: list[JobSpec]) -> None:
    """Let an edited sweep file take over ``out`` when its done jobs are in the new file unchanged.

    So jobs can be added to a sweep (a seed, a model) without rerunning the done ones. A job whose
    expanded config is unchanged keeps its folder (a done job its result, a stopped job resumes);
    a changed or removed job that is not done may hold only its ``error.json``, which is removed
    (failed jobs run again anyway). A done job that the new file changes or drops, or partial work
    of a changed job, is refused with a ValueError that names it.
    """
    mixed = (
        f"{out} holds a sweep made from another sweep file ({previous.get('source')}, sha256 "
        f"{str(previous.get('sha256'))[:12]}...), not {sweep_path} (sha256 {sha256[:12]}...)"
    )
    # Files next to the sweep file are recorded as absolute paths: a sweep file and its results
    # checked out or copied elsewhere keep their jobs when those paths move with the file.
    moved_from = Path(str(previous.get("source", ""))).parent
    old = {job["name"]: _relocated(job, str(moved_from), str(sweep_path.parent)) for job in previous.get("jobs", [])}
    new = {job.name: json.loads(json.dumps(asdict(job))) for job in jobs}
    done = [name for name in old if (job_folder(out, name) / RESULT_FILE).is_file()]
    old = {name: _with_new_defaults(job, new.get(name)) for name, job in old.items()}
    changed = [name for name in done if new.get(name) != old[name]]
    if changed:
        raise ValueError(
            f"{mixed}, and its done jobs {changed} are changed or missing in the new file: use a new --out "
            "folder rather than mix results"
        )
    stale = [name for name, job in old.items() if new.get(name) != job and job_folder(out, name).exists()]
    for name in stale:
        leftovers = sorted(p.name for p in job_folder(out, name).iterdir() if p.name != ERROR_FILE)
        if leftovers:
            raise ValueError(
                f"{mixed}; no job is done, but job {name!r} differs in the new file and its folder holds "
                f"partial work {leftovers}: use a new --out folder, or delete {job_folder(out, name)}"
            )
    for name in stale:
        (job_folder(out, name) / ERROR_FILE).unlink(missing_ok=True)
        job_folder(out, name).rmdir()


def _with_new_defaults(old: dict[str, Any], new: dict[str, Any] | None) -> dict[str, Any]:
    """The recorded job ``old`` with the fields that its kind gained since, where ``new`` (the same
    job in the new file) holds their defaults: a field added to a kind with a default that keeps
    what jobs did (e.g. ``ensemble_std_weight = 0``) changes no recorded job."""
    if new is None or new.get("kind") != old.get("kind") or old.get("kind") not in KINDS:
        return old
    fields = KINDS[old["kind"]].fields
    added = {
        key: value
        for key, value in new["config"].items()
        if key not in old["config"] and key in fields and not fields[key].required and value == fields[key].default
    }
    return {**old, "config": {**old["config"], **added}} if added else old


def _relocated(value: Any, old_base: str, new_base: str) -> Any:
    """``value`` (a recorded job: dicts, lists, strings) with the paths under ``old_base`` moved under ``new_base``."""
    if isinstance(value, dict):
        return {k: _relocated(v, old_base, new_base) for k, v in value.items()}
    if isinstance(value, list):
        return [_relocated(v, old_base, new_base) for v in value]
    if isinstance(value, str) and old_base not in ("", ".") and (value + "/").startswith(old_base.rstrip("/") + "/"):
        return new_base + value[len(old_base.rstrip("/")) :]
    return value


def run_sweep(
    sweep: str | Path,
    out: str | Path,
    executor: str = "local",
    workers: int = 1,
    threads: int = 1,
    address: str | None = None,
    progress: bool = True,
    only: Sequence[str] | None = None,
) -> list[JobStatus]:
    """Run the jobs of the sweep file ``sweep`` that are not done in ``out``; returns every job's status.

    Args:
        sweep: the sweep file (TOML, see :mod:`tradyn_agent.sweeps.spec`); checked before anything runs.
        out: output folder (made absolute; on a cluster, storage every node sees at the same path).
        executor: ``"local"`` (worker processes) or ``"ray"`` (Ray tasks; extra ``tradyn[ray]``).
        workers: jobs at once (local: processes; ray: a local Ray gets ``workers * threads`` CPUs).
        threads: torch threads per job (ray: CPUs each task requests).
        address: Ray cluster address (ray only; default ``RAY_ADDRESS``, else Ray starts here).
        progress: show a progress bar over jobs.
        only: run just the jobs whose names match one of these shell-style patterns (``fnmatch``,
            e.g. ``"plan*"``); each pattern must match some job. None: every job.

    A SIGINT or SIGTERM stops the sweep cleanly: no job starts after it, running jobs stop at
    their next checkpoint (local; Ray cancels its tasks), no worker is left running, and
    :class:`~tradyn_agent.infra.interrupts.JobInterrupted` is raised (the CLI exits 130 / 143 and
    prints the command that resumes). A second signal stops at once.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {list(EXECUTORS)}, got {executor!r}")
    positive_int("workers", workers)
    positive_int("threads", threads)
    if address is not None and executor != "ray":
        raise ValueError(f"address is for the ray executor only, got address={address!r} with executor={executor!r}")
    if executor == "ray":
        import_ray()  # refuse before anything is written
    spec = load_sweep(sweep)
    selected = _select(spec.jobs, only)  # refuse a bad pattern before anything is written
    out = Path(out).resolve()
    _claim(out, spec.path, spec.sha256, spec.jobs)
    todo = [(job, job_folder(out, job.name)) for job in selected]
    todo = [(job, folder) for job, folder in todo if not (folder / RESULT_FILE).is_file()]
    if todo:
        with stop_on_signals():
            outcomes: Iterator[dict[str, Any]] = (
                run_local(todo, workers, threads, stop=stop_requested)
                if executor == "local"
                else run_ray(todo, workers, threads, address, stop=stop_requested)
            )
            stopped = []
            bar = tqdm(total=len(todo), desc="sweep", unit="job", disable=not progress)
            with bar, closing(outcomes):  # closing: the executor's cleanup runs on any exit
                for outcome in outcomes:
                    if outcome["status"] == "stopped":
                        stopped.append(outcome["message"])
                        continue
                    bar.update(1)
                    if outcome["status"] == "failed":
                        error = outcome["error"]
                        bar.write(f"job {outcome['job']} failed: {error['type']}: {error['message']}")
            if stop_requested():
                left = sum(s.status != "done" for s in sweep_status(out))
                raise JobInterrupted(
                    stop_signal(),
                    f"sweep stopped with {left} of {len(spec.jobs)} jobs not done in {out}"
                    + "".join(f"\n  {message}" for message in stopped),
                )
    return sweep_status(out)


def _select(jobs: list[JobSpec], only: Sequence[str] | None) -> list[JobSpec]:
    """The jobs whose names match a pattern of ``only`` (all for None), in the sweep's order."""
    if only is None:
        return jobs
    if isinstance(only, str) or not all(isinstance(p, str) for p in only):
        raise TypeError(f"only must be a list of name patterns, got {only!r}")
    unmatched = [p for p in only if not any(fnmatch.fnmatchcase(job.name, p) for job in jobs)]
    if unmatched:
        raise ValueError(f"job pattern(s) {unmatched} match no job of the sweep; its jobs are {[j.name for j in jobs]}")
    return [job for job in jobs if any(fnmatch.fnmatchcase(job.name, p) for p in only)]


def sweep_status(out: str | Path) -> list[JobStatus]:
    """The status of every job of the sweep in the output folder ``out``, in the sweep's order."""
    out = Path(out).resolve()
    record = out / SWEEP_RECORD
    if not record.is_file():
        raise FileNotFoundError(f"{out} is not a sweep output folder (no {SWEEP_RECORD})")
    statuses = []
    for job in json.loads(record.read_text())["jobs"]:
        folder = job_folder(out, job["name"])
        if (folder / RESULT_FILE).is_file():
            statuses.append(JobStatus(job["name"], job["kind"], "done", folder))
        elif (folder / ERROR_FILE).is_file():
            error = json.loads((folder / ERROR_FILE).read_text())
            statuses.append(JobStatus(job["name"], job["kind"], "failed", folder, error))
        else:
            statuses.append(JobStatus(job["name"], job["kind"], "pending", folder))
    return statuses
