"""Planning costs: the reward cost equals the env's return, user costs, checks, and the paper default."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from tradyn_agent import MPCPolicy, OraclePolicy
from tradyn_agent.planning.costs import (
    PaperCost,
    RewardCost,
    evaluate_cost,
    goal_distances,
    reads_final_only,
    resolve_cost,
    throttle_energy,
)
from tradyn_agent.planning.optimizer import planning_cost
from tradyn_env import ENV_ID
from tradyn_env.vector import TerrainUnicycleVectorEnv

# The policies read the goal from the float32 observation: a goal that float32 holds exactly
# keeps that rounding out of a comparison at 1e-5 of returns close to 0.
TASK = {"state": [0.5, 0.5, 0.0, 0.3], "goal": [0.578125, 0.53125], "robot": (2.0, 700.0, 0.5)}
REWARD_OPTIONS = {
    "distance": {},
    "distance-weights-bonus": {"distance_weight": 2.0, "energy_weight": 0.1, "success_bonus": 1.0},
    "distance-terminate": {"terminate_on_success": True, "success_bonus": 0.5},
    "terminal": {"reward_mode": "terminal"},
    "terminal-bonus": {"reward_mode": "terminal", "success_bonus": 2.0},
    "terminal-terminate": {"reward_mode": "terminal", "terminate_on_success": True, "success_bonus": 1.0},
}


def plans(n: int, steps: int = 50) -> np.ndarray:
    """Action sequences (n, steps, 2): pushes of several strengths (some reach the goal) and random ones."""
    rng = np.random.default_rng(0)
    out = rng.uniform(-1, 1, (n, steps, 2))
    out[: n // 2, :, 0] = np.linspace(0.05, 0.6, n // 2)[:, None]
    out[: n // 2, :, 1] = 0.0
    return out.astype(np.float32).astype(np.float64)  # what the planner's float32 candidates hold


def env_returns(kwargs: dict, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Returns of ``actions`` (n, 50, 2) from TASK in the single env, and whether each reached the radius."""
    returns, reached = [], []
    for a in actions:
        env = gym.make(ENV_ID, terrain=3, **kwargs)
        env.reset(seed=0, options=TASK)
        total, hit = 0.0, False
        for u in a:
            _, r, term, trunc, info = env.step(u)
            total += r
            hit = hit or bool(info["is_success"])
            if term or trunc:
                break
        returns.append(total)
        reached.append(hit)
    return np.array(returns), np.array(reached)


@pytest.mark.parametrize("name", sorted(REWARD_OPTIONS))
def test_reward_cost_is_minus_the_single_envs_return(name):
    kwargs = REWARD_OPTIONS[name]
    actions = plans(8)
    expected, reached = env_returns(kwargs, actions)
    assert reached.any() and not reached.all()  # both branches of the success terms are exercised
    env = gym.make(ENV_ID, terrain=3, **kwargs)
    obs, _ = env.reset(seed=0, options=TASK)
    oracle = OraclePolicy.from_env(env, cost="reward")
    assert oracle.cost.settings() == {k: getattr(env.unwrapped.config, k) for k in oracle.cost.settings()}
    oracle.reset(1)
    objective = oracle._objective(np.array([0]), obs[None, :8], obs[None, 8:], 50)
    cost = objective(torch.as_tensor(actions[None], dtype=torch.float32))
    np.testing.assert_allclose(-cost[0].numpy(), expected, rtol=1e-5)


@pytest.mark.parametrize("name", sorted(REWARD_OPTIONS))
def test_reward_cost_is_minus_the_vector_envs_return(name):
    kwargs = REWARD_OPTIONS[name]
    actions = plans(6)
    n = len(actions)
    venv = TerrainUnicycleVectorEnv(num_envs=n, terrain=3, **kwargs)
    obs, _ = venv.reset(seed=0, options=TASK)
    total, done = np.zeros(n), np.zeros(n, dtype=bool)
    oracle = OraclePolicy.from_env(venv, cost="reward")
    oracle.reset(n)
    # each sub-env is one task with one candidate: its own plan
    objective = oracle._objective(np.arange(n), obs[:, :8], obs[:, 8:], 50)
    cost = objective(torch.as_tensor(actions[:, None], dtype=torch.float32))
    for t in range(50):
        _, r, term, trunc, _ = venv.step(actions[:, t])
        total += np.where(done, 0.0, r)
        done |= term | trunc
    np.testing.assert_allclose(-cost[:, 0].numpy(), total, rtol=1e-5)
    np.testing.assert_allclose(total, env_returns(kwargs, actions)[0], rtol=1e-9)


def test_terminal_reward_cost_reads_the_final_state_only_without_termination():
    assert RewardCost(reward_mode="terminal").final_only
    assert not RewardCost(reward_mode="terminal", terminate_on_success=True).final_only
    assert not RewardCost().final_only and reads_final_only(PaperCost())
    cost = RewardCost(reward_mode="terminal", success_bonus=1.0)
    actions = torch.rand(2, 5, 7, 2) * 2 - 1
    states = torch.rand(2, 5, 8, 4)
    goal = torch.rand(2, 2)
    final = cost(actions, states[:, :, [0, -1]], goal)
    full = RewardCost(reward_mode="terminal", success_bonus=1.0, terminate_on_success=False)
    full.final_only = False  # the step-by-step sum telescopes to the same return
    torch.testing.assert_close(final, full(actions, states, goal), rtol=1e-5, atol=1e-5)


def test_reward_cost_settings_and_mode_defaults():
    env = gym.make(ENV_ID, reward_mode="terminal", distance_weight=7.0)
    cost = RewardCost.from_env(env)
    assert cost.settings()["distance_weight"] == 7.0 and cost.settings()["reward_mode"] == "terminal"
    # switching the mode takes the new mode's default weights, not the old mode's values
    switched = RewardCost(env.unwrapped.config, reward_mode="distance")
    assert switched.settings()["distance_weight"] == 1.0
    with pytest.raises(ValueError, match="unknown reward settings.*'gamma'"):
        RewardCost(gamma=0.9)
    with pytest.raises(ValueError, match="reward_mode"):
        RewardCost(reward_mode="sparse")
    with pytest.raises(TypeError, match="EnvConfig"):
        RewardCost({"reward_mode": "terminal"})


def test_paper_cost_is_the_default_and_unchanged():
    actions = torch.rand(3, 9, 6, 2) * 2 - 1
    states = torch.rand(3, 9, 2, 4)
    goal = torch.rand(3, 2)
    torch.testing.assert_close(PaperCost()(actions, states, goal), planning_cost(actions, states[:, :, -1, :2], goal))
    members = torch.rand(2, 3, 9, 2, 4)
    torch.testing.assert_close(
        evaluate_cost(PaperCost(), actions, members, goal), planning_cost(actions, members[:, :, :, -1, :2], goal)
    )
    env = gym.make(ENV_ID, terrain="test")
    assert isinstance(MPCPolicy.from_pretrained(env).cost, PaperCost)
    assert isinstance(OraclePolicy.from_env(env).cost, PaperCost)


def test_pessimistic_ensemble_costs_add_the_members_spread():
    actions = torch.zeros(1, 3, 4, 2)
    goal = torch.zeros(1, 2)
    # two candidates with the same mean squared distance over the members (2): the first's members
    # agree (2, 2), the second's disagree (0, 4); a third is far for both (9, 9)
    members = torch.zeros(2, 1, 3, 2, 4)
    members[:, 0, 0, -1, :2] = 1.0
    members[1, 0, 1, -1, 0] = 2.0
    members[:, 0, 2, -1, 0] = 3.0
    mean = evaluate_cost(PaperCost(), actions, members, goal)
    torch.testing.assert_close(mean[0, 0], mean[0, 1])
    pessimistic = evaluate_cost(PaperCost(ensemble_std_weight=1.0), actions, members, goal)
    assert pessimistic[0, 1] > pessimistic[0, 0]
    # the reward cost: the members' mean return cost plus k times its spread
    reward = RewardCost(reward_mode="terminal", ensemble_std_weight=2.0)
    per_member = torch.stack([reward(actions, m, goal) for m in members])
    expected = per_member.mean(0) + 2.0 * per_member.std(0, correction=0)
    torch.testing.assert_close(evaluate_cost(reward, actions, members, goal), expected)
    plain = RewardCost(reward_mode="terminal")
    torch.testing.assert_close(evaluate_cost(plain, actions, members, goal), per_member.mean(0), rtol=0, atol=0)
    assert "ensemble_std_weight=2.0" in repr(reward) and repr(PaperCost(0.5)) == "PaperCost(ensemble_std_weight=0.5)"
    assert resolve_cost("paper", ensemble_std_weight=1.5).ensemble_std_weight == 1.5
    assert resolve_cost("reward", ensemble_std_weight=1.5).ensemble_std_weight == 1.5


@pytest.mark.parametrize(
    ("weight", "exc", "match"),
    [
        (-0.5, ValueError, "finite and >= 0, got -0.5"),
        (float("nan"), ValueError, "finite and >= 0, got nan"),
        (float("inf"), ValueError, "finite and >= 0, got inf"),
        ("1", TypeError, "real number >= 0, got '1'"),
        (True, TypeError, "real number >= 0, got True"),
    ],
)
def test_bad_ensemble_std_weights_are_refused(weight, exc, match):
    for make in (PaperCost, lambda k: RewardCost(ensemble_std_weight=k), lambda k: resolve_cost("paper", None, k)):
        with pytest.raises(exc, match=match):
            make(weight)


def test_a_callable_cost_takes_no_ensemble_std_weight():
    with pytest.raises(ValueError, match="ensemble_std_weight=1.0 applies to the named costs"):
        resolve_cost(lambda a, s, g: a.sum((-1, -2)), None, 1.0)


def test_a_user_costs_ensemble_value_is_the_members_mean():
    def arrive_early(actions, states, goal):
        return goal_distances(states, goal).sum(-1) + 0.1 * throttle_energy(actions)

    actions = torch.rand(2, 4, 5, 2)
    members = torch.rand(3, 2, 4, 6, 4)
    goal = torch.rand(2, 2)
    expected = torch.stack([arrive_early(actions, m, goal) for m in members]).mean(0)
    torch.testing.assert_close(evaluate_cost(arrive_early, actions, members, goal), expected)


def test_policies_pass_the_trajectory_to_a_user_cost():
    seen = {}

    def spy(actions, states, goal):
        seen["shapes"] = (tuple(actions.shape), tuple(states.shape), tuple(goal.shape))
        seen["start"] = states[:, :, 0].clone()
        return goal_distances(states, goal)[..., -1]

    env = gym.make(ENV_ID, terrain="test")
    obs, _ = env.reset(seed=1)
    policy = MPCPolicy.from_pretrained(env, preset="fast", cost=spy)
    policy.predict(obs)
    (t, c, h, _), states_shape, goal_shape = seen["shapes"]
    assert states_shape == (t, c, h + 1, 4) and goal_shape == (1, 2)
    x, y, v, cos, sin = obs[:5]
    expected_start = torch.tensor([x, y, v, np.arctan2(sin, cos)], dtype=torch.float32)
    torch.testing.assert_close(seen["start"][0, 0], expected_start)
    oracle = OraclePolicy.from_env(env, cost=spy)
    oracle.predict(obs)
    assert seen["shapes"][1][2] == seen["shapes"][0][2] + 1
    torch.testing.assert_close(seen["start"][0, 0].double(), torch.as_tensor(env.unwrapped.state).float().double())


@pytest.mark.parametrize(
    ("cost", "exc", "match"),
    [
        (lambda a, s, g: s[..., -1, 0].numpy(), TypeError, "must return a torch.Tensor.*ndarray"),
        (lambda a, s, g: s[..., -1, :2], ValueError, r"returned shape .*expected \(tasks, candidates\)"),
        (lambda a, s, g: s[..., -1, 0] * float("nan"), ValueError, "non-finite"),
        (lambda a, s, g: s[..., -1, 0] > 0.5, TypeError, "float tensor"),
    ],
)
def test_bad_user_costs_are_named_in_the_error(cost, exc, match):
    env = gym.make(ENV_ID, terrain="test")
    obs, _ = env.reset(seed=0)
    policy = OraclePolicy.from_env(env, cost=cost)
    with pytest.raises(exc, match=match) as info:
        policy.predict(obs)
    assert "cost" in str(info.value) and "lambda" in str(info.value)


def test_unknown_cost_names_list_the_choices():
    with pytest.raises(ValueError, match=r"unknown cost 'energy'; choose one of \['paper', 'reward'\]"):
        resolve_cost("energy")
    with pytest.raises(TypeError, match="cost must be one of"):
        resolve_cost(3)
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="unknown cost"):
        MPCPolicy.from_pretrained(env, cost="papr")
    with pytest.raises(ValueError, match="unknown cost"):
        OraclePolicy.from_env(env, cost="rewards")


def test_a_policy_without_a_preset_plans_with_its_costs_own():
    from tradyn_agent.configs import COST_PRESETS, PRESETS
    from tradyn_agent.planning.costs import RewardCost, default_preset
    from tradyn_agent.planning.policy import OraclePolicy

    assert COST_PRESETS == {"paper": "fast", "reward": "fast-reward"}
    assert PRESETS["fast-reward"] == dataclasses.replace(PRESETS["fast"], explore_beta=2.0)
    for cost, preset in [("paper", "fast"), ("reward", "fast-reward"), (RewardCost(), "fast-reward")]:
        assert default_preset(cost) == preset
        assert OraclePolicy(lambda: [], cost=cost).planner == PRESETS[preset]
    assert default_preset(lambda actions, states, goal: actions.sum((-1, -2))) == "fast"
    assert OraclePolicy(lambda: [], preset="paper", cost="reward").planner == PRESETS["paper"]  # a given one wins
