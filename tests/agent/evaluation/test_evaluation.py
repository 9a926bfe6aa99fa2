import dataclasses
import json
import os
import signal

import numpy as np
import pytest
from conftest import TINY_PLANNER, perturbed, shipped

from tradyn_agent.evaluation.protocols import (
    compare_energies,
    evaluate_planning,
    evaluate_prediction,
    failure_counts,
    make_env,
    make_tasks,
    model_fingerprint,
    oracle_factory,
    ratio_of_means_ci,
    record_calibration,
    run_planning,
    summarize_planning,
)


def test_tasks_follow_the_protocol():
    ts = make_tasks(8, seed=1)
    for t in ts.tasks:
        assert 50 <= t.terrain_index < 100
        assert np.all((t.state[:2] >= 0.1) & (t.state[:2] < 0.9)) and t.state[2] == 0
        assert np.all((t.goal >= 0.1) & (t.goal < 0.9))
    o, a, n = ts.calibration
    assert o.shape == (8, 10, 10) and a.shape == (8, 10, 2)
    np.testing.assert_allclose(o[:, 0, :2], np.stack([t.state[:2] for t in ts.tasks]), atol=1e-6)
    again = make_tasks(8, seed=1)
    assert np.array_equal(again.calibration[0], o)


def test_record_calibration_puts_the_env_back():
    env = make_env(3)
    obs, _ = env.reset(seed=2)
    starts = env.states.copy()
    actions = np.full((3, 4, 2), 0.5, dtype=np.float32)
    o, a, n = record_calibration(env, obs, actions)
    assert o.shape == n.shape == (3, 4, 10) and a is actions
    np.testing.assert_array_equal(o[:, 0], obs)
    np.testing.assert_array_equal(o[:, 1:], n[:, :-1])  # consecutive transitions
    assert np.linalg.norm(n[:, -1, :2] - obs[:, :2], axis=1).min() > 0  # the robots moved ...
    np.testing.assert_array_equal(env.states, starts)  # ... and are back at their starts
    assert not env.steps.any()
    env.step(actions[:, 0])
    with pytest.raises(ValueError, match="right after reset"):
        record_calibration(env, obs, actions)


def test_run_planning_records_the_executed_actions():
    ts = make_tasks(3, seed=4)
    r = run_planning(oracle_factory(TINY_PLANNER, 0), ts, calibrate=False, episode_steps=4, progress=False)
    assert r["actions"].shape == (3, 4, 2) and r["positions"].shape == (3, 5, 2)
    assert np.all(np.abs(r["actions"]) <= 1)
    np.testing.assert_allclose(r["energy"], (r["actions"][..., 0].astype(np.float64) ** 2).sum(1), rtol=1e-5)


def test_failure_counts_and_comparison():
    d = np.array([0.001, 0.02, 0.07, 0.2])
    assert failure_counts(d) == {"10cm": 1, "5cm": 2, "1cm": 3}
    rng = np.random.default_rng(0)
    e_a = rng.uniform(1, 2, 40)
    cmp = compare_energies({"a": e_a, "b": e_a + 0.5}, np.ones(40, bool))
    assert cmp["a"]["b"]["p_less"] < 0.05 and cmp["b"]["a"]["p_less"] > 0.5
    assert cmp["a"]["b"]["median"] == pytest.approx(-0.5)


def test_planning_protocol_is_resumable(tmp_path):
    models = {"lookup": [shipped("tradyn")], "no-lookup": [shipped("tradyn-no-lookup")]}
    s = evaluate_planning(models, tmp_path, n_tasks=2, preset=TINY_PLANNER, progress=False)
    assert set(s["variants"]) == {"-T-C", "-T+C", "+T-C", "+T+C", "oracle"}
    assert (tmp_path / "planning.csv").exists() and (tmp_path / "planning_trajectories.png").exists()
    mtimes = {p.name: p.stat().st_mtime for p in (tmp_path / "runs").iterdir()}
    s2 = evaluate_planning(models, tmp_path, n_tasks=2, preset=TINY_PLANNER, progress=False)
    assert {p.name: p.stat().st_mtime for p in (tmp_path / "runs").iterdir()} == mtimes
    assert s2["variants"] == json.loads((tmp_path / "planning.json").read_text())["variants"]
    # A stored run made with another preset is an error, not a silent reuse.
    other = dataclasses.replace(TINY_PLANNER, population=TINY_PLANNER.population + 1)
    with pytest.raises(ValueError, match="another model, preset"):
        evaluate_planning(models, tmp_path, n_tasks=2, preset=other, progress=False)


def test_planning_variants_subset_shares_a_folder(tmp_path):
    models = {"lookup": [shipped("tradyn")], "no-lookup": [shipped("tradyn-no-lookup")]}
    kw = dict(n_tasks=2, preset=TINY_PLANNER, progress=False)
    s = evaluate_planning(models, tmp_path, variants=["+T+C"], **kw)
    assert set(s["variants"]) == {"+T+C"}
    s = evaluate_planning(models, tmp_path, variants=["oracle", "-T-C"], **kw)
    assert set(s["variants"]) == {"+T+C", "-T-C", "oracle"}
    with pytest.raises(ValueError, match="unknown variants"):
        evaluate_planning(models, tmp_path, variants=["+T"], **kw)


def test_planning_with_an_ensemble(tmp_path):
    base = shipped("tradyn")
    ensemble = [base, perturbed(base, seed=1), perturbed(base, seed=2)]
    kw = dict(n_tasks=2, preset=TINY_PLANNER, progress=False, variants=["+T+C"])
    s = evaluate_planning({"lookup": [ensemble]}, tmp_path, **kw)
    assert s["variants"]["+T+C"]["runs"] == 2
    assert model_fingerprint(ensemble) != model_fingerprint(ensemble[::-1]) != model_fingerprint(ensemble[0])
    # the stored run belongs to the ensemble: the single model may not reuse it
    with pytest.raises(ValueError, match="another model"):
        evaluate_planning({"lookup": [ensemble[0]]}, tmp_path, **kw)
    # nor the ensemble's pessimistic cost, which is recorded with its runs
    with pytest.raises(ValueError, match="another model"):
        evaluate_planning({"lookup": [ensemble]}, tmp_path, ensemble_std_weight=1.0, **kw)
    s = evaluate_planning({"lookup": [ensemble]}, tmp_path / "pessimistic", ensemble_std_weight=1.0, **kw)
    assert s["provenance"]["ensemble_std_weight"] == 1.0 and s["variants"]["+T+C"]["runs"] == 2
    with pytest.raises(ValueError, match="ensemble_std_weight must be finite and >= 0, got -1"):
        evaluate_planning({"lookup": [ensemble]}, tmp_path / "bad", ensemble_std_weight=-1, **kw)


def test_prediction_protocol(tmp_path):
    models = {"lookup": [shipped("tradyn")], "no-lookup": [shipped("tradyn-no-lookup")]}
    s = evaluate_prediction(models, tmp_path, n_tasks=4, horizon=12)
    assert set(s) == {"-T-C", "-T+C", "+T-C", "+T+C"}
    assert (tmp_path / "prediction.png").exists() and (tmp_path / "prediction.csv").exists()


def test_prediction_over_model_seeds_gives_the_seeds_range(tmp_path):
    base = shipped("tradyn")
    one = evaluate_prediction({"lookup": [base]}, tmp_path / "one", n_tasks=3, horizon=12)
    other = evaluate_prediction({"lookup": [perturbed(base, seed=1)]}, tmp_path / "other", n_tasks=3, horizon=12)
    both = evaluate_prediction({"lookup": [base, perturbed(base, seed=1)]}, tmp_path / "both", n_tasks=3, horizon=12)
    assert "range_over_seeds" not in one["+T+C"]
    assert both["+T+C"]["seeds"] == 2
    for key, (low, high) in both["+T+C"]["range_over_seeds"].items():
        seeds = sorted([one["+T+C"][key], other["+T+C"][key]])
        np.testing.assert_allclose([low, high], seeds, rtol=1e-6)
        np.testing.assert_allclose(both["+T+C"][key], np.mean(seeds), rtol=1e-6)  # the mean over the seeds
    stored = json.loads((tmp_path / "both" / "prediction.json").read_text())
    assert stored["+T-C"]["range_over_seeds"] == both["+T-C"]["range_over_seeds"]


def _runs(rng: np.random.Generator, n: int, solved: float) -> dict:
    return {
        "final_distance": np.where(rng.random(n) < solved, 0.01, 0.2),
        "energy": rng.uniform(0.2, 1.5, n),
        "returns": rng.normal(9.0, 1.0, n),
        "positions": rng.uniform(0, 1, (n, 51, 2)),  # only drawn
        "seconds": 1.0,
        "evaluations_per_step": 5.0,
    }


def test_planning_summary_over_model_seeds(tmp_path):
    """750-run tables: failures pooled, a row per seed, the energy comparison on per-task means over
    the seeds, and the oracle ratio pooled (two-level bootstrap) and per seed."""
    rng = np.random.default_rng(3)
    n = 40
    taskset = make_tasks(n, seed=0)
    results = {(v, i): _runs(rng, n, 0.9) for v in ("-T-C", "+T+C") for i in range(3)}
    results[("oracle", 0)] = _runs(rng, n, 0.95)
    s = summarize_planning(results, tmp_path, taskset, {"x": 1})
    mpc = s["variants"]["+T+C"]
    assert mpc["runs"] == 3 * n and [r["model_seed"] for r in mpc["per_seed"]] == [0, 1, 2]
    for k in ("10cm", "5cm", "1cm"):
        assert mpc["failures"][k] == sum(r["failures"][k] for r in mpc["per_seed"])
    d = {v: np.stack([results[(v, i)]["final_distance"] for i in range(3)]) for v in ("-T-C", "+T+C")}
    e = {v: np.stack([results[(v, i)]["energy"] for i in range(3)]) for v in ("-T-C", "+T+C")}
    solved = (d["-T-C"] <= 0.05).all(0) & (d["+T+C"] <= 0.05).all(0)
    assert s["solved_by_all"] == solved.sum()
    assert s["comparison"] == compare_energies({v: e[v].mean(0) for v in e}, solved)
    oracle = results[("oracle", 0)]
    both = (d["+T+C"] <= 0.05).all(0) & (oracle["final_distance"] <= 0.05)
    pooled = s["energy_vs_oracle_+T+C"]
    assert pooled["n_tasks"] == both.sum()
    assert pooled["ratio"] == pytest.approx(e["+T+C"][:, both].mean() / oracle["energy"][both].mean())
    assert pooled["ci95"][0] < pooled["ratio"] < pooled["ci95"][1]
    for i, row in enumerate(pooled["per_seed"]):
        own = (d["+T+C"][i] <= 0.05) & (oracle["final_distance"] <= 0.05)
        assert row["n_tasks"] == own.sum()
        assert row["ratio"] == pytest.approx(e["+T+C"][i, own].mean() / oracle["energy"][own].mean())


def test_ratio_of_means_ci_over_tasks_and_seeds():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(1, 2, 30), rng.uniform(1, 2, 30)
    assert ratio_of_means_ci(a, b) == ratio_of_means_ci(a[None], b)  # one seed: the tasks' bootstrap
    seeds = np.stack([a, a * 1.5, a * 0.7])
    ratio, low, high = ratio_of_means_ci(seeds, b)
    assert ratio == pytest.approx(seeds.mean() / b.mean())
    _, low_one, high_one = ratio_of_means_ci(seeds.mean(0), b)
    assert high - low > high_one - low_one  # the seeds' spread widens the interval
    with pytest.raises(ValueError, match=r"a and b must be \(n,\) or \(seeds, n\).*\(3, 29\) and \(30,\)"):
        ratio_of_means_ci(seeds[:, 1:], b)


def test_ratio_of_means_ci_with_seeds_of_the_reference():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(1, 2, 30), rng.uniform(1, 2, 30)
    assert ratio_of_means_ci(a, b[None]) == ratio_of_means_ci(a, b)  # one reference seed: as a 1-d b
    ref = np.stack([b, b * 1.4, b * 0.8])
    ratio, low, high = ratio_of_means_ci(a, ref)
    assert ratio == pytest.approx(a.mean() / ref.mean())
    _, low_one, high_one = ratio_of_means_ci(a, ref.mean(0))
    assert high - low > high_one - low_one  # the reference's seeds widen the interval too
    # both with seeds: the inverse of the swapped ratio, its interval within the resampling noise
    swapped = ratio_of_means_ci(ref, np.stack([a, a * 1.1]))
    both = ratio_of_means_ci(np.stack([a, a * 1.1]), ref)
    assert both[0] == pytest.approx(1 / swapped[0])
    assert both[1] == pytest.approx(1 / swapped[2], rel=0.05) and both[2] == pytest.approx(1 / swapped[1], rel=0.05)
    with pytest.raises(ValueError, match=r"\(30,\) and \(1, 2, 30\)"):
        ratio_of_means_ci(a, ref[None, :2])


def test_interrupted_planning_keeps_the_finished_runs(tmp_path, monkeypatch):
    from tradyn_agent.infra.interrupts import JobInterrupted
    from tradyn_agent.planning.policy import OraclePolicy

    models = {"lookup": [shipped("tradyn")]}
    kw = dict(n_tasks=2, preset=TINY_PLANNER, progress=False, variants=["+T+C", "oracle"])
    calls = []
    predict = OraclePolicy.predict

    def predict_then_sigint(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return predict(self, *args, **kwargs)

    monkeypatch.setattr(OraclePolicy, "predict", predict_then_sigint)
    with pytest.raises(JobInterrupted) as exc:
        evaluate_planning(models, tmp_path, **kw)
    assert exc.value.exit_code == 130
    # of the two runs asked for (+T+C and the oracle), not of the three variants of one lookup model
    assert "oracle seed 0 stopped at control step 3 of 50 (run dropped); 1 of 2 runs stored" in exc.value.message
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["+T+C_seed0.npz"]
    kept = (tmp_path / "runs" / "+T+C_seed0.npz").stat().st_mtime
    monkeypatch.setattr(OraclePolicy, "predict", predict)
    s = evaluate_planning(models, tmp_path, **kw)
    assert set(s["variants"]) == {"+T+C", "oracle"}
    assert s["provenance"]["tasks"]["n_tasks"] == 2 and s["provenance"]["models"]["lookup"][0]["name"] == "tradyn"
    assert (tmp_path / "runs" / "+T+C_seed0.npz").stat().st_mtime == kept


def test_ratio_of_means_ci_by_hand():
    from tradyn_agent.evaluation.protocols import ratio_of_means_ci

    ratio, low, high = ratio_of_means_ci(np.array([2.0, 4.0]), np.array([1.0, 1.0]))
    assert ratio == 3.0
    # resampling 2 tasks gives the ratios 2 (both task 0), 3 (one each) and 4 (both task 1), with
    # probabilities 1/4, 1/2, 1/4: the 2.5 % and 97.5 % quantiles are the extremes
    assert (low, high) == (2.0, 4.0)
    ratio, low, high = ratio_of_means_ci(np.full(5, 1.5), np.full(5, 1.0))
    assert ratio == low == high == 1.5
    with pytest.raises(ValueError, match="shapes"):
        ratio_of_means_ci(np.ones(3), np.ones(2))
