"""Model-free RL baselines (Stable-Baselines3) against TRADYN's MPC on ``TerrainUnicycle-v0``.

Every agent is asked for one objective, :data:`REWARD_MODE` (``reward_mode="terminal"``): the
baselines train on it and are scored by its return; the MPC agents and the oracle plan with
``cost="reward"`` for it.

- :data:`HYPERPARAMS`: SAC, PPO, TD3 and SAC+HER settings, adapted from rl-zoo3's tuned presets.
- :func:`train_baseline`: resumable training on the training terrains (random robot per episode).
- :func:`evaluate_agents`: one evaluation loop over the same test tasks for every agent (SB3
  models, MPC with and without calibration, the oracle planner, :class:`RandomPolicy`).
- :func:`write_report`: a markdown table and a bar plot (``tradyn baselines evaluate`` writes them
  under ``--out``, default ``results/baselines/``; docs/benchmarks.md is written by
  ``tradyn sweep report --write-docs`` from the baselines sweep).
- :func:`register_cli`: the ``tradyn baselines train|evaluate`` subcommands.

Stable-Baselines3 (extra ``tradyn[sb3]``) and matplotlib (``tradyn[plot]``) are imported only
where needed, so importing this module (and registering the CLI) works without them.

The same presets ship in rl-zoo3's format in ``tradyn_agent/zoo_hyperparams/`` (``sac.yml``,
``sac_her.yml``, ``td3.yml``, ``ppo.yml``) for ``python -m rl_zoo3.train ... -conf FILE``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import re
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import tradyn_env  # registers TerrainUnicycle-v0
from tradyn_agent.argtypes import add_threads_arg, positive_int
from tradyn_agent.files import markers, write_marked_section, write_text
from tradyn_agent.interrupts import JobInterrupted, stop_on_signals, stop_requested, stop_signal
from tradyn_agent.provenance import describe_file, git_commit, machine_description, package_version, run_metadata
from tradyn_agent.tables import format_duration, text_table
from tradyn_env.published import REFERENCE_MODE, beside_published, load_published
from tradyn_env.task import REWARD_MODES
from tradyn_env.tasks import SPLITS, TaskSet, make_tasks, single_task_options

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

    from tradyn_agent.planning import PlannerConfig

ENV_ID = "TerrainUnicycle-v0"
GOAL_ENV_ID = "TerrainUnicycleGoal-v0"
"""The goal-conditioned variant (dict observations, ``compute_reward``) that SAC + HER trains on."""
EPISODE_STEPS = tradyn_env.MAX_EPISODE_STEPS
"""Steps per evaluation episode (the env's time limit; no early termination)."""
REWARD_MODE = REFERENCE_MODE
"""The benchmark's objective: every baseline trains on, and every agent is scored by, the return
under ``reward_mode="terminal"`` with the env's default weights (docs/env.md, "Rewards")."""
# Starting points (rl-zoo3 2.9.2, hyperparams/*.yml): SAC Pendulum-v1 / FetchReach-v1, TD3
# Pendulum-v1, PPO Pendulum-v1, HER parking-v0 (tqc.yml) / FetchReach-v1 (sac.yml). Common changes
# for this task: gamma 0.98 (1 / (1 - gamma) = 50 = the episode length, as in parking-v0 and TD3
# Pendulum-v1), no VecNormalize (observations are already O(1): positions and goals in [0, 1] m,
# colours in [0, 1], v in [-5, 5] m/s; and saved models stay self-contained), learning_starts
# of about 20 episodes (presets with 10k random steps would spend most small budgets exploring),
# and replay buffers of 2e5 (TD3 Pendulum-v1) so that resumable checkpoints stay ~20 MB.
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "sac": {
        "policy": "MlpPolicy",
        "learning_rate": 1e-3,  # sac.yml Pendulum-v1 (the only change there from SB3's 3e-4)
        "buffer_size": 200_000,  # td3.yml Pendulum-v1 (SB3 default 1e6); 4000 episodes
        "learning_starts": 1000,  # sac.yml FetchReach-v1; 20 random episodes (SB3 default 100)
        "batch_size": 256,  # SB3 default = sac.yml LunarLanderContinuous-v3, FetchReach-v1
        "tau": 0.005,  # SB3 default
        "gamma": 0.98,  # parking-v0 / td3 Pendulum-v1: horizon of one 50-step episode
        "train_freq": 1,  # SB3 default: one gradient step per env step
        "gradient_steps": 1,
        "ent_coef": "auto",  # SB3 default (learned temperature)
        "policy_kwargs": {"net_arch": [256, 256]},  # SB3 default (sac.yml Pendulum-v1 keeps it)
    },
    # PPO: the best of 20 trials of the study in benchmarks/sweeps/tune.toml (trial 21, mean return
    # 9.27 on the first 50 tasks of tuning/0 at 500,000 env steps), searched on top of rl-zoo3's
    # PPO Pendulum-v1 preset (n_envs 4, n_steps 512, batch 64, 10 epochs, lr 1e-3, gamma 0.98,
    # gae_lambda 0.95, clip 0.2, ent_coef 0, use_sde with sde_sample_freq 4), which reached 34 %
    # at 5 cm on test/0 under the distance reward. Summary in docs/benchmarks.md, "Tuning".
    "ppo": {
        "policy": "MlpPolicy",
        "n_envs": 16,
        "normalize": True,  # VecNormalize on observations and rewards
        "n_steps": 128,
        "batch_size": 64,
        "n_epochs": 5,
        "learning_rate": 0.00016035901589828838,
        "gamma": 0.9849243671461503,
        "gae_lambda": 0.9710622501073933,
        "clip_range": 0.2,
        "ent_coef": 3.382476067927209e-08,
        "max_grad_norm": 0.4097062135768213,
        "use_sde": False,
        "policy_kwargs": {"net_arch": {"pi": [256, 256], "vf": [256, 256]}, "activation_fn": "tanh"},
    },
    "td3": {
        "policy": "MlpPolicy",
        "learning_rate": 1e-3,  # td3.yml Pendulum-v1
        "buffer_size": 200_000,  # td3.yml Pendulum-v1
        "learning_starts": 1000,  # td3.yml Pendulum-v1 uses 10000; 20 episodes as for SAC
        "batch_size": 256,  # SB3 default
        "gamma": 0.98,  # td3.yml Pendulum-v1
        "train_freq": 1,  # td3.yml Pendulum-v1
        "gradient_steps": 1,  # td3.yml Pendulum-v1
        "noise_type": "normal",  # td3.yml Pendulum-v1: Gaussian action noise ...
        "noise_std": 0.1,  # ... of std 0.1 (actions in [-1, 1])
        "policy_kwargs": {"net_arch": [400, 300]},  # td3.yml Pendulum-v1
    },
    "sac-her": {
        "policy": "MultiInputPolicy",  # dict observations (TerrainUnicycleGoal-v0)
        "learning_rate": 1.5e-3,  # tqc.yml parking-v0
        "buffer_size": 200_000,  # parking-v0 uses 1e6; as for SAC
        "learning_starts": 500,  # tqc.yml parking-v0
        "batch_size": 512,  # tqc.yml parking-v0
        "tau": 0.005,  # tqc.yml parking-v0
        "gamma": 0.98,  # tqc.yml parking-v0
        "train_freq": 1,  # SB3 default
        "gradient_steps": 1,
        "ent_coef": "auto",  # sac.yml FetchReach-v1
        "replay_buffer_class": "HerReplayBuffer",
        # sac.yml FetchReach-v1 and SB3's default ("future"; parking-v0 uses "episode"): 4 relabelled goals per real one;
        # copy_info_dict: compute_reward reads the step's throttle, previous position and last step from info
        "replay_buffer_kwargs": {"goal_selection_strategy": "future", "n_sampled_goal": 4, "copy_info_dict": True},
        "policy_kwargs": {"net_arch": [256, 256]},  # as the SAC baseline, so HER is the only difference
    },
}
"""Hyperparameters per algorithm, in rl-zoo3's vocabulary (``n_envs``, ``noise_type``, ``noise_std``
and ``replay_buffer_class`` by name; everything else goes to the SB3 constructor)."""

ALGOS = tuple(HYPERPARAMS)
_GOAL_CONDITIONED = {"sac-her"}


class PolicyLike(Protocol):
    """Anything with Stable-Baselines3's ``predict`` contract."""

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True) -> tuple[Any, Any]: ...


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------


def _sb3():
    """The Stable-Baselines3 module, with an install hint when it is missing."""
    try:
        import stable_baselines3
    except ImportError as exc:
        raise ImportError("the baselines need Stable-Baselines3: pip install 'tradyn[sb3]'") from exc
    return stable_baselines3


def _algo_class(algo: str) -> type[BaseAlgorithm]:
    sb3 = _sb3()
    return {"sac": sb3.SAC, "ppo": sb3.PPO, "td3": sb3.TD3, "sac-her": sb3.SAC}[algo]


def _check_algo(algo: str) -> None:
    if algo not in HYPERPARAMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {list(ALGOS)}")


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _constructor_kwargs(params: dict[str, Any], action_space: spaces.Box) -> dict[str, Any]:
    """SB3 constructor kwargs from rl-zoo3-style ``params`` (noise and buffer class by name)."""
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    # A deep copy: SB3 adds entries to policy_kwargs, which would change the recorded hyperparameters.
    kwargs = copy.deepcopy({k: v for k, v in params.items() if k not in _ZOO_ONLY})
    noise_type = params.get("noise_type")
    n = action_space.shape[0]
    if noise_type in _NOISES:
        noise = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}[noise_type]
        kwargs["action_noise"] = noise(np.zeros(n), np.full(n, float(params["noise_std"])))
    elif noise_type is not None:
        raise ValueError(f"noise_type must be one of {list(_NOISES)} or absent, got {noise_type!r}")
    activation = kwargs.get("policy_kwargs", {}).get("activation_fn")
    if activation is not None:
        kwargs["policy_kwargs"]["activation_fn"] = _activation(activation)
    buffer = params.get("replay_buffer_class")
    if buffer == "HerReplayBuffer":
        kwargs["replay_buffer_class"] = HerReplayBuffer
    elif buffer is not None:
        raise ValueError(f"replay_buffer_class must be 'HerReplayBuffer' or absent, got {buffer!r}")
    return kwargs


_ZOO_ONLY = ("policy", "n_envs", "noise_type", "noise_std", "normalize")
"""rl-zoo3 hyperparameters that are not SB3 constructor arguments."""
_NOISES = ("normal", "ornstein-uhlenbeck")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
"""``policy_kwargs["activation_fn"]`` by name (hyperparameters stay JSON; rl-zoo3's names)."""


def _activation(name: Any) -> type:
    import torch.nn as nn

    if name not in ACTIVATIONS:
        raise ValueError(f"policy_kwargs['activation_fn'] must be one of {list(ACTIVATIONS)}, got {name!r}")
    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[name]


def normalize_kwargs(params: Mapping[str, Any]) -> dict[str, Any] | None:
    """VecNormalize's kwargs from rl-zoo3's ``normalize`` hyperparameter (``True``, or a dict such
    as ``{"norm_obs": True, "norm_reward": False}``); None where it is absent or false. Reward
    normalisation discounts with the algorithm's ``gamma``, as rl-zoo3 does."""
    normalize = params.get("normalize", False)
    if normalize is False or normalize is None:
        return None
    if normalize is True:
        kwargs: dict[str, Any] = {}
    elif isinstance(normalize, Mapping):
        kwargs = dict(normalize)
        unknown = sorted(set(kwargs) - {"norm_obs", "norm_reward", "clip_obs", "clip_reward", "epsilon"})
        if unknown:
            raise ValueError(f"normalize takes norm_obs, norm_reward, clip_obs, clip_reward, epsilon; got {unknown}")
    else:
        raise TypeError(f"normalize must be a bool or a dict of VecNormalize arguments, got {normalize!r}")
    if kwargs.get("norm_reward", True) and "gamma" in params:
        kwargs["gamma"] = float(params["gamma"])
    return kwargs


def check_hyperparams(algo: str, params: Mapping[str, Any]) -> None:
    """Refuse, before anything trains, hyperparameters that ``algo``'s SB3 constructor does not take
    (a typo such as ``learning_startz``) and bad values of rl-zoo3's own entries."""
    _check_algo(algo)
    import inspect

    taken = set(inspect.signature(_algo_class(algo).__init__).parameters) - {"self", "env"}
    unknown = sorted(set(params) - taken - set(_ZOO_ONLY))
    if unknown:
        import difflib

        known = sorted(taken | set(_ZOO_ONLY))
        close = {name: difflib.get_close_matches(name, known, n=1) for name in unknown}
        hint = "; ".join(f"did you mean {match[0]!r} for {name!r}?" for name, match in close.items() if match)
        raise ValueError(
            f"hyperparams {unknown} are not arguments of {algo}'s constructor "
            f"({_algo_class(algo).__name__}) nor rl-zoo3 entries {list(_ZOO_ONLY)}" + (f"; {hint}" if hint else "")
        )
    if "n_envs" in params:
        _check_positive_int("hyperparams['n_envs']", params["n_envs"])
    noise = params.get("noise_type")
    if noise is not None and noise not in _NOISES:
        raise ValueError(f"noise_type must be one of {list(_NOISES)} or absent, got {noise!r}")
    if noise is not None and "noise_std" not in params:
        raise ValueError(f"noise_type {noise!r} needs noise_std")
    policy_kwargs = params.get("policy_kwargs") or {}
    if not isinstance(policy_kwargs, Mapping):
        raise TypeError(f"policy_kwargs must be a dict, got {policy_kwargs!r}")
    if policy_kwargs.get("activation_fn") is not None:
        _activation(policy_kwargs["activation_fn"])
    if params.get("replay_buffer_class") == "HerReplayBuffer" and not (params.get("replay_buffer_kwargs") or {}).get(
        "copy_info_dict"
    ):
        raise ValueError(
            "HerReplayBuffer needs replay_buffer_kwargs['copy_info_dict'] = True here: the goal env's compute_reward "
            "reads the step's throttle, previous position and last step from its info"
        )
    normalize_kwargs(params)


def _env_id(goal_conditioned: bool) -> str:
    return GOAL_ENV_ID if goal_conditioned else ENV_ID


def _train_env(algo: str, n_envs: int, out: Path, prefix: str, append: bool, env_kwargs: Mapping[str, Any]) -> VecEnv:
    """``n_envs`` training envs (``env_kwargs``: train terrains, random robots, the reward), each
    in a Monitor writing to ``out``."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    def factory(rank: int) -> Callable[[], gym.Env]:
        def make() -> gym.Env:
            env = gym.make(_env_id(algo in _GOAL_CONDITIONED), **env_kwargs)
            return Monitor(
                env, str(out / f"{prefix}_env{rank}"), info_keywords=("is_success",), override_existing=not append
            )

        return make

    return DummyVecEnv([factory(r) for r in range(n_envs)])


def _read_record(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _latest_checkpoint(out: Path, prefix: str) -> tuple[int, Path, Path, Path] | None:
    """``(env steps, model zip, replay-buffer pkl, VecNormalize pkl)`` of the newest checkpoint or
    finished model in ``out`` (the pkl files may be absent)."""
    found = []  # (steps, is_final, zip, pkls): the finished model wins a tie with its last checkpoint
    for path in out.glob(f"{prefix}_*_steps.zip"):
        match = re.fullmatch(rf"{re.escape(prefix)}_(\d+)_steps\.zip", path.name)
        if match:
            buffer = out / f"{prefix}_replay_buffer_{match[1]}_steps.pkl"
            found.append((int(match[1]), False, path, buffer, out / f"{prefix}_vecnormalize_{match[1]}_steps.pkl"))
    record = _read_record(out / f"{prefix}.json")
    if record is not None and record.get("status") == "done" and (out / f"{prefix}.zip").is_file():
        final = (out / f"{prefix}.zip", out / f"{prefix}_replay_buffer.pkl", vecnormalize_path(out / f"{prefix}.zip"))
        found.append((int(record["env_steps"]), True, *final))
    if not found:
        return None
    steps, _, model, buffer, norm = max(found, key=lambda item: item[:2])
    return steps, model, buffer, norm


def vecnormalize_path(model: Path) -> Path:
    """The VecNormalize statistics saved beside a final model ``<algo>_seed<N>.zip``."""
    return model.with_name(f"{model.stem}_vecnormalize.pkl")


def _prune(out: Path, pattern: str, keep: Path) -> None:
    """Delete the files of ``out`` matching ``pattern`` other than ``keep`` (checkpoint replay
    buffers are ~20 MB each; only the newest is needed to resume)."""
    for path in out.glob(pattern):
        if path != keep:
            path.unlink()


def train_baseline(
    algo: str,
    total_timesteps: int,
    seed: int,
    out: str | Path,
    progress: bool = True,
    checkpoint_every: int | None = None,
    *,
    hyperparams: Mapping[str, Any] | None = None,
    device: str = "cpu",
    reward_mode: str = REWARD_MODE,
) -> Path:
    """Train ``algo`` on the training terrains for ``total_timesteps`` env steps in all; resumable.

    Writes to ``out``: ``<algo>_seed<seed>.zip`` (the model), ``<algo>_seed<seed>.json`` (env steps,
    wall time in s, env kwargs, hyperparameters, updated at every checkpoint), checkpoints
    ``<algo>_seed<seed>_<steps>_steps.zip`` (+ the newest replay buffer), Monitor CSVs and, with
    the ``normalize`` hyperparameter, the VecNormalize statistics
    (``<algo>_seed<seed>_vecnormalize.pkl``, read back by :func:`load_sb3_agents`).

    If ``out`` holds a checkpoint or finished model of this run, training continues from the newest
    one (with its replay buffer) up to ``total_timesteps``; the run's hyperparameters and reward
    must match.

    Args:
        algo: one of :data:`ALGOS` (``"sac"``, ``"ppo"``, ``"td3"``, ``"sac-her"``).
        total_timesteps: env steps in all (PPO rounds up to whole rollouts of ``n_steps * n_envs``).
        seed: seeds Python, numpy, torch, the envs and the action space.
        out: output folder (created).
        progress: show a progress bar (needs tqdm and rich; skipped with a warning otherwise).
        checkpoint_every: env steps between checkpoints; None: a tenth of the budget, at least 1000.
        hyperparams: entries replacing those of ``HYPERPARAMS[algo]`` (JSON-serialisable values;
            rl-zoo3's vocabulary: ``n_envs``, ``normalize``, ``noise_type``/``noise_std``,
            ``policy_kwargs.activation_fn`` by name).
        device: torch device for the networks.
        reward_mode: the training reward (default: the benchmark's objective, :data:`REWARD_MODE`).

    Returns:
        The path of the saved model.
    """
    _check_algo(algo)
    total_timesteps = _check_positive_int("total_timesteps", total_timesteps)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    seed = int(seed)
    if checkpoint_every is None:
        checkpoint_every = max(total_timesteps // 10, 1000)
    checkpoint_every = _check_positive_int("checkpoint_every", checkpoint_every)
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode must be one of {list(REWARD_MODES)}, got {reward_mode!r}")
    env_kwargs = {"terrain": "train", "reward_mode": reward_mode}
    params = {**HYPERPARAMS[algo], **(hyperparams or {})}
    try:
        params = json.loads(json.dumps(params))
    except TypeError as exc:
        raise TypeError(f"hyperparams must be JSON-serialisable (they are recorded): {exc}") from None
    check_hyperparams(algo, params)

    _sb3()
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, ProgressBarCallback
    from stable_baselines3.common.utils import set_random_seed

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    prefix = f"{algo}_seed{seed}"
    record_path = out / f"{prefix}.json"
    previous = _read_record(record_path)
    latest = _latest_checkpoint(out, prefix)
    if latest is not None and previous is not None and previous["hyperparameters"] != params:
        changed = sorted(
            k
            for k in set(params) | set(previous["hyperparameters"])
            if params.get(k) != previous["hyperparameters"].get(k)
        )
        raise ValueError(
            f"{out} holds a run of {prefix} with other hyperparameters ({changed}); pass the same ones or another out folder"
        )
    if latest is not None and previous is not None and previous.get("env_kwargs") != env_kwargs:
        raise ValueError(
            f"{out} holds a run of {prefix} on env kwargs {previous.get('env_kwargs')}, asked for {env_kwargs}; "
            "pass the same reward_mode or another out folder"
        )
    start_steps = 0 if latest is None else latest[0]
    if start_steps >= total_timesteps:  # nothing left to train
        return _finish_from(latest, out, prefix)

    n_envs = int(params.get("n_envs", 1))
    run_seed = seed + start_steps  # a resumed run draws new tasks instead of replaying the first ones
    set_random_seed(run_seed)
    env = _train_env(algo, n_envs, out, prefix, latest is not None, env_kwargs)
    norm = normalize_kwargs(params)
    if norm is not None:
        from stable_baselines3.common.vec_env import VecNormalize

        env = VecNormalize.load(str(latest[3]), env) if latest is not None else VecNormalize(env, **norm)
    cls = _algo_class(algo)
    if latest is None:
        model = cls(
            params["policy"], env, seed=seed, device=device, verbose=0, **_constructor_kwargs(params, env.action_space)
        )
    else:
        model = cls.load(latest[1], env=env, device=device)
        model.set_random_seed(run_seed)
        if latest[2].is_file() and hasattr(model, "replay_buffer"):
            model.load_replay_buffer(latest[2])
    prior_wall = float(previous["wall_time_s"]) if latest is not None and previous is not None else 0.0
    t0 = time.perf_counter()

    def record(status: str) -> None:
        info = {
            "algo": algo,
            "seed": seed,
            "env_id": _env_id(algo in _GOAL_CONDITIONED),
            "env_kwargs": env_kwargs,
            "status": status,
            "env_steps": int(model.num_timesteps),
            "total_timesteps": total_timesteps,
            "wall_time_s": prior_wall + time.perf_counter() - t0,
            "hyperparameters": params,
            "stable_baselines3": _sb3().__version__,
        }
        write_text(record_path, json.dumps(info, indent=2) + "\n")

    class Checkpoints(CheckpointCallback):
        """Checkpoints that keep only the newest replay buffer and refresh the JSON record."""

        def _on_step(self) -> bool:
            saving = self.n_calls % self.save_freq == 0
            super()._on_step()
            if saving:
                _prune(out, f"{prefix}_replay_buffer_*_steps.pkl", Path(self._checkpoint_path("replay_buffer_", "pkl")))
                record("running")
            return True

    class StopOnSignal(BaseCallback):
        """Ends ``learn`` after the env step in which SIGINT/SIGTERM arrived."""

        def _on_step(self) -> bool:
            if not stop_requested():
                return True
            model, loc = self.model, self.locals
            if getattr(model, "replay_buffer", None) is not None and "buffer_actions" in loc:
                # SB3's off-policy loop returns before storing the step's transition when a callback
                # stops it; storing it here keeps the replay buffer level with num_timesteps.
                model._update_info_buffer(loc["infos"], loc["dones"])
                model._store_transition(
                    model.replay_buffer,
                    loc["buffer_actions"],
                    loc["new_obs"],
                    loc["rewards"],
                    loc["dones"],
                    loc["infos"],
                )
            return False

    callbacks = [
        Checkpoints(
            max(checkpoint_every // n_envs, 1),
            str(out),
            name_prefix=prefix,
            save_replay_buffer=True,
            save_vecnormalize=norm is not None,
        ),
        StopOnSignal(),
    ]
    if progress:
        try:
            callbacks.append(ProgressBarCallback())
        except ImportError:
            warnings.warn("no progress bar: it needs tqdm and rich (pip install rich)", stacklevel=2)
    record("running")
    with stop_on_signals():
        model.learn(total_timesteps - start_steps, callback=callbacks, reset_num_timesteps=latest is None)
        if stop_requested():
            steps = int(model.num_timesteps)
            model.save(out / f"{prefix}_{steps}_steps.zip")
            buffer = out / f"{prefix}_replay_buffer_{steps}_steps.pkl"
            if getattr(model, "replay_buffer", None) is not None:
                model.save_replay_buffer(buffer)
                _prune(out, f"{prefix}_replay_buffer_*_steps.pkl", buffer)
            if norm is not None:
                env.save(str(out / f"{prefix}_vecnormalize_{steps}_steps.pkl"))
            record("running")
            env.close()
            raise JobInterrupted(
                stop_signal(), f"{prefix} stopped at {steps:,} of {total_timesteps:,} env steps; checkpoint in {out}"
            )
    model.save(out / f"{prefix}.zip")
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        model.save_replay_buffer(out / f"{prefix}_replay_buffer.pkl")
        _prune(out, f"{prefix}_replay_buffer_*_steps.pkl", out / f"{prefix}_replay_buffer.pkl")
    if norm is not None:
        env.save(str(vecnormalize_path(out / f"{prefix}.zip")))
    record("done")
    env.close()
    return out / f"{prefix}.zip"


def rollout_steps(algo: str, hyperparams: Mapping[str, Any] | None = None) -> int:
    """Env steps SB3 collects between two checks of the budget: ``n_steps * n_envs`` for PPO,
    ``train_freq * n_envs`` for the off-policy algorithms (budgets round up to multiples of it)."""
    _check_algo(algo)
    params = {**HYPERPARAMS[algo], **(hyperparams or {})}
    n_envs = int(params.get("n_envs", 1))
    if algo == "ppo":
        return int(params.get("n_steps", 2048)) * n_envs
    freq = params.get("train_freq", 1)
    return (freq if isinstance(freq, int) else 1) * n_envs


def planned_env_steps(
    algo: str, total_timesteps: int, start_steps: int = 0, hyperparams: Mapping[str, Any] | None = None
) -> int:
    """The env steps a run of :func:`train_baseline` ends at: ``total_timesteps`` rounded up to
    whole rollouts (:func:`rollout_steps`) counted from ``start_steps`` (a resumed run's)."""
    if start_steps >= total_timesteps:
        return start_steps
    unit = rollout_steps(algo, hyperparams)
    return start_steps + math.ceil((total_timesteps - start_steps) / unit) * unit


def _finish_from(latest: tuple[int, Path, Path, Path], out: Path, prefix: str) -> Path:
    """The final model of a run whose newest checkpoint already reached the budget (copied if needed)."""
    steps, model, buffer, norm = latest
    final = out / f"{prefix}.zip"
    if model != final:
        final.write_bytes(model.read_bytes())
        if buffer.is_file():
            buffer.replace(out / f"{prefix}_replay_buffer.pkl")
        if norm.is_file():
            vecnormalize_path(final).write_bytes(norm.read_bytes())
        record = _read_record(out / f"{prefix}.json")
        if record is not None:
            record.update(status="done", env_steps=steps)
            write_text(out / f"{prefix}.json", json.dumps(record, indent=2) + "\n")
    return final


# ---------------------------------------------------------------------------------------------
# Agents
# ---------------------------------------------------------------------------------------------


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
    calibrate: bool, preset: str | PlannerConfig = "fast", name: str = "tradyn", cost: str = "reward"
) -> Agent:
    """MPC with a shipped TRADYN model; with ``calibrate``, calibrated per episode (no online
    updates). ``cost``: ``"reward"`` plans for the evaluation env's reward (the benchmark's
    objective), ``"paper"`` with the paper's cost."""
    from tradyn_agent.policy import MPCPolicy

    def make(env: gym.Env) -> PolicyLike:
        return MPCPolicy.from_pretrained(
            env, model=name, use_context=calibrate, preset=preset, online_calibration=False, cost=cost
        )

    return Agent(make=make, on_reset=calibrate_on_reset if calibrate else None)


def oracle_agent(preset: str | PlannerConfig = "fast", cost: str = "reward") -> Agent:
    """The planner on the true simulator, robot and friction (an upper bound for MPC); ``cost`` as
    for :func:`mpc_agent`."""
    from tradyn_agent.policy import OraclePolicy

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


# ---------------------------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------------------------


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
    ``split``/``seed`` (:func:`tradyn_agent.evaluation.make_tasks`, the planning evaluation's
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
    n_episodes = _check_positive_int("n_episodes", n_episodes)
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
    agent = load_sb3_agents(train_dir)[f"{algo}_seed{seed}"]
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


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------

MARKER_START, MARKER_END = markers("baselines")
_REPORT_KEYS = ("return", "success_rate", "energy", "final_distance", "decision_time_s")


def _fmt_steps(steps: int | None) -> str:
    return "-" if steps is None else f"{steps:,}"


def _plot(results: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    """Bars of success, energy and final distance per agent, with 95 % intervals over the tasks
    (Wilson for the success rate, mean +- 1.96 standard errors for the others)."""
    from matplotlib.figure import Figure

    from tradyn_agent.plots import wilson_interval

    names = list(results)
    panels = (
        ("success_rate", "success", "success within 5 cm [%]", 100.0),
        ("energy", "energy", "throttle energy [sum of u^2]", 1.0),
        ("final_distance", "final_distance", "final distance to goal [cm]", 100.0),
    )
    fig = Figure(figsize=(4.5 + 1.2 * len(names), 4.0), layout="constrained")
    for ax, (key, episode_key, label, scale) in zip(fig.subplots(1, len(panels)), panels, strict=True):
        means, low, high = [], [], []
        for n in names:
            values = np.asarray(results[n].get("per_episode", {}).get(episode_key, [results[n][key]]), dtype=float)
            mean = float(results[n][key])
            if key == "success_rate":
                lo, hi = wilson_interval(values.sum(), len(values))
            else:
                half = 1.96 * values.std(ddof=1) / math.sqrt(len(values)) if len(values) > 1 else 0.0
                lo, hi = mean - half, mean + half
            means.append(mean * scale)
            low.append((mean - float(lo)) * scale)
            high.append((float(hi) - mean) * scale)
        ax.bar(range(len(names)), means, color="tab:blue", yerr=[low, high], capsize=3, ecolor="black")
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel(label)
        if key == "success_rate":
            ax.set_ylim(0, 105)
        else:
            ax.set_ylim(bottom=0)
    first = next(iter(results.values()))
    fig.suptitle(
        f"{first.get('episodes', '?')} tasks per agent ({first.get('split', '?')} split, seed {first.get('seed', '?')}), "
        f"{EPISODE_STEPS} steps each; bars: 95 % intervals over tasks",
        fontsize=9,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def write_report(results: Mapping[str, Mapping[str, Any]], path: str | Path) -> tuple[Path, Path]:
    """Write the results table between the baselines markers of ``path`` and a bar plot in ``img/``.

    ``results`` is the output of :func:`evaluate_agents`. The file is created if missing; an
    existing block between ``<!-- baselines:start -->`` and ``<!-- baselines:end -->`` is replaced
    (else the block is appended). Returns ``(markdown path, png path)``.
    """
    if not isinstance(results, Mapping) or not results:
        raise ValueError("results must be a non-empty mapping of agent name -> metrics (from evaluate_agents)")
    for name, metrics in results.items():
        missing = [k for k in _REPORT_KEYS if k not in metrics]
        if missing:
            raise ValueError(f"results[{name!r}] lacks {missing}")
    md = Path(path)
    png = md.parent / "img" / f"{md.stem}-baselines.png"
    _plot(results, png)
    first = next(iter(results.values()))
    lines = [
        MARKER_START,
        f"Task set {first.get('split', '?')}/{first.get('seed', '?')} (test terrains), {first.get('episodes', '?')} "
        f"tasks per agent (the same for every agent), {EPISODE_STEPS} steps, no early termination. "
        f"Return: the undiscounted episode return under `reward_mode={first.get('reward_mode', REWARD_MODE)!r}` "
        "(default weights), the objective every agent is asked for. "
        "Energy: sum of squared throttle per episode. MPC agents plan with the shipped `tradyn` model; "
        f"commit {git_commit() or 'unknown'}, tradyn {package_version()}, {time.strftime('%Y-%m-%d')}, "
        f"{machine_description()}.",
        "",
        "| agent | return | success@5cm | energy | final distance | training env steps | training wall time | decision time/step |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in results.items():
        lines.append(
            f"| {name} | {m['return']:.3f} | {100 * m['success_rate']:.1f} % | {m['energy']:.2f} | {100 * m['final_distance']:.1f} cm | "
            f"{_fmt_steps(m.get('train_env_steps'))} | {format_duration(m.get('train_wall_time_s'))} | "
            f"{1000 * m['decision_time_s']:.2f} ms |"
        )
    rel = Path(os.path.relpath(png, md.parent)).as_posix()
    lines += [
        "",
        "Training columns: SB3 baselines on the training terrains (random robot per episode); '-' for agents",
        "without online training (MPC plans with a dynamics model trained offline, see docs/training.md).",
        "",
        f"![baselines vs MPC]({rel})",
        MARKER_END,
    ]
    write_between_markers(md, "\n".join(lines))
    return md, png


def write_between_markers(path: str | Path, block: str) -> Path:
    """Put ``block`` (which starts with :data:`MARKER_START` and ends with :data:`MARKER_END`) in
    the markdown file ``path`` in place of its block between the markers, else append it.

    A missing file is created with a ``# Benchmarks`` title; a file with one marker only, or the
    end marker first, is refused.
    """
    if not (block.startswith(MARKER_START + "\n") and block.endswith("\n" + MARKER_END)):
        raise ValueError(f"block must start with {MARKER_START} and end with {MARKER_END}")
    body = block[len(MARKER_START) + 1 : -len(MARKER_END) - 1]
    return write_marked_section(path, "baselines", body, title="# Benchmarks")


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------


def _cmd_train(args: argparse.Namespace) -> None:
    from tradyn_agent.runtime import set_threads

    set_threads(args.threads, "training")
    out, prefix = Path(args.out), f"{args.algo}_seed{args.seed}"
    latest = _latest_checkpoint(out, prefix) if out.is_dir() else None
    start = 0 if latest is None else latest[0]
    if start >= args.timesteps:
        print(f"nothing left to do: {prefix} in {out} is at {start:,} env steps, --timesteps is {args.timesteps:,}")
    planned = planned_env_steps(args.algo, args.timesteps, start)
    if planned != args.timesteps and start < args.timesteps:
        unit = rollout_steps(args.algo)
        print(
            f"{args.algo} collects {unit:,} env steps per rollout: training runs from {start:,} to {planned:,} "
            f"env steps (--timesteps {args.timesteps:,} rounded up)"
        )
    path = train_baseline(
        args.algo,
        args.timesteps,
        args.seed,
        args.out,
        progress=not args.quiet,
        checkpoint_every=args.checkpoint_every,
        reward_mode=args.reward_mode,
    )
    record = _read_record(path.with_suffix(".json")) or {}
    print(f"wrote {path}: {record.get('env_steps')} env steps, {record.get('wall_time_s', math.nan):.1f} s in all")


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from tradyn_agent.runtime import set_threads

    set_threads(args.threads, "single")  # one episode at a time: single-task planning
    sb3 = load_sb3_agents(args.agents_dir)
    agents: dict[str, Agent | PolicyLike] = dict(sb3)
    if not args.no_mpc:
        agents["mpc (calibrated)"] = mpc_agent(calibrate=True, preset=args.preset, cost=args.cost)
        agents["mpc (uncalibrated)"] = mpc_agent(calibrate=False, preset=args.preset, cost=args.cost)
        agents["oracle"] = oracle_agent(preset=args.preset, cost=args.cost)
    agents["random"] = RandomPolicy(gym.make(ENV_ID).action_space, seed=args.seed)
    results = evaluate_agents(agents, args.episodes, args.seed, args.split, args.reward_mode)
    out = Path(args.out)
    written = list(write_report(results, Path(args.out_md) if args.out_md else out / "benchmarks.md"))
    raw = Path(args.out_json) if args.out_json else out / "baselines.json"
    raw.parent.mkdir(parents=True, exist_ok=True)
    sb3_files = [describe_file(p) for p in sorted(Path(args.agents_dir).glob("*.zip")) if _MODEL_FILE.fullmatch(p.name)]
    if args.no_mpc:
        mpc = []
    else:
        from tradyn_agent.pretrained import load_pretrained

        mpc = [load_pretrained("tradyn")]
    provenance = run_metadata(
        {"mpc": mpc, "sb3": sb3_files},
        preset=None if args.no_mpc else args.preset,
        tasks={"split": args.split, "seed": args.seed, "n_tasks": args.episodes},
        reward_mode=args.reward_mode,
        cost=None if args.no_mpc else args.cost,
    )
    raw.write_text(json.dumps({**results, "provenance": provenance}, indent=2) + "\n")
    written.append(raw)
    beside = _beside_published({name: results[name] for name in sb3}, args)
    if beside is not None:
        path = out / "beside-published.md"
        path.write_text(beside + "\n")
        written.append(path)
    print(f"{args.episodes} tasks per agent ({args.split} split, seed {args.seed}), {EPISODE_STEPS} steps each:")
    print(results_table(results))
    print("wrote " + ", ".join(str(p) for p in written))


def _beside_published(results: Mapping[str, Mapping[str, Any]], args: argparse.Namespace) -> str | None:
    """The SB3 agents' rows beside the published table, in its format, when they ran its tasks."""
    ts = load_published()["task_set"]
    if not results:
        return None
    if (args.split, args.seed, args.episodes) != (ts["split"], ts["seed"], ts["n_tasks"]):
        print(
            f"(rows beside the published table need its tasks: --split {ts['split']} --seed {ts['seed']} "
            f"--episodes {ts['n_tasks']})"
        )
        return None
    table = beside_published(
        {
            name: (
                np.array(m["per_episode"]["success"]),
                np.array(m["per_episode"]["energy"]),
                m["decision_time_s"],
                False,
            )
            for name, m in results.items()
        }
    )
    print(table)
    return table


def results_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """The results of :func:`evaluate_agents` as a text table with units."""
    headers = ["agent", "return", "success @5 cm [%]", "energy [sum u^2]", "final distance [cm]", "decision [ms/step]"]
    rows = [
        [
            name,
            f"{m['return']:.3f}",
            f"{100 * m['success_rate']:.1f}",
            f"{m['energy']:.2f}",
            f"{100 * m['final_distance']:.1f}",
        ]
        + [f"{1000 * m['decision_time_s']:.2f}"]
        for name, m in results.items()
    ]
    return text_table(headers, rows)


def register_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``baselines train`` and ``baselines evaluate`` to an argparse ``add_subparsers()`` object.

    Each leaf parser sets ``func`` to a callable taking the parsed Namespace.
    """
    p = subparsers.add_parser("baselines", help="train and evaluate SB3 baselines against MPC")
    sub = p.add_subparsers(dest="baselines_command", metavar="ACTION", required=True)

    t = sub.add_parser("train", help="train one SB3 baseline on the training terrains (resumable)")
    t.add_argument("--algo", choices=ALGOS, required=True)
    t.add_argument("--timesteps", type=positive_int, default=100_000, help="env steps in all (default: %(default)s)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs/baselines", help="output folder (default: %(default)s)")
    t.add_argument("--checkpoint-every", type=positive_int, default=None, help="env steps between checkpoints")
    t.add_argument(
        "--reward-mode", choices=REWARD_MODES, default=REWARD_MODE, help="training reward (default: %(default)s)"
    )
    add_threads_arg(t, "training")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("evaluate", help="evaluate trained baselines, MPC, the oracle and a random policy")
    e.add_argument(
        "--agents-dir", default="runs/baselines", help="folder of <algo>_seed<seed>.zip (default: %(default)s)"
    )
    e.add_argument("--episodes", type=positive_int, default=50, help="test tasks per agent (default: %(default)s)")
    e.add_argument("--seed", type=int, default=0, help="task-set seed (default: %(default)s)")
    e.add_argument("--split", choices=SPLITS, default="test", help="task-set split (default: %(default)s)")
    e.add_argument(
        "--out",
        default="results/baselines",
        help="folder for benchmarks.md, img/ and baselines.json (default: %(default)s)",
    )
    e.add_argument("--out-md", default=None, help="markdown report instead of OUT/benchmarks.md")
    e.add_argument("--out-json", default=None, help="raw results instead of OUT/baselines.json")
    e.add_argument("--no-mpc", action="store_true", help="skip the MPC agents (calibrated, uncalibrated, oracle)")
    e.add_argument("--preset", choices=("fast", "paper"), default="fast", help="planner preset for the MPC agents")
    e.add_argument(
        "--reward-mode", choices=REWARD_MODES, default=REWARD_MODE, help="reward scored (default: %(default)s)"
    )
    e.add_argument(
        "--cost",
        choices=("reward", "paper"),
        default="reward",
        help="planning cost of the MPC agents and the oracle (default: %(default)s, the scored reward)",
    )
    add_threads_arg(e, "single")
    e.set_defaults(func=_cmd_evaluate)
