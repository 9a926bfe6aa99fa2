"""Hyperparameter search: rl-zoo3's space, trials shared through one Optuna storage, resume, configs."""

from __future__ import annotations

import json

import pytest
import yaml

optuna = pytest.importorskip("optuna")
pytest.importorskip("stable_baselines3")

from tradyn_agent.baselines import ALGOS, HYPERPARAMS, check_hyperparams  # noqa: E402
from tradyn_agent.baselines.tuning import (  # noqa: E402
    eval_budgets,
    open_study,
    run_trials,
    sample_hyperparams,
    study_summary,
    zoo_config,
)
from tradyn_agent.cli import main  # noqa: E402

TINY = {"learning_starts": 20, "buffer_size": 500}


@pytest.mark.parametrize("algo", ALGOS)
def test_every_sampled_trial_is_a_valid_json_config(algo):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(30):
        params = sample_hyperparams(study.ask(), algo)
        check_hyperparams(algo, {**HYPERPARAMS[algo], **params})
        assert json.loads(json.dumps(params)) == params
    with pytest.raises(ValueError, match="'dqn'"):
        sample_hyperparams(study.ask(), "dqn")


def test_eval_budgets():
    assert eval_budgets(1000, 4) == [250, 500, 750, 1000]
    with pytest.raises(ValueError, match="n_evaluations"):
        eval_budgets(3, 4)


def _tiny_trials(monkeypatch):
    """Trials of SAC that fit a test: a small buffer and early updates on top of the sampled ones."""
    import tradyn_agent.baselines.tuning as tuning

    sample = tuning.sample_hyperparams
    monkeypatch.setattr(tuning, "sample_hyperparams", lambda trial, algo: {**sample(trial, algo), **TINY})


def test_tune_sweep_runs_a_shared_study_and_resumes_a_stopped_trial(tmp_path, monkeypatch, capsys):
    _tiny_trials(monkeypatch)
    sweep = tmp_path / "tune.toml"
    sweep.write_text(
        '[[job]]\nkind = "tune"\nname = "sac-w0"\nalgo = "sac"\nstorage = "study.journal"\nn_trials = 3\n'
        "total_timesteps = 60\nn_evaluations = 2\neval_tasks = 1\nn_startup_trials = 1\n"
    )
    # A trial this worker left running (a killed job): failed, then retried with its hyperparameters.
    study = open_study(tmp_path / "study.journal", "sac", 0, 1, 0)
    stale = study.ask()
    sample_hyperparams(stale, "sac")
    stale.set_user_attr("worker", "sac-w0")
    other = study.ask()  # another worker's running trial counts toward the study and is left alone
    sample_hyperparams(other, "sac")
    other.set_user_attr("worker", "sac-w1")

    assert main(["sweep", "run", str(sweep), "--out", str(tmp_path / "out"), "--quiet"]) in (None, 0)
    study = open_study(tmp_path / "study.journal", "sac", 0, 1, 0)
    states = {t.number: t.state.name for t in study.get_trials()}
    assert states[0] == "FAIL" and states[1] == "RUNNING"
    done = [t for t in study.get_trials() if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(done) == 2  # 3 trials in all: the other worker's running one and two of this job's
    retry = next(t for t in done if t.user_attrs.get("retry_of") == 0)
    assert retry.params == study.trials[0].params
    result = json.loads((tmp_path / "out" / "jobs" / "sac-w0" / "result.json").read_text())["result"]
    assert [t["number"] for t in result["trials"]] == [t.number for t in done]
    for t in done:
        folder = tmp_path / "out" / "jobs" / "sac-w0" / t.user_attrs["folder"]
        assert [p.name for p in folder.iterdir()] == ["curve.json"]  # models and buffers deleted
        curve = json.loads((folder / "curve.json").read_text())
        assert [point["budget"] for point in curve] == [30, 60] and curve[-1]["return"] == pytest.approx(t.value)
        assert curve[-1]["reward_mode"] == "terminal"
    summary = study_summary(study)
    assert summary["best"]["value"] == max(t.value for t in done if t.state.name == "COMPLETE")
    assert [t["state"] for t in summary["trials"]][:2] == ["FAIL", "RUNNING"] and len(summary["trials"]) == 4

    # The report: the study's counts, best trial and trials table, into a file of the user's choice.
    md = tmp_path / "tune.md"
    assert main(["sweep", "report", str(tmp_path / "out"), "--out-md", str(md)]) in (None, 0)
    text = md.read_text()
    assert text.count("<!-- tune:start -->") == 1 and "**sac** (study `sac`, jobs sac-w0)" in text
    assert (
        "0 failed and 1 running of 3 trials (and 1 stopped by a stop of their job, tried again)" in text
        and f"return {summary['best']['value']:.3f}" in text
    )
    assert "rl-zoo3 2.9.2" in text and "batch_size" in text
    walls = [t.user_attrs["wall_time_s"] for t in done]
    assert f"Cost: the 2 finished trials of the 1 studies took {sum(walls) / 3600:.1f} CPU-hours" in text
    assert "2 cores 0.0 h" in text


def test_a_restarted_worker_draws_new_hyperparameters(tmp_path):
    # Same sampler seed, as a restarted job has: the study's earlier trials move the seed on.
    first = open_study(tmp_path / "study.journal", "sac", 0, 5, 0)
    trial = first.ask()
    drawn = sample_hyperparams(trial, "sac")
    first.tell(trial, 1.0)
    again = open_study(tmp_path / "study.journal", "sac", 0, 5, 0)
    assert sample_hyperparams(again.ask(), "sac") != drawn
    fresh = open_study(tmp_path / "other.journal", "sac", 0, 5, 0)
    assert sample_hyperparams(fresh.ask(), "sac") == drawn  # a new study starts from the seed itself


def test_run_trials_records_a_refused_combination_as_failed(tmp_path, monkeypatch):
    import tradyn_agent.baselines.tuning as tuning

    monkeypatch.setattr(
        tuning, "sample_hyperparams", lambda trial, algo: {"learning_startz": trial.suggest_int("x", 1, 2)}
    )
    study = open_study(tmp_path / "s.journal", "sac", 0, 1, 0)
    ran = run_trials("sac", study, 2, 10, tmp_path, "w", n_evaluations=1, eval_tasks=1)
    assert [r["state"] for r in ran] == ["FAIL", "FAIL"] and "learning_startz" in ran[0]["error"]
    assert [t.state.name for t in study.trials] == ["FAIL", "FAIL"]  # failed trials count: no endless retries
    assert "learning_startz" in study.trials[0].user_attrs["error"]


def test_bad_tune_jobs_are_refused_when_read(tmp_path, capsys):
    base = 'kind = "tune"\nalgo = "sac"\nstorage = "s.journal"\ntotal_timesteps = 10\n'
    for extra, message in [
        ('algo = "dqn"\n', "field 'algo'"),
        ("n_evaluations = 20\n", "n_evaluations"),
        ("n_trials = 0\n", "n_trials"),
        ('reward_mode = "sparse"\n', "reward_mode"),
    ]:
        text = base.replace('algo = "sac"\n', "") if extra.startswith("algo") else base
        (tmp_path / "t.toml").write_text("[[job]]\n" + text + extra)
        assert main(["sweep", "run", str(tmp_path / "t.toml"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
        assert message in capsys.readouterr().err


@pytest.mark.parametrize("algo", ALGOS)
def test_zoo_config_round_trips(algo):
    import torch.nn as nn

    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    params = sample_hyperparams(study.ask(), algo)
    text = zoo_config(algo, params, 100_000, "tuned here\n\nsecond line")
    assert text.startswith("# tuned here\n#\n# second line\n")
    entry = next(iter(yaml.safe_load(text).values()))
    assert entry.pop("n_timesteps") == 100_000
    for key in ("policy_kwargs", "replay_buffer_kwargs", "normalize"):  # rl-zoo3 evaluates these strings
        if isinstance(entry.get(key), str):
            entry[key] = eval(entry[key], {"__builtins__": {}, "dict": dict, "nn": nn})
    expected = {**HYPERPARAMS[algo], **params}
    activation = expected.get("policy_kwargs", {}).get("activation_fn")
    if activation is not None:
        names = {"tanh": nn.Tanh, "relu": nn.ReLU}
        expected["policy_kwargs"] = {**expected["policy_kwargs"], "activation_fn": names[activation]}
    assert entry.keys() == expected.keys()
    for key, value in expected.items():
        assert entry[key] == (pytest.approx(value) if isinstance(value, float) else value), key
