"""MPCPolicy.from_pretrained in other people's loops: SB3 and Gymnasium vector envs, model files, ensembles."""

import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY_PLANNER, perturbed, shipped

import tradyn_env  # noqa: F401 - registers the env
from tradyn_agent import MPCPolicy, TradynModel, collect_calibration
from tradyn_agent.planning.envaccess import env_views

STEPS = 6  # a short time limit keeps whole episodes fast


def _sb3_vec(n_envs: int = 2):
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env("TerrainUnicycle-v0", n_envs=n_envs, env_kwargs={"terrain": "test", "max_episode_steps": STEPS})


def test_evaluate_policy_with_an_sb3_vec_env_of_two():
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = _sb3_vec(2)
    policy = MPCPolicy.from_pretrained(venv, preset=TINY_PLANNER)
    assert policy.episode_length == STEPS  # the env's time limit, not the default 50
    rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=4, return_episode_rewards=True)
    assert lengths == [STEPS] * 4 and np.all(np.isfinite(rewards))
    # every episode start was seen: online context never spans two episodes
    assert all(len(o) <= STEPS - 1 for o in policy._online)


def test_sb3_vec_normalize_observations_are_undone():
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(_sb3_vec(2), norm_reward=False)
    policy = MPCPolicy.from_pretrained(venv, preset=TINY_PLANNER)
    normalised = venv.reset()
    raw = venv.get_original_obs()
    assert not np.allclose(normalised, raw)
    np.testing.assert_allclose(policy._unnormalise(normalised), raw, rtol=1e-5, atol=1e-5)
    actions, _ = policy.predict(normalised)
    assert actions.shape == (2, 2)


def test_gymnasium_sync_vector_env():
    envs = gym.make_vec(
        "TerrainUnicycle-v0", num_envs=2, vectorization_mode="sync", terrain="test", max_episode_steps=4
    )
    policy = MPCPolicy.from_pretrained(envs, preset=TINY_PLANNER, online_calibration=False)
    assert policy.episode_length == 4
    obs, _ = envs.reset(seed=0)
    o, a, n = collect_calibration(envs, 5, seed=1)
    assert o.shape == (2, 5, 10) and a.shape == (2, 5, 2) and n.shape == (2, 5, 10)
    assert not np.allclose(a[0], a[1])  # each sub-env draws its own noise
    np.testing.assert_allclose(o[:, 0], obs)
    assert all(e.unwrapped.elapsed_steps == 0 for e in envs.envs)  # put back into the same tasks
    policy.calibrate(o, a, n)
    seen = []
    for _ in range(6):  # past the time limit: the sub-envs reset themselves
        actions, _ = policy.predict(obs)
        seen.append(policy._t.copy())
        obs, *_ = envs.step(actions)
    assert actions.shape == (2, 2)
    assert [int(t[0]) for t in seen] == [1, 2, 3, 4, 5, 1]  # the clock restarted the episode


def test_native_vector_env_calibration_is_per_env():
    envs = gym.make_vec("TerrainUnicycle-v0", num_envs=3, terrain="test")
    obs, _ = envs.reset(seed=0)
    o, a, n = collect_calibration(envs, 4, seed=0)
    assert o.shape == (3, 4, 10) and a.shape == (3, 4, 2) and n.shape == (3, 4, 10)
    np.testing.assert_allclose(o[:, 0], obs)
    assert not envs.unwrapped.steps.any()


def test_gymnasium_async_vector_env_reads_through_get_attr():
    envs = gym.make_vec(
        "TerrainUnicycle-v0", num_envs=2, vectorization_mode="async", terrain="test", max_episode_steps=5
    )
    try:
        views = env_views(envs)
        policy = MPCPolicy.from_pretrained(envs, preset=TINY_PLANNER)
        assert views.remote and policy.episode_length == 5
        obs, _ = envs.reset(seed=0)
        assert list(views.clock()) == [0, 0]
        actions, _ = policy.predict(obs)
        obs, *_ = envs.step(actions)
        assert list(views.clock()) == [1, 1] and actions.shape == (2, 2)
        with pytest.raises(TypeError, match="in this process"):
            collect_calibration(envs)
    finally:
        envs.close()


def test_unsupported_envs_say_what_is_needed():
    with pytest.raises(TypeError, match="MPCPolicy\\(model, terrain=..., clock=..."):
        MPCPolicy.from_pretrained(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="sub-env CartPoleEnv"):
        MPCPolicy.from_pretrained(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync"))


def test_a_model_file_and_a_list_of_files(tmp_path):
    env = gym.make("TerrainUnicycle-v0", terrain="test")
    base = shipped("tradyn")
    a = base.save(tmp_path / "a.safetensors")
    b = perturbed(base, seed=1).save(tmp_path / "b.safetensors")
    single = MPCPolicy.from_pretrained(env, model=str(a), preset=TINY_PLANNER)
    assert len(single.models) == 1
    ensemble = MPCPolicy.from_pretrained(env, model=[a, str(b), base], preset=TINY_PLANNER)
    assert len(ensemble.models) == 3
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(ensemble.predict(obs)[0])
    loaded = MPCPolicy.from_pretrained(env, model=TradynModel.load(b), preset=TINY_PLANNER)
    assert loaded.model is not base
    with pytest.raises(ValueError, match="empty list"):
        MPCPolicy.from_pretrained(env, model=[])
    with pytest.raises(TypeError, match="shipped name, a model file or a TradynModel"):
        MPCPolicy.from_pretrained(env, model=3)


def test_one_online_calibration_default():
    env = gym.make("TerrainUnicycle-v0", terrain="test")
    built = MPCPolicy(shipped("tradyn"), tradyn_env.builtin_terrain(0))
    assert MPCPolicy.from_pretrained(env).online_calibration == built.online_calibration


def test_unavailable_device_is_one_line():
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is available here")
    with pytest.raises(ValueError, match="'cuda' is not available"):
        MPCPolicy(shipped("tradyn"), tradyn_env.builtin_terrain(0), device="cuda")


def test_sb3_subproc_vec_env_reads_through_get_attr():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        "TerrainUnicycle-v0",
        n_envs=2,
        env_kwargs={"terrain": "test", "max_episode_steps": STEPS},
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "fork"},
    )
    try:
        policy = MPCPolicy.from_pretrained(venv, preset=TINY_PLANNER)
        assert policy.episode_length == STEPS and policy._maps_at_starts_only
        obs = venv.reset()
        actions, _ = policy.predict(obs)
        venv.step(actions)
        assert list(policy.clock()) == [1, 1] and actions.shape == (2, 2)
    finally:
        venv.close()


def test_reward_cost_reads_the_reward_settings_of_every_env_kind():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize

    kwargs = {"terrain": "test", "reward_mode": "terminal", "distance_weight": 7.0, "success_bonus": 0.5}
    want = {"reward_mode": "terminal", "distance_weight": 7.0, "success_bonus": 0.5}
    envs = {
        "single": gym.make("TerrainUnicycle-v0", **kwargs),
        "native": gym.make_vec("TerrainUnicycle-v0", num_envs=2, **kwargs),
        "sync": gym.make_vec("TerrainUnicycle-v0", num_envs=2, vectorization_mode="sync", **kwargs),
        "dummy": VecNormalize(make_vec_env("TerrainUnicycle-v0", n_envs=2, env_kwargs=kwargs)),
        "subproc": make_vec_env(
            "TerrainUnicycle-v0",
            n_envs=2,
            env_kwargs=kwargs,
            vec_env_cls=SubprocVecEnv,
            vec_env_kwargs={"start_method": "fork"},
        ),
    }
    try:
        for name, env in envs.items():
            settings = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER, cost="reward").cost.settings()
            assert {k: settings[k] for k in want} == want, name
    finally:
        for env in envs.values():
            env.close()
    mixed = gym.vector.SyncVectorEnv(
        [lambda: gym.make("TerrainUnicycle-v0"), lambda: gym.make("TerrainUnicycle-v0", reward_mode="terminal")]
    )
    with pytest.raises(ValueError, match="different rewards"):
        MPCPolicy.from_pretrained(mixed, cost="reward")
    assert MPCPolicy.from_pretrained(mixed).cost.__class__.__name__ == "PaperCost"  # no reward settings needed
