"""The report of a tune sweep: per study its trials, best return, cost, search-space changes and
parameter importances, as markdown (``tradyn sweep report`` on a folder of ``tune`` jobs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tradyn_agent.baselines.tuning import SEARCH_SPACE_CHANGES, load_existing_study, study_summary
from tradyn_agent.infra.files import markers
from tradyn_agent.reports.benchmark import CLUSTER_CORES, cluster_hours
from tradyn_agent.sweeps.runner import SWEEP_RECORD

MARKER_START, MARKER_END = markers("tune")


def tune_studies(out: str | Path) -> list[dict[str, Any]]:
    """The studies the ``tune`` jobs of the sweep output folder ``out`` ran: one dict per
    ``(storage, study)`` with its ``algo``, trial budget (``total_timesteps``, ``n_trials``,
    ``eval_tasks``, ``eval_seed``) and its jobs' names. A journal file missing where the jobs
    wrote it is looked for in ``out`` and beside it (an output folder copied with its journal)."""
    record = json.loads((Path(out) / SWEEP_RECORD).read_text())
    studies: dict[tuple[str, str], dict[str, Any]] = {}
    for job in record["jobs"]:
        if job["kind"] != "tune":
            continue
        c = dict(job["config"])
        c["storage"] = _find_storage(c["storage"], Path(out))
        entry = studies.setdefault(
            (c["storage"], c["study"]),
            {k: c[k] for k in ("algo", "storage", "study", "total_timesteps", "n_trials", "eval_tasks", "eval_seed")}
            | {"jobs": []},
        )
        entry["jobs"].append(job["name"])
    return list(studies.values())


def _find_storage(storage: str, out: Path) -> str:
    """The recorded storage, or, for a journal file that is not where the jobs wrote it (a copied
    output folder), the file of that name in ``out`` or beside it."""
    if "://" in storage or Path(storage).is_file():
        return storage
    for folder in (out, out.parent):
        if (folder / Path(storage).name).is_file():
            return str(folder / Path(storage).name)
    raise ValueError(f"the study storage {storage} is missing (nor is {Path(storage).name} in or beside {out})")


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return "-" if value is None else str(value)


def study_markdown(spec: dict[str, Any], summary: dict[str, Any] | None) -> str:
    """One study's section from its :func:`study_summary` (None: not started): counts, best trial
    and its hyperparameters, CPU time, importances."""
    if summary is None:
        return f"**{spec['algo']}** (study `{spec['study']}`, jobs {', '.join(spec['jobs'])}): not started."
    trials = summary["trials"]
    states = {
        s: sum(t["state"] == s and not t["stopped"] for t in trials) for s in ("COMPLETE", "PRUNED", "FAIL", "RUNNING")
    }
    stopped = sum(t["stopped"] for t in trials)
    wall = sum(t["wall_time_s"] or 0.0 for t in trials)
    lines = [
        f"**{spec['algo']}** (study `{spec['study']}`, jobs {', '.join(spec['jobs'])}): "
        f"{states['COMPLETE']} complete, {states['PRUNED']} pruned, {states['FAIL']} failed and "
        f"{states['RUNNING']} running of {spec['n_trials']} trials (and {stopped} stopped by a stop of their job, "
        f"tried again); {spec['total_timesteps']:,} env steps per trial, scored by the mean return on the first "
        f"{spec['eval_tasks']} tasks of tuning/{spec['eval_seed']}; {wall / 3600:.2f} h of finished trials' wall "
        "time, one thread each.",
        "",
    ]
    enqueued = [t for t in trials if t["enqueued"]]
    if enqueued:
        lines += [
            "Trials given by hand (Optuna's `enqueue_trial`): "
            + "; ".join(f"trial {t['number']}: {t['enqueued']}" for t in enqueued)
            + ".",
            "",
        ]
    best = summary["best"]
    if best is None:
        return "\n".join([*lines, "No complete trial yet."])
    lines += [
        f"Best: trial {best['number']}, return {best['value']:.3f}.",
        "",
        "| hyperparameter | best |",
        "|---|---|",
    ]
    lines += [f"| `{k}` | `{json.dumps(v)}` |" for k, v in best["hyperparams"].items()]
    if summary["importance"]:
        top = list(summary["importance"].items())[:5]
        lines += ["", "Importance (Optuna's default evaluator): " + ", ".join(f"`{k}` {v:.2f}" for k, v in top) + "."]
    done = sorted((t for t in trials if t["value"] is not None), key=lambda t: -t["value"])
    lines += ["", "| trial | state | return | env steps | wall time (s) |", "|---:|---|---:|---:|---:|"]
    lines += [
        f"| {t['number']} | {t['state'].lower()} | {t['value']:.3f} | {_cell(t['env_steps'])} | {_cell(t['wall_time_s'])} |"
        for t in done
    ]
    return "\n".join(lines)


def cost_markdown(summaries: list[dict[str, Any] | None]) -> str:
    """The studies' measured trial time (from their :func:`study_summary`, None: not started) and its
    extrapolated wall time on clusters of :data:`~tradyn_agent.reports.benchmark.CLUSTER_CORES`
    cores ('' before any trial finished)."""
    times = [t["wall_time_s"] for summary in summaries if summary for t in summary["trials"] if t["wall_time_s"]]
    if not times:
        return ""
    on = ", ".join(f"{c} cores {cluster_hours(times, c):.1f} h" for c in CLUSTER_CORES)
    return (
        f"Cost: the {len(times)} finished trials of the {len(summaries)} studies took {sum(times) / 3600:.1f} "
        "CPU-hours (trial wall time x 1 thread; a trial resumed after a stop counts its last run only), the "
        f"longest {max(times) / 3600:.2f} h. Packed longest first onto free cores, one trial per core (one `tune` job "
        f"per worker, the jobs of a study sharing its storage): {on} "
        "(`tradyn_agent.reports.benchmark.cluster_hours`; cores as fast as those the trials ran on). A study "
        "run on more workers than its random startup trials samples more trials before TPE sees their scores."
    )


def tune_report_markdown(out: str | Path) -> str:
    """The block between the tune markers: every study of the sweep folder ``out``, their cost,
    the search space."""
    studies = tune_studies(out)
    if not studies:
        raise ValueError(f"{out} holds no tune job")
    changes = "; ".join(f"{k}: {v}" for k, v in SEARCH_SPACE_CHANGES.items())
    summaries = []
    for spec in studies:
        study = load_existing_study(spec["storage"], spec["study"])
        summaries.append(None if study is None else study_summary(study))
    parts = [MARKER_START, *(study_markdown(spec, summary) for spec, summary in zip(studies, summaries, strict=True))]
    cost = cost_markdown(summaries)
    if cost:
        parts.append(cost)
    parts.append(
        "Search space: rl-zoo3 2.9.2's `hyperparams_opt.py` (`tradyn_agent.baselines.tuning.sample_hyperparams`) on top of "
        f"`tradyn_agent.baselines.HYPERPARAMS`, with these changes: {changes}. TPE sampler (multivariate), "
        "median pruner, as rl-zoo3's `--optimize`."
    )
    parts.append(MARKER_END)
    return "\n\n".join(parts)
