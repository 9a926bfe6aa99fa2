"""One evaluation loop over the same tasks for every agent (:func:`evaluate_agents`,
:func:`evaluate_run`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tradyn_agent.baselines.agents import Agent, load_sb3_agents
from tradyn_agent.baselines.hyperparams import REWARD_MODE, PolicyLike
from tradyn_agent.baselines.training import _env_id, run_name
from tradyn_env.checks import positive_int
from tradyn_env.task import REWARD_MODES
from tradyn_env.tasks import TaskSet, make_tasks, single_task_options

if TYPE_CHECKING:
    pass


class CallablePolicy:
    """A plain callable ``obs -> action`` with SB3's ``predict`` contract (``state`` returned unchanged)."""

    def __init__(self, function: Callable[[Any], Any]) -> None:
        if not callable(function):
            raise TypeError(f"function must be callable obs -> action, got {type(function).__name__}")
        self.function = function

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(function(observation), state)``."""
        return np.asarray(self.function(observation)), state


def _as_agent(name: str, agent: Agent | PolicyLike | Callable[[Any], Any]) -> Agent:
    if isinstance(agent, Agent):
        return agent
    if not callable(getattr(agent, "predict", None)):
        if not callable(agent):
            raise TypeError(
                f"agent {name!r} must be an Agent, have a predict() method or be a callable obs -> action, "
                f"got {type(agent).__name__}"
            )
        agent = CallablePolicy(agent)
    goal_conditioned = isinstance(getattr(agent, "observation_space", None), spaces.Dict)
    return Agent(make=lambda env: agent, goal_conditioned=goal_conditioned)


def _run_agent(agent: Agent, taskset: TaskSet, reward_mode: str) -> dict[str, Any]:
    env = gym.make(_env_id(agent.goal_conditioned), terrain="test", reward_mode=reward_mode)
    policy = agent.make(env)
    success, energy, distance, seconds, returns = [], [], [], [], []
    steps = 0
    for k, task in enumerate(taskset.tasks):
        obs, info = env.reset(seed=taskset.env_seed + k, options=single_task_options(task))
        if agent.on_reset is not None:
            agent.on_reset(policy, env, tuple(c[k] for c in taskset.calibration))
            obs = env.unwrapped.last_obs
        start, done, episode_return = True, False, 0.0
        while not done:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, state=None, episode_start=np.array([start]), deterministic=True)
            seconds.append(time.perf_counter() - t0)
            obs, reward, terminated, truncated, info = env.step(action)
            episode_return += float(reward)
            start, done = False, terminated or truncated
            steps += 1
        returns.append(episode_return)
        success.append(bool(info["is_success"]))
        energy.append(float(info["throttle_energy"]))
        distance.append(float(info["distance"]))
    env.close()
    return {
        "episodes": len(taskset.tasks),
        "split": taskset.split,
        "seed": taskset.seed,
        "reward_mode": reward_mode,
        "return": float(np.mean(returns)),
        "success_rate": float(np.mean(success)),
        "energy": float(np.mean(energy)),
        "final_distance": float(np.mean(distance)),
        "decision_time_s": float(np.mean(seconds)),
        "env_steps": steps,
        "train_env_steps": agent.train_env_steps,
        "train_wall_time_s": agent.train_wall_time_s,
        "per_episode": {"success": success, "energy": energy, "final_distance": distance, "return": returns},
    }


def evaluate_agents(
    agents: Mapping[str, Agent | PolicyLike | Callable[[Any], Any]],
    n_episodes: int,
    seed: int = 0,
    split: str = "test",
    reward_mode: str = REWARD_MODE,
) -> dict[str, dict[str, Any]]:
    """Run every agent on the same tasks: the first ``n_episodes`` tasks of the task set
    ``split``/``seed`` (:func:`tradyn_agent.evaluation.protocols.make_tasks`, the planning evaluation's
    tasks), 50 steps each, calibrated agents with the set's calibration transitions.

    Args:
        agents: name -> a policy-like object (SB3 model, :class:`RandomPolicy`; SB3 models with a
            dict observation space get the goal-conditioned env), a plain callable ``obs -> action``
            or an :class:`Agent` (see :func:`mpc_agent`, :func:`oracle_agent`, :func:`load_sb3_agents`).
        n_episodes: episodes (tasks) per agent.
        seed, split: the task set.
        reward_mode: the reward whose episode return is scored (default: the benchmark's
            objective, :data:`REWARD_MODE`, with the env's default weights).

    Returns:
        name -> ``return`` (mean undiscounted episode return under ``reward_mode``),
        ``success_rate`` (final distance < 5 cm), ``energy`` (mean final sum of squared
        throttle), ``final_distance`` (mean, m), ``decision_time_s`` (mean ``predict`` time per
        step), ``train_env_steps``, ``train_wall_time_s``, and the ``per_episode`` lists.
    """
    if not isinstance(agents, Mapping) or not agents:
        raise ValueError(f"agents must be a non-empty mapping of name -> agent, got {agents!r}")
    n_episodes = positive_int("n_episodes", n_episodes)
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode must be one of {list(REWARD_MODES)}, got {reward_mode!r}")
    specs = {str(name): _as_agent(str(name), agent) for name, agent in agents.items()}
    taskset = make_tasks(n_episodes, seed, split)
    return {name: _run_agent(spec, taskset, reward_mode) for name, spec in specs.items()}


def evaluate_run(
    algo: str, seed: int, train_dir: Path, n_tasks: int, split: str, eval_seed: int, reward_mode: str
) -> dict[str, Any]:
    """Scores of the final model ``<algo>_seed<seed>.zip`` in ``train_dir`` on the first ``n_tasks``
    tasks of ``split``/``eval_seed``: mean ``return`` under ``reward_mode``, success, energy, final
    distance, decision time, and ``per_task`` lists."""
    agent = load_sb3_agents(train_dir)[run_name(algo, seed)]
    metrics = evaluate_agents({"agent": agent}, n_tasks, seed=eval_seed, split=split, reward_mode=reward_mode)["agent"]
    return {
        "env_steps": agent.train_env_steps,
        "wall_time_s": agent.train_wall_time_s,
        "n_tasks": n_tasks,
        "reward_mode": reward_mode,
        "return": metrics["return"],
        "success_rate": metrics["success_rate"],
        "energy": metrics["energy"],
        "final_distance": metrics["final_distance"],
        "decision_time_s": metrics["decision_time_s"],
        "per_task": metrics["per_episode"],
    }
