"""Aggregate scores over seeds as rliable defines them (Agarwal et al. 2021, "Deep RL at the Edge
of the Statistical Precipice"): IQM and mean with 95 % stratified bootstrap intervals, and the
probability of improvement.

Scores are matrices of shape ``(runs, tasks)``: one row per independent run (training seed), one
column per evaluation task (e.g. success 0/1 or throttle energy on each held-out task).

Written on numpy and scipy rather than the ``rliable`` package: rliable 1.2 (its repository is
archived) imports only with ``arch<8`` and ``pandas<3`` (arch 7.2 fails on pandas 3, arch 8 is
refused by rliable), which would pin two heavy dependencies for a few lines of estimators. The
estimators follow rliable's definitions: IQM is ``scipy.stats.trim_mean(scores, 0.25)`` over all
entries, the stratified bootstrap resamples runs with replacement independently within each task
and takes percentile intervals, and the probability of improvement is the Mann-Whitney U
statistic over ``m * n`` per task, averaged over tasks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.stats import trim_mean

from tradyn_env.checks import positive_int

Aggregate = Callable[..., float]


def _scores(scores: object, name: str = "scores") -> np.ndarray:
    arr = np.asarray(scores, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must be a (runs, tasks) matrix with at least one of each, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {int(np.sum(~np.isfinite(arr)))} non-finite entries")
    return arr


def iqm(scores: object) -> float:
    """Interquartile mean: the mean of the middle 50 % of all ``(runs, tasks)`` entries (25 % trimmed
    from each end, ``scipy.stats.trim_mean``)."""
    return float(trim_mean(_scores(scores).ravel(), 0.25))


def mean(scores: object) -> float:
    """The mean of all ``(runs, tasks)`` entries."""
    return float(np.mean(_scores(scores)))


# The same aggregates over a stack of (reps, runs, tasks) resamples at once: one call instead of
# one per bootstrap replicate (scipy's per-call checks dominated a sweep report's time).
_BATCHED: dict[Callable, Callable[[np.ndarray], np.ndarray]] = {
    iqm: lambda stack: trim_mean(stack.reshape(len(stack), -1), 0.25, axis=1),
    mean: lambda stack: stack.reshape(len(stack), -1).mean(axis=1),
}


def probability_of_improvement(x: object, y: object) -> float:
    """P(X > Y) + P(X = Y) / 2 for a random run of X and one of Y on the same task, averaged over
    tasks: per task the Mann-Whitney U statistic of X over ``runs_x * runs_y``.

    Args:
        x, y: ``(runs_x, tasks)`` and ``(runs_y, tasks)`` scores where higher is better (negate
            costs such as energy).
    """
    x, y = _scores(x, "x"), _scores(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must score the same tasks, got {x.shape[1]} and {y.shape[1]} task columns")
    # U / (m n) directly from all (run of x, run of y) pairs of each task: shape (m, n, tasks).
    greater = x[:, None, :] > y[None, :, :]
    ties = x[:, None, :] == y[None, :, :]
    return float(np.mean(greater.mean(axis=(0, 1)) + 0.5 * ties.mean(axis=(0, 1))))


def stratified_bootstrap_ci(
    aggregate: Aggregate,
    *scores: object,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, low, high)``: ``aggregate(*scores)`` and its percentile bootstrap interval.

    Each replicate resamples the runs of every score matrix with replacement, independently within
    each task (rliable's ``StratifiedBootstrap``; with several matrices, as its
    ``StratifiedIndependentBootstrap``: each matrix on its own), and applies ``aggregate``.

    Args:
        aggregate: e.g. :func:`iqm`, :func:`mean` or :func:`probability_of_improvement`.
        scores: one or more ``(runs, tasks)`` matrices.
        reps: bootstrap replicates.
        confidence: interval coverage in (0, 1).
        seed: seed of the resampling (numpy ``default_rng``).
    """
    if not scores:
        raise ValueError("stratified_bootstrap_ci needs at least one score matrix")
    mats = [_scores(s, f"scores[{i}]") for i, s in enumerate(scores)]
    reps = positive_int("reps", reps)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    rng = np.random.default_rng(seed)
    cols = [np.arange(m.shape[1]) for m in mats]
    batched = _BATCHED.get(aggregate) if len(mats) == 1 else None
    if batched is not None:
        m, c = mats[0], cols[0]
        values = batched(np.stack([m[rng.integers(0, m.shape[0], size=m.shape), c] for _ in range(reps)]))
    else:
        values = np.empty(reps)
        for r in range(reps):
            resampled = [m[rng.integers(0, m.shape[0], size=m.shape), c] for m, c in zip(mats, cols, strict=True)]
            values[r] = aggregate(*resampled)
    alpha = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(values, [alpha, 100.0 - alpha])
    return float(aggregate(*mats)), float(low), float(high)


Interval = tuple[float, float, float]
"""``(point, low, high)``."""


def score_summary(
    success: object,
    energy: object,
    reference: tuple[object, object] | None = None,
    reps: int = 2000,
    seed: int = 0,
    returns: object | None = None,
) -> dict[str, Interval]:
    """The benchmark table's aggregates of one agent: IQM and mean of success and energy (and of
    the return, when given) with 95 % stratified bootstrap intervals over runs, and the
    probability that ``reference`` improves on the agent (success: higher is better; energy:
    lower is better, so both are negated).

    Args:
        success, energy: ``(runs, tasks)`` scores (success 0/1, energy as sum of squared throttle).
        reference: ``(success, energy)`` of the reference agent, ``(runs, tasks)`` each, or None.
        reps, seed: bootstrap replicates and the resampling seed.
        returns: ``(runs, tasks)`` episode returns under the benchmark's objective, or None.

    Returns:
        ``success_iqm``, ``success_mean``, ``energy_iqm``, ``energy_mean``; with ``returns``,
        ``return_iqm`` and ``return_mean``; with a ``reference``, ``p_success`` and ``p_energy``.
    """
    out = {}
    metrics = [("success", success), ("energy", energy)] + ([] if returns is None else [("return", returns)])
    for metric, scores in metrics:
        for name, aggregate in (("iqm", iqm), ("mean", mean)):
            out[f"{metric}_{name}"] = stratified_bootstrap_ci(aggregate, scores, reps=reps, seed=seed)
    if reference is not None:
        ref_success, ref_energy = (np.asarray(r, dtype=float) for r in reference)
        pairs = (
            ("p_success", ref_success, success),
            ("p_energy", -ref_energy, -np.asarray(energy, dtype=float)),
        )
        for key, x, y in pairs:
            out[key] = stratified_bootstrap_ci(probability_of_improvement, x, y, reps=reps, seed=seed)
    return out


def format_interval(value: Interval, runs: int, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    """``"point [low, high]"`` of ``value`` scaled by ``scale``; the point alone for one run."""
    point, low, high = (scale * v for v in value)
    text = f"{point:.{digits}f}{unit}"
    return text if runs < 2 else f"{text} [{low:.{digits}f}, {high:.{digits}f}]"


def over_tasks(values: object, reps: int = 2000, seed: int = 0) -> dict[str, Interval]:
    """IQM and mean of one run's per-task ``values`` (tasks,) with 95 % bootstrap intervals over
    tasks: :func:`stratified_bootstrap_ci` of the ``(tasks, 1)`` matrix, whose "runs" are the tasks."""
    column = np.asarray(values, dtype=float).reshape(-1, 1)
    return {
        name: stratified_bootstrap_ci(agg, column, reps=reps, seed=seed) for name, agg in (("iqm", iqm), ("mean", mean))
    }
