"""The oracle gap of a sweep's planning rows, against numbers computed by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tradyn_agent.reports.benchmark import REFERENCE, AgentRuns, SweepResults
from tradyn_agent.reports.oracle_gap import energy_ratio, oracle_gap, oracle_gap_markdown

N = 6


def _row(name: str, distance: list[list[float]], energy: list[list[float]], cost: str = "paper") -> AgentRuns:
    d = np.asarray(distance)
    return AgentRuns(
        name=name,
        success=(d < 0.05).astype(float),
        energy=np.asarray(energy, dtype=float),
        returns=np.zeros_like(d),
        final_distance=d,
        decision_time_s=0.002,
        cost=cost,
    )


def _results(*rows: AgentRuns) -> SweepResults:
    return SweepResults(
        outs=(Path("x"),),
        sweeps=({},),
        counts={"done": len(rows), "failed": 0, "pending": 0},
        tasks=("tuning", 0, N),
        curve_tasks=None,
        agents={r.name: r for r in rows},
        curves={},
    )


ORACLE = _row("oracle (paper cost)", [[0.001] * N], [[0.4] * N])
# Two model seeds: seed 1 misses task 5 at 8 cm (a failure at 10 / 5 / 1 cm: no, yes, yes), and
# ends task 4 at 2 cm (a failure at 1 cm only).
SINGLE = _row(
    f"{REFERENCE} (paper cost)",
    [[0.002] * N, [0.002, 0.002, 0.002, 0.002, 0.02, 0.08]],
    [[0.5] * N, [0.7] * N],
)
ENSEMBLE = _row(f"{REFERENCE} ensemble of 3 [tradyn] (paper cost)", [[0.003] * N], [[0.48] * N])


def test_rows_against_the_oracle_and_the_reference_by_hand():
    rows = {r.name: r for r in oracle_gap(_results(ORACLE, SINGLE, ENSEMBLE), reps=500)}
    assert list(rows) == [SINGLE.name, ENSEMBLE.name]  # the oracle has no row of its own
    single, ensemble = rows[SINGLE.name], rows[ENSEMBLE.name]
    assert single.runs == 2 and single.failures == {"10cm": 0, "5cm": 1, "1cm": 2}
    assert single.mean_energy == pytest.approx(0.6)
    # tasks 0-4 are solved by both seeds and the oracle: (0.5 + 0.7) / 2 / 0.4
    assert single.vs_oracle.n_tasks == 5 and single.vs_oracle.ratio == pytest.approx(1.5)
    assert single.vs_oracle.low < 1.5 < single.vs_oracle.high  # the seeds' spread: 1.25 or 1.75 alone
    assert single.vs_reference is None  # the reference is not compared with itself
    assert ensemble.failures == {"10cm": 0, "5cm": 0, "1cm": 0}
    assert ensemble.vs_oracle.ratio == pytest.approx(1.2) and ensemble.vs_oracle.n_tasks == N
    assert ensemble.vs_oracle.low == pytest.approx(1.2) and ensemble.vs_oracle.high == pytest.approx(1.2)
    assert ensemble.vs_reference.n_tasks == 5 and ensemble.vs_reference.ratio == pytest.approx(0.8)
    # one ensemble run against two reference seeds: the reference's seeds are resampled
    assert ensemble.vs_reference.low < 0.8 < ensemble.vs_reference.high
    assert ensemble.decision_time_s == 0.002


def test_the_oracle_of_the_rows_cost_and_none_without_an_oracle():
    reward = _row("MPC -T-C", [[0.002] * N], [[0.8] * N], cost="reward")
    rows = {r.name: r for r in oracle_gap(_results(ORACLE, SINGLE, reward), reps=200)}
    assert rows["MPC -T-C"].vs_oracle is None  # no oracle planned for the reward
    assert rows["MPC -T-C"].vs_reference.ratio == pytest.approx(0.8 / 0.6)
    assert oracle_gap(_results(SINGLE, ENSEMBLE)) == []
    assert oracle_gap_markdown(_results(SINGLE, ENSEMBLE)) == []


def test_no_task_solved_by_both_is_a_nan_ratio_and_a_cell_that_says_so():
    lost = _row(f"{REFERENCE} ensemble of 2 [tradyn] (paper cost)", [[0.2] * N], [[0.1] * N])
    ratio = energy_ratio(lost, ORACLE)
    assert ratio.n_tasks == 0 and np.isnan(ratio.ratio)
    table = oracle_gap_markdown(_results(ORACLE, SINGLE, lost), reps=200)
    assert f"| {lost.name} | 1 | 6 / 6 / 6 of 6 | 0.100 | no task solved by both | no task solved by both |" in (
        "\n".join(table)
    )
    assert f"| {SINGLE.name} | 2 | 0 / 1 / 2 of 12 | 0.600 | 1.500 (" in "\n".join(table)


def test_rows_of_different_task_sets_are_refused():
    short = _row("MPC +T-C", [[0.002] * (N - 1)], [[0.5] * (N - 1)])
    with pytest.raises(ValueError, match="hold 5 and 6 tasks"):
        energy_ratio(short, ORACLE)
