import json

import pytest
from conftest import TINY_PLANNER, shipped

from tradyn_agent.cli import main
from tradyn_agent.evaluation.diagnostics import context_probe, score_planner, throttle_test
from tradyn_agent.training.data import DataConfig, generate_dataset, save_dataset


@pytest.fixture(scope="module")
def probe_data():
    return generate_dataset(DataConfig(n_train=1, n_val=300, seed=21), progress=False)


def test_context_probe_finds_the_steer_gain(probe_data):
    scores = context_probe(shipped("tradyn"), probe_data.val, n=300)
    assert set(scores) == {"belief mean", "code"}
    # the shipped model's belief encodes the steer gain (it is trained to, with the auxiliary loss)
    assert scores["belief mean"]["k_steer"] > 0.9
    with pytest.raises(ValueError, match="at least 6"):
        context_probe(shipped("tradyn"), probe_data.val, n=3)


def test_throttle_test_orders_the_robots():
    result = throttle_test(shipped("tradyn"), n_tasks=4)
    assert list(result) == [125, 333, 1000]
    true = [result[r]["true"] for r in result]
    assert true[0] < true[1] < true[2]  # more throttle per kg, more travel
    with pytest.raises(ValueError, match="terrain lookup"):
        throttle_test(shipped("tradyn-no-lookup"))


def test_score_planner_uses_the_tuning_split_only():
    r = score_planner(TINY_PLANNER, n_tasks=2, seed=3)
    assert r["split"] == "tuning" and r["seed"] == 3 and r["n_tasks"] == 2 and r["variant"] == "oracle"
    assert len(r["per_task"]["energy"]) == 2 and r["mean_energy"] > 0
    with pytest.raises(ValueError, match="held out"):
        score_planner(TINY_PLANNER, n_tasks=2, split="test")


def test_diagnose_commands(tmp_path, capsys, tiny_dataset):
    data = save_dataset(tiny_dataset, tmp_path / "d.npz")
    assert main(["diagnose", "validation", str(data), "tradyn", "--settings", "5"]) == 0
    assert "tradyn" in capsys.readouterr().out
    out = tmp_path / "p.json"
    args = ["diagnose", "planner", "--tasks", "2", "--seed", "1", "--set", "iterations=1", "--json", str(out)]
    assert main([*args, "--quiet"]) == 0
    assert "oracle on tuning/1 (2 tasks)" in capsys.readouterr().out
    assert json.loads(out.read_text())["overrides"] == {"iterations": 1}
    assert main(["diagnose", "planner", "--tasks", "2", "--set", "iterationz=1"]) == 2
    assert "'iterationz' is not a PlannerConfig field" in capsys.readouterr().err
