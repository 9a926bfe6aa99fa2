"""The shipped model reaches held-out goals: a guard on the claim the results page makes."""

from conftest import shipped

from tradyn_agent.evaluation import failure_counts, make_tasks, model_policy_factory, run_planning


def test_shipped_model_plans_held_out_tasks_to_5_cm():
    # The first tasks of the published test set, calibrated as in the evaluation, `fast` preset in
    # bf16 (the evaluation's settings).
    tasks = make_tasks(3, seed=0, split="test")
    factory = model_policy_factory(shipped("tradyn"), True, "fast", seed=0, bf16=True)
    result = run_planning(factory, tasks, calibrate=True, progress=False)
    assert failure_counts(result["final_distance"])["5cm"] == 0, result["final_distance"]
