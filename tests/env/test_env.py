"""TerrainUnicycle-v0: API conformance, determinism, options, argument checks, info and rewards."""

from __future__ import annotations

import importlib
import inspect
import json
import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from PIL import Image

import tradyn_env
from tradyn_env import ENV_ID, GOAL_ENV_ID, MAX_EPISODE_STEPS, TEST_TERRAINS, TRAIN_TERRAINS, RobotParams, Terrain
from tradyn_env.env import TerrainUnicycleEnv, TerrainUnicycleGoalEnv
from tradyn_env.task import REWARD_DEFAULTS
from tradyn_env.terrain import builtin_terrain

CONFIGS = {  # env id, keyword arguments
    "default": (ENV_ID, {}),
    "goal": (GOAL_ENV_ID, {}),
    "noisy": (ENV_ID, {"action_noise": 0.1, "observation_noise": 0.05, "map_noise": 0.1, "terrain": 4}),
}


def rollout(env, seed, actions, options=None):
    """Run ``actions`` through ``env`` (resetting without a seed after an episode ends)."""
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, None, None, None, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, None, None, None, info))
    return out


def assert_same_rollouts(a, b):
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b, strict=True):
        if isinstance(o1, dict):
            assert o1.keys() == o2.keys()
            for k in o1:
                np.testing.assert_array_equal(o1[k], o2[k])
        else:
            np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        assert i1 == i2


# -- API conformance ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_gymnasium_env_checker_without_warnings(name):
    env_id, kwargs = CONFIGS[name]
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("cls", [TerrainUnicycleEnv, TerrainUnicycleGoalEnv])
def test_stable_baselines3_env_checker(cls):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(cls(), warn=True)


def test_compute_reward_is_a_plain_method_of_the_goal_env_only():
    # tools such as SB3 detect goal envs by hasattr(env, "compute_reward"): the flat env has none
    assert not hasattr(TerrainUnicycleEnv, "compute_reward") and not hasattr(TerrainUnicycleEnv(), "compute_reward")
    assert inspect.isfunction(TerrainUnicycleGoalEnv.__dict__["compute_reward"])
    env = gym.make(GOAL_ENV_ID)
    assert type(env.unwrapped) is TerrainUnicycleGoalEnv and isinstance(env.unwrapped, TerrainUnicycleEnv)
    assert env.spec.max_episode_steps == 50
    assert TerrainUnicycleGoalEnv.goal_conditioned and not TerrainUnicycleEnv.goal_conditioned
    with pytest.raises(TypeError, match="goal_conditioned"):  # the goal env has its own id, not a flag
        gym.make(ENV_ID, goal_conditioned=True)


def test_make_in_fresh_subprocess_without_prior_import():
    code = (
        "import json, sys\n"
        "import gymnasium as gym\n"
        "before = 'tradyn_env' in sys.modules\n"
        "env = gym.make('tradyn_env:TerrainUnicycle-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "print(json.dumps({'before': before, 'cls': type(env.unwrapped).__name__, 'shape': list(obs.shape),\n"
        "                  'max_steps': env.spec.max_episode_steps, 'reward': type(r).__name__}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"before": False, "cls": "TerrainUnicycleEnv", "shape": [10], "max_steps": 50, "reward": "float"}


def test_registration_and_reimport():
    assert ENV_ID == "TerrainUnicycle-v0" and MAX_EPISODE_STEPS == 50
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == 50
    assert spec.vector_entry_point == "tradyn_env.vector:TerrainUnicycleVectorEnv"
    importlib.reload(tradyn_env)  # registering twice is safe
    assert gym.spec(ENV_ID).entry_point == "tradyn_env.env:TerrainUnicycleEnv"


def test_spaces():
    env = TerrainUnicycleEnv()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    assert env.observation_space.shape == (10,) and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.observation_space.low, [0, 0, -5, -1, -1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(env.observation_space.high, [1, 1, 5, 1, 1, 1, 1, 1, 1, 1])
    gc = TerrainUnicycleGoalEnv()
    assert set(gc.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert gc.observation_space["observation"].shape == (8,)


# -- episodes and determinism ---------------------------------------------------------------------


def test_truncation_after_50_steps():
    env = gym.make(ENV_ID, terrain=2)
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, term, trunc, _ = env.step(np.array([0.2, 0.1], dtype=np.float32))
        assert term is False
        assert trunc is (t == 50)


def test_seeded_determinism():
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, size=(120, 2))
    a = rollout(gym.make(ENV_ID), 11, actions)
    b = rollout(gym.make(ENV_ID), 11, actions)
    assert_same_rollouts(a, b)
    c = rollout(gym.make(ENV_ID), 12, actions)
    assert not np.array_equal(a[0][0], c[0][0])
    # the same env re-seeded reproduces itself
    env = gym.make(ENV_ID)
    assert_same_rollouts(rollout(env, 11, actions), a)
    assert_same_rollouts(rollout(env, 11, actions), a)


def test_unseeded_resets_differ_and_start_distribution():
    env = TerrainUnicycleEnv(terrain=3)
    env.reset(seed=0)
    starts, goals, robots = [], [], []
    for _ in range(200):
        env.reset()
        starts.append(env.start)
        goals.append(env.goal)
        robots.append(env.robot.as_array())
    starts, goals, robots = np.array(starts), np.array(goals), np.array(robots)
    assert len({tuple(s) for s in starts}) == 200
    assert np.all(starts[:, :2] >= 0.1) and np.all(starts[:, :2] < 0.9)
    assert np.all(starts[:, 2] == 0.0)
    assert np.all(starts[:, 3] >= 0) and np.all(starts[:, 3] < 2 * math.pi)
    assert np.all(goals >= 0.1) and np.all(goals < 0.9)
    assert robots[:, 0].min() >= 1 and robots[:, 0].max() <= 4
    assert robots[:, 1].min() >= 500 and robots[:, 1].max() <= 1000
    assert robots[:, 2].min() >= math.pi / 8 and robots[:, 2].max() <= math.pi / 4
    assert env.terrain_index == 3


@pytest.mark.parametrize(("split", "indices"), [("train", TRAIN_TERRAINS), ("test", TEST_TERRAINS)])
def test_terrain_split_draws_layouts_from_the_split(split, indices):
    env = TerrainUnicycleEnv(terrain=split)
    env.reset(seed=1)
    seen = set()
    for _ in range(40):
        env.reset()
        assert env.terrain_index in indices
        assert env.terrain is builtin_terrain(env.terrain_index)
        seen.add(env.terrain_index)
    assert len(seen) > 18


def test_fixed_robot_and_custom_terrain():
    robot = RobotParams(2.0, 700.0, 0.5)
    custom = Terrain(np.full((4, 4, 3), 200, dtype=np.uint8), name="flat")
    env = TerrainUnicycleEnv(robot=robot, terrain=custom)
    for seed in range(3):
        env.reset(seed=seed)
        assert env.robot == robot
        assert env.terrain is custom and env.terrain_index is None
        _, _, _, _, info = env.step([1.0, 0.0])
        assert info["friction"] == custom.friction[0, 0]


# -- reset options --------------------------------------------------------------------------------


def test_reset_options_are_honoured():
    env = gym.make(ENV_ID)
    robot = RobotParams(3.0, 555.0, 0.6)
    custom = Terrain(np.full((5, 5, 3), 30, dtype=np.uint8))
    state = np.array([0.25, 0.75, 1.5, 2.0])
    obs, info = env.reset(seed=0, options={"state": state, "goal": [0.9, 0.1], "robot": robot, "terrain": 17})
    base = env.unwrapped
    np.testing.assert_array_equal(base.state, state)
    np.testing.assert_array_equal(base.start, state)
    np.testing.assert_array_equal(base.goal, [0.9, 0.1])
    assert base.robot == robot
    assert base.terrain is builtin_terrain(17) and base.terrain_index == 17
    np.testing.assert_array_equal(obs[8:], np.float32([0.9, 0.1]))
    assert obs[2] == np.float32(1.5)
    assert info["distance"] == pytest.approx(math.hypot(0.25 - 0.9, 0.75 - 0.1), abs=1e-15)
    assert info["friction"] == builtin_terrain(17).friction_at(state[:2])
    env.reset(options={"terrain": custom})
    assert base.terrain is custom and base.terrain_index is None


def test_reset_options_do_not_change_the_random_stream():
    env = TerrainUnicycleEnv()
    env.reset(seed=5)
    start, goal, robot, index = env.start, env.goal, env.robot, env.terrain_index
    env.reset(seed=5, options={"goal": [0.5, 0.5]})
    np.testing.assert_array_equal(env.start, start)
    assert env.robot == robot and env.terrain_index == index
    np.testing.assert_array_equal(env.goal, [0.5, 0.5])
    env.reset(seed=5, options={"state": [0.5, 0.5, 0.0, 0.0], "robot": RobotParams(1, 600, 0.5)})
    np.testing.assert_array_equal(env.goal, goal)


@pytest.mark.parametrize(
    ("options", "exc", "match"),
    [
        ({"stat": [0.5, 0.5, 0, 0]}, ValueError, "unknown reset option"),
        ({"seed": 3}, ValueError, "unknown reset option"),
        ({"state": [0.5, 0.5, 0]}, ValueError, "state"),
        ({"state": [0.5, 0.5, 0, math.nan]}, ValueError, "state"),
        ({"state": [1.5, 0.5, 0, 0]}, ValueError, "state"),
        ({"state": [0.5, 0.5, 6.0, 0]}, ValueError, "state"),
        ({"goal": [0.5]}, ValueError, "goal"),
        ({"goal": [0.5, -0.1]}, ValueError, "goal"),
        ({"goal": [0.5, math.inf]}, ValueError, "goal"),
        ({"robot": (1.0, 600.0)}, ValueError, "robot"),
        ({"robot": {"mass": 1.0}}, ValueError, "k_throttle"),
        ({"robot": "heavy"}, TypeError, "RobotParams"),
        ({"robot": None}, TypeError, "robot"),
        ({"terrain": 100}, ValueError, "terrain"),
        ({"terrain": "train"}, ValueError, "not allowed in reset options"),
        ({"terrain": 2.0}, TypeError, "terrain"),
        ({"terrain": "nowhere/missing.png"}, FileNotFoundError, "not found"),
    ],
)
def test_bad_reset_options_raise(options, exc, match):
    env = TerrainUnicycleEnv()
    with pytest.raises(exc, match=match):
        env.reset(seed=0, options=options)
    with pytest.raises(TypeError, match="options"):
        env.reset(options=[("goal", [0.5, 0.5])])


# -- constructor arguments ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"integrator": "euler"}, ValueError, "integrator"),
        ({"terrain": "valid"}, ValueError, "terrain"),
        ({"terrain": 100}, ValueError, "terrain"),
        ({"terrain": -1}, ValueError, "terrain"),
        ({"terrain": 1.5}, TypeError, "terrain"),
        ({"terrain": True}, TypeError, "terrain"),
        ({"success_radius": -0.1}, ValueError, "success_radius"),
        ({"success_radius": 0.0}, ValueError, "success_radius"),
        ({"success_radius": math.nan}, ValueError, "success_radius"),
        ({"render_mode": "human"}, ValueError, "render_mode"),
        ({"render_mode": "ansi"}, ValueError, "render_mode"),
        ({"robot": (1.0, 600.0)}, ValueError, "mass, k_throttle, k_steer"),
        ({"robot": {"mass": 1.0, "k_throttle": 600.0, "steer": 0.5}}, ValueError, "RobotParams"),
        ({"robot": 3.0}, TypeError, "RobotParams"),
        ({"robot": (1.0, -600.0, 0.5)}, ValueError, "k_throttle"),
        ({"terrain": "nowhere/map.png"}, FileNotFoundError, "not found"),
        ({"goal_conditioned": 1}, TypeError, "goal_conditioned"),
        ({"terminate_on_success": "yes"}, TypeError, "terminate_on_success"),
        ({"energy_weight": -1.0}, ValueError, "energy_weight"),
        ({"distance_weight": math.inf}, ValueError, "distance_weight"),
        ({"success_bonus": "1"}, TypeError, "success_bonus"),
        ({"action_noise": -0.1}, ValueError, "action_noise"),
        ({"observation_noise": math.nan}, ValueError, "observation_noise"),
        ({"map_noise": -1}, ValueError, "map_noise"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        TerrainUnicycleEnv(**kwargs)


# -- step -----------------------------------------------------------------------------------------


def test_step_before_reset_raises():
    env = TerrainUnicycleEnv()
    with pytest.raises(ResetNeeded):
        env.step([0.0, 0.0])
    for attr in ("state", "goal", "robot", "terrain", "terrain_index", "agent_terrain", "start"):
        with pytest.raises(ResetNeeded):
            getattr(env, attr)
    with pytest.raises(ResetNeeded):
        gym.make(ENV_ID).step(np.zeros(2, dtype=np.float32))


@pytest.mark.parametrize(
    "action",
    [[math.nan, 0.0], [0.0, math.inf], [-math.inf, 0.0], [0.0, 0.0, 0.0], [[0.0, 0.0]], 0.5, [], np.zeros((2, 1))],
)
def test_bad_actions_raise(action):
    env = TerrainUnicycleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_accepted_action_types():
    env = TerrainUnicycleEnv(terrain=1)
    env.reset(seed=0)
    for action in ([0.1, 0.2], (0.1, -0.2), np.array([0.3, 0.0], dtype=np.float32), np.array([5, -7]), [1e300, 0]):
        obs, reward, *_ = env.step(action)
        assert env.observation_space.contains(obs) and math.isfinite(reward)


def test_step_return_types():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert obs.dtype == np.float32 and obs.shape == (10,)
    assert sorted(info) == ["distance", "friction", "is_success", "throttle_energy"]
    # numpy scalars (a dtype for readers such as TorchRL's); the floats are also Python floats
    assert type(info["distance"]) is np.float64 and type(info["throttle_energy"]) is np.float64
    assert type(info["friction"]) is np.float64
    # a 0-d bool array: Gymnasium's vector info merge batches it into a bool array
    assert (
        type(info["is_success"]) is np.ndarray and info["is_success"].shape == () and info["is_success"].dtype == bool
    )
    _, reset_info = env.reset(seed=1)
    assert {type(v) for v in reset_info.values()} == {np.float64, np.ndarray}
    goal_env = gym.make(GOAL_ENV_ID)
    goal_env.reset(seed=0)
    assert type(goal_env.step([0.5, 0.0])[4]["throttle"]) is np.float64


def test_info_and_reward_values():
    env = gym.make(ENV_ID, terrain=8)
    obs, info = env.reset(seed=3)
    base = env.unwrapped
    assert info["throttle_energy"] == 0.0
    rng = np.random.default_rng(1)
    energy = 0.0
    for t in range(50):
        action = rng.uniform(-1.5, 1.5, size=2)  # also outside the action bounds
        obs, reward, term, trunc, info = env.step(action)
        state = base.state
        u = float(np.clip(action[0], -1, 1))
        energy += u * u
        d = math.hypot(state[0] - base.goal[0], state[1] - base.goal[1])
        assert info["distance"] == pytest.approx(d, rel=1e-15, abs=1e-15)
        assert info["throttle_energy"] == pytest.approx(energy, rel=1e-12)
        assert info["is_success"] == (d < 0.05)
        assert info["friction"] == base.terrain.friction_at(state[:2])
        assert reward == pytest.approx(-d - 0.5 * u * u, rel=1e-12, abs=1e-15)
        assert trunc is (t == 49) and term is False
    assert energy > 10  # clipped throttles contributed


def test_observation_layout():
    env = gym.make(ENV_ID, terrain="test")
    rng = np.random.default_rng(2)
    obs, _ = env.reset(seed=4)
    base = env.unwrapped
    for _ in range(60):
        px, py, v, phi = base.state
        feat = base.agent_terrain.feature_at(np.array([px, py]))
        expected = np.array([px, py, v, np.cos(phi), np.sin(phi), *feat, *base.goal], dtype=np.float32)
        np.testing.assert_array_equal(obs, expected)
        assert env.observation_space.contains(obs)
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, size=2))
        if term or trunc:
            obs, _ = env.reset()


def test_reward_weights_and_success_bonus():
    opts = {"state": [0.5, 0.5, 0.0, 0.0], "goal": [0.52, 0.5]}
    env = TerrainUnicycleEnv(terrain=0, distance_weight=2.0, energy_weight=0.25, success_bonus=3.0)
    env.reset(seed=0, options=opts)
    _, reward, term, _, info = env.step([0.0, 0.0])  # at rest, no throttle: stays put
    assert info["distance"] == pytest.approx(0.02)
    assert info["is_success"] and term is False
    assert reward == pytest.approx(-2.0 * 0.02 + 3.0)
    env.reset(seed=0, options={**opts, "goal": [0.9, 0.5]})
    _, reward, _, _, info = env.step([0.5, 0.0])
    assert reward == pytest.approx(-2.0 * info["distance"] - 0.25 * 0.25)


@pytest.mark.parametrize("bonus", [0.0, 2.0])
def test_terminal_reward_mode_pays_the_decrease_of_the_distance(bonus):
    env = gym.make(ENV_ID, terrain=4, reward_mode="terminal", success_bonus=bonus, success_radius=0.3)
    cfg = env.unwrapped.config
    assert (cfg.distance_weight, cfg.energy_weight) == (
        REWARD_DEFAULTS["terminal"]["distance_weight"],
        REWARD_DEFAULTS["terminal"]["energy_weight"],
    )
    _, info = env.reset(seed=2, options={"state": [0.5, 0.5, 0.0, 0.0], "goal": [0.6, 0.5]})
    d0, total, rewards = float(info["distance"]), 0.0, []
    rng = np.random.default_rng(0)
    for t in range(50):
        previous = float(info["distance"])
        a = np.array([rng.uniform(0, 0.4), 0.0])
        _, reward, term, trunc, info = env.step(a)
        bonus_now = bonus * (t == 49 and info["distance"] < 0.3)
        expected = cfg.distance_weight * (previous - info["distance"]) - cfg.energy_weight * a[0] ** 2 + bonus_now
        assert reward == pytest.approx(expected, rel=1e-12, abs=1e-12)
        rewards.append(reward)
        total += reward
    assert trunc and not term
    final = float(info["distance"])
    telescoped = cfg.distance_weight * (d0 - final) - cfg.energy_weight * float(info["throttle_energy"])
    assert total == pytest.approx(telescoped + bonus * (final < 0.3), rel=1e-9)


def test_reward_mode_and_weights_are_checked():
    with pytest.raises(ValueError, match="reward_mode.*'final'"):
        TerrainUnicycleEnv(reward_mode="final")
    with pytest.raises(TypeError, match="distance_weight"):
        TerrainUnicycleEnv(reward_mode="terminal", distance_weight="20")
    env = TerrainUnicycleEnv(reward_mode="terminal", distance_weight=3.0)
    assert (env.config.distance_weight, env.config.energy_weight) == (3.0, REWARD_DEFAULTS["terminal"]["energy_weight"])
    assert TerrainUnicycleEnv().config.distance_weight == REWARD_DEFAULTS["distance"]["distance_weight"] == 1.0


def test_terminate_on_success():
    opts = {"state": [0.5, 0.5, 0.0, 0.0], "goal": [0.51, 0.5]}
    env = TerrainUnicycleEnv(terminate_on_success=True)
    env.reset(seed=0, options=opts)
    _, _, term, trunc, info = env.step([0.0, 0.0])
    assert term is True and trunc is False and info["is_success"] == np.True_
    with pytest.raises(ResetNeeded):
        env.step([0.0, 0.0])
    env.reset(seed=0, options={**opts, "goal": [0.9, 0.9]})
    _, _, term, _, info = env.step([0.0, 0.0])
    assert term is False and info["is_success"] == np.False_
    # not terminated by default, even at the goal
    env = TerrainUnicycleEnv()
    env.reset(seed=0, options=opts)
    assert env.step([0.0, 0.0])[2] is False


# -- goal-conditioned -----------------------------------------------------------------------------


def test_goal_conditioned_observation_and_compute_reward():
    env = gym.make(GOAL_ENV_ID, terrain=6)
    flat_env = gym.make(ENV_ID, terrain=6)
    obs, info = env.reset(seed=9)
    flat, _ = flat_env.reset(seed=9)
    base = env.unwrapped
    rng = np.random.default_rng(3)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(30):
        np.testing.assert_array_equal(obs["observation"], flat[:8])
        np.testing.assert_array_equal(obs["achieved_goal"], flat[:2])
        np.testing.assert_array_equal(obs["desired_goal"], flat[8:])
        a = rng.uniform(-1.3, 1.3, size=2)
        obs, reward, _, _, info = env.step(a)
        flat, flat_reward, _, _, _ = flat_env.step(a)
        assert info["throttle"] == float(np.clip(a[0], -1, 1))
        # the step reward is what HER recomputes from the stored observation
        assert base.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
        assert reward == pytest.approx(flat_reward, abs=1e-6)  # float32 goals only
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    achieved, desired = np.array(achieved), np.array(desired)
    batch = base.compute_reward(achieved, desired, np.array(infos))
    assert batch.shape == (30,)
    np.testing.assert_array_equal(batch, rewards)
    # relabelled goals, nested batch shape, dict info
    relabel = base.compute_reward(achieved.reshape(5, 6, 2), achieved[::-1].reshape(5, 6, 2), {"throttle": 0.0})
    assert relabel.shape == (5, 6)
    a64 = achieved.astype(np.float64)
    d = np.linalg.norm(a64.reshape(5, 6, 2) - a64[::-1].reshape(5, 6, 2), axis=-1)
    np.testing.assert_allclose(relabel, -d, rtol=1e-12, atol=1e-15)
    assert base.compute_reward(desired[0], desired[0], {})[()] == 0.0


@pytest.mark.parametrize("terminate", [False, True])
def test_goal_env_compute_reward_follows_the_terminal_mode(terminate):
    kwargs = {"reward_mode": "terminal", "success_bonus": 1.5, "success_radius": 0.3, "terminate_on_success": terminate}
    env = gym.make(GOAL_ENV_ID, terrain=6, **kwargs)
    base, cfg = env.unwrapped, env.unwrapped.config
    obs, info = env.reset(seed=9, options={"state": [0.5, 0.5, 0.0, 0.0], "goal": [0.75, 0.5]})
    np.testing.assert_array_equal(info["previous_achieved_goal"], obs["achieved_goal"])
    achieved, desired, infos, rewards = [], [], [], []
    rng = np.random.default_rng(1)
    for _ in range(50):
        previous = obs["achieved_goal"]
        obs, reward, term, trunc, info = env.step(np.array([rng.uniform(0.0, 0.3), 0.0]))
        np.testing.assert_array_equal(info["previous_achieved_goal"], previous)
        assert bool(info["last_step"]) == (term or trunc)
        # the step reward is what HER recomputes from the stored transition
        assert base.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        if term or trunc:
            break
    assert bool(infos[-1]["last_step"]) and (term if terminate else trunc)
    achieved, desired = np.array(achieved), np.array(desired)
    np.testing.assert_array_equal(base.compute_reward(achieved, desired, np.array(infos)), rewards)
    # relabelled goals get what the env would have paid for them
    goal = np.broadcast_to(achieved[-1], achieved.shape)
    relabel = base.compute_reward(achieved, goal, np.array(infos))
    before = np.array([i["previous_achieved_goal"] for i in infos], np.float64)
    d_before = np.linalg.norm(before - goal, axis=-1)
    d_after = np.linalg.norm(achieved.astype(np.float64) - goal, axis=-1)
    u = np.array([i["throttle"] for i in infos])
    last = np.array([bool(i["last_step"]) for i in infos])
    expected = cfg.distance_weight * (d_before - d_after) - cfg.energy_weight * u**2 + 1.5 * (last & (d_after < 0.3))
    np.testing.assert_allclose(relabel, expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="previous_achieved_goal"):
        base.compute_reward(achieved, desired, {"throttle": 0.0})
    # a batch of infos in a (1, n) shape, some without a throttle (0), is what each info gives alone
    n = len(infos)
    mixed = [dict(i) for i in infos]
    for i in mixed[::2]:
        del i["throttle"]
    grid = np.empty((1, n), dtype=object)
    grid[0, :] = mixed
    one_by_one = [base.compute_reward(a, g, i) for a, g, i in zip(achieved, goal, mixed, strict=True)]
    batched = base.compute_reward(achieved[None], goal[None], grid)
    assert batched.shape == (1, n)
    np.testing.assert_array_equal(batched[0], np.ravel(one_by_one))


def test_rk45_integrator_env_is_close_to_exact():
    opts = {"state": [0.5, 0.5, 2.0, 0.0], "robot": RobotParams(2.0, 700.0, 0.5), "goal": [0.8, 0.8]}
    exact, rk = TerrainUnicycleEnv(terrain=5), TerrainUnicycleEnv(terrain=5, integrator="rk45")
    o1, _ = exact.reset(seed=0, options=opts)
    o2, _ = rk.reset(seed=0, options=opts)
    np.testing.assert_array_equal(o1, o2)
    for a in ([0.5, 0.1], [0.8, -0.2], [1.0, 0.0]):  # accelerating: no velocity sign change
        o1, r1, *_ = exact.step(a)
        o2, r2, *_ = rk.step(a)
        np.testing.assert_allclose(o2[:5], o1[:5], atol=1e-3)
        assert r2 == pytest.approx(r1, abs=1e-3)


def test_doctest_example_values():
    # mirrors the class docstring (also run by pytest --doctest-modules on tradyn_env)
    env = gym.make("TerrainUnicycle-v0", terrain=3)
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step([0.1, 0.0])
    assert round(float(info["throttle_energy"]), 6) == 0.01


# -- inputs in other forms and the messages about them -------------------------------------------


def test_robot_as_tuple_dict_or_array():
    robot = RobotParams(1.5, 700.0, 0.5)
    for given in (
        (1.5, 700, 0.5),
        [1.5, 700.0, 0.5],
        np.array([1.5, 700.0, 0.5]),
        {"mass": 1.5, "k_throttle": 700, "k_steer": 0.5},
    ):
        env = gym.make(ENV_ID, robot=given)
        env.reset(seed=0)
        assert env.unwrapped.robot == robot
        env = TerrainUnicycleEnv()
        env.reset(seed=0, options={"robot": given})
        assert env.robot == robot


def test_terrain_as_path_or_array(tmp_path):
    layout = builtin_terrain(12)
    path = tmp_path / "my_map.png"
    layout.to_png(path)
    for given in (str(path), path, np.asarray(layout.rgb), layout.features):
        env = gym.make(ENV_ID, terrain=given)
        env.reset(seed=0)
        assert env.unwrapped.terrain.sha256() == layout.sha256() and env.unwrapped.terrain_index is None
    env = TerrainUnicycleEnv()
    env.reset(seed=0, options={"terrain": path})
    assert env.terrain.sha256() == layout.sha256()


def test_messages_summarise_arrays_and_name_the_fix(tmp_path):
    image = np.zeros((300, 300), dtype=np.uint8)
    with pytest.raises(ValueError, match=r"\(300, 300\)") as err:
        gym.make(ENV_ID, terrain=image)
    assert len(str(err.value)) < 200
    with pytest.raises(ValueError, match=r"shape \(300, 300, 3\) and dtype int32") as err:
        gym.make(ENV_ID, terrain=np.zeros((300, 300, 3), dtype=np.int32))
    assert "[[" not in str(err.value)
    with pytest.raises(ValueError, match=r"shape \(7, 5\) and dtype float64") as err:
        TerrainUnicycleEnv().reset(options={"state": np.zeros((7, 5))})
    env = TerrainUnicycleEnv()
    with pytest.raises(ValueError, match="split names .* are not allowed in reset options") as err:
        env.reset(options={"terrain": "test"})
    assert "one of" not in str(err.value) and "index" in str(err.value) and "Terrain" in str(err.value)
    with pytest.raises(TypeError, match="RobotParams"):
        gym.make(ENV_ID, robot="heavy")
    jpeg = tmp_path / "map.jpg"
    Image.fromarray(builtin_terrain(0).rgb).save(jpeg)
    with pytest.raises(ValueError, match="JPEG is lossy") as err:
        gym.make(ENV_ID, terrain=str(jpeg))
    # the remedy of gym.make, which has no allow_conversion argument: a Terrain converted by from_png
    assert f"give Terrain.from_png({str(jpeg)!r}, allow_conversion=True) as terrain to convert it" in str(err.value)
    assert "pass allow_conversion" not in str(err.value)
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not a png" * 10)
    with pytest.raises(ValueError, match="cannot read terrain image") as err:
        gym.make(ENV_ID, terrain=str(broken))
    assert "allow_conversion" not in str(err.value)  # converting cannot help an unreadable file
    with pytest.raises(ValueError, match="path to a PNG"):
        gym.make(ENV_ID, terrain="valid")


def test_sb3_her_learns_on_the_goal_env():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(GOAL_ENV_ID, n_envs=1, seed=0)
    model = sb3.SAC(
        "MultiInputPolicy",
        venv,
        replay_buffer_class=sb3.HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 2, "goal_selection_strategy": "future"},
        learning_starts=60,
        batch_size=16,
        policy_kwargs={"net_arch": [8]},
        seed=0,
        device="cpu",
    )
    model.learn(80)  # HER relabels through the env's compute_reward once an episode is stored
    assert model.num_timesteps == 80 and model.replay_buffer.size() > 0
