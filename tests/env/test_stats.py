"""rliable-style aggregates checked against small cases computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from tradyn_env.stats import iqm, mean, probability_of_improvement, stratified_bootstrap_ci


def test_iqm_trims_a_quarter_from_each_end():
    assert iqm([[1, 2, 3, 4], [5, 6, 7, 8]]) == 4.5  # mean of 3, 4, 5, 6
    # 6 entries: a quarter is 1.5, scipy (and rliable) trims int(1.5) = 1 from each end.
    assert iqm([[1, 2, 3], [4, 5, 100]]) == 3.5  # mean of 2, 3, 4, 5
    assert mean([[1, 2, 3], [4, 5, 100]]) == 115 / 6


def test_probability_of_improvement_by_hand():
    # Task 0: x = {1, 2}, y = {0, 3}: of the 4 pairs, 1 > 0 and 2 > 0 win -> 2/4.
    # Task 1: x = {1, 1}, y = {1, 0}: two ties (1/2 each) and two wins -> 3/4.
    x = np.array([[1.0, 1.0], [2.0, 1.0]])
    y = np.array([[0.0, 1.0], [3.0, 0.0]])
    assert probability_of_improvement(x, y) == (0.5 + 0.75) / 2
    assert probability_of_improvement(y, x) == (0.5 + 0.25) / 2
    # The same as Mann-Whitney's U over m * n per task, with unequal run counts too.
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 4, (5, 3)).astype(float), rng.integers(0, 4, (3, 3)).astype(float)
    u = [mannwhitneyu(a[:, t], b[:, t]).statistic / (5 * 3) for t in range(3)]
    assert probability_of_improvement(a, b) == pytest.approx(np.mean(u), abs=1e-15)


def test_stratified_bootstrap_keeps_every_task_in_each_replicate():
    # Runs agree within each task, so any resample that keeps each task's count gives 0.5 exactly;
    # resampling (run, task) entries together would not.
    scores = [[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]
    assert stratified_bootstrap_ci(mean, scores, reps=200) == (0.5, 0.5, 0.5)
    assert stratified_bootstrap_ci(iqm, scores, reps=200) == (0.5, 0.5, 0.5)
    assert stratified_bootstrap_ci(probability_of_improvement, [[1.0]] * 2, [[0.0]] * 3, reps=50) == (1.0, 1.0, 1.0)


def test_stratified_bootstrap_interval_by_hand():
    # Two runs scoring 0 and 1 on one task: a replicate's mean is 0, 0.5 or 1 with probability
    # 1/4, 1/2, 1/4, so with 2000 replicates the 2.5 % and 97.5 % percentiles are 0 and 1 (fewer
    # than 51 replicates at 0 has probability ~1e-200).
    assert stratified_bootstrap_ci(mean, [[0.0], [1.0]], reps=2000, seed=3) == (0.5, 0.0, 1.0)
    # A 40 % interval sits inside the middle value's mass (quantiles 0.3 and 0.7 of it are 0.5).
    assert stratified_bootstrap_ci(mean, [[0.0], [1.0]], reps=2000, confidence=0.4, seed=3) == (0.5, 0.5, 0.5)
    first = stratified_bootstrap_ci(iqm, np.arange(12.0).reshape(4, 3), reps=100, seed=1)
    assert first == stratified_bootstrap_ci(iqm, np.arange(12.0).reshape(4, 3), reps=100, seed=1)
    assert first[1] <= first[0] <= first[2]


@pytest.mark.parametrize("aggregate", [iqm, mean], ids=["iqm", "mean"])
def test_stratified_bootstrap_batched_aggregates_equal_one_call_per_replicate(aggregate):
    # iqm and mean take the batched path; a wrapper of the same function takes the loop.
    scores = np.random.default_rng(0).normal(size=(5, 7))
    batched = stratified_bootstrap_ci(aggregate, scores, reps=300, seed=4)
    looped = stratified_bootstrap_ci(lambda x: aggregate(x), scores, reps=300, seed=4)
    assert batched == pytest.approx(looped, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: iqm([1.0, 2.0]), r"\(runs, tasks\) matrix .* shape \(2,\)"),
        (lambda: mean([[1.0, np.nan]]), "must be finite, got 1 non-finite"),
        (lambda: probability_of_improvement([[1.0, 2.0]], [[1.0]]), "same tasks, got 2 and 1"),
        (lambda: stratified_bootstrap_ci(mean), "at least one score matrix"),
        (lambda: stratified_bootstrap_ci(mean, [[1.0]], reps=0), "reps must be a positive integer, got 0"),
        (lambda: stratified_bootstrap_ci(mean, [[1.0]], confidence=95), r"confidence must be in \(0, 1\), got 95"),
    ],
)
def test_bad_input(call, message):
    with pytest.raises(ValueError, match=message):
        call()
