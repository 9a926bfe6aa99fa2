"""The baselines' settings: :data:`HYPERPARAMS` (rl-zoo3's presets, adapted), the objective
:data:`REWARD_MODE`, and the checks of hyperparameters against the SB3 constructors."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from gymnasium import spaces

import tradyn_env  # registers TerrainUnicycle-v0
from tradyn_env.checks import positive_int
from tradyn_env.published import REFERENCE_MODE

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm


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
    # SAC: the best of 20 trials of the study in benchmarks/sweeps/tune.toml (trial 26, mean return
    # 9.13 on the first 50 tasks of tuning/0 at 30,000 env steps), searched on top of rl-zoo3's SAC
    # Pendulum-v1 preset (lr 1e-3, batch 256, tau 0.005, gamma 0.98 here, train_freq 1, 256x256).
    # Summary in docs/benchmarks.md, "Tuning".
    "sac": {
        "policy": "MlpPolicy",
        "learning_rate": 0.0017142189100004981,
        "buffer_size": 200_000,  # td3.yml Pendulum-v1 (SB3 default 1e6); 4000 episodes
        "learning_starts": 1000,  # sac.yml FetchReach-v1; 20 random episodes (SB3 default 100)
        "batch_size": 128,
        "tau": 0.00993970249431143,
        "gamma": 0.9788439763685399,
        "train_freq": 1,  # one gradient step per env step
        "gradient_steps": 1,
        "ent_coef": "auto",  # SB3 default (learned temperature)
        "policy_kwargs": {"net_arch": [256, 256]},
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
    # TD3: the best of 20 trials of the study in benchmarks/sweeps/tune.toml (trial 16, mean return
    # 8.77 on the first 50 tasks of tuning/0 at 30,000 env steps), searched on top of rl-zoo3's TD3
    # Pendulum-v1 preset (lr 1e-3, batch 256, gamma 0.98, train_freq 1, Gaussian noise 0.1,
    # 400x300). Summary in docs/benchmarks.md, "Tuning".
    "td3": {
        "policy": "MlpPolicy",
        "learning_rate": 0.0008848006711550065,
        "buffer_size": 200_000,  # td3.yml Pendulum-v1
        "learning_starts": 1000,  # td3.yml Pendulum-v1 uses 10000; 20 episodes as for SAC
        "batch_size": 256,
        "gamma": 0.9797702762546995,
        "train_freq": 3,
        "gradient_steps": 3,  # rl-zoo3: one gradient step per env step
        "noise_type": "normal",  # Gaussian action noise ...
        "noise_std": 0.45961642297920524,  # ... of this std (actions in [-1, 1])
        "policy_kwargs": {"net_arch": [64, 64]},
        "tau": 0.00790747089390727,
    },
    # SAC + HER: the best of 20 trials of the study in benchmarks/sweeps/tune.toml (trial 25, mean
    # return 9.26 on the first 50 tasks of tuning/0 at 30,000 env steps), searched on top of
    # rl-zoo3's tqc.yml parking-v0 preset (lr 1.5e-3, batch 512, tau 0.005, gamma 0.98, 4 "future"
    # goals, 256x256). Summary in docs/benchmarks.md, "Tuning".
    "sac-her": {
        "policy": "MultiInputPolicy",  # dict observations (TerrainUnicycleGoal-v0)
        "learning_rate": 0.0006405046303297488,
        "buffer_size": 200_000,  # parking-v0 uses 1e6; as for SAC
        "learning_starts": 500,  # tqc.yml parking-v0
        "batch_size": 1024,
        "tau": 0.013273626581983274,
        "gamma": 0.9955810007699177,
        "train_freq": 4,
        "gradient_steps": 4,
        "ent_coef": "auto",  # sac.yml FetchReach-v1
        "replay_buffer_class": "HerReplayBuffer",
        # 4 relabelled goals per real one, drawn from the whole episode; copy_info_dict: compute_reward
        # reads the step's throttle, previous position and last step from info
        "replay_buffer_kwargs": {"goal_selection_strategy": "episode", "n_sampled_goal": 4, "copy_info_dict": True},
        "policy_kwargs": {"net_arch": [256, 256]},
    },
}
"""Hyperparameters per algorithm, in rl-zoo3's vocabulary (``n_envs``, ``noise_type``, ``noise_std``
and ``replay_buffer_class`` by name; everything else goes to the SB3 constructor)."""

ALGOS = tuple(HYPERPARAMS)
_GOAL_CONDITIONED = {"sac-her"}


class PolicyLike(Protocol):
    """Anything with Stable-Baselines3's ``predict`` contract."""

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True) -> tuple[Any, Any]: ...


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
        positive_int("hyperparams['n_envs']", params["n_envs"])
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
