"""Agents for one evaluation loop: SB3 models (:func:`load_sb3_agents`, :class:`NormalizedPolicy`),
MPC and the oracle (:func:`mpc_agent`, :func:`oracle_agent`) and :class:`RandomPolicy`."""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tradyn_agent.baselines.hyperparams import _GOAL_CONDITIONED, ALGOS, GOAL_ENV_ID, PolicyLike, _algo_class
from tradyn_agent.baselines.training import _read_record, vecnormalize_path

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

    from tradyn_agent.planning.optimizer import PlannerConfig


class RandomPolicy:
    """Uniform random actions in a ``Box`` action space, with SB3's ``predict`` contract.

    ``predict`` returns one action of the space's shape for a single observation (1-D array, or a
    dict of 1-D arrays) and ``(n, *shape)`` actions for ``n`` stacked observations.
    """

    def __init__(self, action_space: spaces.Box, seed: int = 0) -> None:
        if not isinstance(action_space, spaces.Box):
            raise TypeError(f"action_space must be a gymnasium Box, got {type(action_space).__name__}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(f"action_space must be bounded, got {action_space}")
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(actions, state)``: uniform actions, ``state`` returned unchanged."""
        if isinstance(observation, Mapping):
            observation = (
                observation["observation"] if "observation" in observation else next(iter(observation.values()))
            )
        obs = np.asarray(observation)
        shape = self.action_space.shape if obs.ndim <= 1 else (obs.shape[0], *self.action_space.shape)
        low, high = self.action_space.low, self.action_space.high
        return self.rng.uniform(low, high, size=shape).astype(self.action_space.dtype), state


@dataclass
class Agent:
    """An entry of :func:`evaluate_agents` whose policy is built on the evaluation env.

    Attributes:
        make: builds the policy from the evaluation env (MPC and the oracle read the env's map).
        on_reset: optional hook ``(policy, env, calibration)`` run right after each reset, with the
            task's calibration transitions ``(obs (K, 10), actions (K, 2), next_obs (K, 10))``
            from its task set; it may step and reset the env (the loop re-reads
            ``env.unwrapped.last_obs``).
        goal_conditioned: evaluate on ``TerrainUnicycleGoal-v0`` (dict observations), same tasks.
        train_env_steps, train_wall_time_s: training cost for the report (None: not applicable).
    """

    make: Callable[[gym.Env], PolicyLike]
    on_reset: Callable[[Any, gym.Env, int], None] | None = None
    goal_conditioned: bool = False
    train_env_steps: int | None = None
    train_wall_time_s: float | None = None


def calibrate_on_reset(policy, env: gym.Env, calibration: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    """Paper protocol: calibrate an MPC policy with the task's calibration transitions from its start."""
    policy.calibrate(*calibration)


def mpc_agent(
    calibrate: bool, preset: str | PlannerConfig | None = None, name: str = "tradyn", cost: str = "reward"
) -> Agent:
    """MPC with a shipped TRADYN model; with ``calibrate``, calibrated per episode (no online
    updates). ``cost``: ``"reward"`` plans for the evaluation env's reward (the benchmark's
    objective), ``"paper"`` with the paper's cost; ``preset`` None: the cost's own
    (:data:`~tradyn_agent.configs.COST_PRESETS`)."""
    from tradyn_agent.planning.policy import MPCPolicy

    def make(env: gym.Env) -> PolicyLike:
        return MPCPolicy.from_pretrained(
            env, model=name, use_context=calibrate, preset=preset, online_calibration=False, cost=cost
        )

    return Agent(make=make, on_reset=calibrate_on_reset if calibrate else None)


def oracle_agent(preset: str | PlannerConfig | None = None, cost: str = "reward") -> Agent:
    """The planner on the true simulator, robot and friction (an upper bound for MPC); ``cost`` as
    for :func:`mpc_agent`."""
    from tradyn_agent.planning.policy import OraclePolicy

    return Agent(make=lambda env: OraclePolicy.from_env(env, preset=preset, cost=cost))


_MODEL_FILE = re.compile(rf"({'|'.join(re.escape(a) for a in ALGOS)})_seed(-?\d+)\.zip")
_CHECKPOINT_FILE = re.compile(rf"({'|'.join(re.escape(a) for a in ALGOS)})_seed(-?\d+)_\d+_steps\.zip")


def load_sb3_agents(folder: str | Path, device: str = "cpu") -> dict[str, Agent]:
    """The final models ``<algo>_seed<seed>.zip`` of :func:`train_baseline` in ``folder``, keyed by stem.

    Checkpoints (``<algo>_seed<N>_<steps>_steps.zip``) are skipped; every other ``.zip`` is skipped
    with a warning that names it. Training steps and wall time come from the JSON record.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"agents folder {str(folder)!r} does not exist")
    agents = {}
    for path in sorted(folder.glob("*.zip")):
        match = _MODEL_FILE.fullmatch(path.name)
        if match is None:
            if not _CHECKPOINT_FILE.fullmatch(path.name):
                warnings.warn(
                    f"{path} is not evaluated: model files are named <algo>_seed<N>.zip with algo one of "
                    f"{list(ALGOS)} (checkpoints <algo>_seed<N>_<steps>_steps.zip are skipped)",
                    stacklevel=2,
                )
            continue
        algo = match[1]
        record = _read_record(path.with_suffix(".json")) or {}
        agents[path.stem] = Agent(
            make=_sb3_loader(algo, path, device),
            goal_conditioned=algo in _GOAL_CONDITIONED,
            train_env_steps=record.get("env_steps"),
            train_wall_time_s=record.get("wall_time_s"),
        )
    return agents


def _sb3_loader(algo: str, path: Path, device: str) -> Callable[[gym.Env], PolicyLike]:
    def make(env: gym.Env) -> PolicyLike:
        # HerReplayBuffer needs an env at load time; a separate one keeps the evaluation env untouched.
        load_env = gym.make(GOAL_ENV_ID) if algo in _GOAL_CONDITIONED else None
        model = _algo_class(algo).load(path, env=load_env, device=device)
        stats = vecnormalize_path(path)
        return NormalizedPolicy(model, stats) if stats.is_file() else model

    return make


class NormalizedPolicy:
    """An SB3 model trained under ``VecNormalize``, fed observations normalised with the training
    run's frozen statistics (``<algo>_seed<N>_vecnormalize.pkl``); SB3's ``predict`` contract."""

    def __init__(self, model: BaseAlgorithm, stats: str | Path) -> None:
        import pickle

        with open(stats, "rb") as f:
            self.normalizer = pickle.load(f)  # VecNormalize without its venv (SB3 pickles it so)
        self.normalizer.training = False
        self.model = model
        self.observation_space = model.observation_space

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The model's ``(actions, state)`` for the normalised ``observation``."""
        obs = self.normalizer.normalize_obs(np.asarray(observation, dtype=np.float32))
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
