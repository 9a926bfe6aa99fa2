"""Resumable training of an SB3 baseline on the training terrains (:func:`train_baseline`)."""

from __future__ import annotations

import json
import math
import re
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from tradyn_agent.baselines.hyperparams import (
    _GOAL_CONDITIONED,
    ENV_ID,
    GOAL_ENV_ID,
    HYPERPARAMS,
    REWARD_MODE,
    _algo_class,
    _check_algo,
    _constructor_kwargs,
    _sb3,
    check_hyperparams,
    normalize_kwargs,
)
from tradyn_agent.infra.files import write_text
from tradyn_agent.infra.interrupts import JobInterrupted, stop_on_signals, stop_requested, stop_signal
from tradyn_env.checks import positive_int
from tradyn_env.task import REWARD_MODES

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv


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


def run_name(algo: str, seed: int) -> str:
    """The stem of a training run's files in its out folder: ``<algo>_seed<seed>`` (``.zip`` the
    final model, ``.json`` its record, ``<stem>_<steps>_steps.zip`` its checkpoints)."""
    return f"{algo}_seed{seed}"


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
    total_timesteps = positive_int("total_timesteps", total_timesteps)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    seed = int(seed)
    if checkpoint_every is None:
        checkpoint_every = max(total_timesteps // 10, 1000)
    checkpoint_every = positive_int("checkpoint_every", checkpoint_every)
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
    prefix = run_name(algo, seed)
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
