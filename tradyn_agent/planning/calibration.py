"""Calibration: transitions from each task's start state that the context encoder turns into a belief.

:func:`collect_calibration` records them from a live env (single or vector), then puts it back
into the same task. The evaluation's protocol, given actions, from a native vector env's current
tasks, is :func:`tradyn_env.tasks.record_calibration` (:func:`tradyn_env.tasks.make_tasks` uses it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from tradyn_agent.planning.envaccess import local_subenvs
from tradyn_env.checks import positive_int
from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.noise import colored_noise_actions
from tradyn_env.tasks import record_calibration, task_options
from tradyn_env.vector import TerrainUnicycleVectorEnv

__all__ = ["collect_calibration"]


def collect_calibration(env, n: int = 10, seed: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Record ``n`` colored-noise transitions from the current task's start state, then put the env
    back into the same task (same start, goal, robot and terrain).

    Call it right after ``env.reset``. ``env`` is a single ``TerrainUnicycle-v0`` (wrapped or not),
    or a vector env whose sub-envs run in this process (native, Gymnasium ``SyncVectorEnv``, SB3
    ``DummyVecEnv``, also under ``VecNormalize``; the transitions are in physical units).

    Returns:
        ``(obs, actions, next_obs)``: ``(n, 10), (n, 2), (n, 10)`` for a single env and
        ``(n_envs, n, 10), (n_envs, n, 2), (n_envs, n, 10)`` for a vector env (sub-env ``i``
        draws its noise from ``seed + i``), which :meth:`MPCPolicy.calibrate` accepts.
    """
    n = positive_int("n", n)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise TypeError(f"seed must be an int or None, got {seed!r}")
    n = int(n)
    base = getattr(env, "unwrapped", None)
    if isinstance(base, TerrainUnicycleEnv):
        return _collect_single(env, base, n, seed)
    if isinstance(base, TerrainUnicycleVectorEnv):
        if base.steps.any():
            raise ValueError("collect_calibration must be called right after reset (some robots have moved)")
        obs, _ = base.reset(options=task_options(base.tasks))  # the same tasks: their start observations
        rng = np.random.default_rng(seed)
        return record_calibration(base, obs, colored_noise_actions(rng, n, (base.num_envs,)).astype(np.float32))
    subenvs = local_subenvs(env)
    if subenvs is None:
        raise TypeError(
            "collect_calibration needs a TerrainUnicycle-v0 env or a vector env whose sub-envs run in this process "
            f"(native, SyncVectorEnv, DummyVecEnv), got {type(env).__name__}; with sub-envs in worker processes, "
            "record calibration in each worker, or plan with online_calibration=True instead"
        )
    parts = [collect_calibration(e, n, None if seed is None else int(seed) + i) for i, e in enumerate(subenvs)]
    return tuple(np.stack([p[j] for p in parts]) for j in range(3))


def _collect_single(env: gym.Env, base: TerrainUnicycleEnv, n: int, seed: int | None):
    task = {
        "state": base.start,
        "goal": base.goal,
        "robot": base.robot,
        "terrain": base.terrain_index if base.terrain_index is not None else base.terrain,
    }
    if base.elapsed_steps != 0:
        raise ValueError("collect_calibration must be called right after reset (the robot has moved)")
    actions = colored_noise_actions(np.random.default_rng(seed), n).astype(np.float32)
    obs_list, next_list = [], []
    obs = _flat(base.last_obs)
    for k in range(n):
        next_obs = _flat(base.step(actions[k])[0])
        obs_list.append(obs)
        next_list.append(next_obs)
        obs = next_obs
    env.reset(options=task)
    return np.stack(obs_list), actions, np.stack(next_list)


def _flat(obs) -> np.ndarray:
    """A (10,) float32 observation from a flat or goal-conditioned one."""
    if isinstance(obs, dict):
        return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)
    return np.asarray(obs, dtype=np.float32)
