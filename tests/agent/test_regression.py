"""The shipped model reaches held-out goals: a guard on the claims of the results and benchmark
pages."""

import pytest
from conftest import shipped

from tradyn_agent.evaluation import failure_counts, make_tasks, model_policy_factory, run_planning
from tradyn_agent.runtime import native_bf16_cpu


@pytest.mark.parametrize(
    "bf16",
    [
        pytest.param(False, id="float32"),
        # bf16 is the results page's setting. On a CPU without bf16 matrix units torch emulates
        # the products about 10x slower than float32 (docs/performance.md), which would make this
        # one test several minutes of the suite: there it is skipped, and float32 guards the claim.
        pytest.param(
            True,
            id="bf16",
            marks=pytest.mark.skipif(not native_bf16_cpu(), reason="no bf16 matrix units on this CPU"),
        ),
    ],
)
def test_shipped_model_plans_held_out_tasks_to_5_cm(bf16):
    # The first tasks of the published test set, calibrated as in the evaluation, `fast` preset.
    tasks = make_tasks(3, seed=0, split="test")
    factory = model_policy_factory(shipped("tradyn"), True, "fast", seed=0, bf16=bf16)
    result = run_planning(factory, tasks, calibrate=True, progress=False)
    assert failure_counts(result["final_distance"])["5cm"] == 0, result["final_distance"]
