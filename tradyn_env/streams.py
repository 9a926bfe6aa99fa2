"""Named task streams: a split and a seed name a ``SeedSequence`` stream of tasks, drawn in order.

The public face is :mod:`tradyn_env.tasks`; this module holds what the envs need to play a task
set (``task_set="test/0"``) without importing the vector env.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tradyn_env.checks import positive_int
from tradyn_env.dynamics import RobotParams
from tradyn_env.task import N_TASK_UNIFORMS, EnvConfig, Task, resolve_terrain, tasks_from_uniforms

SPLITS = ("test", "tuning")
"""Task-set splits; both on the test terrains."""

_STREAM_TAG = 0x7A5C5E7  # keeps task streams apart from any other use of small integer seeds
_SPLIT_KEYS = {"test": 0, "tuning": 1}
_PURPOSES = {"tasks": 0, "calibration": 1, "env": 2, "prediction": 3}
_CHUNK = 64  # tasks drawn at a time by a TaskStream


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


def check_seed(seed: object) -> int:
    """Validate a task-set seed (an integer >= 0) and return it as an int."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return int(seed)


def parse_task_set(name: object) -> tuple[str, int]:
    """``(split, seed)`` of a task-set name ``"<split>/<seed>"``, e.g. ``"test/0"`` -> ``("test", 0)``."""
    if not isinstance(name, str):
        raise TypeError(f"task_set must be a str '<split>/<seed>' such as 'test/0', got {name!r}")
    split, sep, seed = name.partition("/")
    if not sep or not seed.isdigit() or split not in SPLITS:
        raise ValueError(
            f"task_set must be '<split>/<seed>' with a split in {list(SPLITS)} and a seed >= 0 "
            f"(e.g. 'test/0'), got {name!r}"
        )
    return split, int(seed)


def task_stream(split: str, seed: int, purpose: str = "tasks") -> np.random.SeedSequence:
    """The seed sequence of one purpose (``tasks``, ``calibration``, ``env``, ``prediction``) of a set."""
    if purpose not in _PURPOSES:
        raise ValueError(f"purpose must be one of {list(_PURPOSES)}, got {purpose!r}")
    return np.random.SeedSequence([_STREAM_TAG, _SPLIT_KEYS[check_split(split)], check_seed(seed), _PURPOSES[purpose]])


def task_options(tasks: Sequence[Task]) -> dict:
    """Vector-env reset options that reproduce ``tasks`` (one per sub-env)."""
    return {
        "state": np.stack([t.state for t in tasks]),
        "goal": np.stack([t.goal for t in tasks]),
        "robot": [t.robot for t in tasks],
        "terrain": [t.terrain if t.terrain_index is None else t.terrain_index for t in tasks],
    }


def single_task_options(task: Task) -> dict:
    """Single-env reset options that reproduce ``task``."""
    return {
        "state": task.state,
        "goal": task.goal,
        "robot": task.robot,
        "terrain": task.terrain if task.terrain_index is None else task.terrain_index,
    }


def _tasks(uniforms: np.ndarray) -> list[Task]:
    """Test-terrain tasks from uniforms (n, N_TASK_UNIFORMS)."""
    states, goals, params, index = tasks_from_uniforms(uniforms, EnvConfig(terrain="test"))
    tasks = []
    for state, goal, p, i in zip(states, goals, params, index, strict=True):
        terrain, terrain_index = resolve_terrain(int(i))
        tasks.append(
            Task(state=state, goal=goal, robot=RobotParams(*p.tolist()), terrain=terrain, terrain_index=terrain_index)
        )
    return tasks


def draw_tasks(n_tasks: int, seed: int = 0, split: str = "test") -> list[Task]:
    """The first ``n_tasks`` tasks of the set ``split``/``seed`` (no calibration, no env)."""
    n_tasks = positive_int("n_tasks", n_tasks)
    return _tasks(np.random.default_rng(task_stream(split, seed)).random((int(n_tasks), N_TASK_UNIFORMS)))


class TaskStream:
    """The tasks of the set ``name`` (``"<split>/<seed>"``) in order; ``stream[i]`` is task ``i``.

    Tasks are drawn as far as they are asked for: task ``i`` equals ``draw_tasks(n, seed, split)[i]``
    for every ``n > i``.
    """

    def __init__(self, name: str) -> None:
        self.split, self.seed = parse_task_set(name)
        self.name = f"{self.split}/{self.seed}"
        self._rng = np.random.default_rng(task_stream(self.split, self.seed))
        self._tasks: list[Task] = []

    def __getitem__(self, index: int) -> Task:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise IndexError(f"a task index must be an integer >= 0, got {index!r}")
        while len(self._tasks) <= index:
            # one generator drawn in chunks: the same doubles as one draw of all rows at once
            self._tasks += _tasks(self._rng.random((_CHUNK, N_TASK_UNIFORMS)))
        return self._tasks[int(index)]
