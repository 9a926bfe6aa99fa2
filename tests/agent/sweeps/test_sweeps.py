"""Sweeps: the smoke sweep under both executors, resume, refusal of another sweep file, failing
jobs, bad sweep files and the CLI's exit codes."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from tradyn_agent.model.network import TradynModel

pytest.importorskip("stable_baselines3")

from tradyn_agent.baselines import HYPERPARAMS  # noqa: E402
from tradyn_agent.cli import main  # noqa: E402
from tradyn_agent.sweeps import load_sweep, run_sweep, strip_timings, sweep_status  # noqa: E402
from tradyn_agent.sweeps.jobs import checkpoint_budgets  # noqa: E402

SMOKE = Path(__file__).resolve().parents[3] / "benchmarks" / "sweeps" / "smoke.toml"
TINY_PLANNER = "planner = { horizon = 4, population = 8, elites = 2, iterations = 1 }"


def _results(out: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted((out / "jobs").glob("*/result.json"))}


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def smoke_local(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("smoke") / "local"
    statuses = run_sweep(SMOKE, out, "local", workers=2, threads=1, progress=False)
    assert [s.status for s in statuses] == ["done"] * len(statuses), [s.error for s in statuses]
    return out


@pytest.mark.slow
def test_smoke_results(smoke_local):
    results = _results(smoke_local)
    assert set(results) == {"ppo-tiny", "sac-tiny", "plan-shard", "plan-oracle", "plan-+T+C", "recipe-tiny"}
    ppo = results["ppo-tiny"]["result"]
    assert [c["budget"] for c in ppo["checkpoints"]] == [128, 256]
    assert [c["env_steps"] for c in ppo["checkpoints"]] == [128, 256]  # 2 envs x 32 steps per rollout
    for point in ppo["checkpoints"]:
        assert len(point["per_task"]["success"]) == point["n_tasks"] == 3
        assert point["success_rate"] == sum(point["per_task"]["success"]) / 3
    assert ppo["final"]["n_tasks"] == 4 and len(ppo["final"]["per_task"]["energy"]) == 4
    # The final model's first 3 tasks are the curve's tasks: the last checkpoint scores the same there.
    assert ppo["final"]["per_task"]["final_distance"][:3] == ppo["checkpoints"][-1]["per_task"]["final_distance"]
    assert [c["env_steps"] for c in results["sac-tiny"]["result"]["checkpoints"]] == [100, 150]
    # What trained: the preset with the job's entries.
    assert results["sac-tiny"]["result"]["hyperparams"]["batch_size"] == 32
    assert results["sac-tiny"]["result"]["hyperparams"]["gamma"] == HYPERPARAMS["sac"]["gamma"]
    shard = results["plan-shard"]["result"]
    assert shard["task_indices"] == [1, 2] and len(shard["final_distance"]) == len(shard["energy"]) == 2
    assert results["plan-shard"]["config"]["model"] == "tradyn-no-lookup"  # default of a -T variant
    assert shard["bf16"] is False  # float32 unless the job asks for bf16
    assert results["plan-oracle"]["result"]["task_indices"] == [0, 1, 2]
    assert results["plan-+T+C"]["result"]["planner"]["population"] == 16
    recipe = results["recipe-tiny"]["result"]
    assert recipe["recipe"] == "tiny" and recipe["seed"] == "1" and recipe["train_steps"] == "6"
    model = TradynModel.load(smoke_local / "jobs" / "recipe-tiny" / recipe["model"])
    assert model.metadata["recipe_sha256"] == recipe["recipe_sha256"] and len(recipe["fingerprint"]) == 64


def test_recipes_sweep_trains_five_seeds_per_shipped_recipe():
    jobs = load_sweep(SMOKE.with_name("recipes.toml")).jobs
    assert sorted((j.config["recipe"], j.config["seed"]) for j in jobs) == sorted(
        (r, s) for r in ("tradyn", "tradyn-no-lookup") for s in range(5)
    )


@pytest.mark.slow
def test_smoke_ray_matches_local(smoke_local, tmp_path):
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'tradyn[ray]')")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        statuses = run_sweep(SMOKE, tmp_path / "ray", "ray", workers=2, threads=1, progress=False)
    finally:
        ray.shutdown()
    assert [s.status for s in statuses] == ["done"] * len(statuses), [s.error for s in statuses]
    local, remote = _results(smoke_local), _results(tmp_path / "ray")
    assert set(local) == set(remote)
    for name in local:
        assert strip_timings(remote[name]) == strip_timings(local[name]), name


@pytest.mark.slow
def test_rerun_skips_done_jobs_and_refuses_another_sweep(smoke_local, tmp_path):
    before = {p: p.stat().st_mtime_ns for p in (smoke_local / "jobs").glob("*/result.json")}
    statuses = run_sweep(SMOKE, smoke_local, progress=False)
    assert all(s.status == "done" for s in statuses)
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing ran again
    shutil.copy(SMOKE.with_name("tiny-recipe.toml"), tmp_path)  # the smoke sweep's recipe job reads it
    # another sweep file: elsewhere, and with a done job changed (ppo-tiny evaluates 2 tasks, not 3)
    text = SMOKE.read_text()
    assert text.count("eval_tasks = 3\n") == 1
    other = _write(tmp_path, text.replace("eval_tasks = 3\n", "eval_tasks = 2\n"))
    with pytest.raises(ValueError, match=r"another sweep file .* done jobs \['ppo-tiny'\] are changed"):
        run_sweep(other, smoke_local, progress=False)
    with pytest.raises(ValueError, match="not empty"):
        run_sweep(SMOKE, tmp_path, progress=False)  # a folder that is not a sweep's


def test_failing_job_is_recorded_and_the_others_run(tmp_path, capsys):
    sweep = _write(
        tmp_path,
        f"""
[[job]]
kind = "planning"
name = "broken"
variant = "+T+C"
model = "broken.safetensors"
n_tasks = 1

[[job]]
kind = "planning"
name = "fine"
variant = "oracle"
n_tasks = 1
{TINY_PLANNER}
""",
    )
    (tmp_path / "broken.safetensors").write_text("not a model")  # found when read, fails when loaded
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "run", str(sweep), "--out", str(out), "--quiet"])
    assert exit_info.value.code == 1
    statuses = {s.name: s for s in sweep_status(out)}
    assert statuses["fine"].status == "done"
    assert statuses["broken"].status == "failed"
    error = json.loads((out / "jobs" / "broken" / "error.json").read_text())
    assert error["type"] == "ValueError" and "not a readable safetensors model" in error["message"]
    assert "Traceback" in error["traceback"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "status", str(out)])
    assert exit_info.value.code == 1
    printed = capsys.readouterr().out
    assert "1 done, 1 failed, 0 pending of 2 jobs" in printed
    assert "broken failed: ValueError" in printed and "broken.safetensors" in printed


def _job_table(name: str, variant: str, model: str | None = None) -> str:
    model_line = "" if model is None else f'model = "{model}"\n'
    return (
        f'[[job]]\nkind = "planning"\nname = "{name}"\nvariant = "{variant}"\n{model_line}n_tasks = 1\n{TINY_PLANNER}\n'
    )


def test_an_edited_sweep_file_takes_over_its_folder_if_it_keeps_the_done_jobs(tmp_path, monkeypatch):
    from tradyn_agent.sweeps import runner

    (tmp_path / "broken.safetensors").write_text("not a model")
    out = tmp_path / "out"
    first = _write(tmp_path, _job_table("a", "+T+C", "broken.safetensors") + _job_table("b", "oracle"))
    monkeypatch.setattr(runner, "run_local", lambda todo, *a, **k: (o for o in ()))  # nothing runs: b stays pending
    run_sweep(first, out, progress=False)
    (out / "jobs" / "a").mkdir(parents=True)
    (out / "jobs" / "a" / "error.json").write_text("{}")  # a failed
    (out / "jobs" / "b").mkdir()
    (out / "jobs" / "b" / "state.json").write_text("{}")  # b stopped with partial work, unchanged below
    fixed = _write(tmp_path, _job_table("a", "+T-C", "broken.safetensors") + _job_table("b", "oracle"))
    run_sweep(fixed, out, progress=False)
    record = json.loads((out / "sweep.json").read_text())
    assert record["jobs"][0]["config"]["variant"] == "+T-C" and (out / "sweep.toml").read_text() == fixed.read_text()
    assert not (out / "jobs" / "a").exists() and (out / "jobs" / "b" / "state.json").is_file()
    # A changed job with partial work is refused, naming it; so is any edit once a job is done.
    edited = _write(
        tmp_path, _job_table("a", "+T-C", "broken.safetensors") + _job_table("b", "oracle") + "# 2\n", "e.toml"
    )
    (out / "jobs" / "b" / "state.json").unlink()
    (out / "jobs" / "a").mkdir()
    (out / "jobs" / "a" / "ckpt.zip").write_text("")
    with pytest.raises(
        ValueError, match=r"job 'a' differs in the new file and its folder holds partial work \['ckpt.zip'\]"
    ):
        run_sweep(
            _write(tmp_path, _job_table("a", "-T-C", "broken.safetensors") + _job_table("b", "oracle"), "c.toml"), out
        )
    # Once a job is done, an edit may add jobs and keep the done ones as they are, not change them.
    (out / "jobs" / "a" / "ckpt.zip").unlink()
    (out / "jobs" / "b" / "result.json").write_text("{}")
    run_sweep(edited, out, progress=False)
    assert (out / "sweep.toml").read_text() == edited.read_text() and (out / "jobs" / "b" / "result.json").is_file()
    grown = _write(tmp_path, edited.read_text() + _job_table("c", "oracle"), "g.toml")
    run_sweep(grown, out, progress=False)
    assert [j["name"] for j in json.loads((out / "sweep.json").read_text())["jobs"]] == ["a", "b", "c"]
    changed = _write(
        tmp_path,
        _job_table("a", "+T-C", "broken.safetensors") + _job_table("b", "-T+C", "broken.safetensors"),
        "d.toml",
    )
    with pytest.raises(ValueError, match=r"another sweep file .* and its done jobs \['b'\] are changed or missing"):
        run_sweep(changed, out, progress=False)
    with pytest.raises(ValueError, match=r"its done jobs \['b'\] are changed or missing"):
        run_sweep(_write(tmp_path, _job_table("a", "+T-C", "broken.safetensors"), "r.toml"), out, progress=False)


def test_a_field_added_to_a_kind_with_its_default_changes_no_done_job(tmp_path, monkeypatch):
    """A sweep folder recorded before a kind gained a field (here ``ensemble_std_weight``) keeps its
    done jobs when an edited file adds jobs: the new field at its default is what they did. The
    same field set to another value is a change."""
    from tradyn_agent.sweeps import runner

    monkeypatch.setattr(runner, "run_local", lambda todo, *a, **k: (o for o in ()))  # nothing runs
    ensemble = _job_table("a", "+T+C", "x").replace('model = "x"', 'model = ["tradyn", "tradyn-no-lookup"]')
    out = tmp_path / "out"

    def record_as_before_the_field():
        record = json.loads((out / "sweep.json").read_text())
        del record["jobs"][0]["config"]["ensemble_std_weight"]
        (out / "sweep.json").write_text(json.dumps(record))

    run_sweep(_write(tmp_path, ensemble), out, progress=False)
    record_as_before_the_field()
    (out / "jobs" / "a").mkdir(parents=True)
    (out / "jobs" / "a" / "result.json").write_text("{}")
    run_sweep(_write(tmp_path, ensemble + _job_table("b", "oracle"), "g.toml"), out, progress=False)
    assert [j["name"] for j in json.loads((out / "sweep.json").read_text())["jobs"]] == ["a", "b"]
    record_as_before_the_field()
    weighted = ensemble + "ensemble_std_weight = 1.0\n" + _job_table("b", "oracle")
    with pytest.raises(ValueError, match=r"its done jobs \['a'\] are changed or missing"):
        run_sweep(_write(tmp_path, weighted, "w.toml"), out, progress=False)


def test_hyperparams_are_checked_when_the_file_is_read(tmp_path, capsys):
    job = 'kind = "baseline"\nalgo = "sac"\ntotal_timesteps = 10\ncheckpoints = 1\n'
    sweep = _write(tmp_path, f"[[job]]\n{job}hyperparams = {{ learning_startz = 1 }}\n")
    assert main(["sweep", "run", str(sweep), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "field 'hyperparams'" in capsys.readouterr().err and not (tmp_path / "out").exists()
    # A misspelt n_envs of PPO is named as such, before the checkpoints are spaced by its rollout.
    ppo = 'kind = "baseline"\nalgo = "ppo"\n'
    sweep = _write(tmp_path, f"[[job]]\n{ppo}total_timesteps = 1000\nhyperparams = {{ n_env = 4 }}\n")
    assert main(["sweep", "run", str(sweep), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'n_envs' for 'n_env'?" in err and "checkpoints" not in err


def test_status_lists_pending_jobs(tmp_path, capsys):
    from tradyn_agent.sweeps.runner import _claim

    sweep = load_sweep(
        _write(tmp_path, f'[[job]]\nkind = "planning"\nvariant = "oracle"\nn_tasks = 1\n{TINY_PLANNER}\n')
    )
    _claim(tmp_path / "out", sweep.path, sweep.sha256, sweep.jobs)
    assert [(s.name, s.status) for s in sweep_status(tmp_path / "out")] == [("planning-0", "pending")]
    with pytest.raises(SystemExit):
        main(["sweep", "status", str(tmp_path / "out")])
    assert "0 done, 0 failed, 1 pending of 1 jobs" in capsys.readouterr().out


_PLAN = 'kind = "planning"\nname = "p"\n'
_BASE = 'kind = "baseline"\nname = "b"\nalgo = "sac"\n'
BAD = [  # (sweep file, parts of the error message)
    ('[[job]]\nkind = "recipes"\n', ["job 0", "unknown job kind 'recipes'"]),
    ('[[job]]\nname = "x"\n', ["job 0: missing field 'kind'"]),
    (f"[[job]]\n{_PLAN}n_tasks = 3\n", ["job 'p' (kind 'planning'): missing field 'variant'"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nn_tasks = "3"\n', ["job 'p'", "field 'n_tasks' must be int, got str"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nn_tasks = true\n', ["job 'p'", "field 'n_tasks' must be int, got bool"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nn_task = 3\n', ["job 'p'", "unknown field(s) ['n_task']"]),
    (f'[[job]]\n{_PLAN}variant = "+T"\n', ["job 'p'", "field 'variant' must be one of"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nn_tasks = 3\ntasks = [2, 5]\n', ["job 'p'", "field 'tasks'", "[2, 5]"]),
    (
        f'[[job]]\n{_PLAN}variant = "oracle"\nplanner = {{ populaton = 3 }}\n',
        ["job 'p'", "field 'planner'", "populaton"],
    ),
    (f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = "nowhere.safetensors"\n', ["job 'p'", "field 'model'", "nowhere"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nsplit = "train"\n', ["job 'p'", "split must be one of", "'train'"]),
    (f'[[job]]\n{_PLAN}variant = "oracle"\n[[job]]\n{_PLAN}variant = "oracle"\n', ["job name 'p' of job 1"]),
    ('[[job]]\nkind = "baseline"\nname = "b"\nalgo = "a2c"\ntotal_timesteps = 5\n', ["job 'b'", "'algo'", "'a2c'"]),
    (f"[[job]]\n{_BASE}", ["job 'b' (kind 'baseline'): missing field 'total_timesteps'"]),
    (f"[[job]]\n{_BASE}total_timesteps = 100\ncheckpoints = [50, 80]\n", ["job 'b'", "end at total_timesteps"]),
    (f"[[job]]\n{_BASE}total_timesteps = 100\nhyperparams = 3\n", ["job 'b'", "'hyperparams' must be table"]),
    (
        '[[job]]\nkind = "baseline"\nname = "b"\nalgo = "ppo"\ntotal_timesteps = 4096\ncheckpoints = [1000, 2000, 4096]\n',
        ["job 'b'", "whole rollouts of 2048 env steps", "[2048, 2048, 4096]"],
    ),
    # Range constraints are declared on the fields (tradyn_env.checks), in the configs' words.
    (
        f'[[job]]\n{_PLAN}variant = "oracle"\nn_tasks = 0\n',
        ["job 'p'", "field 'n_tasks' must be a positive integer, got 0"],
    ),
    (f'[[job]]\n{_PLAN}variant = "oracle"\nseed = -1\n', ["job 'p'", "field 'seed' must be an integer >= 0, got -1"]),
    (
        f"[[job]]\n{_BASE}total_timesteps = 0\n",
        ["job 'b'", "field 'total_timesteps' must be a positive integer, got 0"],
    ),
    (
        f"[[job]]\n{_BASE}total_timesteps = 100\nfinal_tasks = 0\n",
        ["job 'b'", "field 'final_tasks' must be a positive integer"],
    ),
    ('[[grid]]\nkind = "planning"\nvariant = "oracle"\n', ["grid 0: needs a non-empty 'vary' table"]),
    ('[[grid]]\nkind = "planning"\nname = "p{sed}"\nvary = { seed = [0, 1] }\n', ["name template 'p{sed}'"]),
    (
        '[[grid]]\nkind = "planning"\nname = "p{seed}"\nvariant = "oracle"\nvary = { seed = [0, "1"] }\n',
        ["job 'p1'", "'seed' must be int"],
    ),
    # An ensemble: a list of at least two distinct members; its std weight only with one.
    (f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn"]\n', ["job 'p'", "needs at least 2 members"]),
    (f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn", 3]\n', ["job 'p'", "names or files (str), got 3"]),
    (
        f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn", "tradyn"]\n',
        ["job 'p'", "each member once, got ['tradyn'] more than once"],
    ),
    (
        f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn", "nowhere.safetensors"]\n',
        ["job 'p'", "field 'model'", "nowhere"],
    ),
    (
        f'[[job]]\n{_PLAN}variant = "+T+C"\nensemble_std_weight = 1\n',
        ["job 'p'", "'ensemble_std_weight' (1.0) weighs the spread", "plans with one model"],
    ),
    (
        f'[[job]]\n{_PLAN}variant = "oracle"\nensemble_std_weight = 0.5\n',
        ["job 'p'", "'ensemble_std_weight' (0.5)"],
    ),
    (
        f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn", "tradyn-no-lookup"]\nensemble_std_weight = -1\n',
        ["job 'p'", "field 'ensemble_std_weight' must be finite and >= 0, got -1"],
    ),
    (f'[[job]]\n{_PLAN}variant = "+T+C"\nbf16 = 1\n', ["job 'p'", "'bf16' must be bool"]),
    ("[job]\n", ["'job' must be an array of tables"]),
    ("[sweeps]\n", ["unknown top-level key(s) ['sweeps']"]),
    ("", ["the sweep has no jobs"]),
    ("[[job]\n", ["is not valid TOML"]),
]


@pytest.mark.parametrize(("text", "parts"), BAD)
def test_bad_sweep_files_are_refused_before_anything_runs(tmp_path, capsys, text, parts):
    sweep = _write(tmp_path, text)
    with pytest.raises((ValueError, TypeError)) as info:
        load_sweep(sweep)
    for part in parts:
        assert part in str(info.value)
    out = tmp_path / "out"
    assert main(["sweep", "run", str(sweep), "--out", str(out), "--quiet"]) == 2
    assert parts[-1] in capsys.readouterr().err
    assert not out.exists()


def test_grid_expands_in_order_with_templated_names(tmp_path):
    sweep = load_sweep(
        _write(
            tmp_path,
            '[[grid]]\nkind = "planning"\nname = "plan{variant}-s{seed}"\nn_tasks = 2\n'
            'vary = { variant = ["oracle", "+T+C"], seed = [0, 1] }\n',
        )
    )
    assert [j.name for j in sweep.jobs] == ["planoracle-s0", "planoracle-s1", "plan+T+C-s0", "plan+T+C-s1"]
    assert [j.config["seed"] for j in sweep.jobs] == [0, 1, 0, 1]
    assert sweep.jobs[2].config["model"] == "tradyn" and sweep.jobs[0].config["model"] is None
    assert sweep.jobs[1].config["planner_seed"] == 1  # default: the task-set seed


def test_an_ensemble_job_plans_with_its_members_and_records_them(smoke_local, tmp_path):
    """A planning job whose ``model`` is a list plans with those members as one ensemble, under its
    std weight; the result records both, and the report names the row by its size and weight."""
    from tradyn_agent.reports.benchmark import load_results

    tiny = smoke_local / "jobs" / "recipe-tiny" / _results(smoke_local)["recipe-tiny"]["result"]["model"]
    shutil.copy(tiny, tmp_path / "tiny.safetensors")
    sweep = _write(
        tmp_path,
        f'[[job]]\n{_PLAN}variant = "+T+C"\nmodel = ["tradyn", "tiny.safetensors"]\nensemble_std_weight = 0.5\n'
        f"n_tasks = 1\nbf16 = true\n{TINY_PLANNER}\n",
    )
    with warnings.catch_warnings():  # bf16 on a CPU without bf16 units warns that it is slow
        warnings.simplefilter("ignore", UserWarning)
        statuses = run_sweep(sweep, tmp_path / "out", progress=False)
    assert [s.status for s in statuses] == ["done"], [s.error for s in statuses]
    result = _results(tmp_path / "out")["p"]["result"]
    assert result["model"] == ["tradyn", str((tmp_path / "tiny.safetensors").resolve())]
    assert result["ensemble_std_weight"] == 0.5 and len(result["final_distance"]) == 1
    assert result["bf16"] is True
    assert result["model_recipe"] is None  # the members' recipes differ
    assert result["model_seed"] == [0, 1]  # the shipped model's seed and the tiny recipe run's
    (name,) = load_results(tmp_path / "out", random=False).agents
    tiny_label = "/".join((tmp_path / "tiny.safetensors").resolve().parts[-3:])  # a file: its last three parts
    assert name == f"MPC +T+C ensemble of 2 (mean + 0.5 std) [tradyn, {tiny_label}] (paper cost)"


def test_model_file_resolves_against_the_sweep_folder(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "m.safetensors").write_bytes(b"")
    sweep = load_sweep(_write(tmp_path, f'[[job]]\n{_PLAN}variant = "+T-C"\nmodel = "models/m.safetensors"\n'))
    assert sweep.jobs[0].config["model"] == str((tmp_path / "models" / "m.safetensors").resolve())


@pytest.mark.parametrize("cmd", [["sweep"], ["sweep", "run"], ["sweep", "status"]])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*cmd, "--help"])
    assert exit_info.value.code == 0
    assert "usage: tradyn sweep" in capsys.readouterr().out


def test_baselines_sweep_file_is_valid():
    jobs = load_sweep(SMOKE.with_name("baselines.toml")).jobs
    ppo = [j for j in jobs if j.config.get("algo") == "ppo"]
    assert len(ppo) == 5 and all(j.config["total_timesteps"] == 3_000_000 for j in ppo)
    for algo in ("sac", "td3", "sac-her"):
        runs = [j for j in jobs if j.config.get("algo") == algo]
        assert len(runs) == 3 and all(j.config["total_timesteps"] == 100_000 for j in runs)
    for job in jobs:
        if job.kind == "baseline":
            assert len(job.config["checkpoints"]) >= 8
            assert (job.config["eval_tasks"], job.config["final_tasks"]) == (50, 150)
    shards = sorted((j.config["variant"], j.config["tasks"][0]) for j in jobs if j.kind == "planning")
    assert shards == sorted((v, start) for v in ("+T+C", "-T-C", "oracle") for start in (0, 50, 100))


def test_final_and_tune_sweep_files_are_valid():
    jobs = load_sweep(SMOKE.with_name("final.toml")).jobs
    baselines = [j for j in jobs if j.kind == "baseline"]
    assert sorted({j.config["algo"] for j in baselines}) == ["ppo", "sac", "sac-her", "td3"]
    assert all(j.config["reward_mode"] == "terminal" for j in jobs)
    costs = sorted({(j.config["variant"], j.config["cost"]) for j in jobs if j.kind == "planning"})
    assert costs == [("+T+C", "paper"), ("+T+C", "reward"), ("-T-C", "reward"), ("oracle", "reward")]
    tune = load_sweep(SMOKE.with_name("tune.toml")).jobs
    assert sorted({j.config["algo"] for j in tune}) == ["ppo", "sac", "sac-her", "td3"]
    assert {j.config["storage"] for j in tune} == {str(SMOKE.with_name("results") / "tune" / "optuna.journal")}
    assert all(j.config["n_trials"] == 20 and j.config["eval_tasks"] == 50 for j in tune)
    assert all(j.config["reward_mode"] == "terminal" for j in load_sweep(SMOKE.with_name("tune.toml")).jobs)


def test_ensembles_sweep_file_plans_the_tuning_split_with_three_recipe_seeds():
    jobs = load_sweep(SMOKE.with_name("ensembles.toml")).jobs
    assert {j.config["split"] for j in jobs} == {"tuning"} and {j.config["cost"] for j in jobs} == {"paper"}
    models = [j for j in jobs if j.config["variant"] != "oracle"]
    assert all(j.config["variant"] == "+T+C" and j.config["bf16"] for j in models)
    ensembles = [j for j in models if isinstance(j.config["model"], list)]
    assert sorted({j.config["ensemble_std_weight"] for j in ensembles}) == [0.0, 1.0]
    (members,) = {tuple(j.config["model"]) for j in ensembles}
    assert {j.config["model"] for j in models if isinstance(j.config["model"], str)} == {"tradyn"}
    from tradyn_agent.model.pretrained import read_model_header

    recipes = {read_model_header(m)["recipe_sha256"] for m in members}
    seeds = sorted(read_model_header(m)["seed"] for m in members)
    assert recipes == {read_model_header("tradyn")["recipe_sha256"]} and seeds == ["0", "1", "2"]
    # the test split plans the tuning split's choice (the mean) with the same models once
    test = load_sweep(SMOKE.with_name("ensembles-test.toml")).jobs
    assert {j.config["split"] for j in test} == {"test"}
    assert {(j.config["variant"], str(j.config["model"]), j.config["ensemble_std_weight"]) for j in test} == {
        ("oracle", "None", 0.0),
        ("+T+C", "tradyn", 0.0),
        ("+T+C", str(list(members)), 0.0),
    }


def test_baselines_sweep_pins_the_presets_it_shipped_with():
    # Its results were made with the rl-zoo3 presets: a rerun must not pick up the tuned ones.
    from tradyn_agent.baselines import HYPERPARAMS

    jobs = [j for j in load_sweep(SMOKE.with_name("baselines.toml")).jobs if j.kind == "baseline"]
    assert sorted({j.config["algo"] for j in jobs}) == ["ppo", "sac", "sac-her", "td3"]
    for job in jobs:
        unpinned = set(HYPERPARAMS[job.config["algo"]]) - set(job.config["hyperparams"])
        assert unpinned <= {"policy", "replay_buffer_class"}, (job.name, unpinned)
        assert job.config["reward_mode"] == "distance"
    ppo = next(j for j in jobs if j.config["algo"] == "ppo").config["hyperparams"]
    assert ppo["learning_rate"] == 1e-3 and ppo["use_sde"] and not ppo["normalize"]


def test_mpc_curve_recipes_name_their_dataset_sizes():
    from tradyn_agent.training.recipes import load_recipe, model_recipe

    jobs = load_sweep(SMOKE.with_name("mpc-curve.toml")).jobs
    sizes = {}
    for job in jobs:
        recipe = load_recipe(job.config["recipe"])
        sizes[recipe.name] = recipe.env_steps
    assert sizes == {
        f"tradyn-data{k}": v for k, v in (("1e5", 10**5), ("3e5", 3 * 10**5), ("1e6", 10**6), ("3e6", 3 * 10**6))
    }
    # The planning sweep plans the trained (shipped) models, each found with its recipe by hash.
    plans = load_sweep(SMOKE.with_name("mpc-curve-plan.toml")).jobs
    assert plans and all(j.config["cost"] == "reward" and j.config["n_tasks"] == 150 for j in plans)
    for model in {j.config["model"] for j in plans}:
        assert model_recipe(model).env_steps in sizes.values()


def test_checkpoint_budgets():
    assert checkpoint_budgets(3_000_000, 8) == [23438, 46875, 93750, 187500, 375000, 750000, 1_500_000, 3_000_000]
    assert checkpoint_budgets(100, [10, 100]) == [10, 100]
    with pytest.raises(ValueError, match="strictly increasing"):
        checkpoint_budgets(4, 4)  # 0.5, 1, 2, 4 rounds to 0, 1, 2, 4
    with pytest.raises(ValueError, match="strictly increasing"):
        checkpoint_budgets(100, [60, 50, 100])


def test_ray_executor_without_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    out = tmp_path / "out"
    with pytest.raises(ImportError, match=r'pip install "tradyn\[ray\]"'):
        run_sweep(SMOKE, out, "ray", progress=False)
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "run", str(SMOKE), "--out", str(out), "--executor", "ray"])
    assert exit_info.value.code == 2
    assert 'pip install "tradyn[ray]"' in capsys.readouterr().err
    assert not out.exists()


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="executor must be one of"):
        run_sweep(SMOKE, tmp_path / "o", "dask")
    with pytest.raises(ValueError, match="workers must be a positive integer, got 0"):
        run_sweep(SMOKE, tmp_path / "o", workers=0)
    with pytest.raises(ValueError, match="address is for the ray executor only"):
        run_sweep(SMOKE, tmp_path / "o", address="10.0.0.1:6379")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        run_sweep(tmp_path / "missing.toml", tmp_path / "o")
    with pytest.raises(FileNotFoundError, match="not a sweep output folder"):
        sweep_status(tmp_path)
    assert not (tmp_path / "o").exists()


_LONG_PPO = """
[[job]]
kind = "baseline"
name = "long"
algo = "ppo"
total_timesteps = 100000000
checkpoints = 1
eval_tasks = 1
"""


def _workers_of(pid: int) -> list[int]:
    """Pids of the live spawned worker processes of ``pid`` (Linux /proc). multiprocessing's
    resource tracker, also a child, is left out: it is no worker, and it exits on its own once
    its parent has exited, a moment later."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"multiprocessing.spawn" in cmdline:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(condition, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads processes from /proc")
def test_sigterm_stops_the_sweep_at_checkpoints_and_leaves_no_worker(tmp_path):
    sweep = _write(
        tmp_path,
        _LONG_PPO + f'\n[[job]]\nkind = "planning"\nname = "later"\nvariant = "oracle"\nn_tasks = 1\n{TINY_PLANNER}\n',
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tradyn_agent.cli", "sweep", "run", str(sweep), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(lambda: (out / "jobs" / "long" / "train").is_dir())  # the job has started
        workers = _workers_of(proc.pid)
        assert workers
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 143, stderr
    assert "sweep stopped with 2 of 2 jobs not done" in stderr and "resume with: " in stderr and " sweep run " in stderr
    assert "stopped at" in stderr  # the PPO job's own message: it saved a checkpoint
    assert not [pid for pid in workers if _alive(pid)]
    assert list((out / "jobs" / "long" / "train").glob("*_steps.zip"))
    assert {s.name: s.status for s in sweep_status(out)} == {"long": "pending", "later": "pending"}


class _FakeRay:
    """Just enough of Ray for run_ray's control flow: tasks never finish on their own."""

    class exceptions:  # noqa: N801 - mirrors ray.exceptions
        class TaskCancelledError(Exception):
            pass

        class RayTaskError(Exception):
            pass

    def __init__(self):
        self.cancelled = set()

    def is_initialized(self):
        return True

    def remote(self, **_):
        class Remote:
            def __init__(self, fn):
                self.n = 0

            def remote(self, *args):
                self.n += 1
                return (self.n, args[1])  # a ref: (id, job name)

        return Remote

    def wait(self, refs, num_returns, timeout):
        done = [r for r in refs if r in self.cancelled][:num_returns]
        return done, [r for r in refs if r not in done]

    def cancel(self, ref):
        self.cancelled.add(ref)

    def get(self, ref):
        raise self.exceptions.TaskCancelledError(f"task {ref} cancelled")


def test_stopping_the_ray_executor_cancels_every_task(tmp_path, monkeypatch):
    from tradyn_agent.sweeps import executors

    sweep = _write(
        tmp_path,
        _LONG_PPO + f'\n[[job]]\nkind = "planning"\nname = "later"\nvariant = "oracle"\nn_tasks = 1\n{TINY_PLANNER}\n',
    )
    jobs = [(job, tmp_path / "out" / job.name) for job in load_sweep(sweep).jobs]
    fake = _FakeRay()
    monkeypatch.setattr(executors, "import_ray", lambda: fake)
    polls = iter([False, False, True])
    outcomes = list(executors.run_ray(jobs, workers=1, threads=1, stop=lambda: next(polls, True)))
    assert [(o["job"], o["status"]) for o in outcomes] == [("long", "stopped"), ("later", "stopped")]
    assert len(fake.cancelled) == 2
    assert not list((tmp_path / "out").rglob("error.json"))


def test_a_job_records_the_commit_it_started_at(tmp_path, monkeypatch):
    from tradyn_agent.infra import provenance
    from tradyn_agent.sweeps.jobs import KINDS, JobKind, run_job

    commits = iter(["a" * 40, "b" * 40])
    now = {"commit": next(commits)}
    monkeypatch.setattr(provenance, "git_commit", lambda: now["commit"])

    def run(config, folder):
        now["commit"] = next(commits)  # the checkout changes while the job runs
        return {}

    monkeypatch.setitem(KINDS, "test-kind", JobKind("test-kind", {}, run))
    assert run_job("test-kind", "j", {}, str(tmp_path), 1)["status"] == "done"
    assert json.loads((tmp_path / "result.json").read_text())["provenance"]["commit"] == "a" * 40


def test_a_resumed_job_counts_the_cpu_time_of_every_attempt(tmp_path, monkeypatch):
    from tradyn_agent.infra.interrupts import JobInterrupted
    from tradyn_agent.sweeps import jobs as jobs_module
    from tradyn_agent.sweeps.jobs import KINDS, JobKind, run_job

    clock = iter([0.0, 10.0, 100.0, 103.0, 200.0, 205.0])  # each attempt's start and end (s)
    monkeypatch.setattr(jobs_module.time, "perf_counter", lambda: next(clock))
    ends = iter(["stop", "fail", "done"])

    def run(config, folder):
        end = next(ends)
        if end == "stop":
            raise JobInterrupted(15, "stopped at step 5")
        if end == "fail":
            raise RuntimeError("out of disk")
        return {}

    monkeypatch.setitem(KINDS, "test-kind", JobKind("test-kind", {}, run))
    assert run_job("test-kind", "j", {}, str(tmp_path), 2)["status"] == "stopped"
    assert run_job("test-kind", "j", {}, str(tmp_path), 1)["status"] == "failed"
    assert run_job("test-kind", "j", {}, str(tmp_path), 2)["status"] == "done"
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["wall_time_s"] == 5.0
    assert result["earlier_attempts"] == [
        {"status": "stopped", "wall_time_s": 10.0, "threads": 2},
        {"status": "failed", "wall_time_s": 3.0, "threads": 1},
    ]
    assert result["cpu_time_s"] == 5.0 * 2 + 10.0 * 2 + 3.0 * 1


def test_jobs_option_runs_only_the_matching_jobs(tmp_path, capsys):
    plan = f'kind = "planning"\nvariant = "oracle"\nn_tasks = 1\n{TINY_PLANNER}\n'
    sweep = _write(tmp_path, "".join(f'[[job]]\nname = "{n}"\n{plan}\n' for n in ("plan-a", "plan-b", "other")))
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=r"job pattern\(s\) \['nope\*'\] match no job of the sweep"):
        run_sweep(sweep, out, progress=False, only=["plan*", "nope*"])
    assert not out.exists()  # refused before anything was written
    with pytest.raises(SystemExit) as exit_info:  # exit 1: a job is still pending
        main(["sweep", "run", str(sweep), "--out", str(out), "--jobs", "plan-*", "--quiet"])
    assert exit_info.value.code == 1
    assert {s.name: s.status for s in sweep_status(out)} == {"plan-a": "done", "plan-b": "done", "other": "pending"}
    assert "2 done, 0 failed, 1 pending of 3 jobs" in capsys.readouterr().out


def test_a_job_done_meanwhile_is_not_run_again(tmp_path, monkeypatch):
    from tradyn_agent.sweeps.jobs import KINDS, JobKind, run_job

    def run(config, folder):
        raise AssertionError("ran again")

    monkeypatch.setitem(KINDS, "test-kind", JobKind("test-kind", {}, run))
    (tmp_path / "result.json").write_text('{"job": "j"}\n')  # written by another run into the folder
    assert run_job("test-kind", "j", {}, str(tmp_path), 1) == {"job": "j", "status": "done", "error": None}
    assert (tmp_path / "result.json").read_text() == '{"job": "j"}\n'


def test_an_edited_sweep_file_keeps_its_done_jobs_after_a_move(tmp_path):
    """A sweep file, its model files and its results folder moved together (another checkout):
    the done jobs' recorded paths move with them, so an added job does not need a new folder."""
    import shutil

    first, second = tmp_path / "checkout1", tmp_path / "checkout2"
    first.mkdir()
    (first / "m.safetensors").write_text("a model next to the sweep file")
    sweep = _write(first, _job_table("a", "+T+C", "m.safetensors"))
    out = first / "out"
    from tradyn_agent.sweeps import runner

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "run_local", lambda todo, *a, **k: (o for o in ()))
        run_sweep(sweep, out, progress=False)
        (out / "jobs" / "a").mkdir(parents=True)
        (out / "jobs" / "a" / "result.json").write_text("{}")  # a is done
        shutil.copytree(first, second)
        moved_out = second / "out"
        grown = _write(second, sweep.read_text() + _job_table("b", "oracle"), sweep.name)
        run_sweep(grown, moved_out, progress=False)
        record = json.loads((moved_out / "sweep.json").read_text())
        assert [j["name"] for j in record["jobs"]] == ["a", "b"]
        assert record["jobs"][0]["config"]["model"] == str((second / "m.safetensors").resolve())
        # a path outside the moved folder still counts as a change
        (tmp_path / "elsewhere.safetensors").write_text("another model")
        changed = _write(second, _job_table("a", "+T+C", str(tmp_path / "elsewhere.safetensors")), "c.toml")
        with pytest.raises(ValueError, match=r"its done jobs \['a'\] are changed or missing"):
            run_sweep(changed, moved_out, progress=False)


_SELECTING_PPO = """
[[job]]
kind = "baseline"
name = "ppo-select"
algo = "ppo"
total_timesteps = 192
checkpoints = [64, 128, 192]
eval_tasks = 3
final_tasks = 4
select_tasks = 2
hyperparams = { n_envs = 2, n_steps = 32, batch_size = 32, n_epochs = 2, policy_kwargs = { net_arch = [16] } }
"""


@pytest.mark.slow
def test_a_selecting_baseline_reports_the_checkpoint_of_best_tuning_return(tmp_path):
    from tradyn_agent.baselines import evaluate_run

    out = tmp_path / "out"
    statuses = run_sweep(_write(tmp_path, _SELECTING_PPO), out, progress=False)
    assert [s.status for s in statuses] == ["done"], [s.error for s in statuses]
    result = _results(out)["ppo-select"]["result"]
    curve = result["checkpoints"]
    assert [p["selection"]["n_tasks"] for p in curve] == [2, 2, 2]
    best = max(curve, key=lambda p: (p["selection"]["return"], -p["budget"]))
    selection = result["selection"]
    assert (selection["split"], selection["n_tasks"], selection["budget"]) == ("tuning", 2, best["budget"])
    assert selection["return"] == best["selection"]["return"] and selection["env_steps"] == best["env_steps"]
    # Each checkpoint's tuning score is that model's own evaluation on the tuning split.
    job = out / "jobs" / "ppo-select"
    for point in curve:
        again = evaluate_run("ppo", 0, job / "models" / str(point["budget"]), 2, "tuning", 0, "terminal")
        assert again["return"] == point["selection"]["return"]
    # The final evaluation is the selected model's, on the test tasks whose first 3 are the curve's;
    # the last model's is kept beside it.
    final, last = result["final"], result["final_last"]
    assert final["per_task"]["final_distance"][:3] == best["per_task"]["final_distance"]
    assert last["per_task"]["final_distance"][:3] == curve[-1]["per_task"]["final_distance"]
    assert final["env_steps"] == best["env_steps"] and final["run_env_steps"] == last["env_steps"] == 192


def test_a_selecting_job_refuses_a_curve_scored_without_selection(tmp_path):
    from tradyn_agent.sweeps.jobs import KINDS, check_config

    folder = tmp_path / "job"
    folder.mkdir()
    (folder / "curve.json").write_text(json.dumps([{"budget": 64, "return": 0.0}]))
    config = {"algo": "ppo", "total_timesteps": 128, "checkpoints": [64, 128], "select_tasks": 2}
    kind = KINDS["baseline"]
    config = kind.prepare(check_config(kind, config | {"hyperparams": {"n_envs": 2, "n_steps": 32}}, "job"), tmp_path)
    with pytest.raises(ValueError, match=r"checkpoints \[64\] evaluated without select_tasks"):
        kind.run(config, folder)
