"""The native vector env: sub-env i equals the single env seeded seed + i, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from tradyn_env import ENV_ID, GOAL_ENV_ID, RobotParams, Terrain
from tradyn_env import vector as vector_module
from tradyn_env.terrain import builtin_terrain
from tradyn_env.vector import TerrainUnicycleGoalVectorEnv, TerrainUnicycleVectorEnv

INFO_KEYS = ("distance", "throttle_energy", "is_success", "friction")

EQUIVALENCE_CONFIGS = {  # env id, keyword arguments
    "default": (ENV_ID, {}),
    "noisy-test-split": (ENV_ID, {"action_noise": 0.1, "observation_noise": 0.05, "map_noise": 0.2, "terrain": "test"}),
    "goal-terminate": (GOAL_ENV_ID, {"terminate_on_success": True, "success_radius": 0.3}),
    "terminal-bonus": (ENV_ID, {"reward_mode": "terminal", "success_bonus": 2.0, "success_radius": 0.3}),
    "goal-terminal-terminate": (
        GOAL_ENV_ID,
        {"reward_mode": "terminal", "terminate_on_success": True, "success_radius": 0.3, "success_bonus": 1.0},
    ),
    "fixed-robot-custom-map": (
        ENV_ID,
        {
            "robot": RobotParams(2.0, 800.0, 0.6),
            "terrain": Terrain(np.random.default_rng(0).integers(0, 256, (20, 30, 3)).astype(np.uint8)),
            "observation_noise": 0.02,
            "map_noise": 0.1,
        },
    ),
}


def obs_item(obs, i):
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def assert_obs_equal(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    else:
        np.testing.assert_array_equal(a, b)


def single_rollout(env_id, kwargs, seed, actions, options=None):
    """The single env driven like one sub-env under NEXT_STEP autoreset: after an episode ends the
    next "step" is a reset (without a seed), reported with reward 0 and no termination."""
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info)]
    done = False
    for a in actions:
        if done:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
            done = False
        else:
            obs, r, term, trunc, info = env.step(a)
            out.append((obs, r, term, trunc, info))
            done = term or trunc
    return out


def vector_rollout(venv, seed, actions, options=None):
    obs, info = venv.reset(seed=seed, options=options)
    n = venv.num_envs
    out = [[(obs_item(obs, i), 0.0, False, False, {k: info[k][i] for k in INFO_KEYS}) for i in range(n)]]
    for a in actions:
        obs, r, term, trunc, info = venv.step(a)
        assert r.dtype == np.float64 and term.dtype == bool and trunc.dtype == bool
        out.append([(obs_item(obs, i), r[i], term[i], trunc[i], {k: info[k][i] for k in INFO_KEYS}) for i in range(n)])
    return out


def assert_equivalent(kwargs, n=3, steps=110, seed=7, options=None, single_options=None, env_id=ENV_ID):
    actions = np.random.default_rng(seed).uniform(-1.2, 1.2, size=(steps, n, 2))
    venv = gym.make_vec(env_id, num_envs=n, **kwargs)
    vec = vector_rollout(venv, seed, actions, options)
    seeds = [seed + i for i in range(n)] if isinstance(seed, int) else seed
    ended = 0
    for i in range(n):
        opts = None if single_options is None else single_options[i]
        single = single_rollout(env_id, kwargs, seeds[i], actions[:, i], opts)
        for t, ((o1, r1, te1, tr1, i1), row) in enumerate(zip(single, vec, strict=True)):
            o2, r2, te2, tr2, i2 = row[i]
            assert_obs_equal(o1, o2)
            assert r1 == r2, f"sub-env {i}, step {t}: reward {r1} != {r2}"
            assert (te1, tr1) == (bool(te2), bool(tr2)), f"sub-env {i}, step {t}"
            for k in INFO_KEYS:
                assert i1[k] == i2[k], f"sub-env {i}, step {t}: info[{k!r}]"
            ended += te1 or tr1
    return venv, ended


def test_make_vec_returns_native_vector_env():
    venv = gym.make_vec(ENV_ID, num_envs=4)
    assert type(venv) is TerrainUnicycleVectorEnv
    assert venv.num_envs == 4 and venv.max_episode_steps == 50
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (4, 10) and venv.action_space.shape == (4, 2)
    assert venv.single_observation_space.shape == (10,) and venv.single_action_space.shape == (2,)
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    for k in INFO_KEYS:
        assert info[k].shape == (4,) and info[f"_{k}"].all()
    gc = gym.make_vec(GOAL_ENV_ID, num_envs=2)
    assert type(gc) is TerrainUnicycleGoalVectorEnv
    obs, _ = gc.reset(seed=0)
    assert gc.observation_space.contains(obs)
    assert obs["observation"].shape == (2, 8)


@pytest.mark.parametrize("name", sorted(EQUIVALENCE_CONFIGS))
def test_sub_envs_equal_single_envs_bit_for_bit(name):
    env_id, kwargs = EQUIVALENCE_CONFIGS[name]
    _, ended = assert_equivalent(kwargs, env_id=env_id)
    assert ended >= 3  # every sub-env ended at least one episode, so autoresets were compared


def test_equivalence_with_a_sequence_of_seeds():
    assert_equivalent({"observation_noise": 0.05, "terrain": 9}, seed=[5, 123, 2], steps=60)


def test_equivalence_with_per_env_reset_options():
    robots = [RobotParams(1.0, 500.0, 0.4), RobotParams(4.0, 1000.0, 0.7), RobotParams(2.5, 700.0, 0.5)]
    custom = Terrain(np.full((6, 6, 3), 90, dtype=np.uint8))
    options = {
        "state": np.array([[0.2, 0.2, 0.0, 0.0], [0.5, 0.5, 1.0, 1.0], [0.8, 0.3, -2.0, 3.0]]),
        "goal": [0.5, 0.6],  # one value for all
        "robot": robots,
        "terrain": [3, custom, 51],
    }
    single_options = [
        {"state": options["state"][i], "goal": [0.5, 0.6], "robot": robots[i], "terrain": options["terrain"][i]}
        for i in range(3)
    ]
    venv, _ = assert_equivalent({"action_noise": 0.05}, options=options, single_options=single_options, steps=20)
    tasks = venv.tasks  # still the first episode after 20 steps
    assert [t.robot for t in tasks] == robots
    assert tasks[0].terrain is builtin_terrain(3) and tasks[1].terrain is custom and tasks[2].terrain_index == 51
    assert tasks[1].terrain_index is None
    np.testing.assert_array_equal(np.array([t.state for t in tasks]), options["state"])
    np.testing.assert_array_equal(venv.goals, [[0.5, 0.6]] * 3)


def test_autoreset_next_step():
    n = 2
    venv = gym.make_vec(ENV_ID, num_envs=n, terrain=2)
    venv.reset(seed=3)
    singles = [gym.make(ENV_ID, terrain=2) for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(seed=3 + i)
    a = np.full((n, 2), 0.3)
    for t in range(1, 51):
        _, reward, term, trunc, info = venv.step(a)
        assert not term.any() and trunc.all() == (t == 50) and not (trunc.any() and t < 50)
    np.testing.assert_allclose(info["throttle_energy"], 50 * 0.09, rtol=1e-12)
    # the next step resets: reset observation, reward 0, the action is ignored
    obs, reward, term, trunc, info = venv.step(np.full((n, 2), 1.0))
    np.testing.assert_array_equal(reward, 0.0)
    assert not term.any() and not trunc.any()
    np.testing.assert_array_equal(info["throttle_energy"], 0.0)
    np.testing.assert_array_equal(venv.states, np.array([t.state for t in venv.tasks]))
    np.testing.assert_array_equal(venv.steps, 0)
    for i, e in enumerate(singles):
        reset_obs, reset_info = e.reset()
        np.testing.assert_array_equal(obs[i], reset_obs)
        assert info["distance"][i] == reset_info["distance"]
    # and the episode after it runs normally
    _, reward, _, trunc, _ = venv.step(a)
    assert np.all(reward != 0) and not trunc.any()
    np.testing.assert_array_equal(venv.steps, 1)


# -- autoreset modes: each equals Gymnasium's SyncVectorEnv over single envs in that mode ----------


def assert_same_values(a, b, where=""):
    """Equal observations / info entries; info entries are compared where their ``_key`` mask is set."""
    if isinstance(a, tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_values(x, y, f"{where}[{k}] ")
    elif isinstance(a, dict):
        # rl_zoo3 (imported by other tests in the same process) patches Gymnasium's TimeLimit to add
        # these keys to the single envs' infos; they are not part of either env's own output.
        b = {k: v for k, v in b.items() if k not in ("TimeLimit.truncated", "_TimeLimit.truncated")}
        assert sorted(a) == sorted(b), where
        for key in a:
            if key.startswith("_"):
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{where}{key}")
            elif f"_{key}" in a and not isinstance(a[key], dict):
                mask = a[f"_{key}"]
                for i in np.flatnonzero(mask):
                    assert_same_values(a[key][i], b[key][i], f"{where}{key}[{i}].")
            else:
                assert_same_values(a[key], b[key], f"{where}{key}.")
    else:
        np.testing.assert_array_equal(a, b, err_msg=where)


def assert_native_info_dtypes(info):
    for key, value in info.items():
        if isinstance(value, dict):
            assert_native_info_dtypes(value)
        elif key != "final_obs":
            assert value.dtype != object, key


MODE_CONFIGS = ("default", "noisy-test-split", "goal-terminate", "terminal-bonus", "goal-terminal-terminate")


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("name", MODE_CONFIGS)
def test_autoreset_modes_equal_sync_vector_env(mode, name):
    env_id, kwargs = EQUIVALENCE_CONFIGS[name]
    n, steps = 3, 110
    native = gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, **kwargs)] * n, autoreset_mode=mode)
    assert native.autoreset_mode == sync.autoreset_mode == native.metadata["autoreset_mode"] == mode
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, size=(steps, n, 2))
    assert_same_values(native.reset(seed=5), sync.reset(seed=5))
    ended = final = 0
    for t, a in enumerate(actions):
        out, ref = native.step(a), sync.step(a)
        assert_same_values(out, ref, f"step {t}: ")
        assert out[1].dtype == np.float64 and out[2].dtype == bool and out[3].dtype == bool
        assert_native_info_dtypes(out[4])
        done = out[2] | out[3]
        ended += done.sum()
        final += "final_obs" in out[4]
        if mode == AutoresetMode.DISABLED and done.any():
            with pytest.raises(RuntimeError, match="DISABLED"):
                native.step(a)
            options = {"reset_mask": done}
            assert_same_values(native.reset(options=dict(options)), sync.reset(options=dict(options)), f"reset {t}: ")
    assert ended >= 6
    assert (final > 0) == (mode == AutoresetMode.SAME_STEP)


def test_same_step_final_observation_and_info():
    venv = TerrainUnicycleVectorEnv(num_envs=2, terrain=3, max_episode_steps=2, autoreset_mode="SameStep")
    venv.reset(seed=0)
    venv.step(np.full((2, 2), 0.5))
    obs, reward, _, trunc, info = venv.step(np.full((2, 2), 0.5))
    assert trunc.all() and np.all(reward != 0)
    assert venv.steps.tolist() == [0, 0]  # already reset: the next step is the new episode's first
    np.testing.assert_array_equal(obs[:, :2], np.float32(venv.states[:, :2]))
    final = np.stack(info["final_obs"])
    assert not np.array_equal(final, obs) and info["_final_obs"].all()
    np.testing.assert_allclose(info["final_info"]["throttle_energy"], 2 * 0.25)
    np.testing.assert_array_equal(info["throttle_energy"], 0.0)


def test_autoreset_mode_argument():
    assert TerrainUnicycleVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    venv = gym.make_vec(ENV_ID, num_envs=2, autoreset_mode=AutoresetMode.DISABLED)
    assert venv.autoreset_mode == AutoresetMode.DISABLED == venv.metadata["autoreset_mode"]
    assert TerrainUnicycleVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP  # per instance
    assert TerrainUnicycleVectorEnv(num_envs=1).autoreset_mode == AutoresetMode.NEXT_STEP
    assert TerrainUnicycleVectorEnv(num_envs=1, autoreset_mode="SameStep").autoreset_mode == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="autoreset_mode"):
        TerrainUnicycleVectorEnv(num_envs=1, autoreset_mode="same")


def test_goal_vector_compute_reward():
    venv = gym.make_vec(GOAL_ENV_ID, num_envs=3, terrain=2)
    obs, _ = venv.reset(seed=0)
    obs, reward, _, _, info = venv.step(np.random.default_rng(0).uniform(-1, 1, (3, 2)))
    np.testing.assert_array_equal(venv.compute_reward(obs["achieved_goal"], obs["desired_goal"], info), reward)


def test_custom_max_episode_steps():
    venv = TerrainUnicycleVectorEnv(num_envs=3, max_episode_steps=5, terrain=1)
    venv.reset(seed=0)
    for t in range(1, 6):
        _, _, _, trunc, _ = venv.step(np.zeros((3, 2)))
        assert trunc.all() == (t == 5)


def test_terminated_sub_env_resets_alone():
    venv = TerrainUnicycleVectorEnv(num_envs=2, terrain=0, terminate_on_success=True)
    opts = {"state": [[0.5, 0.5, 0.0, 0.0], [0.2, 0.2, 0.0, 0.0]], "goal": [[0.51, 0.5], [0.9, 0.9]]}
    venv.reset(seed=0, options=opts)
    _, reward, term, trunc, info = venv.step(np.zeros((2, 2)))
    np.testing.assert_array_equal(term, [True, False])
    assert info["is_success"][0] and not trunc.any()
    state1 = venv.states[1].copy()
    _, reward, term, _, _ = venv.step(np.array([[1.0, 0.0], [0.0, 0.0]]))
    assert reward[0] == 0.0 and reward[1] != 0.0 and not term.any()
    assert venv.steps.tolist() == [0, 2]
    np.testing.assert_array_equal(venv.states[1], state1)  # at rest, no throttle: stays


def test_reset_mask():
    n = 3
    venv = TerrainUnicycleVectorEnv(num_envs=n, terrain=4)
    with pytest.raises(ValueError, match="first reset"):
        venv.reset(seed=0, options={"reset_mask": [True, False, True]})
    venv.reset(seed=0)
    for _ in range(5):
        venv.step(np.full((n, 2), 0.5))
    states, goals = venv.states.copy(), venv.goals.copy()
    obs, _ = venv.reset(options={"reset_mask": np.array([True, False, True]), "goal": [0.3, 0.3]})
    np.testing.assert_array_equal(venv.states[1], states[1])
    np.testing.assert_array_equal(venv.goals[1], goals[1])
    np.testing.assert_array_equal(venv.goals[[0, 2]], [[0.3, 0.3], [0.3, 0.3]])
    assert venv.steps.tolist() == [0, 5, 0]
    assert not np.array_equal(venv.states[0], states[0])
    np.testing.assert_array_equal(obs[1, :2], np.float32(states[1, :2]))
    # without options: only the masked sub-envs draw new tasks
    venv.reset(options={"reset_mask": [False, True, False]})
    assert venv.steps.tolist() == [0, 0, 0]
    np.testing.assert_array_equal(venv.goals[[0, 2]], [[0.3, 0.3], [0.3, 0.3]])
    for bad in ([True, False], [[True, True, True]]):
        with pytest.raises(ValueError, match="reset_mask"):
            venv.reset(options={"reset_mask": bad})


def test_reset_mask_keeps_the_last_noisy_observation():
    venv = TerrainUnicycleVectorEnv(num_envs=3, terrain=4, observation_noise=0.1)
    venv.reset(seed=0)
    last, *_ = venv.step(np.full((3, 2), 0.5))
    obs, _ = venv.reset(options={"reset_mask": [True, False, True]})
    np.testing.assert_array_equal(obs[1], last[1])  # not reset: the same (noisy) observation
    assert not np.array_equal(obs[0], last[0])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"state": np.zeros((2, 4)) + 0.5}, "state"),
        ({"robot": [RobotParams(1, 500, 0.5)] * 2}, "robot"),
        ({"terrain": [1, 2]}, "terrain"),
        ({"speed": 1.0}, "unknown reset option"),
        ({"goal": [[0.5, 0.5], [0.5, 0.5], [0.5, 2.0]]}, "goal"),
    ],
)
def test_bad_per_env_options_raise(options, match):
    venv = TerrainUnicycleVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=0, options=options)


def test_bad_seeds_raise():
    venv = TerrainUnicycleVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])


@pytest.mark.parametrize("shape", [(4,), (4, 3), (5, 2), (1, 4, 2), (2,), ()])
def test_bad_action_shapes_raise(shape):
    venv = TerrainUnicycleVectorEnv(num_envs=4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(shape))


def test_non_finite_actions_and_step_before_reset_raise():
    venv = TerrainUnicycleVectorEnv(num_envs=3)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((3, 2)))
    venv.reset(seed=0)
    a = np.zeros((3, 2))
    a[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"sub-envs \[1\]"):
        venv.step(a)
    a[1, 0] = np.inf
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)


@pytest.mark.parametrize(
    ("kwargs", "exc"),
    [
        ({"num_envs": 0}, ValueError),
        ({"num_envs": True}, ValueError),
        ({"num_envs": 2.0}, ValueError),
        ({"num_envs": 2, "max_episode_steps": 0}, ValueError),
        ({"num_envs": 2, "integrator": "euler"}, ValueError),
        ({"num_envs": 2, "render_mode": "human"}, ValueError),
        ({"num_envs": 2, "map_noise": -0.5}, ValueError),
        ({"num_envs": 2, "terrain": "all"}, ValueError),
        ({"num_envs": 2, "autoreset_mode": 1}, ValueError),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, exc):
    with pytest.raises(exc):
        TerrainUnicycleVectorEnv(**kwargs)


def test_friction_tasks_and_agent_maps():
    venv = TerrainUnicycleVectorEnv(num_envs=5, terrain="train", map_noise=0.1)
    venv.reset(seed=0)
    for _ in range(7):
        venv.step(np.random.default_rng(0).uniform(-1, 1, (5, 2)))
    mu = venv.friction_at_robots()
    for i, (task, agent) in enumerate(zip(venv.tasks, venv.agent_terrains, strict=True)):
        assert mu[i] == task.terrain.friction_at(venv.states[i, :2])
        assert task.terrain is builtin_terrain(task.terrain_index)
        assert agent is not task.terrain and agent.shape == task.terrain.shape
        np.testing.assert_array_equal(agent.friction.shape, task.terrain.friction.shape)
    venv.close()


def test_rk45_vector_env_runs():
    venv = TerrainUnicycleVectorEnv(num_envs=2, integrator="rk45", terrain=0)
    exact = TerrainUnicycleVectorEnv(num_envs=2, terrain=0)
    opts = {"state": [[0.5, 0.5, 2.0, 0.0], [0.3, 0.6, -1.0, 1.0]]}
    venv.reset(seed=0, options=opts)
    exact.reset(seed=0, options=opts)
    a = np.array([[0.5, 0.1], [-0.5, 0.2]])
    o1, *_ = venv.step(a)
    o2, *_ = exact.step(a)
    np.testing.assert_allclose(o1[:, :5], o2[:, :5], atol=1e-3)


def test_maps_do_not_accumulate_over_resets(monkeypatch):
    monkeypatch.setattr(vector_module, "NOISY_MAP_CACHE", 2)
    venv = TerrainUnicycleVectorEnv(num_envs=2, terrain="test", map_noise=0.1, max_episode_steps=1)
    venv.reset(seed=0)
    first = [t.features.copy() for t in venv.agent_terrains]
    layouts = [t.terrain_index for t in venv.tasks]
    for k in range(40):
        venv.reset(seed=k, options={"terrain": [Terrain(np.full((4, 4, 3), k % 256, np.uint8))] * 2})
        venv.step(np.zeros((2, 2)))  # truncates: the next step autoresets
    assert len(venv._true_maps) <= 2 * 2 + 16 and len(venv._agent_maps) <= 2 * 2 + 16
    assert len(venv._noisy_cache) <= 2
    # A noisy map is a function of the sub-env's seed and layout: the same after any eviction.
    venv.reset(seed=0, options={"terrain": layouts})
    for a, b in zip(first, venv.agent_terrains, strict=True):
        np.testing.assert_array_equal(a, b.features)


def test_robot_and_terrain_options_in_other_forms():
    venv = TerrainUnicycleVectorEnv(num_envs=3)
    venv.reset(seed=0, options={"robot": (1.5, 700, 0.5), "terrain": builtin_terrain(4).rgb.copy()})
    assert [t.robot for t in venv.tasks] == [RobotParams(1.5, 700.0, 0.5)] * 3
    assert all(t.terrain.sha256() == builtin_terrain(4).sha256() for t in venv.tasks)
    robots = [(1.0, 500, 0.4), {"mass": 2.0, "k_throttle": 600, "k_steer": 0.5}, RobotParams(3.0, 900.0, 0.6)]
    venv.reset(seed=0, options={"robot": robots, "terrain": np.array([1, 2, 3])})
    assert [t.robot.mass for t in venv.tasks] == [1.0, 2.0, 3.0]
    assert [t.terrain_index for t in venv.tasks] == [1, 2, 3]
