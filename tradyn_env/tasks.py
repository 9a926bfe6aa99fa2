"""Evaluation task sets that cannot overlap: each is named by its split and seed (numpy only).

A task set draws its tasks from its own ``numpy.random.SeedSequence`` stream, whose entropy holds
the split and the seed, so two sets with different names share no task whatever their sizes, and
a set of ``n`` tasks is the first ``n`` tasks of any larger set of the same name.

- ``"test"``: the held-out tasks for final numbers (``"test/0"`` is the published test set).
- ``"tuning"``: tasks for every choice (presets, fine-tunes, ensemble members, diagnostics).

Both splits use the test terrains (layouts 50..99) and the paper's protocol: robot parameters from
the paper's ranges, start and goal uniform in [0.1, 0.9)^2, ``v0 = 0``, heading uniform. Each task
comes with 10 colored-noise calibration transitions from its start state (:func:`make_tasks`).

An env plays a set's tasks in order with ``gym.make("TerrainUnicycle-v0", task_set="test/0")``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tradyn_env.checks import positive_int
from tradyn_env.noise import colored_noise_actions
from tradyn_env.streams import (
    SPLITS,
    TaskStream,
    check_split,
    check_tuning_split,
    draw_tasks,
    parse_task_set,
    single_task_options,
    task_options,
    task_stream,
)
from tradyn_env.task import Task
from tradyn_env.vector import TerrainUnicycleVectorEnv

__all__ = [
    "N_CALIBRATION",
    "SPLITS",
    "TaskSet",
    "TaskStream",
    "check_split",
    "check_tuning_split",
    "draw_tasks",
    "env_seed",
    "make_env",
    "make_tasks",
    "parse_task_set",
    "record_calibration",
    "single_task_options",
    "task_options",
    "task_stream",
]

N_CALIBRATION = 10
"""Calibration transitions per task (paper protocol)."""


@dataclass
class TaskSet:
    """Evaluation tasks and their calibration transitions, all arrays with a leading task axis.

    Attributes:
        tasks: the tasks (start ``state`` (4,), ``goal`` (2,), ``robot``, ``terrain``, ``terrain_index``).
        calibration: ``(obs (n, K, 10), actions (n, K, 2), next_obs (n, K, 10))`` from each start.
        split, seed: the set's name.
        env_seed: seed of the evaluation env's noise streams (sub-env ``i`` gets ``env_seed + i``).
    """

    tasks: list[Task]
    calibration: tuple[np.ndarray, np.ndarray, np.ndarray]
    split: str = "test"
    seed: int = 0
    env_seed: int = 0

    @property
    def name(self) -> str:
        """``"<split>/<seed>"``, e.g. ``"test/0"``."""
        return f"{self.split}/{self.seed}"

    def options(self) -> dict:
        """Reset options that put a vector env of ``len(tasks)`` sub-envs into these tasks."""
        return task_options(self.tasks)

    def subset(self, index: Sequence[int] | slice) -> TaskSet:
        """The tasks at ``index`` with their calibration (same name and env seed)."""
        rows = np.arange(len(self.tasks))[index]
        return TaskSet(
            tasks=[self.tasks[int(i)] for i in rows],
            calibration=tuple(c[rows] for c in self.calibration),
            split=self.split,
            seed=self.seed,
            env_seed=self.env_seed,
        )

    def describe(self) -> dict:
        """JSON-ready identity of the set: split, seed and task count."""
        return {"split": self.split, "seed": self.seed, "n_tasks": len(self.tasks)}


def env_seed(split: str, seed: int) -> int:
    """Seed of the evaluation env's noise streams for the set ``split``/``seed``."""
    return int(task_stream(split, seed, "env").generate_state(1)[0])


def make_env(n: int, **env_kwargs) -> TerrainUnicycleVectorEnv:
    """A vector env of ``n`` test-terrain tasks (extra kwargs: noise levels, ``max_episode_steps``)."""
    return TerrainUnicycleVectorEnv(num_envs=n, terrain="test", **env_kwargs)


def record_calibration(
    env: TerrainUnicycleVectorEnv, obs: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apply ``actions`` (n, K, 2) from the env's current tasks, then reset it into the same tasks.

    Call it right after a reset, with the observations (n, 10) that reset returned. Returns
    ``(obs (n, K, 10), actions (n, K, 2), next_obs (n, K, 10))`` (the paper's protocol:
    calibration from the task's start).
    """
    if env.steps.any():
        raise ValueError("record_calibration must be called right after reset (some robots have moved)")
    tasks = env.tasks
    o_list, n_list = [], []
    for k in range(actions.shape[1]):
        nxt, *_ = env.step(actions[:, k])
        o_list.append(obs)
        n_list.append(nxt)
        obs = nxt
    env.reset(options=task_options(tasks))
    return np.stack(o_list, 1), actions, np.stack(n_list, 1)


def make_tasks(
    n_tasks: int = 150, seed: int = 0, split: str = "test", n_calibration: int = N_CALIBRATION, **env_kwargs
) -> TaskSet:
    """Draw the task set ``split``/``seed`` of ``n_tasks`` tasks and record their calibration.

    Args:
        n_tasks: tasks in the set (the first ``n`` of the named stream).
        seed: the set's seed (>= 0).
        split: ``"test"`` (final numbers) or ``"tuning"`` (every choice).
        n_calibration: calibration transitions per task.
        env_kwargs: noise levels of the env that records the calibration (as in the evaluation).
    """
    tasks = draw_tasks(n_tasks, seed, split)
    n_calibration = positive_int("n_calibration", n_calibration)
    seed_env = env_seed(split, seed)
    env = make_env(len(tasks), **env_kwargs)
    obs, _ = env.reset(seed=seed_env, options=task_options(tasks))
    rng = np.random.default_rng(task_stream(split, seed, "calibration"))
    actions = colored_noise_actions(rng, int(n_calibration), (len(tasks),)).astype(np.float32)
    calibration = record_calibration(env, obs, actions)
    env.close()
    return TaskSet(tasks=tasks, calibration=calibration, split=split, seed=int(seed), env_seed=seed_env)
