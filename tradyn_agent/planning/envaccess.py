"""What a policy reads from the env it plans for, whatever loop the env sits in.

:func:`env_views` finds, for a single ``TerrainUnicycle-v0`` env (wrapped or not), a Gymnasium
vector env (native, sync or async, wrapped or not) or a Stable-Baselines3 ``VecEnv`` (Dummy,
Subproc, or wrapped, e.g. by ``VecNormalize``):

- the agent's map of each sub-env (what the policy may know of the terrain),
- the steps since each sub-env's reset (the episode clock, which detects new episodes),
- the episode length (the env's time limit),
- how to undo observation normalisation (``VecNormalize``), so planning sees physical units.

Local sub-envs are read directly; sub-envs in other processes (``AsyncVectorEnv``,
``SubprocVecEnv``) through ``get_attr``, their maps only at episode starts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.task import REWARD_SETTINGS, EnvConfig, reward_settings
from tradyn_env.terrain import Terrain
from tradyn_env.vector import TerrainUnicycleVectorEnv

NEEDS = (
    "a TerrainUnicycle-v0 env: a single env (wrapped or not), a Gymnasium vector env (native, "
    "SyncVectorEnv, AsyncVectorEnv) or a Stable-Baselines3 VecEnv of them; other envs need the constructor, "
    "MPCPolicy(model, terrain=..., clock=..., episode_length=...)"
)


@dataclass(frozen=True)
class EnvViews:
    """Readers of one env (single or vector) for a planning policy."""

    terrain: Callable[[], Terrain | list[Terrain]]
    """The agent's map: one ``Terrain`` (single env) or one per sub-env."""
    clock: Callable[[], int | np.ndarray]
    """Steps since reset: an int (single env) or an (n,) int array."""
    episode_length: int | None
    """The env's time limit in steps, None where it has none."""
    remote: bool = False
    """Sub-envs live in other processes: read the maps at episode starts only (each read copies them)."""
    unnormalise: Callable[[np.ndarray | dict], np.ndarray | dict] | None = None
    """Maps the observations the env hands out back to physical units (``VecNormalize``)."""
    single: bool = False
    """A single env (not a vector env): it hands out one observation at a time, never a batch."""


def _base(env: gym.Env) -> TerrainUnicycleEnv:
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, TerrainUnicycleEnv):
        raise TypeError(f"expected {NEEDS}; got a sub-env {type(base).__name__}")
    return base


def _spec_length(env) -> int | None:
    """The time limit in an env's (or a bare ``EnvSpec``'s) spec, None where there is none."""
    spec = env if isinstance(env, gym.envs.registration.EnvSpec) else getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    return int(steps) if steps else None


def _one_length(lengths: list[int | None]) -> int | None:
    known = {n for n in lengths if n is not None}
    if len(known) > 1:
        raise ValueError(f"the sub-envs have different time limits {sorted(known)}; plan for each separately")
    return known.pop() if known else None


def _local(envs: list[gym.Env], unnormalise=None) -> EnvViews:
    bases = [_base(e) for e in envs]
    return EnvViews(
        terrain=lambda: [b.agent_terrain for b in bases],
        clock=lambda: np.array([b.elapsed_steps for b in bases], dtype=np.int64),
        episode_length=_one_length([_spec_length(e) for e in envs]),
        unnormalise=unnormalise,
    )


def _remote(get_attr: Callable[[str], list], unnormalise=None) -> EnvViews:
    def read(name: str) -> list:
        try:
            return list(get_attr(name))
        except AttributeError as exc:  # read lazily: before the first reset the sub-envs hold no episode
            raise TypeError(f"expected {NEEDS}; the sub-envs in the worker processes have no {name} ({exc})") from None

    return EnvViews(
        terrain=lambda: read("agent_terrain"),
        clock=lambda: np.asarray(read("elapsed_steps"), dtype=np.int64),
        episode_length=_one_length([_spec_length(s) for s in get_attr("spec")]),
        remote=True,
        unnormalise=unnormalise,
    )


def _sb3_views(venv) -> EnvViews | None:
    """Views of a Stable-Baselines3 VecEnv (None if ``venv`` is not one or SB3 is not installed)."""
    if not hasattr(venv, "env_method"):
        return None
    try:
        from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize
    except ImportError:
        return None
    if not isinstance(venv, VecEnv):
        return None
    undo: list[Callable] = []
    inner = venv
    while isinstance(inner, VecEnvWrapper):
        if isinstance(inner, VecNormalize) and inner.norm_obs:
            undo.append(inner.unnormalize_obs)  # outermost first, as the observations pass outwards
        inner = inner.venv

    def unnormalise(obs):
        for f in undo:
            obs = f(obs)
        return obs

    fix = unnormalise if undo else None
    if isinstance(inner, DummyVecEnv):
        return _local(list(inner.envs), fix)
    return _remote(inner.get_attr, fix)


def env_views(env) -> EnvViews:
    """The agent's maps, the episode clock and the time limit of ``env`` (see the module docstring).

    Raises:
        TypeError: ``env`` is none of the supported kinds, or its sub-envs are not TerrainUnicycle-v0.
    """
    views = _sb3_views(env)
    if views is not None:
        return views
    base = getattr(env, "unwrapped", None)
    if isinstance(base, TerrainUnicycleVectorEnv):
        return EnvViews(
            terrain=lambda: base.agent_terrains,
            clock=lambda: base.steps.copy(),
            episode_length=base.max_episode_steps,
        )
    if isinstance(base, TerrainUnicycleEnv):
        return EnvViews(
            terrain=lambda: base.agent_terrain,
            clock=lambda: base.elapsed_steps,
            episode_length=_spec_length(env),
            single=True,
        )
    if isinstance(base, gym.vector.SyncVectorEnv):
        return _local(list(base.envs))
    if isinstance(base, gym.vector.AsyncVectorEnv):
        return _remote(base.get_attr)
    raise TypeError(f"expected {NEEDS}; got {type(env).__name__}")


def env_config(env) -> EnvConfig:
    """The settings (``EnvConfig``) of ``env``, of any kind :func:`env_views` reads; for a vector env
    those of its first sub-env, after checking that all of them pay the same reward.

    Raises:
        TypeError: ``env`` is none of the supported kinds.
        ValueError: the sub-envs have different reward settings.
    """
    base = getattr(env, "unwrapped", None)
    if isinstance(base, (TerrainUnicycleEnv, TerrainUnicycleVectorEnv)):
        return base.config
    subenvs = local_subenvs(env)
    if subenvs is not None:
        configs = [_base(e).config for e in subenvs]
    elif hasattr(env, "get_attr"):  # AsyncVectorEnv, SubprocVecEnv (also wrapped)
        configs = list(env.get_attr("config"))
    else:
        raise TypeError(f"expected {NEEDS}; got {type(env).__name__}")
    if not configs or not all(isinstance(c, EnvConfig) for c in configs):
        raise TypeError(f"expected {NEEDS}; its sub-envs hold no TerrainUnicycle config")
    rewards = {tuple(reward_settings(c).values()) for c in configs}
    if len(rewards) > 1:
        raise ValueError(
            f"the sub-envs pay different rewards {sorted(rewards)} ({REWARD_SETTINGS}); plan for each separately"
        )
    return configs[0]


def local_subenvs(env) -> list[gym.Env] | None:
    """The sub-envs of a vector env that runs them in this process (``SyncVectorEnv``,
    ``DummyVecEnv``, also wrapped), else None."""
    base = getattr(env, "unwrapped", None)
    if isinstance(base, gym.vector.SyncVectorEnv):
        return list(base.envs)
    if hasattr(env, "env_method"):
        inner = env
        while hasattr(inner, "venv"):  # SB3 VecEnvWrapper chain
            inner = inner.venv
        envs = getattr(inner, "envs", None)
        if isinstance(envs, list):
            return envs
    return None
