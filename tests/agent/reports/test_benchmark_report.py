"""``tradyn sweep report`` on a sweep output folder written by hand: numbers against values computed
by hand, shards joined and refused, the markers of docs/benchmarks.md replaced, the figure written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tradyn_agent.baselines import MARKER_END, MARKER_START
from tradyn_agent.cli import main
from tradyn_agent.reports.benchmark import (
    REFERENCE,
    cluster_hours,
    equal_steps_markdown,
    load_results,
    model_points,
    recipe_env_steps,
    report_markdown,
    start_distances,
    summarize,
    write_sweep_report,
)

pytest.importorskip("matplotlib")

DOCS = Path(__file__).resolve().parents[3] / "docs" / "benchmarks.md"
N_TASKS, CURVE_TASKS, BUDGETS = 8, 4, [100, 1000, 10000]
# Final success per seed and task of the SAC runs (16 of 24), and of MPC +T+C (all but task 7).
SAC_SUCCESS = [[1, 1, 0, 0, 1, 0, 1, 0], [1, 1, 1, 0, 1, 0, 1, 1], [1, 0, 1, 0, 1, 1, 1, 1]]
MPC_SUCCESS = [1, 1, 1, 1, 1, 1, 1, 0]


def _distances(success: list[int]) -> list[float]:
    # Failures exactly at 5 cm: success is a final distance strictly below it.
    return [0.01 if s else 0.05 for s in success]


def _evaluation(success: list[int], energy: list[float], env_steps: int, wall: float, decision: float) -> dict:
    return {
        "env_steps": env_steps,
        "wall_time_s": wall,
        "n_tasks": len(success),
        "success_rate": float(np.mean(success)),
        "energy": float(np.mean(energy)),
        "final_distance": float(np.mean(_distances(success))),
        "decision_time_s": decision,
        "per_task": {"success": [bool(s) for s in success], "energy": energy, "final_distance": _distances(success)},
    }


def _baseline(algo: str, seed: int, success: list[int], energy: list[float], wall: float, decision: float) -> dict:
    checkpoints = []
    for k, budget in enumerate(BUDGETS):  # curve: the first tasks, energies falling with the budget
        curve_energy = [e + 3.0 * (len(BUDGETS) - 1 - k) for e in energy[:CURVE_TASKS]]
        point = _evaluation(success[:CURVE_TASKS], curve_energy, budget, wall * (k + 1) / len(BUDGETS), decision)
        checkpoints.append({"budget": budget, **point})
    return {
        "algo": algo,
        "seed": seed,
        "eval": {"split": "test", "seed": 0},
        "reward_mode": "terminal",
        "checkpoints": checkpoints,
        "final": _evaluation(success, energy, BUDGETS[-1], wall, decision),
    }


def _planning(
    variant: str, start: int, stop: int, success: list[int], energy: list[float], seconds: float, cost="reward"
) -> dict:
    return {
        "variant": variant,
        "cost": cost,
        "model": None if variant == "oracle" else "tradyn",
        "planner": {"population": 16},
        "split": "test",
        "seed": 0,
        "task_indices": list(range(start, stop)),
        "final_distance": _distances(success[start:stop]),
        "energy": energy[start:stop],
        "evaluations_per_step": 100.0,
        "seconds": seconds,
    }


def _write_sweep(out: Path, jobs: dict[str, tuple[str, dict | None, float]], failed=(), n_tasks=N_TASKS) -> Path:
    """A sweep output folder: ``jobs`` name -> (kind, result or None for pending, job wall time)."""
    records = [{"name": name, "kind": kind, "config": {}} for name, (kind, _, _) in jobs.items()]
    records += [{"name": name, "kind": "baseline", "config": {}} for name in failed]
    out.mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps({"sha256": "ab" * 32, "source": "/x/baselines.toml", "jobs": records}))
    for name, (kind, result, wall) in jobs.items():
        folder = out / "jobs" / name
        folder.mkdir(parents=True)
        if result is None:
            continue
        config = {"n_tasks": n_tasks, "preset": "fast"} if kind == "planning" else {}
        record = {"job": name, "kind": kind, "config": config, "result": result, "wall_time_s": wall, "threads": 2}
        record["provenance"] = {"commit": "abc1234", "tradyn_version": "0.2.0", "machine": "2-core CPU (x86_64)"}
        (folder / "result.json").write_text(json.dumps(record))
    for name in failed:
        (out / "jobs" / name).mkdir(parents=True)
        (out / "jobs" / name / "error.json").write_text(json.dumps({"type": "RuntimeError", "message": "boom"}))
    return out


def _jobs() -> dict[str, tuple[str, dict | None, float]]:
    sac_energy = [[1.0 + 8 * s + t for t in range(N_TASKS)] for s in range(3)]  # 1 .. 24
    jobs = {
        f"sac-seed{s}": (
            "baseline",
            _baseline("sac", s, SAC_SUCCESS[s], sac_energy[s], 600.0 + 300 * s, 2e-4 + 1e-4 * s),
            3600.0,
        )
        for s in range(3)
    }
    for s in range(2):
        result = _baseline("ppo", s, [0] * N_TASKS, [6.0] * N_TASKS, 60.0, 1e-4)
        jobs[f"ppo-seed{s}"] = ("baseline", result, 90.0)
    mpc_energy = [0.5] * (N_TASKS - 1) + [30.0]  # task 7: worse than every SAC run
    jobs["plan+T+C-tasks0"] = ("planning", _planning("+T+C", 0, 4, MPC_SUCCESS, mpc_energy, 2.0), 10.0)
    jobs["plan+T+C-tasks4"] = ("planning", _planning("+T+C", 4, 8, MPC_SUCCESS, mpc_energy, 3.0), 20.0)
    jobs["plan-oracle"] = ("planning", _planning("oracle", 0, 8, [1] * N_TASKS, [0.4] * N_TASKS, 0.5), 1.0)
    jobs["plan-T-C-tasks0"] = ("planning", _planning("-T-C", 0, 4, [1] * N_TASKS, [0.6] * N_TASKS, 2.0), 10.0)
    jobs["plan-T-C-tasks4"] = ("planning", None, 0.0)  # pending: -T-C is incomplete
    paper = _planning("+T+C", 0, 8, [1] * N_TASKS, [0.45] * N_TASKS, 4.0, cost="paper")
    jobs["plan+T+C-paper"] = ("planning", paper, 5.0)  # the paper's cost: a row of its own
    return jobs


@pytest.fixture
def sweep_out(tmp_path) -> Path:
    return _write_sweep(tmp_path / "sweep", _jobs(), failed=["td3-seed0"])


def test_results_and_aggregates_by_hand(sweep_out):
    results = load_results(sweep_out, random=False)
    assert results.counts == {"done": 10, "failed": 1, "pending": 1}
    assert list(results.agents) == ["sac", "ppo", REFERENCE, "oracle", f"{REFERENCE} (paper cost)"]
    assert results.tasks == ("test", 0, N_TASKS) and results.curve_tasks == CURVE_TASKS
    assert results.left_out == ["MPC -T-C [tradyn]: its done shards ['plan-T-C-tasks0'] cover 4 of 8 tasks"]
    sac, mpc = results.agents["sac"], results.agents[REFERENCE]
    np.testing.assert_array_equal(sac.success, SAC_SUCCESS)  # 5 cm exactly is a failure
    np.testing.assert_array_equal(mpc.success, [MPC_SUCCESS])
    assert sac.cpu_seconds == 3 * 3600.0 * 2 and mpc.cpu_seconds == (10.0 + 20.0) * 2
    assert mpc.decision_time_s == pytest.approx(5.0 / (N_TASKS * 50)) and mpc.dataset_env_steps == recipe_env_steps(
        "tradyn"
    )
    # Two datasets (paper, from rest), each (10,000 + 5,000 settings) x 2 trajectories x 100 steps.
    assert recipe_env_steps("tradyn") == 6_000_000
    # The objective's return, 25 (d_0 - d_T) - 0.5 E, from each task's start distance.
    start = start_distances("test", 0, N_TASKS)
    assert start.shape == (N_TASKS,) and np.all((start > 0) & (start < np.sqrt(2)))
    sac_distance = np.array([_distances(row) for row in SAC_SUCCESS])
    np.testing.assert_allclose(sac.returns, 25.0 * (start - sac_distance) - 0.5 * sac.energy)
    assert mpc.returns.shape == (1, N_TASKS)

    s = summarize(sac, mpc, reps=500)
    # 16 ones, 8 zeros: the IQM drops 6 zeros and 6 ones, leaving 2 zeros and 10 ones.
    assert s["success_iqm"][0] == pytest.approx(10 / 12) and s["success_mean"][0] == pytest.approx(16 / 24)
    assert s["energy_iqm"][0] == pytest.approx(np.mean(np.arange(7, 19))) and s["energy_mean"][0] == 12.5
    # Per task, P(MPC > a SAC run) + half the ties (SAC columns: 111, 110, 011, 000, 111, 001, 111, 011; MPC 0 on 7).
    p = (0.5 + 2 / 3 + 2 / 3 + 1 + 0.5 + 5 / 6 + 0.5 + 1 / 6) / 8
    assert s["p_success"][0] == pytest.approx(p)
    assert s["p_energy"][0] == pytest.approx(7 / 8)  # lower energy on every task but 7
    assert s["return_mean"][0] == pytest.approx(sac.returns.mean())
    assert s["return_iqm"][0] == pytest.approx(np.sort(sac.returns.ravel())[6:18].mean())
    for value in s.values():
        assert value[1] <= value[0] <= value[2]
    assert "p_success" not in summarize(mpc, mpc, reps=10)

    curve = results.curves["sac"]
    assert curve.success.shape == curve.energy.shape == (3, 3, CURVE_TASKS)
    np.testing.assert_array_equal(curve.env_steps, BUDGETS)
    np.testing.assert_array_equal(curve.energy[0, 1], [9 + 6.0, 10 + 6.0, 11 + 6.0, 12 + 6.0])


def results_sac(sweep_out):
    return load_results(sweep_out, random=False).agents["sac"]


def test_cli_writes_table_and_figure_next_to_the_report(sweep_out, tmp_path, capsys, monkeypatch):
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)  # by default the report goes to the current folder, not into the results
    assert main(["sweep", "report", str(sweep_out), "--reps", "300"]) == 0
    printed = capsys.readouterr().out
    assert (
        "10 of 12 jobs done; left out: 1 failed, 1 pending" in printed
        and "MPC -T-C [tradyn]: its done shards" in printed
    )
    assert sorted(p.name for p in sweep_out.iterdir()) == ["jobs", "sweep.json"]
    text = (here / "sweep-report.md").read_text()
    assert (here / "sweep-report-learning-curves.png").stat().st_size > 0
    assert "![learning curves](sweep-report-learning-curves.png)" in text
    assert "10 of 12 jobs done (1 failed, 1 pending: left out)" in text and "sha256 abababababab" in text
    assert "jobs ran at commit abc1234, tradyn 0.2.0, 2-core CPU (x86_64), 2 thread(s) per job" in text
    rows, gap = {}, {}  # the first table's rows, then the oracle gap's
    for line in text.splitlines():
        if line.startswith("| "):
            cells = line.split(" | ")
            (gap if cells[0][2:] in rows and cells[0][2:] not in gap else rows).setdefault(cells[0][2:], cells)
    sac = rows["sac"]
    assert sac[1:6] == ["3", "10,000", "15.0 min", "6.00", "0.30 ms"]  # wall 600/900/1200 s, 3 x 1 h x 2 threads
    assert sac[6].startswith(f"{summarize(results_sac(sweep_out), None, 300)['return_iqm'][0]:.2f} [")
    assert sac[8].startswith("83.3 % [") and sac[9].startswith("66.7 % [") and sac[11].startswith("12.50 [")
    mpc = rows[REFERENCE]
    assert mpc[1:6] == ["1", "6,000,000 (dataset)", "-", "0.02", "12.50 ms (batched)"]
    # 8 entries: the IQM drops the lowest 2 and the highest 2 (0/1 and 0.5/30 on task 7).
    assert mpc[8:] == ["100.0 %", "87.5 %", "0.50", "4.19", "-", "- |"]  # one run: no intervals
    assert "[" not in mpc[6] and "[" not in mpc[7]
    assert rows["ppo"][8] == "0.0 % [0.0, 0.0]" and rows["ppo"][12] == "0.94 [0.94, 0.94]"  # (7 + 0.5) / 8
    assert rows[f"{REFERENCE} (paper cost)"][8] == "100.0 %"
    assert "| return IQM | return mean | success@5cm IQM |" in text and 'reward_mode="terminal"' in text
    assert (
        'the baselines train on it, MPC and the oracle plan with `cost="reward"` for it, rows marked "paper cost"'
        in text
    )
    assert rows["oracle"][2] == "-"
    # The oracle gap: +T+C spends 0.5 against the oracle's 0.4 on tasks 0-6 (30 on task 7) and ends task 7 at 5 cm
    # (a failure at 1 cm only); the paper-cost row has no oracle of its cost, 0.45 / 0.5 of +T+C.
    assert "Oracle gap of the planning rows." in text
    assert set(gap) == {"agent", REFERENCE, f"{REFERENCE} (paper cost)"}  # its header, then its rows
    assert gap[REFERENCE][1:6] == ["1", "0 / 0 / 1 of 8", "4.188", "1.250 (1.250-1.250) [7]", "-"]
    assert gap[f"{REFERENCE} (paper cost)"][2:6] == ["0 / 0 / 0 of 8", "0.450", "-", "0.900 (0.900-0.900) [7]"]
    random = rows["random"]
    assert random[1] == "1" and random[5].endswith(" ms") and 0 <= float(random[9].split()[0]) <= 100
    assert float(random[7]) < 0  # random actions drive away from the goal on average
    # Done jobs x 2 threads: 3 SAC x 3600 s, 2 PPO x 90 s, planning 10 + 20 + 1 + 10 s.
    assert "Cost: the 10 done jobs took 6.1 CPU-hours" in text and "the longest, `sac-seed0`, 2.00 h" in text
    assert "2 cores 4.0 h, 4 cores 2.0 h, 8 cores 2.0 h" in text  # 2 cores: two SAC jobs on one


def test_the_report_names_the_commit_before_it_writes(sweep_out, tmp_path, monkeypatch):
    from tradyn_agent.reports import benchmark as report

    figure = tmp_path / "curves.png"
    # Writing the figure into a clean checkout makes it dirty: the report must name the checkout
    # as it was before its own outputs.
    monkeypatch.setattr(report, "git_commit", lambda: "abcdef0" + ("-dirty" if figure.exists() else ""))
    md, _ = write_sweep_report(load_results(sweep_out, random=False), tmp_path / "report.md", figure, reps=50)
    assert figure.stat().st_size > 0
    assert "report by `tradyn sweep report` at commit abcdef0," in md.read_text()


def test_cluster_hours_packs_longest_first():
    hour = 3600.0
    # 3, 3 on two cores, then 2, 2 (each core at 5 h), then the last 2 h job: 7 h.
    assert cluster_hours([2 * hour, 3 * hour, 2 * hour, 3 * hour, 2 * hour], 2) == pytest.approx(7.0)
    assert cluster_hours([2 * hour, 3 * hour, 2 * hour, 3 * hour, 2 * hour], 1) == pytest.approx(12.0)
    assert cluster_hours([1 * hour, 5 * hour], 8) == pytest.approx(5.0)  # never below the longest job
    assert cluster_hours([], 4) == 0.0
    with pytest.raises(ValueError, match="cores must be a positive integer, got 0"):
        cluster_hours([1.0], 0)
    with pytest.raises(ValueError, match="job times must be finite"):
        cluster_hours([1.0, float("nan")], 2)


def test_write_docs_replaces_only_the_marked_block(sweep_out, tmp_path, monkeypatch):
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    shutil.copy(DOCS, root / "docs" / "benchmarks.md")
    before = (root / "docs" / "benchmarks.md").read_text()
    monkeypatch.chdir(root)
    assert main(["sweep", "report", str(sweep_out), "--write-docs", "--no-random", "--reps", "100"]) == 0
    after = (root / "docs" / "benchmarks.md").read_text()
    head, tail = before.split(MARKER_START)[0], before.split(MARKER_END)[1]
    assert after.startswith(head + MARKER_START) and after.endswith(MARKER_END + tail)
    block = after.split(MARKER_START)[1].split(MARKER_END)[0]  # the page has tables of its own elsewhere
    assert after.count(MARKER_START) == 1 and "| sac | 3 |" in block and "| random |" not in block
    assert "![learning curves](img/benchmarks-learning-curves.png)" in after
    assert (root / "docs" / "img" / "benchmarks-learning-curves.png").stat().st_size > 0


def test_overlapping_and_inconsistent_shards_are_refused(tmp_path):
    jobs = _jobs()
    jobs["plan+T+C-tasks4"] = ("planning", _planning("+T+C", 3, 8, MPC_SUCCESS, [0.5] * N_TASKS, 3.0), 20.0)
    with pytest.raises(ValueError, match=r"'plan\+T\+C-tasks0' and 'plan\+T\+C-tasks4' .* both hold task 3"):
        load_results(_write_sweep(tmp_path / "overlap", jobs), random=False)
    jobs = _jobs()
    jobs["plan+T+C-tasks4"][1]["planner"] = {"population": 32}
    with pytest.raises(ValueError, match="differ in 'planner'"):
        load_results(_write_sweep(tmp_path / "planner", jobs), random=False)
    jobs = _jobs()  # shards of other models are other agents: two incomplete ones here
    jobs["plan+T+C-tasks4"][1]["model"] = "tradyn-no-lookup"
    results = load_results(_write_sweep(tmp_path / "model", jobs), random=False)
    assert REFERENCE not in results.agents and len(results.left_out) == 3


def test_inconsistent_results_are_refused(tmp_path):
    jobs = {name: job for name, job in _jobs().items() if name.startswith("sac")}
    jobs["plan-oracle"] = ("planning", _planning("oracle", 0, 10, [1] * 10, [0.4] * 10, 0.5), 1.0)
    with pytest.raises(ValueError, match="different final task sets"):  # oracle on 10 tasks, SAC on 8
        load_results(_write_sweep(tmp_path / "tasks", jobs, n_tasks=10), random=False)
    jobs = {name: job for name, job in _jobs().items() if name.startswith("sac")}
    jobs["sac-seed1"][1]["checkpoints"].pop(0)
    with pytest.raises(ValueError, match="different checkpoint budgets"):
        load_results(_write_sweep(tmp_path / "budgets", jobs), random=False)
    jobs = {name: job for name, job in _jobs().items() if name.startswith("ppo")}
    jobs["ppo-seed0"][1]["final"] = None
    with pytest.raises(ValueError, match="'ppo-seed0' has no final evaluation"):
        load_results(_write_sweep(tmp_path / "final", jobs), random=False)
    jobs = {name: job for name, job in _jobs().items() if name.startswith("ppo")}
    del jobs["ppo-seed1"][1]["eval"]
    with pytest.raises(ValueError, match=r"\['ppo-seed0', 'ppo-seed1'\] \(ppo\) lacks the entry 'eval'"):
        load_results(_write_sweep(tmp_path / "old", jobs), random=False)
    jobs = {name: job for name, job in _jobs().items() if name.startswith("ppo")}
    jobs["ppo-seed1"][1]["reward_mode"] = "distance"
    with pytest.raises(ValueError, match=r"runs of ppo .* trained on different rewards \['distance', 'terminal'\]"):
        load_results(_write_sweep(tmp_path / "modes", jobs), random=False)
    empty = _write_sweep(tmp_path / "empty", {"sac-seed0": ("baseline", None, 0.0)})
    assert main(["sweep", "report", str(empty)]) == 2


def test_the_notes_say_what_results_made_before_the_objective_were_asked_for(tmp_path):
    # Results from before the fields: baselines trained on the distance reward, planners the paper's cost.
    jobs = {name: job for name, job in _jobs().items() if name.startswith(("ppo", "plan+T+C-tasks"))}
    for _, result, _ in jobs.values():
        result.pop("reward_mode" if "algo" in result else "cost")
    results = load_results(_write_sweep(tmp_path / "old", jobs), random=False)
    assert results.agents["ppo"].reward_mode == "distance" and results.agents[REFERENCE].cost is None
    text = report_markdown(results, reps=50)
    assert 'the baselines trained on `reward_mode="distance"` and are scored under it' in text
    assert "the planning rows without a cost tag planned with the paper's cost" in text
    assert 'plan with `cost="reward"`' not in text


TINY_SWEEP = """
[[grid]]
kind = "baseline"
name = "ppo-seed{seed}"
algo = "ppo"
total_timesteps = 128
checkpoints = 2
eval_tasks = 2
final_tasks = 3
hyperparams = { n_envs = 2, n_steps = 32, batch_size = 32, n_epochs = 1, policy_kwargs = { net_arch = [16] } }
vary = { seed = [0, 1] }

[[grid]]
kind = "planning"
name = "plan{variant}-{tasks[0]}"
n_tasks = 3
cost = "reward"
planner = { horizon = 4, population = 8, elites = 2, iterations = 1 }
vary = { variant = ["+T+C", "oracle"], tasks = [[0, 2], [2, 3]] }
"""


@pytest.mark.slow
def test_report_of_a_real_tiny_sweep(tmp_path):
    pytest.importorskip("stable_baselines3")
    from tradyn_agent.sweeps import run_sweep

    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY_SWEEP)
    statuses = run_sweep(sweep, tmp_path / "out", workers=2, progress=False)
    assert [s.status for s in statuses] == ["done"] * 6, [s.error for s in statuses]
    results = load_results(tmp_path / "out")
    assert list(results.agents) == ["ppo", REFERENCE, "oracle", "random"]
    assert results.tasks == ("test", 0, 3) and results.curve_tasks == 2
    assert results.threads == [1] and results.presets == ["fast"]
    ppo = results.agents["ppo"]
    assert ppo.success.shape == ppo.energy.shape == (2, 3) and ppo.env_steps == (128, 128)
    np.testing.assert_array_equal(results.curves["ppo"].env_steps, [64, 128])
    md, png = write_sweep_report(results, tmp_path / "report.md", tmp_path / "curves.png", reps=100)
    text = md.read_text()
    assert png.stat().st_size > 0 and "| ppo | 2 | 128 |" in text and "| oracle | 1 | - | - |" in text
    assert f"commit {results.job_provenance[0][0][:7]}" in text


def test_help_and_exclusive_options(sweep_out, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "report", "--help"])
    assert exit_info.value.code == 0 and "--write-docs" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "report", str(sweep_out), "--write-docs", "--out-md", "x.md"])
    assert exit_info.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_models_of_other_data_sizes_are_points_of_one_curve_beside_the_baselines(sweep_out, tmp_path):
    """A second sweep folder plans with a model trained on 1,000 env steps (a recipe run's file):
    its row is named by its recipe, is a point of MPC +T+C's curve, and sits in the "equal env
    steps" table beside the baselines' 1,000-step checkpoints."""
    small = _planning("+T+C", 0, 8, [1, 0, 1, 0, 1, 0, 1, 0], [2.0] * N_TASKS, 4.0)
    small["model"] = "/runs/curve/jobs/tradyn-data1e3/run/model.safetensors"
    small["model_recipe"] = {"name": "tradyn-data1e3", "sha256": "cd" * 32, "env_steps": 1000}
    curve_out = _write_sweep(tmp_path / "curve", {"plan-data1e3": ("planning", small, 60.0)})
    results = load_results([sweep_out, curve_out], random=False)
    assert results.counts == {"done": 11, "failed": 1, "pending": 1} and len(results.sweeps) == 2
    point = results.agents[f"{REFERENCE} [tradyn-data1e3]"]
    assert point.family == REFERENCE and point.dataset_env_steps == 1000
    assert [p.name for p in model_points(results)] == [point.name, REFERENCE]  # by env steps
    lines = equal_steps_markdown(results, reps=100)
    rows = [line.split(" | ") for line in lines if line.startswith("| 1,000 |") or line.startswith("| 6,000,000 |")]
    # At 1,000: the model and the 1,000-step checkpoint of each baseline; at 6,000,000 none is near.
    assert [r[1] for r in rows] == [point.name, "sac", "ppo", REFERENCE]
    assert rows[1][2:4] == ["3", "1,000"] and rows[0][3] == "1,000 (dataset)"
    # The curves' 4 tasks: successes 1, 0, 1, 0 -> 50 %; SAC's first 4 tasks hold 7 of 12.
    assert rows[0][5] == "50.0 %" and rows[1][5].startswith("58.3 % [")
    md, png = write_sweep_report(results, tmp_path / "r.md", tmp_path / "r.png", reps=50)
    text = md.read_text()
    assert png.stat().st_size > 0 and "At equal env steps" in text
    assert "Sweeps `baselines.toml` (sha256 abababababab) + `baselines.toml` (sha256 abababababab)" in text
    with pytest.raises(ValueError, match="job 'plan-data1e3' is in both"):
        load_results([curve_out, curve_out], random=False)


def test_seeds_of_one_recipe_are_runs_of_one_row_and_an_ensemble_is_a_row_of_its_own(sweep_out, tmp_path):
    """Models of one recipe (its seeds) pool into one row, one run per model, whatever their shards;
    an ensemble of them is a row of its own, named by its size and std weight, off the single
    models' curve; a seed whose shards miss tasks leaves the row out, naming them."""
    recipe = {"name": "tradyn-data1e3", "sha256": "cd" * 32, "env_steps": 1000}

    def run(start: int, stop: int, success: list[int], model: str | list[str], seconds: float, **extra) -> dict:
        result = _planning("+T+C", start, stop, success, [1.0 + start] * N_TASKS, seconds)
        return result | {"model": model, "model_recipe": recipe, **extra}

    seed1, seed2 = "/runs/recipes/jobs/seed1/model.safetensors", "/runs/recipes/jobs/seed2/model.safetensors"
    ones, halves = [1] * N_TASKS, [1, 0] * (N_TASKS // 2)
    jobs = {
        "s1": ("planning", run(0, 8, ones, seed1, 4.0), 60.0),
        "s2-a": ("planning", run(0, 4, halves, seed2, 2.0), 30.0),
        "s2-b": ("planning", run(4, 8, halves, seed2, 2.0), 30.0),
        "ens": ("planning", run(0, 8, ones, [seed1, seed2], 16.0, ensemble_std_weight=1.0), 120.0),
    }
    results = load_results([sweep_out, _write_sweep(tmp_path / "seeds", jobs)], random=False)
    pooled = results.agents[f"{REFERENCE} [tradyn-data1e3]"]
    assert pooled.jobs == ("s1", "s2-a", "s2-b") and pooled.family == REFERENCE
    np.testing.assert_array_equal(pooled.success, [ones, halves])
    np.testing.assert_array_equal(pooled.energy[1], [1.0] * 4 + [5.0] * 4)
    assert pooled.decision_time_s == pytest.approx(8.0 / (2 * N_TASKS * 50))
    ensemble = results.agents[f"{REFERENCE} ensemble of 2 (mean + 1 std) [tradyn-data1e3]"]
    assert ensemble.success.shape == (1, N_TASKS) and ensemble.family == f"{REFERENCE} ensemble of 2 (mean + 1 std)"
    assert ensemble.name not in [p.name for p in model_points(results)]
    del jobs["s2-b"]
    partial = load_results([sweep_out, _write_sweep(tmp_path / "partial", jobs)], random=False)
    assert f"{REFERENCE} [tradyn-data1e3]" not in partial.agents
    assert f"{REFERENCE} [tradyn-data1e3]: its done shards ['s2-a'] cover 4 of 8 tasks" in partial.left_out


def test_two_evaluations_with_one_row_name_are_refused(sweep_out, tmp_path):
    """Two model files of unknown recipe whose last three path parts agree would share a row
    name: the report refuses them, naming both jobs, instead of keeping one of them."""
    jobs = {}
    for root in ("a", "b"):
        result = _planning("+T+C", 0, 8, [1] * N_TASKS, [1.0] * N_TASKS, 4.0)
        jobs[f"plan-{root}"] = ("planning", result | {"model": f"/{root}/jobs/small/model.safetensors"}, 60.0)
    with pytest.raises(ValueError, match=r"planning jobs \['plan-a'\] and \['plan-b'\] .* share the row name"):
        load_results([sweep_out, _write_sweep(tmp_path / "same-name", jobs)], random=False)


def test_a_selected_checkpoint_is_named_and_its_run_counts_its_whole_budget(tmp_path):
    jobs = {name: job for name, job in _jobs().items() if name.startswith(("ppo", "sac"))}
    for s in range(2):
        result = jobs[f"ppo-seed{s}"][1]
        result["selection"] = {"split": "tuning", "seed": 0, "n_tasks": 5, "budget": 1000, "env_steps": 1024}
        result["selection"]["return"] = 1.0
        result["final_last"] = dict(result["final"])
        result["final"] = result["final"] | {"env_steps": 1024, "run_env_steps": BUDGETS[-1], "wall_time_s": 6.0}
    results = load_results(_write_sweep(tmp_path / "selected", jobs), random=False)
    assert results.agents["ppo"].selected == ((1024, 5), (1024, 5)) and results.agents["sac"].selected == ()
    # Its costs are the whole run's: the last model's env steps and training time.
    assert results.agents["ppo"].env_steps == (BUDGETS[-1], BUDGETS[-1])
    assert results.agents["ppo"].train_wall_time_s == (60.0, 60.0)
    text = report_markdown(results, reps=50)
    assert "ppo: the checkpoint of highest mean return on the first 5 tasks of the tuning split" in text
    assert "at 1,024, 1,024 env steps" in text and "Every other baseline reports its last model." in text
    del jobs["ppo-seed1"][1]["selection"]
    with pytest.raises(ValueError, match=r"the ppo runs \['ppo-seed1'\] report their last model"):
        load_results(_write_sweep(tmp_path / "mixed", jobs), random=False)
