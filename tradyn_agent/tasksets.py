"""Evaluation task sets that cannot overlap: each is named by its split and seed.

A task set draws its tasks from its own ``numpy.random.SeedSequence`` stream, whose entropy holds
the split and the seed, so two sets with different names share no task whatever their sizes, and
a set of ``n`` tasks is the first ``n`` tasks of any larger set of the same name.

- ``"test"``: the held-out tasks for final numbers (seed 0 is the published test set).
- ``"tuning"``: tasks for every choice (presets, fine-tunes, ensemble members, diagnostics).

Both splits use the test terrains (layouts 50..99) and the paper's protocol: robot parameters from
the paper's ranges, start and goal uniform in [0.1, 0.9)^2, ``v0 = 0``, heading uniform. Each task
comes with 10 colored-noise calibration transitions from its start state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tradyn_agent.calibration import record_calibration, task_options
from tradyn_env.dynamics import RobotParams
from tradyn_env.noise import colored_noise_actions
from tradyn_env.task import N_TASK_UNIFORMS, EnvConfig, Task, resolve_terrain, tasks_from_uniforms
from tradyn_env.vector import TerrainUnicycleVectorEnv

SPLITS = ("test", "tuning")
"""Task-set splits; both on the test terrains."""
N_CALIBRATION = 10
"""Calibration transitions per task (paper protocol)."""

_STREAM_TAG = 0x7A5C5E7  # keeps task streams apart from any other use of small integer seeds
_SPLIT_KEYS = {"test": 0, "tuning": 1}
_PURPOSES = {"tasks": 0, "calibration": 1, "env": 2, "prediction": 3}


def check_split(split: object) -> str:
    """Validate a split name and return it."""
    if not isinstance(split, str):
        raise TypeError(f"split must be a str, one of {list(SPLITS)}, got {split!r}")
    if split not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")
    return split


def check_tuning_split(split: str) -> str:
    """``split`` if it is a tuning split; the test split is refused (it is for final numbers only)."""
    if check_split(split) == "test":
        raise ValueError("the test split is held out for final numbers; tune and diagnose on split='tuning'")
    return split


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return int(seed)


def task_stream(split: str, seed: int, purpose: str = "tasks") -> np.random.SeedSequence:
    """The seed sequence of one purpose (``tasks``, ``calibration``, ``env``, ``prediction``) of a set."""
    return np.random.SeedSequence([_STREAM_TAG, _SPLIT_KEYS[check_split(split)], _check_seed(seed), _PURPOSES[purpose]])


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


def make_env(n: int, **env_kwargs) -> TerrainUnicycleVectorEnv:
    """A vector env of ``n`` test-terrain tasks (extra kwargs: noise levels, ``max_episode_steps``)."""
    return TerrainUnicycleVectorEnv(num_envs=n, terrain="test", **env_kwargs)


def draw_tasks(n_tasks: int, seed: int = 0, split: str = "test") -> list[Task]:
    """The first ``n_tasks`` tasks of the set ``split``/``seed`` (no calibration, no env)."""
    if isinstance(n_tasks, bool) or not isinstance(n_tasks, (int, np.integer)) or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer, got {n_tasks!r}")
    uniforms = np.random.default_rng(task_stream(split, seed)).random((int(n_tasks), N_TASK_UNIFORMS))
    states, goals, params, index = tasks_from_uniforms(uniforms, EnvConfig(terrain="test"))
    tasks = []
    for state, goal, p, i in zip(states, goals, params, index, strict=True):
        terrain, terrain_index = resolve_terrain(int(i))
        tasks.append(
            Task(state=state, goal=goal, robot=RobotParams(*p.tolist()), terrain=terrain, terrain_index=terrain_index)
        )
    return tasks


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
    if isinstance(n_calibration, bool) or not isinstance(n_calibration, (int, np.integer)) or n_calibration < 1:
        raise ValueError(f"n_calibration must be a positive integer, got {n_calibration!r}")
    env_seed = int(task_stream(split, seed, "env").generate_state(1)[0])
    env = make_env(len(tasks), **env_kwargs)
    obs, _ = env.reset(seed=env_seed, options=task_options(tasks))
    rng = np.random.default_rng(task_stream(split, seed, "calibration"))
    actions = colored_noise_actions(rng, int(n_calibration), (len(tasks),)).astype(np.float32)
    calibration = record_calibration(env, obs, actions)
    env.close()
    return TaskSet(tasks=tasks, calibration=calibration, split=split, seed=int(seed), env_seed=env_seed)
