"""tradyn_env.benchmark: any policy on a named task set, scored as the env pays and as published."""

from __future__ import annotations

import copy
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from tradyn_env import ENV_ID
from tradyn_env.benchmark import SUCCESS_RADII_M, evaluate, make_env, normalized_score
from tradyn_env.published import check_published, load_published, load_references, published_rows
from tradyn_env.task import REWARD_MODES
from tradyn_env.tasks import draw_tasks, env_seed, single_task_options

ROOT = Path(__file__).resolve().parents[2]


def heuristic(obs: np.ndarray) -> np.ndarray:
    """Drive at the goal, with a throttle offset for the friction read from the map's colour; (n, 10) or (10,)."""
    obs = np.asarray(obs, dtype=np.float64)
    px, py, v, c, s, r, g, b, gx, gy = np.moveaxis(obs, -1, 0)
    err = np.arctan2(gy - py, gx - px) - np.arctan2(s, c)
    err = (err + np.pi) % (2 * np.pi) - np.pi
    mu = 0.1 + 9.9 * (r + g / 256 + b / 65536) ** 2
    v_goal = np.minimum(8 * np.hypot(gx - px, gy - py), 3.0) * np.maximum(np.cos(err), 0.0)
    throttle = np.where(v_goal > v, mu * 9.81 * 2.5 / 750, 0.0) + 0.2 * (v_goal - v)
    return np.stack([np.clip(throttle, -1, 1), np.clip(err / 0.5, -1, 1)], axis=-1)


class OneAtATime:
    """An SB3-style ``predict`` that takes one observation only."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        assert np.shape(observation) == (10,) and deterministic
        return heuristic(observation), state


class Batched(OneAtATime):
    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return heuristic(observation), state


def single_rollouts(policy, n, **kwargs):
    """Per task: final distance, energy, sum of rewards, steps, in the single env on the set's tasks."""
    out = []
    for k, task in enumerate(draw_tasks(n)):
        env = gym.make(ENV_ID, terrain="test", **kwargs)
        obs, info = env.reset(seed=env_seed("test", 0) + k, options=single_task_options(task))
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total, steps, done = total + reward, steps + 1, terminated or truncated
        out.append((info["distance"], info["throttle_energy"], total, steps))
    return [np.array(v) for v in zip(*out, strict=True)]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"action_noise": 0.05, "observation_noise": 0.02, "success_bonus": 2.0},
        {"reward_mode": "terminal", "distance_weight": 3.0, "success_bonus": 1.0},
    ],
)
def test_per_task_scores_and_returns_equal_what_the_single_env_pays(kwargs):
    res = evaluate(heuristic, n_tasks=12, reps=50, **kwargs)
    assert (res.steps == 50).all() and res.task_set == "test/0" and res.n_tasks == 12
    own = kwargs.get("reward_mode", "distance")
    for mode in REWARD_MODES:
        # the env's own weights for its own mode, the defaults of the other mode
        weights = {k: v for k, v in kwargs.items() if k != "distance_weight" or mode == own}
        distance, energy, total, steps = single_rollouts(heuristic, 12, **{**weights, "reward_mode": mode})
        np.testing.assert_array_equal(res.final_distance, distance)
        np.testing.assert_array_equal(res.energy, energy)
        np.testing.assert_allclose(res.returns[mode], total, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", REWARD_MODES)
def test_early_termination_ends_each_task_at_its_own_step(mode):
    kwargs = {"terminate_on_success": True, "success_radius": 0.1, "success_bonus": 1.0, "reward_mode": mode}
    res = evaluate(heuristic, n_tasks=10, reps=50, **kwargs)
    distance, energy, total, steps = single_rollouts(heuristic, 10, **kwargs)
    assert steps.min() < 50
    np.testing.assert_array_equal(res.steps, steps)
    np.testing.assert_array_equal(res.final_distance, distance)
    np.testing.assert_allclose(res.returns[mode], total, rtol=0, atol=1e-12)


def test_every_kind_of_policy_gives_the_same_scores():
    ref = evaluate(heuristic, n_tasks=6, reps=20)
    for policy in (lambda o: heuristic(o).tolist() if np.ndim(o) == 1 else np.ones(3), OneAtATime(), Batched()):
        res = evaluate(policy, n_tasks=6, reps=20)
        np.testing.assert_array_equal(res.final_distance, ref.final_distance)
        np.testing.assert_array_equal(res.energy, ref.energy)


def test_aggregates_are_bootstrap_intervals_over_tasks():
    res = evaluate(heuristic, n_tasks=30, reps=200)
    assert set(res.aggregates) == {
        *(f"success@{100 * r:.0f}cm" for r in SUCCESS_RADII_M),
        "energy",
        "final_distance",
        "return/distance",
        "return/terminal",
    }
    point, low, high = res.aggregates["energy"]["mean"]
    assert point == pytest.approx(res.energy.mean()) and low < point < high
    assert res.aggregates["success@5cm"]["mean"][0] == pytest.approx(res.success(0.05).mean())
    assert res.success(0.10).sum() >= res.success(0.05).sum() >= res.success(0.01).sum()
    assert "energy: iqm" in res.summary()


@pytest.mark.slow
def test_the_heuristic_on_the_published_test_set_and_its_row_beside_the_table():
    res = evaluate(heuristic)
    assert res.success(0.05).mean() > 0.85 and res.energy.mean() < 1.5
    text = res.report("heuristic")
    rows = published_rows()
    assert all(row in text for row in rows)
    (row,) = [line for line in text.splitlines() if line.startswith("| **heuristic**")]
    assert f"| {100 * res.success(0.05).mean():.1f} % [" in row
    mean_return = res.aggregates["return/terminal"]["mean"]
    assert f"| {mean_return[0]:.2f} [{mean_return[1]:.2f}, {mean_return[2]:.2f}] |" in row  # the objective's
    with pytest.raises(ValueError, match="reward weights"):
        evaluate(heuristic, reward_mode="terminal", energy_weight=1.0, reps=10).report()
    with pytest.raises(ValueError, match="without noise"):
        evaluate(heuristic, action_noise=0.1, reps=10).report()
    with pytest.raises(ValueError, match="150 tasks of test/0"):
        evaluate(heuristic, n_tasks=5, reps=10).report()


def test_the_packaged_table_is_the_published_one():
    docs = (ROOT / "docs" / "benchmarks.md").read_text()
    data = load_published()
    assert data["provenance"]["docs_line"] in docs.splitlines()
    for row in published_rows():
        assert row in docs.splitlines(), row
    assert [a["name"] for a in data["agents"]][-1] == "random" and data["reference"] == "MPC +T+C"


def test_published_data_without_returns_or_of_another_format_is_refused():
    data = copy.deepcopy(load_published())
    with pytest.raises(ValueError, match="of format 2"):
        check_published({**data, "format": 1})
    del data["agents"][0]["returns"]
    with pytest.raises(ValueError, match=r"returns must be \(runs, 150\), got shape \(\)"):
        check_published(data)


def test_a_policy_built_on_the_env():
    env = make_env(n_tasks=4)
    goals = []

    def reads_the_env(obs):
        goals.append(env.unwrapped.goals.copy())
        return heuristic(obs)

    res = evaluate(reads_the_env, n_tasks=4, env=env, reps=10)
    np.testing.assert_array_equal(goals[0], np.stack([t.goal for t in draw_tasks(4)]))
    assert res.n_tasks == 4


@pytest.mark.parametrize(
    ("call", "exc", "match"),
    [
        (lambda: evaluate(object(), n_tasks=2), TypeError, "policy must be a callable"),
        (lambda: evaluate(lambda o: np.zeros(3), n_tasks=2), ValueError, "shape \\(3,\\)"),
        (lambda: evaluate(heuristic, n_tasks=2, num_envs=3), ValueError, "num_envs"),
        (lambda: evaluate(heuristic, n_tasks=0), ValueError, "n_tasks"),
        (lambda: evaluate(heuristic, split="train"), ValueError, "'train'"),
        (lambda: evaluate(heuristic, n_tasks=2, env=make_env("tuning", 0, 2)), ValueError, "'test/0'"),
        (lambda: evaluate(heuristic, n_tasks=3, env=make_env(n_tasks=2)), ValueError, "2 sub-envs"),
        (lambda: evaluate(heuristic, n_tasks=2, env=make_env(n_tasks=2), action_noise=0.1), ValueError, "make_env"),
        (lambda: evaluate(heuristic, n_tasks=2, reps=3).success(0), ValueError, "radius_m"),
    ],
)
def test_bad_arguments_raise(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_normalized_score_is_0_for_random_and_100_for_the_oracle():
    refs = load_references()
    for name, sets in refs["sets"].items():
        split, seed = name.split("/")
        assert normalized_score(np.array(sets["random"]), split, int(seed)) == pytest.approx(0.0, abs=1e-9)
        assert normalized_score(np.array(sets["oracle"]), split, int(seed)) == pytest.approx(100.0)
        assert normalized_score(np.array(sets["oracle"][:10]), split, int(seed)) == pytest.approx(100.0)
    res = evaluate(heuristic, n_tasks=20, reps=10)  # a distance-mode env: its terminal returns score
    assert normalized_score(res) == normalized_score(res.returns["terminal"])


def test_normalized_score_refuses_other_weights_and_missing_references():
    refs = load_references()
    with pytest.raises(ValueError, match="reward settings"):
        normalized_score(evaluate(heuristic, n_tasks=3, reps=10, reward_mode="terminal", energy_weight=1.0))
    other = {**refs, "weights": {**refs["weights"], "distance_weight": 1.0}}
    with pytest.raises(ValueError, match="reward settings.*'distance_weight': 1.0"):
        normalized_score(np.zeros(3), data=other)
    with pytest.raises(ValueError, match="no \\['random', 'oracle'\\] reference returns for test/1"):
        normalized_score(np.zeros(3), "test", 1)
    with pytest.raises(ValueError, match="cover 150 tasks"):
        normalized_score(np.zeros(151))
    with pytest.raises(ValueError, match="ran on test/0"):
        normalized_score(evaluate(heuristic, n_tasks=3, reps=10), "tuning", 0)
    with pytest.raises(ValueError, match="shape"):
        normalized_score(np.zeros((2, 3)))


def test_sb3_evaluate_policy_on_an_env_playing_the_set_gives_the_benchmark_returns():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy

    n = 10
    returns, lengths = evaluate_policy(
        Batched(), gym.make(ENV_ID, task_set="test/0"), n_eval_episodes=n, return_episode_rewards=True, warn=False
    )
    res = evaluate(heuristic, n_tasks=n, reps=10)
    assert lengths == [50] * n
    np.testing.assert_allclose(returns, res.returns["distance"], rtol=1e-5)
