"""Benchmark any policy on a named task set, without torch: per-task scores and their aggregates.

:func:`evaluate` plays one episode per task of the set ``split``/``seed`` (the published test set
is ``test/0``) in a native vector env made with ``task_set=`` and returns an :class:`Evaluation`:
per task the final distance, success at 10 / 5 / 1 cm, the throttle energy and the return under
each reward mode, with IQM and mean and their 95 % bootstrap intervals over tasks
(:mod:`tradyn_env.stats`). :meth:`Evaluation.report` puts the policy as a row beside the published
table (:mod:`tradyn_env.published`); :func:`normalized_score` scales returns so that a random
policy scores 0 and the oracle planner 100, as D4RL does, under ``reward_mode="terminal"``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from tradyn_env.checks import positive_int
from tradyn_env.env import step_reward
from tradyn_env.published import REFERENCE_MODE, beside_published, check_comparable, load_references, reward_weights
from tradyn_env.stats import over_tasks
from tradyn_env.streams import check_seed, check_split
from tradyn_env.task import REWARD_DEFAULTS, REWARD_MODES, EnvConfig
from tradyn_env.tasks import env_seed
from tradyn_env.vector import TerrainUnicycleVectorEnv

SUCCESS_RADII_M = (0.10, 0.05, 0.01)
"""Radii (m) of the success rates :func:`evaluate` reports; 0.05 is the published table's."""
N_TASKS = 150
"""Tasks of the published test set."""
_RESERVED = ("num_envs", "task_set", "autoreset_mode", "vectorization_mode")

Interval = tuple[float, float, float]
"""``(point, low, high)``."""


def make_env(
    split: str = "test", seed: int = 0, n_tasks: int = N_TASKS, env_id: str = "TerrainUnicycle-v0", **env_kwargs
):
    """The native vector env of :func:`evaluate`: ``n_tasks`` sub-envs playing the set's tasks.

    Build a policy that reads the env (a planner) on it, then pass it as ``evaluate(..., env=env)``.
    ``env_kwargs`` go to the env (noise levels, reward weights); the set fixes robot and terrain.
    """
    split, seed = check_split(split), check_seed(seed)
    n_tasks = positive_int("n_tasks", n_tasks)
    reserved = sorted(set(env_kwargs) & set(_RESERVED))
    if reserved:
        raise ValueError(f"evaluate sets {reserved} itself (one sub-env per task of the set); drop them")
    return gym.make_vec(
        env_id, int(n_tasks), vectorization_mode="vector_entry_point", task_set=f"{split}/{seed}", **env_kwargs
    )


def _first(obs: Any, i: int) -> Any:
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, Mapping) else obs[i]


class _Actor:
    """Calls a policy on a batch of observations: a callable ``obs -> action`` or an object with
    SB3's ``predict``, batched or one observation at a time (found out at the first call)."""

    def __init__(self, policy: Any, n: int) -> None:
        predict = getattr(policy, "predict", None)
        if callable(predict):
            self._call: Callable[..., Any] = self._predict
            self._policy = predict
        elif callable(policy):
            self._call, self._policy = (lambda obs, start, state: (self._policy(obs), None)), policy
        else:
            raise TypeError(
                f"policy must be a callable obs -> action or have SB3's predict(obs, state, episode_start, "
                f"deterministic), got {type(policy).__name__}"
            )
        self._n = n
        self.batched: bool | None = None
        self._state: Any = None

    def _predict(self, obs: Any, start: np.ndarray, state: Any) -> tuple[Any, Any]:
        return self._policy(obs, state=state, episode_start=start, deterministic=True)

    def __call__(self, obs: Any, start: np.ndarray) -> np.ndarray:
        """Actions (n, 2) for observations (n, ...) and episode starts (n,)."""
        n = self._n
        if self.batched is not False:
            try:
                action, state = self._call(obs, start, self._state)
                actions = np.asarray(action, dtype=np.float64)
                ok = actions.shape == (n, 2)
            except Exception:  # an unbatched policy may fail on a batch: try one observation at a time
                if self.batched:
                    raise
                ok = False
            if ok:
                self.batched, self._state = True, state
                return actions
            if self.batched:
                raise ValueError(
                    f"the policy returned actions of shape {actions.shape} for {n} observations, not ({n}, 2)"
                )
        self.batched = False
        if not isinstance(self._state, list):
            self._state = [None] * n
        rows = []
        for i in range(n):
            action, self._state[i] = self._call(_first(obs, i), start[i : i + 1], self._state[i])
            a = np.asarray(action, dtype=np.float64).reshape(-1) if np.size(action) == 2 else np.asarray(action)
            if a.shape != (2,):
                raise ValueError(
                    f"the policy returned an action of shape {np.shape(action)} for one observation, not (2,) "
                    "[u_throttle, u_steer]"
                )
            rows.append(a)
        return np.stack(rows)


def mode_config(config: EnvConfig, mode: str) -> EnvConfig:
    """``config`` under the reward mode ``mode``: its own weights for its own mode, the defaults
    (``REWARD_DEFAULTS``) of ``mode`` otherwise; bonus, radius and termination kept."""
    if mode == config.reward_mode:
        return config
    if mode not in REWARD_MODES:
        raise ValueError(f"mode must be one of {list(REWARD_MODES)}, got {mode!r}")
    return dataclasses.replace(config, reward_mode=mode, **REWARD_DEFAULTS[mode])


def episode_returns(
    distances: np.ndarray, throttles: np.ndarray, steps: np.ndarray, config: EnvConfig
) -> dict[str, np.ndarray]:
    """Undiscounted returns (n,) under each reward mode, from the env's step reward
    (:func:`tradyn_env.env.step_reward`) with :func:`mode_config`'s weights.

    Args:
        distances: (n, T + 1) distance to the goal at the start and after each step, m.
        throttles: (n, T) clipped throttle of each step.
        steps: (n,) steps each episode ran (its last step ends it; later columns are ignored).
        config: the env's arguments (reward mode and weights).

    Returns:
        mode -> (n,) returns, as ``TerrainUnicycle-v0`` with that mode pays them (float64 distances).
    """
    t = np.arange(throttles.shape[1])[None, :]
    steps = np.asarray(steps)[:, None]
    live, last = t < steps, t == steps - 1
    out = {}
    for mode in REWARD_MODES:
        rewards = step_reward(distances[:, :-1], distances[:, 1:], throttles, last, mode_config(config, mode))
        out[mode] = np.where(live, rewards, 0.0).sum(axis=1)
    return out


def terminal_return(
    start_distance: np.ndarray, final_distance: np.ndarray, energy: np.ndarray, config: EnvConfig | None = None
) -> np.ndarray:
    """The undiscounted return of whole episodes under ``reward_mode="terminal"`` from what every
    evaluation records: ``w_d (d_0 - d_T) - w_e E`` plus the success bonus where ``d_T`` is within
    the success radius (the shaping telescopes; :func:`tradyn_env.env.step_reward`).

    Args:
        start_distance: distance to the goal at the start (m), broadcast against the others.
        final_distance: distance after the last step (m).
        energy: sum of squared clipped throttle over the episode.
        config: reward settings (default: the env's, in the terminal mode).
    """
    config = mode_config(EnvConfig() if config is None else config, "terminal")
    d0, dt = np.asarray(start_distance, dtype=float), np.asarray(final_distance, dtype=float)
    bonus = config.success_bonus * (dt < config.success_radius)
    return config.distance_weight * (d0 - dt) - config.energy_weight * np.asarray(energy, dtype=float) + bonus


@dataclass(frozen=True)
class Evaluation:
    """Per-task scores of one policy on a task set, and their aggregates.

    Attributes:
        task_set: the set's name, e.g. ``"test/0"``.
        final_distance: (n,) distance to the goal after the last step, m.
        energy: (n,) sum of squared clipped throttle over the episode.
        returns: reward mode -> (n,) undiscounted episode return under that mode.
        steps: (n,) steps each episode ran (50 unless it terminated on success).
        config: the env's validated arguments (reward weights, noise levels).
        seconds: wall time of the evaluation, s.
        decision_time_s: mean policy time per task and step, s (a batched call's time / tasks).
        batched: whether the policy was called with all tasks' observations at once.
        aggregates: metric -> ``{"iqm": (point, low, high), "mean": ...}`` with 95 % bootstrap
            intervals over tasks; metrics ``success@10cm``, ``success@5cm``, ``success@1cm``
            (fractions), ``energy``, ``final_distance`` and ``return/<mode>``.
    """

    task_set: str
    final_distance: np.ndarray
    energy: np.ndarray
    returns: dict[str, np.ndarray]
    steps: np.ndarray
    config: EnvConfig
    seconds: float
    decision_time_s: float
    batched: bool
    aggregates: dict[str, dict[str, Interval]] = field(default_factory=dict)

    @property
    def n_tasks(self) -> int:
        """Tasks evaluated."""
        return len(self.final_distance)

    def success(self, radius_m: float = 0.05) -> np.ndarray:
        """(n,) bool: final distance below ``radius_m`` (m)."""
        if isinstance(radius_m, bool) or not isinstance(radius_m, (int, float)) or not radius_m > 0:
            raise ValueError(f"radius_m must be a positive number of metres, got {radius_m!r}")
        return self.final_distance < radius_m

    def summary(self) -> str:
        """The aggregates as text lines: ``metric: IQM [low, high], mean [low, high]``."""
        lines = [f"{self.n_tasks} tasks of {self.task_set}, intervals: 95 % bootstrap over tasks"]
        for metric, values in self.aggregates.items():
            scale = 100.0 if metric.startswith("success") else 1.0
            unit = " %" if scale == 100.0 else ""
            cells = [
                f"{name} {scale * p:.2f}{unit} [{scale * lo:.2f}, {scale * hi:.2f}]"
                for name, (p, lo, hi) in values.items()
            ]
            lines.append(f"{metric}: " + ", ".join(cells))
        return "\n".join(lines)

    def report(self, name: str = "your agent") -> str:
        """The published benchmark table with this evaluation as a row ``name``, and its provenance."""
        check_comparable(self.task_set, self.n_tasks, self.config)
        weights = reward_weights(mode_config(self.config, REFERENCE_MODE))
        if weights != reward_weights():
            raise ValueError(
                f"the published returns are under the reward weights {reward_weights()}; this evaluation's "
                f"{REFERENCE_MODE} returns are under {weights}"
            )
        row = (self.success(0.05), self.energy, self.returns[REFERENCE_MODE], self.decision_time_s, self.batched)
        return beside_published({name: row})


def evaluate(
    policy: Any,
    split: str = "test",
    seed: int = 0,
    n_tasks: int = N_TASKS,
    *,
    env: TerrainUnicycleVectorEnv | None = None,
    reps: int = 2000,
    **env_kwargs: Any,
) -> Evaluation:
    """Play one episode of ``policy`` on each of the first ``n_tasks`` tasks of ``split``/``seed``.

    Args:
        policy: a callable ``obs -> action`` or an object with SB3's ``predict`` (called with
            ``deterministic=True``), batched ((n, 10) -> (n, 2)) or one observation at a time
            ((10,) -> (2,)); a policy with a ``Dict`` ``observation_space`` (SB3 + HER) plays
            ``TerrainUnicycleGoal-v0``.
        split, seed, n_tasks: the task set (``"test"``, 0, 150: the published test set).
        env: an env from :func:`make_env` with the same set, for a policy built on it (it is
            reset here); None: one is made from ``env_kwargs``.
        reps: bootstrap replicates of the intervals.
        env_kwargs: the env's keyword arguments (noise levels, reward weights, ``terminate_on_success``).

    Returns:
        An :class:`Evaluation`; the episodes' noise is seeded from the set (reproducible).
    """
    if env is None:
        goal = isinstance(getattr(policy, "observation_space", None), gym.spaces.Dict)
        env = make_env(split, seed, n_tasks, "TerrainUnicycleGoal-v0" if goal else "TerrainUnicycle-v0", **env_kwargs)
    elif env_kwargs:
        raise ValueError(f"give env_kwargs {sorted(env_kwargs)} to make_env, not with env=")
    base = env.unwrapped
    name = f"{check_split(split)}/{check_seed(seed)}"
    if not isinstance(base, TerrainUnicycleVectorEnv) or base.task_set is None or base.task_set.name != name:
        raise ValueError(f"env must be a native vector env playing the task set {name!r} (from make_env)")
    if base.num_envs != n_tasks:
        raise ValueError(f"env has {base.num_envs} sub-envs, n_tasks is {n_tasks}: one sub-env per task")
    actor = _Actor(policy, base.num_envs)
    t_start = time.perf_counter()
    obs, info = env.reset(seed=env_seed(split, seed))
    n, horizon = base.num_envs, base.max_episode_steps
    distances = np.zeros((n, horizon + 1))  # distance after each step (column 0: at the start), m
    throttles = np.zeros((n, horizon))
    distances[:, 0] = info["distance"]
    done = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    final_distance, energy = np.zeros(n), np.zeros(n)
    decide = 0.0
    for t in range(horizon):
        t0 = time.perf_counter()
        actions = actor(obs, np.full(n, t == 0))
        decide += time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(actions)
        live = ~done
        throttles[live, t] = np.clip(actions[live, 0], -1.0, 1.0)
        distances[live, t + 1] = info["distance"][live]
        steps[live] += 1
        ended = live & (terminated | truncated)
        final_distance[ended], energy[ended] = info["distance"][ended], info["throttle_energy"][ended]
        done |= ended
        if done.all():
            break
    env.close()
    result = Evaluation(
        task_set=name,
        final_distance=final_distance,
        energy=energy,
        returns=episode_returns(distances, throttles, steps, base.config),
        steps=steps,
        config=base.config,
        seconds=time.perf_counter() - t_start,
        decision_time_s=decide / (n * max(int(steps.max()), 1)),
        batched=bool(actor.batched),
    )
    metrics: dict[str, np.ndarray] = {f"success@{100 * r:.0f}cm": result.success(r) for r in SUCCESS_RADII_M}
    metrics |= {"energy": energy, "final_distance": final_distance}
    metrics |= {f"return/{mode}": r for mode, r in result.returns.items()}
    result.aggregates.update({metric: over_tasks(v, reps) for metric, v in metrics.items()})
    return result


def normalized_score(
    returns: Evaluation | np.ndarray, split: str = "test", seed: int = 0, data: dict[str, Any] | None = None
) -> float:
    """D4RL's normalised score: ``100 * (R - R_random) / (R_oracle - R_random)``, with ``R`` the
    mean return over the first ``n`` tasks of ``split``/``seed`` and the references' means over
    the same tasks (0: a random policy, 100: the oracle planner).

    Args:
        returns: an :class:`Evaluation` (its ``"terminal"`` returns, with its weights checked), or
            per-task returns (n,) under ``reward_mode="terminal"`` with the env's default weights,
            of the first ``n`` tasks of the set.
        split, seed: the task set.
        data: reference returns as in the package's ``reference_returns.json`` (default: those).

    Raises ValueError where the references were made with other reward weights than the returns
    (or than the env's defaults now), or do not cover the set or its ``n`` tasks.
    """
    data = load_references() if data is None else data
    name = f"{check_split(split)}/{check_seed(seed)}"
    if isinstance(returns, Evaluation):
        if returns.task_set != name:
            raise ValueError(f"the evaluation ran on {returns.task_set}, normalized_score was asked for {name}")
        weights = reward_weights(mode_config(returns.config, REFERENCE_MODE))
        values = returns.returns[REFERENCE_MODE]
    else:
        weights = reward_weights()
        values = np.asarray(returns, dtype=float)
        if values.ndim != 1 or values.size < 1 or not np.all(np.isfinite(values)):
            raise ValueError(f"returns must be finite per-task returns of shape (n,), got shape {values.shape}")
    if data["weights"] != weights:
        raise ValueError(
            f"the reference returns were made with the reward settings {data['weights']}, these returns with "
            f"{weights}: normalised scores need the same ones (remake the references with "
            "`tradyn package-data references` if the env's defaults changed)"
        )
    refs = data["sets"].get(name, {})
    missing = [p for p in ("random", "oracle") if p not in refs]
    if missing:
        raise ValueError(f"no {missing} reference returns for {name}; sets with references: {sorted(data['sets'])}")
    n = len(values)
    if n > len(refs["random"]):
        raise ValueError(f"{n} returns, but the references of {name} cover {len(refs['random'])} tasks")
    low, high = float(np.mean(refs["random"][:n])), float(np.mean(refs["oracle"][:n]))
    return 100.0 * (float(values.mean()) - low) / (high - low)
