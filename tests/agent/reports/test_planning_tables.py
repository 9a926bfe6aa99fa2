"""The paper's planning tables from a sweep's planning jobs: seeds of one recipe pooled per
variant, failures counted by hand, per-seed rows, and the refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tradyn_agent.cli import main
from tradyn_agent.reports.benchmark import load_results
from tradyn_agent.reports.planning_tables import planning_runs, planning_tables

N_TASKS = 6
SHIPPED = {"name": "tradyn", "sha256": "aa" * 32, "env_steps": 6_000_000}
NO_LOOKUP = {"name": "tradyn-no-lookup", "sha256": "bb" * 32, "env_steps": 6_000_000}


def _result(variant: str, model, recipe, seed, distance: list[float], energy: list[float]) -> dict:
    return {
        "variant": variant,
        "cost": "paper",
        "model": model,
        "model_recipe": recipe,
        "model_seed": seed,
        "planner": {"population": 16},
        "split": "test",
        "seed": 0,
        "task_indices": list(range(N_TASKS)),
        "final_distance": distance,
        "energy": energy,
        "evaluations_per_step": 100.0,
        "seconds": 30.0,
    }


def _sweep(out: Path, results: dict[str, dict]) -> Path:
    jobs = [{"name": name, "kind": "planning", "config": {}} for name in results]
    out.mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps({"sha256": "cd" * 32, "source": "/x/seeds.toml", "jobs": jobs}))
    for name, result in results.items():
        (out / "jobs" / name).mkdir(parents=True)
        record = {"job": name, "kind": "planning", "config": {"n_tasks": N_TASKS, "preset": "fast"}}
        record |= {"result": result, "wall_time_s": 30.0, "threads": 1}
        (out / "jobs" / name / "result.json").write_text(json.dumps(record))
    return out


# Seed 0 is the shipped model, seed 1 a recipe run of the same recipe: one row of two runs.
NEAR, FAR = [0.004] * N_TASKS, [0.004, 0.02, 0.07, 0.2, 0.004, 0.004]  # FAR: 3 fail at 1 cm, 2 at 5, 1 at 10
RUNS = {
    "plus-seed0": _result("+T+C", "tradyn", SHIPPED, 0, NEAR, [1.0] * N_TASKS),
    "plus-seed1": _result(
        "+T+C", "/runs/recipes/jobs/tradyn-seed1/model.safetensors", SHIPPED, 1, FAR, [2.0] * N_TASKS
    ),
    "minus": _result("-T-C", "tradyn-no-lookup", NO_LOOKUP, 0, NEAR, [3.0] * N_TASKS),
    "minus-seed1": _result(
        "-T-C", "/runs/recipes/jobs/no-lookup-seed1/model.safetensors", NO_LOOKUP, 1, NEAR, [3.0] * 6
    ),
    "oracle": _result("oracle", None, None, None, NEAR, [0.5] * N_TASKS),
}


def test_seeds_of_a_recipe_are_a_variants_runs_in_the_papers_tables(tmp_path):
    results = load_results(_sweep(tmp_path / "sweep", RUNS), random=False)
    assert sorted(planning_runs(results)) == [("+T+C", 0), ("+T+C", 1), ("-T-C", 0), ("-T-C", 1), ("oracle", 0)]
    summary = planning_tables(results, tmp_path / "tables")
    plus = summary["variants"]["+T+C"]
    assert plus["runs"] == 2 * N_TASKS and plus["failures"] == {"10cm": 1, "5cm": 2, "1cm": 3}
    assert [(s["model_seed"], s["failures"]["1cm"], s["mean_energy"]) for s in plus["per_seed"]] == [
        (0, 0, 1.0),
        (1, 3, 2.0),
    ]
    assert plus["seconds_per_run"] == pytest.approx(30.0) and plus["evaluations_per_control_step"] == 100.0
    ratio = summary["energy_vs_oracle_+T+C"]
    # Tasks solved by the oracle and by both seeds: 0, 1, 4, 5; the seeds' mean energy 1.5 against 0.5.
    assert ratio["n_tasks"] == 4 and ratio["ratio"] == pytest.approx(3.0)
    assert [s["ratio"] for s in ratio["per_seed"]] == pytest.approx([2.0, 4.0])
    # Energies compared on per-task means over the seeds, on the tasks every variant solved with every seed.
    assert summary["solved_by_all"] == 4 and summary["provenance"]["cost"] == "paper"
    pair = summary["comparison"]["+T+C"]["-T-C"]
    assert pair["n"] == 4 and pair["median"] == pytest.approx(1.5 - 3.0)
    assert (tmp_path / "tables" / "planning.json").is_file() and (tmp_path / "tables" / "planning.csv").is_file()


def test_the_cli_writes_the_tables_beside_the_report(tmp_path, capsys, monkeypatch):
    sweep = _sweep(tmp_path / "sweep", RUNS)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "report", str(sweep), "--no-random", "--reps", "50", "--planning-tables", "tables"]) == 0
    printed = capsys.readouterr().out
    assert "planning tables on 6 tasks (test split, seed 0), cost paper:" in printed
    assert "+T+C / oracle energy: 3.000" in printed and (tmp_path / "tables" / "planning.json").is_file()


def test_refusals_name_the_problem(tmp_path):
    twice = RUNS | {"plus-again": RUNS["plus-seed1"] | {"model": "/elsewhere/model.safetensors"}}
    results = load_results(_sweep(tmp_path / "twice", twice), random=False)
    with pytest.raises(ValueError, match=r"MPC \+T\+C \(paper cost\): runs of jobs .* share model seeds \[1\]"):
        planning_runs(results)
    with pytest.raises(ValueError, match="no planning variant with its shipped model's recipe and cost 'reward'"):
        planning_runs(load_results(_sweep(tmp_path / "paper", RUNS), random=False), "reward")
    with pytest.raises(ValueError, match="cost must be one of"):
        planning_runs(results, "energy")
