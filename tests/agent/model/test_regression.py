"""The shipped model reaches held-out goals: a guard on the claims of the results and benchmark
pages."""

import pytest
from conftest import shipped

from tradyn_agent.evaluation.protocols import failure_counts, make_tasks, model_policy_factory, run_planning


@pytest.mark.slow
@pytest.mark.parametrize(
    "bf16",
    [
        pytest.param(False, id="float32"),
        # bf16 is the results page's setting; on a CPU without bf16 matrix units its products run
        # as rounded float32 products (tradyn_agent.infra.bf16).
        pytest.param(True, id="bf16"),
    ],
)
def test_shipped_model_plans_held_out_tasks_to_5_cm(bf16):
    # The first tasks of the published test set, calibrated as in the evaluation, `fast` preset.
    tasks = make_tasks(3, seed=0, split="test")
    factory = model_policy_factory(shipped("tradyn"), True, "fast", seed=0, bf16=bf16)
    result = run_planning(factory, tasks, calibrate=True, progress=False)
    assert failure_counts(result["final_distance"])["5cm"] == 0, result["final_distance"]
