"""Noise wrappers: action noise, physical observation noise and terrain-map noise."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from tradyn_env import ENV_ID, RobotParams, Terrain
from tradyn_env.terrain import builtin_terrain
from tradyn_env.wrappers import ActionNoise, PhysicalObservationNoise, TerrainMapNoise

WRAPPERS = {
    ActionNoise: "action_noise",
    PhysicalObservationNoise: "observation_noise",
    TerrainMapNoise: "map_noise",
}


def grid_terrain(n: int = 16) -> Terrain:
    """Colours encode the pixel: red = 17 * column, green = 17 * row from the bottom (n = 16)."""
    rgb = np.zeros((n, n, 3), dtype=np.uint8)
    cols = np.arange(n)
    rgb[..., 0] = (17 * cols)[None, :]
    rgb[..., 1] = (17 * cols[::-1])[:, None]
    return Terrain(rgb, name="grid")


def trajectory(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            out.append(env.reset()[0])
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])
            assert x[1:] == y[1:]
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(("wrapper", "kwarg"), list(WRAPPERS.items()))
def test_wrapper_equals_constructor_argument(wrapper, kwarg):
    actions = np.random.default_rng(0).uniform(-1, 1, size=(70, 2))
    wrapped = wrapper(gym.make(ENV_ID, terrain=2), 0.1)
    assert wrapped.sigma == 0.1
    assert getattr(wrapped.unwrapped.config, kwarg) == 0.1
    assert_same(trajectory(wrapped, 3, actions), trajectory(gym.make(ENV_ID, terrain=2, **{kwarg: 0.1}), 3, actions))
    # and noise actually changes something
    clean = trajectory(gym.make(ENV_ID, terrain=2), 3, actions)
    noisy = trajectory(wrapped, 3, actions)
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(clean[1:5], noisy[1:5], strict=True))


@pytest.mark.parametrize("wrapper", list(WRAPPERS))
@pytest.mark.parametrize(
    ("sigma", "exc"), [(-0.1, ValueError), (math.nan, ValueError), (math.inf, ValueError), ("0.1", TypeError)]
)
def test_bad_sigma_raises(wrapper, sigma, exc):
    with pytest.raises(exc, match="sigma"):
        wrapper(gym.make(ENV_ID), sigma)


@pytest.mark.parametrize("wrapper", list(WRAPPERS))
def test_wrapper_needs_terrain_unicycle(wrapper):
    with pytest.raises(TypeError, match="TerrainUnicycleEnv"):
        wrapper(gym.make("CartPole-v1"), 0.1)


def test_zero_sigma_is_the_clean_env():
    actions = np.random.default_rng(1).uniform(-1, 1, size=(20, 2))
    env = TerrainMapNoise(PhysicalObservationNoise(ActionNoise(gym.make(ENV_ID, terrain=1), 0.0), 0.0), 0.0)
    assert_same(trajectory(env, 0, actions), trajectory(gym.make(ENV_ID, terrain=1), 0, actions))


# -- observation noise ----------------------------------------------------------------------------


def test_observation_noise_statistics_and_feature_at_noisy_position():
    sigma = 0.05
    terrain = grid_terrain()
    env = PhysicalObservationNoise(gym.make(ENV_ID, terrain=terrain), sigma)
    state = np.array([0.5, 0.5, 0.0, math.pi / 4])  # central: 4+ std from every bound, no clipping
    truth = np.array([0.5, 0.5, 0.0, math.cos(math.pi / 4), math.sin(math.pi / 4)])
    n = 2000
    env.reset(seed=0)
    obs = np.array([env.reset(options={"state": state, "goal": [0.3, 0.7]})[0] for _ in range(n)], dtype=np.float64)
    span = np.array([1.0, 1.0, 10.0, 2.0, 2.0])
    expected_std = sigma * span / 2  # sigma * (max - min) / 2
    noise = obs[:, :5] - truth
    np.testing.assert_allclose(noise.std(axis=0), expected_std, rtol=0.08)
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * expected_std / math.sqrt(n))
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.1  # independent components
    np.testing.assert_array_equal(obs[:, 8:], np.tile(np.float32([0.3, 0.7]), (n, 1)))  # the goal is not noised
    # the colour is read at the noisy position (here it encodes the pixel)
    np.testing.assert_array_equal(obs[:, 5:8], terrain.feature_at(obs[:, :2]))
    assert len({tuple(c) for c in obs[:, 5:7]}) >= 4  # noisy positions fall into several pixels
    np.testing.assert_array_equal(env.unwrapped.state, state)  # the true state is untouched


def test_observation_noise_is_clipped_to_bounds():
    env = PhysicalObservationNoise(gym.make(ENV_ID, terrain=0), 0.5)
    env.reset(seed=0)
    for _ in range(100):
        obs, _ = env.reset(options={"state": [0.0, 1.0, 5.0, 0.0]})
        assert env.observation_space.contains(obs)
    obs, *_ = env.step([1.0, 0.0])
    assert env.observation_space.contains(obs)


# -- map noise ------------------------------------------------------------------------------------


def test_map_noise_statistics_and_true_friction():
    sigma = 0.1
    env = TerrainMapNoise(gym.make(ENV_ID, terrain=3), sigma)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    true = builtin_terrain(3)
    agent = base.agent_terrain
    assert base.terrain is true and agent is not true
    assert agent.features.dtype == np.float32 and agent.shape == true.shape
    assert agent.features.min() >= 0 and agent.features.max() <= 1
    diff = agent.features.astype(np.float64) - true.features
    central = (true.features > 0.25) & (true.features < 0.75)  # > 5 std from the clipping bounds
    assert central.sum() > 50_000
    assert diff[central].std() == pytest.approx(sigma / 2, rel=0.02)
    assert abs(diff[central].mean()) < 1e-3
    # independent per pixel and channel
    assert abs(np.corrcoef(diff[:, :-1, 0].ravel(), diff[:, 1:, 0].ravel())[0, 1]) < 0.02
    assert abs(np.corrcoef(diff[..., 0].ravel(), diff[..., 1].ravel())[0, 1]) < 0.02
    # observations show the noisy colours; the simulator feels the true friction
    for _ in range(20):
        state = base.state
        np.testing.assert_array_equal(obs[5:8], agent.feature_at(state[:2]))
        assert info["friction"] == true.friction_at(state[:2])
        obs, _, _, _, info = env.step([0.8, 0.3])
    np.testing.assert_array_equal(true.friction, builtin_terrain(3).friction)  # true map untouched


def test_map_noise_drawn_once_per_layout_and_seed():
    env = TerrainMapNoise(gym.make(ENV_ID, terrain=3), 0.2)
    env.reset(seed=0)
    first = env.unwrapped.agent_terrain.features.copy()
    env.reset()
    np.testing.assert_array_equal(env.unwrapped.agent_terrain.features, first)
    env.reset(options={"terrain": 5})
    other_layout = env.unwrapped.agent_terrain.features.copy()
    assert env.unwrapped.terrain is builtin_terrain(5)
    env.reset(options={"terrain": 3})
    np.testing.assert_array_equal(env.unwrapped.agent_terrain.features, first)
    env.reset(seed=1)
    assert not np.array_equal(env.unwrapped.agent_terrain.features, first)
    env.reset(seed=1, options={"terrain": 5})
    assert not np.array_equal(env.unwrapped.agent_terrain.features, other_layout)
    # a fresh env with the same seed draws the same map
    fresh = TerrainMapNoise(gym.make(ENV_ID, terrain=3), 0.2)
    fresh.reset(seed=0)
    np.testing.assert_array_equal(fresh.unwrapped.agent_terrain.features, first)


def test_map_noise_on_custom_terrain():
    custom = Terrain(np.full((10, 12, 3), 128, dtype=np.uint8))
    env = TerrainMapNoise(gym.make(ENV_ID, terrain=custom), 0.2)
    env.reset(seed=4)
    agent = env.unwrapped.agent_terrain
    assert agent.shape == (10, 12) and not np.array_equal(agent.features, custom.features)
    _, _, _, _, info = env.step([0.5, 0.0])
    assert info["friction"] == custom.friction[0, 0]


# -- action noise ---------------------------------------------------------------------------------


def test_action_noise_changes_the_trajectory_but_not_the_energy():
    actions = np.random.default_rng(2).uniform(-1.5, 1.5, size=(50, 2))
    clean = gym.make(ENV_ID, terrain=2)
    noisy = ActionNoise(gym.make(ENV_ID, terrain=2), 0.2)
    clean.reset(seed=5)
    noisy.reset(seed=5)
    np.testing.assert_array_equal(clean.unwrapped.state, noisy.unwrapped.state)
    energy = 0.0
    for a in actions:
        _, r_clean, _, _, info_clean = clean.step(a)
        _, r_noisy, _, _, info_noisy = noisy.step(a)
        energy += float(np.clip(a[0], -1, 1)) ** 2
        assert info_noisy["throttle_energy"] == pytest.approx(energy, rel=1e-12)
        assert info_noisy["throttle_energy"] == info_clean["throttle_energy"]
    assert not np.allclose(clean.unwrapped.state, noisy.unwrapped.state)


def test_action_noise_statistics_on_the_heading():
    # with zero steer command the heading changes by eps_steer * k_steer per step
    sigma, k_steer = 0.1, 0.5
    env = ActionNoise(gym.make(ENV_ID, terrain=0, robot=RobotParams(2.0, 600.0, k_steer)), sigma)
    env.reset(seed=0)
    eps = []
    for _ in range(20):
        env.reset()
        phi = env.unwrapped.state[3]
        for _ in range(50):
            env.step([0.0, 0.0])
            new_phi = env.unwrapped.state[3]
            eps.append((new_phi - phi) / k_steer)
            phi = new_phi
    eps = np.array(eps)
    assert eps.std() == pytest.approx(sigma, rel=0.07)
    assert abs(eps.mean()) < 4 * sigma / math.sqrt(len(eps))
    # noise is added after clipping: a saturated steer command still jitters around the bound
    env.reset(options={"state": [0.5, 0.5, 0.0, 0.0]})
    steps = []
    for _ in range(50):
        phi = env.unwrapped.state[3]
        env.step([0.0, 5.0])
        steps.append((env.unwrapped.state[3] - phi) / k_steer)
    assert np.mean(steps) == pytest.approx(1.0, abs=0.05) and np.std(steps) > 0.05
