"""Envs made with ``task_set="<split>/<seed>"`` play the set's tasks in order."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tradyn_env import ENV_ID, GOAL_ENV_ID
from tradyn_env.tasks import draw_tasks, single_task_options


def same_task(env, task) -> bool:
    return (
        np.array_equal(env.start, task.state)
        and np.array_equal(env.goal, task.goal)
        and env.robot == task.robot
        and env.terrain_index == task.terrain_index
    )


@pytest.mark.parametrize("env_id", [ENV_ID, GOAL_ENV_ID])
def test_single_env_episode_i_is_task_i(env_id):
    tasks = draw_tasks(4, seed=1, split="tuning")
    env = gym.make(env_id, task_set="tuning/1")
    base = env.unwrapped
    for i in range(3):
        env.reset()
        assert base.task_index == i and same_task(base, tasks[i])
        for _ in range(50):
            *_, truncated, _ = env.step(env.action_space.sample())
        assert truncated
    env.reset(seed=3)  # a seed restarts the set
    assert base.task_index == 0 and same_task(base, tasks[0])
    env.reset(options={"goal": [0.5, 0.5]})  # options win and do not advance the set
    assert base.task_index is None and base.goal.tolist() == [0.5, 0.5] and 50 <= base.terrain_index < 100
    env.reset()
    assert base.task_index == 1 and same_task(base, tasks[1])


def test_native_vector_env_plays_the_tasks_in_the_order_episodes_start():
    tasks = draw_tasks(12)
    venv = gym.make_vec(ENV_ID, 3, vectorization_mode="vector_entry_point", task_set="test/0", success_radius=0.3)
    venv.reset(seed=0)
    assert venv.task_indices.tolist() == [0, 1, 2]
    seen = [0, 1, 2]
    for _ in range(102):  # two autoresets of every sub-env (NEXT_STEP: steps 51 and 102)
        venv.step(np.zeros((3, 2)))
        new = [int(k) for k in venv.task_indices if k not in seen]
        seen += new
    assert seen == list(range(9))
    for task, k in zip(venv.tasks, venv.task_indices, strict=True):
        assert np.array_equal(task.state, tasks[k].state) and task.robot == tasks[k].robot
    # early terminations take the next tasks in sub-env order
    venv = gym.make_vec(ENV_ID, 3, task_set="test/0", terminate_on_success=True, success_radius=2.0)
    venv.reset(seed=0)
    venv.step(np.zeros((3, 2)))  # every sub-env ends at once (radius 2 m) ...
    venv.step(np.zeros((3, 2)))  # ... and resets into tasks 3, 4, 5
    assert venv.task_indices.tolist() == [3, 4, 5]
    venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert venv.task_indices.tolist() == [3, 6, 5]
    venv.reset(options={"terrain": 60})
    assert venv.task_indices.tolist() == [-1, -1, -1] and all(t.terrain_index == 60 for t in venv.tasks)
    venv.reset(seed=1)
    assert venv.task_indices.tolist() == [0, 1, 2]


def test_vector_sub_env_trajectories_equal_the_single_env_on_the_same_task():
    kwargs = {"action_noise": 0.1, "observation_noise": 0.05, "map_noise": 0.2}
    tasks = draw_tasks(3)
    venv = gym.make_vec(ENV_ID, 3, task_set="test/0", **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 3, 2))
    obs, _ = venv.reset(seed=10)
    vec = [obs]
    for a in actions:
        vec.append(venv.step(a)[0])
    for j in range(3):
        env = gym.make(ENV_ID, terrain="test", **kwargs)
        single = [env.reset(seed=10 + j, options=single_task_options(tasks[j]))[0]]
        single += [env.step(a)[0] for a in actions[:, j]]
        np.testing.assert_array_equal(np.stack(single), np.stack(vec)[:, j])


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"task_set": "test"}, ValueError, "task_set must be '<split>/<seed>'.*'test'"),
        ({"task_set": "train/0"}, ValueError, "'train/0'"),
        ({"task_set": 0}, TypeError, "task_set must be a str"),
        ({"task_set": "test/0", "terrain": "test"}, ValueError, "leave robot and terrain unset.*terrain='test'"),
        ({"task_set": "test/0", "robot": (1.0, 600.0, 0.5)}, ValueError, "robot=\\(1.0, 600.0, 0.5\\)"),
    ],
)
def test_bad_task_set_arguments_raise(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        gym.make(ENV_ID, **kwargs)
    with pytest.raises(exc, match=match):
        gym.make_vec(ENV_ID, 2, **kwargs)
