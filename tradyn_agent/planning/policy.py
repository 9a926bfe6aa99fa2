"""Model-predictive control with Stable-Baselines3's ``predict()`` contract.

- :class:`MPCPolicy` plans with a :class:`TradynModel` (calibrated or not) on the agent's map, or
  with an ensemble of them (the members' mean cost).
- :class:`OraclePolicy` plans with the true simulator, robot parameters and friction: the upper
  bound any learned model can reach.
- :func:`collect_calibration` records calibration transitions from a task's start state and puts
  the env back into the same task (paper protocol).

Both policies minimise a planning cost (``cost=``, :mod:`tradyn_agent.planning.costs`): the paper's
objective by default, the env's reward (``"reward"``) or a cost of your own. Both replan every step with a receding horizon shrunk to the steps left in the episode
(the env's time limit, 50 by default), keep per-environment state for batched observations, and
reset it where ``episode_start`` is True or the env's clock is back at 0. What they read from an
env (single, Gymnasium or SB3 vector) is found by :func:`tradyn_agent.planning.envaccess.env_views`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from os import PathLike

import gymnasium as gym
import numpy as np
import torch

from tradyn_agent.infra.bf16 import bf16_autocast
from tradyn_agent.infra.runtime import native_bf16_cpu, resolve_device, warn_if_slow_bf16
from tradyn_agent.model.lookup import TerrainTable
from tradyn_agent.model.network import OBS_DIM, TradynModel
from tradyn_agent.planning.calibration import collect_calibration  # noqa: F401 - importable from here, its former home
from tradyn_agent.planning.costs import Cost, default_preset, evaluate_cost, reads_final_only, resolve_cost
from tradyn_agent.planning.envaccess import env_config, env_views
from tradyn_agent.planning.optimizer import PlannerConfig, get_preset, optimize, shift_warm_start
from tradyn_env import MAX_EPISODE_STEPS
from tradyn_env.checks import positive_int
from tradyn_env.dynamics import exact_step_arrays
from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.terrain import Terrain, TerrainStack
from tradyn_env.vector import TerrainUnicycleVectorEnv

TerrainSource = Terrain | Sequence[Terrain] | Callable[[], Terrain | Sequence[Terrain]]
ModelSource = str | PathLike | TradynModel | Sequence[str | PathLike | TradynModel]
"""A shipped model's name, a model file, a loaded model, or a list of them (an ensemble)."""
Clock = Callable[[], int | np.ndarray]
ONLINE_CALIBRATION = True
"""Default of ``online_calibration`` (constructor and :meth:`MPCPolicy.from_pretrained`): add the
transitions seen in the episode to the context (pass False for the paper's protocol)."""
MAX_ROWS = 1 << 16
"""Candidate rollouts evaluated at once; larger batches are chunked to bound memory (~0.5 GB)."""


def _split_observation(observation) -> tuple[np.ndarray, np.ndarray, bool]:
    """(obs8 (n, 8), goal (n, 2), was_single) from a flat (10,)/(n, 10) or a goal-conditioned dict."""
    if isinstance(observation, dict):
        if not {"observation", "desired_goal"} <= set(observation):
            raise ValueError(f"dict observations need 'observation' and 'desired_goal', got keys {sorted(observation)}")
        obs = np.asarray(observation["observation"], dtype=np.float32)
        goal = np.asarray(observation["desired_goal"], dtype=np.float32)
        single = obs.ndim == 1
        obs, goal = np.atleast_2d(obs), np.atleast_2d(goal)
    else:
        arr = np.asarray(observation, dtype=np.float32)
        single = arr.ndim == 1
        arr = np.atleast_2d(arr)
        if arr.ndim != 2 or arr.shape[1] != 10:
            raise ValueError(
                f"observation must have shape (10,) or (n, 10) (TerrainUnicycle-v0 observations), got {np.shape(observation)}"
            )
        obs, goal = arr[:, :OBS_DIM], arr[:, OBS_DIM:]
    if obs.shape[1] != OBS_DIM or goal.shape[1] != 2 or obs.shape[0] != goal.shape[0]:
        raise ValueError(f"observation parts have shapes {obs.shape} and {goal.shape}; expected (n, 8) and (n, 2)")
    if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(goal))):
        raise ValueError("observation holds non-finite values")
    return obs, goal, single


class _RecedingHorizonPolicy(abc.ABC):
    """Shared replanning logic: per-env step counters, warm starts and the SB3 ``predict`` API.

    ``clock``, when given, returns the env's steps since reset (an int or (n,) array); it then
    decides the steps left and detects new episodes, so plain loops need no ``episode_start``.
    """

    def __init__(
        self,
        preset: str | PlannerConfig | None,
        episode_length: int,
        seed: int,
        device: str | torch.device,
        clock: Clock | None = None,
        cost: str | Cost = "paper",
    ) -> None:
        self.cost = resolve_cost(cost)
        """The planning cost (:mod:`tradyn_agent.planning.costs`) minimised over the candidate plans."""
        self.planner = get_preset(default_preset(self.cost) if preset is None else preset)
        episode_length = positive_int("episode_length", episode_length)
        if clock is not None and not callable(clock):
            raise TypeError(f"clock must be a callable returning the steps since reset, got {type(clock).__name__}")
        self.episode_length = int(episode_length)
        self.clock = clock
        """Returns the env's steps since reset (int or (n,)); None: count steps, trust ``episode_start``."""
        self.device = resolve_device(device)
        self.rng = np.random.default_rng(seed)
        self.evaluations = 0
        """Candidate rollouts evaluated so far (summed over tasks)."""
        self._n = 0
        self._unnormalise: Callable | None = None  # set from the env: undoes VecNormalize on observations
        self._single_env = False  # set from the env: built for a single env, so a batch is a mistake

    # -- to implement -----------------------------------------------------------------------------
    @abc.abstractmethod
    def _start(self, rows: np.ndarray) -> None:
        """Hook: new episodes begin in envs ``rows``."""

    @abc.abstractmethod
    def _observe(self, obs: np.ndarray) -> None:
        """Hook: the current observations (before planning) of all envs."""

    @abc.abstractmethod
    def _objective(
        self, rows: np.ndarray, obs: np.ndarray, goal: np.ndarray, horizon: int
    ) -> Callable[[torch.Tensor], torch.Tensor]:
        """The planning objective for envs ``rows`` at their current observations."""

    # -- SB3 contract -----------------------------------------------------------------------------
    def reset(self, n_envs: int | None = None) -> None:
        """Forget all per-episode state (online transitions, warm starts, step counters)."""
        n = self._n if n_envs is None else n_envs
        self._n = n
        self._t = np.zeros(n, dtype=np.int64)
        self._plans: list[torch.Tensor | None] = [None] * n
        self._start(np.arange(n))

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Plan and return ``(actions, state)`` (SB3's ``PolicyPredictor``; ``state`` is returned unchanged).

        Args:
            observation: (10,) or (n, 10) env observations, or a goal-conditioned dict; a policy
                built from a single env (``from_pretrained``, ``from_env``) refuses batches of n > 1.
            state: ignored (kept for SB3 compatibility); ``state=None`` with ``episode_start``
                None on a new batch size starts new episodes.
            episode_start: (n,) bools (as ``evaluate_policy`` passes them); True clears that env's
                online transitions and warm start (the calibration set by ``calibrate`` is kept).
                With a ``clock`` (``from_pretrained``), a clock at 0 also starts an episode.
            deterministic: accepted for compatibility; planning is seeded either way.

        Returns:
            actions (2,) or (n, 2) float32 in [-1, 1], and ``state``.
        """
        if self._unnormalise is not None:
            observation = self._unnormalise(observation)
        obs, goal, single = _split_observation(observation)
        n = obs.shape[0]
        self._check_batch(n, observation)
        if n != self._n:
            self.reset(n)
        starts = np.zeros(n, dtype=bool)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.shape[0] != n:
                raise ValueError(f"episode_start has {starts.shape[0]} entries for {n} observations")
        if self.clock is not None:
            t_env = np.broadcast_to(np.asarray(self.clock(), dtype=np.int64), (n,))
            starts = starts | (t_env == 0)
            self._t = t_env.copy()
        rows = np.flatnonzero(starts)
        if rows.size:
            self._t[rows] = 0
            for r in rows:
                self._plans[r] = None
            self._start(rows)
        self._observe(obs)
        left = np.maximum(self.episode_length - self._t, 1)
        horizons = np.minimum(self.planner.horizon, left)
        actions = np.zeros((n, 2), dtype=np.float32)
        for h in np.unique(horizons):
            rows = np.flatnonzero(horizons == h)
            actions[rows] = self._plan(rows, obs[rows], goal[rows], int(h))
        self._t += 1
        self._last_actions = actions.copy()
        return (actions[0] if single else actions), state

    def _check_batch(self, n: int, observation) -> None:
        """Refuse ``n > 1`` observations where the policy was built for a single env."""
        if self._single_env and n != 1:
            shape = (
                f"observation['observation'] of shape {np.shape(observation['observation'])}"
                if isinstance(observation, dict)
                else f"shape {np.shape(observation)}"
            )
            raise ValueError(
                f"this policy was built for a single env, whose observations have shape (10,); got {shape}, "
                f"a batch of {n}: for batches build the policy from a vector env"
            )

    def _plan(self, rows: np.ndarray, obs: np.ndarray, goal: np.ndarray, horizon: int) -> np.ndarray:
        cfg = self.planner
        init = None
        if cfg.warm_start and all(self._plans[r] is not None for r in rows):
            init = shift_warm_start(torch.stack([self._plans[r] for r in rows]), horizon)
        objective = self._objective(rows, obs, goal, horizon)
        with torch.inference_mode():
            result = optimize(objective, len(rows), horizon, cfg, self.rng, init_mean=init, device=self.device)
        self.evaluations += result.evaluations * len(rows)
        for i, r in enumerate(rows):
            self._plans[r] = result.mean[i]
        return result.actions[:, 0].clamp(-1, 1).cpu().numpy()


class MPCPolicy(_RecedingHorizonPolicy):
    """MPC with a TRADYN model (``predict`` follows Stable-Baselines3).

    Build it with :meth:`from_pretrained` from an env (it reads the agent's maps, the episode
    clock and the time limit from the env), or with the constructor from explicit parts.

    Args:
        model: a trained :class:`TradynModel`, or a sequence of them (an ensemble: each member
            infers its own belief from the same context, and the planner minimises the members'
            mean squared terminal distance, so a plan must look good to all of them).
        terrain: the agent's map: a ``Terrain`` for all envs, one per env, or a callable returning
            either (re-read at every episode start, e.g. ``lambda: env.unwrapped.agent_terrain``).
        preset: ``"fast"`` (iCEM), ``"fast-reward"`` (iCEM exploring with coherent pushes),
            ``"paper"`` (the authors' CEM) or a ``PlannerConfig``; None: the cost's own
            (:data:`~tradyn_agent.configs.COST_PRESETS`: ``"fast"`` for the paper's cost and a
            callable, ``"fast-reward"`` for ``"reward"``).
        device: torch device for planning.
        seed: seeds the candidate noise.
        use_context: infer the robot from context at all; False is the uncalibrated variant
            (empty context, :meth:`calibrate` has no effect).
        online_calibration: add the transitions observed during an episode to the context.
        episode_length: steps per episode (the horizon shrinks to the steps left).
        bf16: bfloat16 for the GRU's matrix products (gates, hidden state and decoders stay
            float32); None (default): bf16 where the device is a CPU with bf16 matrix units
            (:func:`~tradyn_agent.infra.runtime.native_bf16_cpu`: AVX-512 bf16 or AMX, where bf16 plans
            faster than float32: docs/performance.md, "Planning latency"), float32 elsewhere.
        clock: returns the env's steps since reset (an int or (n,) ints); with it the policy
            knows the steps left and notices new episodes without ``episode_start``.
        cost: what the planner minimises (:mod:`tradyn_agent.planning.costs`): ``"paper"`` (the paper's
            objective, default), ``"reward"`` (minus the return under ``TerrainUnicycle-v0``'s
            default reward; :meth:`from_pretrained` takes the given env's reward settings, or pass
            ``RewardCost.from_env(env)``) or a callable ``cost(actions, states, goal)``. With an
            ensemble the cost is the mean over the members (the paper cost averages the members'
            squared terminal distances before its z-score).

    Example:
        >>> import gymnasium as gym, tradyn_env
        >>> from tradyn_agent import MPCPolicy
        >>> env = gym.make("TerrainUnicycle-v0", terrain="test")
        >>> policy = MPCPolicy.from_pretrained(env)
        >>> obs, info = env.reset(seed=0)
        >>> action, _ = policy.predict(obs)
        >>> action.shape
        (2,)
    """

    def __init__(
        self,
        model: TradynModel | Sequence[TradynModel],
        terrain: TerrainSource,
        preset: str | PlannerConfig | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
        use_context: bool = True,
        online_calibration: bool = ONLINE_CALIBRATION,
        episode_length: int = MAX_EPISODE_STEPS,
        bf16: bool | None = None,
        clock: Clock | None = None,
        cost: str | Cost = "paper",
    ) -> None:
        members = list(model) if isinstance(model, (list, tuple)) else [model]
        bad = [type(m).__name__ for m in members if not isinstance(m, TradynModel)]
        if bad or not members:
            raise TypeError(
                f"model must be a TradynModel or a non-empty sequence of them, got {bad or 'an empty sequence'}"
                " (MPCPolicy.from_pretrained also takes names and files)"
            )
        if len({m.config.terrain_lookup for m in members}) > 1:
            raise ValueError("an ensemble must not mix models with and without terrain lookup")
        super().__init__(preset, episode_length, seed, device, clock, cost)
        self.models = [m.to(self.device).eval() for m in members]
        """The ensemble's members (one for a single model)."""
        self.model = self.models[0]
        self.terrain_source = terrain
        self.use_context = bool(use_context)
        self.online_calibration = bool(online_calibration) and self.use_context
        self.bf16 = default_bf16(self.device) if bf16 is None else bool(bf16)
        """Whether the rollouts' matrix products run in bfloat16."""
        if bf16:
            warn_if_slow_bf16(self.device, "MPCPolicy(bf16=True)", "bf16=False plans in float32")
        self._calibration: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._maps: list[Terrain] = []
        self._table: TerrainTable | None = None
        self._table_key: tuple[int, ...] = ()
        self._maps_at_starts_only = False  # set for envs in other processes (each read copies the maps)

    @classmethod
    def from_pretrained(
        cls,
        env,
        model: ModelSource = "tradyn",
        use_context: bool = True,
        preset: str | PlannerConfig | None = None,
        *,
        cost: str | Cost = "paper",
        **kwargs,
    ) -> MPCPolicy:
        """A policy that reads the agent's (possibly noisy) maps, the episode clock and the time
        limit from ``env``.

        Args:
            env: a ``TerrainUnicycle-v0`` env (wrapped or not), a Gymnasium vector env (native,
                ``SyncVectorEnv`` or ``AsyncVectorEnv``) or a Stable-Baselines3 ``VecEnv``
                (``DummyVecEnv``, ``SubprocVecEnv``, also wrapped, e.g. by ``VecNormalize``,
                whose observation normalisation the policy undoes).
            model: a shipped name (``"tradyn"``, ``"tradyn-no-lookup"``), a model file written by
                ``tradyn train`` / :meth:`TradynModel.save`, a loaded :class:`TradynModel`, or a
                list of any of these (an ensemble).
            use_context: as for the constructor.
            preset: planner preset or ``PlannerConfig``; None: the cost's own, as for the constructor.
            cost: ``"paper"`` (default), ``"reward"`` (minus the return under ``env``'s reward
                settings: ``reward_mode``, weights, bonus) or a callable (:mod:`tradyn_agent.planning.costs`).
            kwargs: other constructor arguments (``episode_length`` and ``clock`` default to the env's).

        Online calibration is on by default (:data:`ONLINE_CALIBRATION`); for the paper's protocol
        pass ``online_calibration=False`` and call :meth:`calibrate` with :func:`collect_calibration`.
        """
        views = env_views(env)
        kwargs.setdefault("clock", views.clock)
        if views.episode_length is not None:
            kwargs.setdefault("episode_length", views.episode_length)
        if cost == "reward":  # only this cost reads the env's reward settings
            cost = resolve_cost(cost, env_config(env))
        policy = cls(resolve_models(model), views.terrain, preset=preset, use_context=use_context, cost=cost, **kwargs)
        policy._maps_at_starts_only = views.remote
        policy._unnormalise = views.unnormalise
        policy._single_env = views.single
        return policy

    # -- calibration ------------------------------------------------------------------------------
    def calibrate(self, obs, actions, next_obs) -> None:
        """Set the calibration context, kept across episodes.

        Args:
            obs: (K, 8|10) or (n, K, 8|10) observations (the goal part is dropped).
            actions: (K, 2) or (n, K, 2).
            next_obs: like ``obs``.
        """
        o = np.asarray(obs, dtype=np.float32)
        a = np.asarray(actions, dtype=np.float32)
        no = np.asarray(next_obs, dtype=np.float32)
        if o.ndim == 2:
            o, a, no = o[None], a[None], no[None]
        if o.ndim != 3 or o.shape[-1] not in (8, 10) or no.shape != o.shape or a.shape != o.shape[:2] + (2,):
            raise ValueError(
                "calibration arrays must be (K, 8|10), (K, 2), (K, 8|10) (or with a leading n), "
                f"got {np.shape(obs)}, {np.shape(actions)}, {np.shape(next_obs)}"
            )
        if not (np.isfinite(o).all() and np.isfinite(a).all() and np.isfinite(no).all()):
            raise ValueError("calibration transitions hold non-finite values")
        self._calibration = (o[..., :OBS_DIM], a, no[..., :OBS_DIM])

    def clear_calibration(self) -> None:
        """Drop the calibration set (online transitions are cleared at episode starts)."""
        self._calibration = None

    # -- hooks ------------------------------------------------------------------------------------
    def reset(self, n_envs: int | None = None) -> None:
        n = self._n if n_envs is None else n_envs
        self._online: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in range(n)]
        self._prev_obs: np.ndarray | None = None
        super().reset(n_envs)

    def _start(self, rows: np.ndarray) -> None:
        for r in rows:
            self._online[r] = []
        if self._prev_obs is not None:
            self._prev_obs[rows] = np.nan  # no transition across an episode boundary
        self._refresh_maps()

    def _refresh_maps(self) -> None:
        src = self.terrain_source() if callable(self.terrain_source) else self.terrain_source
        maps = [src] * self._n if isinstance(src, Terrain) else list(src)
        if len(maps) != self._n:
            raise ValueError(f"terrain gives {len(maps)} maps for {self._n} environments")
        key = tuple(id(m) for m in maps)
        if key != self._table_key:
            stack = TerrainStack(maps)
            self._maps = maps
            self._map_ids = np.array([stack.add(m) for m in maps])
            self._table = TerrainTable([stack[i] for i in range(len(stack))], self.device)
            self._table_key = key

    def _observe(self, obs: np.ndarray) -> None:
        if callable(self.terrain_source) and not self._maps_at_starts_only:
            self._refresh_maps()  # cheap unless the env switched maps without an episode_start
        if self.online_calibration and self._prev_obs is not None:
            for r in range(self._n):
                if np.isfinite(self._prev_obs[r, 0]):
                    self._online[r].append((self._prev_obs[r], self._last_actions[r], obs[r]))
        self._prev_obs = obs.copy()

    @torch.inference_mode()
    def belief(self, rows: np.ndarray, member: int = 0) -> torch.Tensor:
        """Posterior mean of beta for envs ``rows`` from calibration + online transitions, (len(rows), beta),
        as inferred by the ensemble's ``member`` (what planning uses)."""
        return self.belief_distribution(rows, member)[0]

    @torch.inference_mode()
    def belief_distribution(self, rows: np.ndarray, member: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """Gaussian belief over beta for envs ``rows``: ``(mean, var)``, each (len(rows), beta)."""
        m = self.models[member]
        dev = self.device
        if not self.use_context:
            empty = torch.zeros(len(rows), 0, OBS_DIM, device=dev)
            return m.context_belief(empty, torch.zeros(len(rows), 0, 2, device=dev), empty)
        sets = []
        for r in rows:
            parts = []
            if self._calibration is not None:
                c = self._calibration
                k = 0 if c[0].shape[0] == 1 else r
                parts.append(tuple(x[k] for x in c))
            if self._online[r]:
                on = self._online[r]
                parts.append(tuple(np.stack([t[j] for t in on]) for j in range(3)))
            if parts:
                sets.append(tuple(np.concatenate([p[j] for p in parts]) for j in range(3)))
            else:
                sets.append(
                    (
                        np.zeros((0, OBS_DIM), np.float32),
                        np.zeros((0, 2), np.float32),
                        np.zeros((0, OBS_DIM), np.float32),
                    )
                )
        k_max = max(s[0].shape[0] for s in sets)
        pad = lambda x, d: np.concatenate([x, np.zeros((k_max - x.shape[0], d), np.float32)])  # noqa: E731
        o = torch.as_tensor(np.stack([pad(s[0], OBS_DIM) for s in sets]), device=dev)
        a = torch.as_tensor(np.stack([pad(s[1], 2) for s in sets]), device=dev)
        no = torch.as_tensor(np.stack([pad(s[2], OBS_DIM) for s in sets]), device=dev)
        mask = torch.as_tensor(np.stack([np.arange(k_max) < s[0].shape[0] for s in sets]), device=dev)
        return m.belief_from_code(m.aggregate(m.transition_codes(o, a, no), mask))

    @torch.inference_mode()
    def predicted_positions(self, observation, actions) -> np.ndarray:
        """Positions (m) the model expects after each of ``actions``, with the policy's belief and maps.

        Uses what planning uses: each env's calibration and online context and its map; for an
        ensemble, the mean of the members' predictions.

        Args:
            observation: (10,) or (n, 10) current observations of the policy's envs (or a dict).
            actions: (T, 2) or (n, T, 2) action sequences in [-1, 1].

        Returns:
            (T, 2) or (n, T, 2) predicted x, y after each action.
        """
        obs, _, single = _split_observation(observation)
        n = obs.shape[0]
        self._check_batch(n, observation)
        u = np.asarray(actions, dtype=np.float32)
        if u.ndim == 2:
            u = u[None]
        if u.ndim != 3 or u.shape[0] != n or u.shape[1] < 1 or u.shape[2] != 2:
            raise ValueError(
                f"actions must have shape (T, 2) or ({n}, T, 2) for {n} observations, got {np.shape(actions)}"
            )
        if not np.all(np.isfinite(u)) or np.abs(u).max() > 1.0:
            raise ValueError(f"actions must be finite and in [-1, 1], got values in [{u.min()}, {u.max()}]")
        if n != self._n:
            self.reset(n)
        elif callable(self.terrain_source) and not self._maps_at_starts_only:
            self._refresh_maps()
        x0 = torch.as_tensor(obs, device=self.device)
        u_t = torch.as_tensor(u, device=self.device)
        ids = torch.as_tensor(self._map_ids, device=self.device)
        xy = 0.0
        for i, m in enumerate(self.models):
            with bf16_autocast(self.device, enabled=self.bf16):
                mean, _ = m.predict_normalised(
                    x0, u_t, self.belief(np.arange(n), i), self._table, ids, return_var=False
                )
            xy = xy + (mean[..., :2].float() * m.state_scale[:2] + m.state_offset[:2]).cpu().numpy()
        xy = xy / len(self.models)
        return xy[0] if single else xy

    def _objective(self, rows, obs, goal, horizon):
        dev = self.device
        betas = [self.belief(rows, i) for i in range(len(self.models))]
        x0 = torch.as_tensor(obs, device=dev)
        g = torch.as_tensor(goal, device=dev)
        ids = torch.as_tensor(self._map_ids[rows], device=dev)
        table = self._table
        final_only = reads_final_only(self.cost)
        current = _physical_state(x0[:, :5])  # (t, 4): index 0 of every plan

        def objective(cand: torch.Tensor) -> torch.Tensor:
            t, c, h, _ = cand.shape
            flat = cand.reshape(t * c, h, 2)
            rows_x0 = x0[:, None].expand(t, c, OBS_DIM).reshape(t * c, OBS_DIM)
            rows_task = torch.arange(t, device=dev).repeat_interleave(c)  # each row's beta: its task's
            rows_ids = ids[rows_task]
            start = current[:, None, None].expand(t, c, 1, 4)
            members = []  # per member: (t, c, steps, 4), steps = 2 (final only) or h + 1
            for m, beta in zip(self.models, betas, strict=True):
                chunks = []
                for s in range(0, t * c, MAX_ROWS):
                    sl = slice(s, s + MAX_ROWS)
                    first, last = int(rows_task[sl][0]), int(rows_task[sl][-1])  # the chunk's tasks
                    with bf16_autocast(dev, enabled=self.bf16):
                        mean, _ = m.predict_normalised(
                            rows_x0[sl],
                            flat[sl],
                            beta[first : last + 1],
                            table,
                            rows_ids[sl],
                            return_var=False,
                            final_only=final_only,
                            beta_index=rows_task[sl] - first,
                        )
                    chunks.append(mean.float())
                physical = torch.cat(chunks) * m.state_scale + m.state_offset
                members.append(torch.cat([start, _physical_state(physical).reshape(t, c, -1, 4)], dim=2))
            states = members[0] if len(members) == 1 else torch.stack(members)
            return evaluate_cost(self.cost, cand, states, g)

        return objective


def default_bf16(device: torch.device | str) -> bool:
    """``MPCPolicy``'s default precision on ``device``: bf16 on CPUs with bf16 matrix units
    (:func:`~tradyn_agent.infra.runtime.native_bf16_cpu`), float32 on other CPUs and other devices."""
    return torch.device(device).type == "cpu" and native_bf16_cpu()


def _physical_state(x: torch.Tensor) -> torch.Tensor:
    """``[x, y, v, cos phi, sin phi]`` (..., 5) in physical units -> ``[x, y, v, phi]`` (..., 4)."""
    return torch.cat([x[..., :3], torch.atan2(x[..., 4:5], x[..., 3:4])], dim=-1)


def resolve_models(model: ModelSource, device: torch.device | str = "cpu") -> TradynModel | list[TradynModel]:
    """A loaded model (or a list of them) from names, files or models; see :data:`ModelSource`."""
    from tradyn_agent.model.pretrained import load_model

    def one(m) -> TradynModel:
        if isinstance(m, TradynModel):
            return m
        if isinstance(m, (str, PathLike)):
            return load_model(m, device)
        raise TypeError(f"model must be a shipped name, a model file or a TradynModel, got {type(m).__name__}")

    if isinstance(model, (list, tuple)):
        if not model:
            raise ValueError("model is an empty list; give at least one name, file or TradynModel")
        return [one(m) for m in model]
    return one(model)


class OraclePolicy(_RecedingHorizonPolicy):
    """The same planner on the true simulator with the true robot parameters and friction.

    Args:
        tasks: a callable returning, per env, ``(state (4,), robot params (3,), true terrain)``
            for the current true state (read at every step); see :meth:`from_env`.
        cost: as for :class:`MPCPolicy`; the states it reads are the simulator's.
    """

    def __init__(
        self,
        tasks: Callable[[], list[tuple[np.ndarray, np.ndarray, Terrain]]],
        preset: str | PlannerConfig | None = None,
        seed: int = 0,
        episode_length: int = MAX_EPISODE_STEPS,
        clock: Clock | None = None,
        cost: str | Cost = "paper",
    ) -> None:
        super().__init__(preset, episode_length, seed, "cpu", clock, cost)
        self.tasks = tasks

    @classmethod
    def from_env(
        cls,
        env: gym.Env,
        preset: str | PlannerConfig | None = None,
        seed: int = 0,
        episode_length: int | None = None,
        *,
        cost: str | Cost = "paper",
    ) -> OraclePolicy:
        """An oracle reading the true state, robot and terrain of ``env`` (single or native vector
        env, wrapped or not); ``episode_length`` defaults to the env's time limit, and
        ``cost="reward"`` follows ``env``'s reward settings."""
        base = env.unwrapped
        if not isinstance(base, (TerrainUnicycleEnv, TerrainUnicycleVectorEnv)):
            raise TypeError(
                f"env must be a TerrainUnicycle env or TerrainUnicycleVectorEnv (the oracle reads their true state), "
                f"got {type(base).__name__}"
            )

        def source() -> list[tuple[np.ndarray, np.ndarray, Terrain]]:
            if isinstance(base, TerrainUnicycleVectorEnv):
                return [(base.states[i].copy(), t.robot.as_array(), t.terrain) for i, t in enumerate(base.tasks)]
            return [(base.state, base.robot.as_array(), base.terrain)]

        views = env_views(env)
        if episode_length is None:
            episode_length = views.episode_length or MAX_EPISODE_STEPS
        if cost == "reward":
            cost = resolve_cost(cost, base.config)
        policy = cls(source, preset=preset, seed=seed, episode_length=episode_length, clock=views.clock, cost=cost)
        policy._single_env = views.single
        return policy

    def _start(self, rows: np.ndarray) -> None:
        return None  # the oracle keeps nothing per episode besides the warm starts

    def _observe(self, obs: np.ndarray) -> None:
        return None  # it reads the true state from the env instead of observations

    def _objective(self, rows, obs, goal, horizon):
        truth = self.tasks()
        if len(truth) != self._n:
            raise ValueError(f"the oracle's env has {len(truth)} sub-envs but predict got {self._n} observations")
        stack = TerrainStack()
        states = np.stack([truth[r][0] for r in rows])
        params = np.stack([truth[r][1] for r in rows])
        ids = np.array([stack.add(truth[r][2]) for r in rows])
        g = torch.as_tensor(goal)
        final_only = reads_final_only(self.cost)

        def objective(cand: torch.Tensor) -> torch.Tensor:
            t, c, h, _ = cand.shape
            u = cand.double().numpy().reshape(t * c, h, 2)
            s = np.repeat(states, c, axis=0)
            p = np.repeat(params, c, axis=0)
            mid = np.repeat(ids, c)
            path = [s]
            for k in range(h):
                s = exact_step_arrays(s, u[:, k], p, stack.friction_at(s[:, :2], mid))
                if not final_only or k == h - 1:
                    path.append(s)
            # in the simulator's float64, so that a return near 0 keeps its relative precision
            along = torch.as_tensor(np.stack(path, axis=1)).reshape(t, c, len(path), 4)
            return evaluate_cost(self.cost, cand.double(), along, g.double())

        return objective
