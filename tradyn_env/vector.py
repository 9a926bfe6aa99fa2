"""A natively batched ``VectorEnv`` for ``TerrainUnicycle-v0`` over the same step function.

Each sub-env has its own generator (seeded ``seed + i`` like Gymnasium's ``SyncVectorEnv``),
terrain, robot and goal. Random numbers are drawn per sub-env in the same order as the single env,
so with the same seeds and options each sub-env's trajectory equals the single env's bit for bit.
The autoreset mode (``autoreset_mode=``, Gymnasium's ``AutoresetMode``) is ``NEXT_STEP`` by
default; ``SAME_STEP`` and ``DISABLED`` behave as Gymnasium's ``SyncVectorEnv`` in those modes.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tradyn_env.checks import positive_int
from tradyn_env.dynamics import RobotParams, exact_step_arrays, step
from tradyn_env.env import TerrainUnicycleEnv, TerrainUnicycleGoalEnv, goal_distance, goal_reward, step_reward
from tradyn_env.render import REAL_TIME_FPS, draw_frame
from tradyn_env.streams import single_task_options
from tradyn_env.task import (
    N_TASK_UNIFORMS,
    OBS_HIGH,
    OBS_LOW,
    PHYSICAL_DIMS,
    EnvConfig,
    Task,
    check_options,
    layout_key,
    noisy_map,
    observation_noise_std,
    sample_task,
    tasks_from_uniforms,
)
from tradyn_env.terrain import Terrain, TerrainStack, builtin_terrain

NOISY_MAP_CACHE = 256
"""Noisy agent maps kept in memory (at least one per sub-env); others are redrawn when revisited."""


def _one_value_for_all(key: str, value: Any) -> bool:
    """Whether a ``robot`` / ``terrain`` reset option is one value for every sub-env (else one per sub-env)."""
    if key == "robot" and isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str):
        items = list(np.asarray(value).ravel()) if isinstance(value, np.ndarray) and value.ndim <= 1 else list(value)
        # a (mass, k_throttle, k_steer) triple, not a list of robots
        return all(not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) for v in items)
    if key == "terrain" and isinstance(value, np.ndarray):
        return value.ndim == 3  # an image; a 1-D array holds one index per sub-env
    return not isinstance(value, Sequence) or isinstance(value, str)


def _equal(a: Any, b: Any) -> bool:
    """Whether two attribute values are equal (arrays element-wise)."""
    try:
        return bool(np.all(a == b))
    except (TypeError, ValueError):
        return False


class TerrainUnicycleVectorEnv(VectorEnv):
    """``num_envs`` copies of ``TerrainUnicycleEnv`` stepped together with numpy.

    Takes the single env's keyword arguments plus ``num_envs``, ``max_episode_steps`` (default
    50, from the registration) and ``autoreset_mode`` (an ``AutoresetMode`` or its value, default
    ``NEXT_STEP``; also in ``metadata["autoreset_mode"]``):

    - ``NEXT_STEP``: the step after a sub-env's episode ended ignores its action and returns the
      first observation of a new episode, with reward 0 and no termination.
    - ``SAME_STEP``: an ending sub-env is reset within the same step; the step returns the new
      episode's first observation and the reset's info, with the ending step's reward, flags,
      observation (``info["final_obs"]``, an object array) and info (``info["final_info"]``).
    - ``DISABLED``: no automatic reset; reset ended sub-envs with ``reset(options={"reset_mask": mask})``
      before stepping again.

    ``reset(options=...)`` takes the single env's keys with a value for all sub-envs or a sequence
    of ``num_envs`` values (arrays with a leading ``num_envs`` axis), and ``reset_mask`` (bool,
    (num_envs,)) to reset only some sub-envs; the info of a masked reset holds only those.

    With ``task_set="<split>/<seed>"`` the episodes play the set's tasks in the order they start
    (sub-env ``j`` gets task ``j`` at the first reset, then each reset or autoreset, in sub-env
    order, the next task); a reset of every sub-env with a seed restarts the set at task 0, and a
    reset with task options plays those instead.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP, "render_fps": REAL_TIME_FPS}
    _single_env = TerrainUnicycleEnv

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int = 50,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ):
        num_envs = positive_int("num_envs", num_envs)
        max_episode_steps = positive_int("max_episode_steps", max_episode_steps)
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            modes = [m.value for m in AutoresetMode]
            raise ValueError(
                f"autoreset_mode must be a gymnasium.vector.AutoresetMode or one of {modes}, got {autoreset_mode!r}"
            ) from None
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        # The single env validates every keyword and provides the spaces.
        proto = self._single_env(render_mode=render_mode, **kwargs)
        self.config: EnvConfig = proto.config
        self.task_set = proto.task_set
        self._next_task = 0
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.single_observation_space = proto.observation_space
        self.single_action_space = proto.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._rngs: list[np.random.Generator] = [None] * n  # type: ignore[list-item]
        self._map_keys: list[int | None] = [None] * n
        # Noisy agent maps by (sub-env map key, layout): a bounded cache, since a map is a pure
        # function of its key (noisy_map) and can be redrawn; per-sub-env caches would hold up to
        # one 2.5 MB copy per layout visited by every sub-env.
        self._noisy_cache: OrderedDict[tuple[int, int], Terrain] = OrderedDict()
        self.states = np.zeros((n, 4))
        self._starts = np.zeros((n, 4))
        self._terrain_index = np.zeros(n, dtype=np.int64)
        self._mu = np.zeros(n)
        self.goals = np.zeros((n, 2))
        self.params = np.ones((n, 3))
        self.energy = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self._true_id = np.zeros(n, dtype=np.int64)
        self._agent_id = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._task_idx = np.full(n, -1, dtype=np.int64)
        self._trails: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._started = False
        # True maps (friction) and agent maps (features); one stack when the agent sees the truth.
        self._true_maps = TerrainStack()
        self._agent_maps = self._true_maps if self.config.map_noise == 0 else TerrainStack()

    # -- public ----------------------------------------------------------------------------------
    @property
    def tasks(self) -> list[Task]:
        """Each sub-env's current task (start state, goal, robot, true terrain)."""
        self._check_started()
        return [
            Task(
                state=self._starts[i].copy(),
                goal=self.goals[i].copy(),
                robot=RobotParams(*self.params[i].tolist()),
                terrain=self._true_maps[self._true_id[i]],
                terrain_index=None if self._terrain_index[i] < 0 else int(self._terrain_index[i]),
            )
            for i in range(self.num_envs)
        ]

    @property
    def task_indices(self) -> np.ndarray:
        """Index of each sub-env's task in ``task_set``, int64 (num_envs,); -1 without a task set
        or after a reset with task options."""
        self._check_started()
        return self._task_idx.copy()

    @property
    def agent_terrains(self) -> list[Terrain]:
        """Each sub-env's agent map (noisy under map noise)."""
        self._check_started()
        return [self._agent_maps[a] for a in self._agent_id]

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
        if not self._started and not mask.all():
            raise ValueError("the first reset must reset every sub-env (reset_mask all True)")
        seeds = self._seeds(seed)
        idx = np.flatnonzero(mask)
        if seed is not None and mask.all():
            self._next_task = 0  # a seeded reset restarts the task set
        for i in idx:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        if options:
            per_env = self._split_options(options)
            for i in idx:
                self._reset_one(int(i), check_options(per_env[i]), reseeded=seeds[i] is not None)
                self._task_idx[i] = -1
        else:
            self._reset_many(idx, reseeded=np.array([seeds[i] is not None for i in idx], dtype=bool))
        self._started = True
        self._autoreset[mask] = False
        self._compact_maps()
        flat = self._locate(self.states[:, :2])
        self._mu = self._true_maps.friction_flat(flat)
        obs = self._observe(idx, flat, keep=~mask)
        info = self._info(self.distance(), mask)
        if self.config.goal_conditioned:
            self._add_goal_info(info, np.zeros(n), self.states[:, :2], np.zeros(n, dtype=bool), mask)
        return obs, info

    def step(self, actions):
        self._check_started()
        n = self.num_envs
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (n, 2):
            raise ValueError(f"actions must have shape ({n}, 2), got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
            raise ValueError(f"actions must be finite; sub-envs {bad.tolist()} got {a[bad].tolist()}")
        cfg = self.config
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._autoreset.any():
            ended = np.flatnonzero(self._autoreset).tolist()
            raise RuntimeError(
                f"sub-envs {ended} ended their episodes and autoreset_mode is DISABLED: reset them first, "
                "reset(options={'reset_mask': mask})"
            )
        resetting = self._autoreset.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        stepping = ~resetting
        throttle = np.clip(a[:, 0], -1.0, 1.0)
        if resetting.any():
            self._reset_many(np.flatnonzero(resetting), reseeded=np.zeros(int(resetting.sum()), dtype=bool))
            self._compact_maps()
            idx = np.flatnonzero(stepping)
        else:
            idx = slice(None)  # every sub-env steps: plain views, no gathers
        before = self.states[:, :2].copy()
        if stepping.any():
            noise = None
            if cfg.action_noise > 0:
                noise = np.stack(
                    [self._rngs[i].normal(0.0, cfg.action_noise, size=2) for i in np.flatnonzero(stepping)]
                )
            if cfg.integrator == "exact":
                nxt = exact_step_arrays(self.states[idx], a[idx], self.params[idx], self._mu[idx], noise)
            else:
                nxt = step(self.states[idx], a[idx], self.params[idx], self._mu[idx], noise, "rk45")
            self.states[idx] = nxt
            self.energy[idx] += throttle[idx] * throttle[idx]
            self.steps[idx] += 1
            if self.render_mode is not None:
                for i in np.flatnonzero(stepping):
                    self._trails[i].append(self.states[i, :2].copy())
        flat = self._locate(self.states[:, :2])
        self._mu = self._true_maps.friction_flat(flat)
        d = self.distance()
        terminated = stepping & (d < cfg.success_radius) if cfg.terminate_on_success else np.zeros(n, dtype=bool)
        truncated = stepping & (self.steps >= self.max_episode_steps)
        last = terminated | truncated
        if cfg.goal_conditioned:  # as the single env: from the float32 goals of the observation
            goals32 = self.goals.astype(np.float32)
            d_before = goal_distance(before.astype(np.float32), goals32)
            d_reward = goal_distance(self.states[:, :2].astype(np.float32), goals32)
        else:  # the distance mode reads no distance before the step
            d_before = goal_distance(before, self.goals) if cfg.reward_mode == "terminal" else d
            d_reward = d
        reward = np.where(stepping, step_reward(d_before, d_reward, throttle, last, cfg), 0.0)
        self._autoreset = last
        # Every sub-env draws observation noise: stepping ones for their new state, autoreset
        # ones for their reset observation (as the single env's reset() does).
        obs = self._observe(np.arange(n), flat)
        info = self._info(d)
        if cfg.goal_conditioned:
            previous = np.where(stepping[:, None], before, self.states[:, :2])
            self._add_goal_info(info, np.where(stepping, throttle, 0.0), previous, last, np.ones(n, dtype=bool))
        if mode == AutoresetMode.SAME_STEP and self._autoreset.any():
            obs, info = self._reset_ended(obs, info)
        return obs, reward, terminated, truncated, info

    def _reset_ended(self, obs, info: dict[str, np.ndarray]):
        """SAME_STEP: reset the sub-envs that just ended; their last observation and info move to
        ``final_obs`` / ``final_info`` (laid out as Gymnasium's ``SyncVectorEnv`` does)."""
        ended = self._autoreset.copy()
        idx = np.flatnonzero(ended)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = {k: v[i].copy() for k, v in obs.items()} if isinstance(obs, dict) else obs[i].copy()
        final_info: dict[str, np.ndarray] = {}
        for key, value in info.items():
            if not key.startswith("_"):
                where = ended.reshape(-1, *[1] * (np.ndim(value) - 1))  # (n, 2) entries: per row
                final_info[key] = np.where(where, value, np.zeros_like(value))
                final_info[f"_{key}"] = ended.copy()
        self._reset_many(idx, reseeded=np.zeros(len(idx), dtype=bool))
        self._compact_maps()
        self._autoreset[:] = False
        flat = self._locate(self.states[:, :2])
        self._mu = self._true_maps.friction_flat(flat)
        obs = self._observe(idx, flat, keep=~ended)
        step_info = info
        info = self._info(self.distance())
        if self.config.goal_conditioned:  # the reset sub-envs' entries are those of a reset
            throttle = np.where(ended, 0.0, step_info["throttle"])
            previous = np.where(ended[:, None], self.states[:, :2], step_info["previous_achieved_goal"])
            everywhere = np.ones(self.num_envs, dtype=bool)
            self._add_goal_info(info, throttle, previous, np.zeros(self.num_envs, dtype=bool), everywhere)
        info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended.copy())
        return obs, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Frames of every sub-env, a tuple of ``num_envs`` uint8 (H, W, 3) arrays (as Gymnasium's
        ``VectorEnv.render``), or None without a render mode."""
        if self.render_mode is None:
            return None
        self._check_started()
        radius = self.config.success_radius
        return tuple(
            draw_frame(
                self._agent_maps[self._agent_id[i]], self.states[i], self.goals[i], np.array(self._trails[i]), radius
            )
            for i in range(self.num_envs)
        )

    # Attributes of the single env that differ between sub-envs, as one sequence of num_envs values each.
    _PER_ENV_ATTRS: dict[str, Callable[[TerrainUnicycleVectorEnv], Sequence[Any]]] = {
        "state": lambda self: list(self.states.copy()),
        "start": lambda self: list(self._starts.copy()),
        "goal": lambda self: list(self.goals.copy()),
        "robot": lambda self: [t.robot for t in self.tasks],
        "terrain": lambda self: [t.terrain for t in self.tasks],
        "terrain_index": lambda self: [t.terrain_index for t in self.tasks],
        "agent_terrain": lambda self: self.agent_terrains,
        "task_index": lambda self: [None if k < 0 else int(k) for k in self.task_indices],
        "elapsed_steps": lambda self: [int(s) for s in self.steps],
        "np_random": lambda self: list(self._rngs),
        "observation_space": lambda self: [self.single_observation_space] * self.num_envs,
        "action_space": lambda self: [self.single_action_space] * self.num_envs,
    }

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """What ``SyncVectorEnv.call`` gives for ``render`` and attributes: each sub-env's value, a
        tuple of ``num_envs`` values.

        ``render`` gives each sub-env's frame; the single env's per-episode attributes (``state``,
        ``start``, ``goal``, ``robot``, ``terrain``, ``terrain_index``, ``agent_terrain``,
        ``task_index``, ``elapsed_steps``, ``np_random``, and the single spaces) each sub-env's
        value; any other attribute of this env is shared by every sub-env. Other methods are refused
        (the sub-envs have no methods of their own).
        """
        if name == "render":
            frames = self.render(*args, **kwargs)
            return (None,) * self.num_envs if frames is None else frames
        if name in self._PER_ENV_ATTRS:
            return tuple(self._PER_ENV_ATTRS[name](self))
        if not isinstance(name, str) or not hasattr(self, name):
            raise AttributeError(f"the sub-envs of {type(self).__name__} have no attribute {name!r}")
        value = getattr(self, name)
        if callable(value):
            raise AttributeError(
                f"{type(self).__name__} steps its sub-envs together: call its method {name!r} on it directly "
                "(call() gives render and attributes)"
            )
        return (value,) * self.num_envs

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each sub-env's attribute ``name`` (``call(name)``), a tuple of ``num_envs`` values."""
        return self.call(name)

    def set_attr(self, name: str, values: Any) -> None:
        """Set an attribute that every sub-env shares (``values``: one value, or a list or tuple of
        ``num_envs`` equal values, as ``SyncVectorEnv.set_attr`` takes them).

        Per-episode attributes are set through ``reset(options=...)`` and refused here.
        """
        if name in self._PER_ENV_ATTRS or name == "render":
            raise ValueError(f"{name!r} is set per episode: pass it as reset(options=...), not set_attr")
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"set_attr needs one value or {self.num_envs} values for {name!r}, got {len(values)}")
        if any(v is not values[0] and not _equal(v, values[0]) for v in values[1:]):
            raise ValueError(
                f"the sub-envs of {type(self).__name__} share {name!r}: set_attr needs equal values, got {list(values)!r}"
            )
        setattr(self, name, values[0])

    def distance(self) -> np.ndarray:
        """Distance of each robot to its goal in m, shape (num_envs,)."""
        dx = self.states[:, 0] - self.goals[:, 0]
        dy = self.states[:, 1] - self.goals[:, 1]
        return np.sqrt(dx * dx + dy * dy)

    def friction_at_robots(self) -> np.ndarray:
        """True friction at each robot's position, shape (num_envs,)."""
        self._check_started()
        return self._mu.copy()

    # -- internals -------------------------------------------------------------------------------
    def _check_started(self) -> None:
        if not self._started:
            raise RuntimeError("call reset() before step() on the vector env")

    def _seeds(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed must be an int or a sequence of {n} ints, got {len(seeds)} values")
        return [None if s is None else int(s) for s in seeds]

    def _split_options(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        n = self.num_envs
        per_env: list[dict[str, Any]] = [{} for _ in range(n)]
        single_ndim = {"state": 1, "goal": 1}
        for key, value in options.items():
            if key in single_ndim:
                arr = np.asarray(value, dtype=np.float64)
                values = list(arr) if arr.ndim == 2 else [arr] * n
            elif _one_value_for_all(key, value):
                values = [value] * n
            else:
                values = list(value)
            if len(values) != n:
                raise ValueError(f"options[{key!r}] must hold one value or {n} values, got {len(values)}")
            for i in range(n):
                per_env[i][key] = values[i]
        return per_env

    def _reset_one(self, i: int, opts: dict, reseeded: bool) -> None:
        """Reset sub-env ``i`` with options (the general path)."""
        rng = self._rngs[i]
        task = sample_task(rng, self.config, opts)
        agent = task.terrain
        if self.config.map_noise > 0:
            if reseeded or self._map_keys[i] is None:
                self._map_keys[i] = int(rng.integers(2**63))
            agent = self._noisy_map(task, self._map_keys[i])
        self._set_task(np.array([i]), task.state[None], task.goal[None], task.robot.as_array()[None])
        self._terrain_index[i] = -1 if task.terrain_index is None else task.terrain_index
        self._true_id[i] = self._true_maps.add(task.terrain)
        self._agent_id[i] = self._agent_maps.add(agent)

    def _noisy_map(self, task: Task, map_key: int) -> Terrain:
        """The agent's noisy map of ``task``'s layout for a sub-env with ``map_key`` (cached)."""
        key = (map_key, layout_key(task))
        cache = self._noisy_cache
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        agent = cache[key] = noisy_map(task.terrain, self.config.map_noise, *key)
        while len(cache) > max(NOISY_MAP_CACHE, self.num_envs):
            cache.popitem(last=False)
        return agent

    def _compact_maps(self) -> None:
        """Drop maps no sub-env uses any more (custom and noisy maps would otherwise accumulate).

        Runs only once a stack holds more than ``2 * num_envs + 16`` maps (at most ``num_envs``
        are live), so the autoreset path pays one length check per call.
        """
        shared = self._agent_maps is self._true_maps
        pairs = [("_true_maps", "_true_id")] + ([] if shared else [("_agent_maps", "_agent_id")])
        for name, ids in pairs:
            stack: TerrainStack = getattr(self, name)
            if len(stack) <= 2 * self.num_envs + 16:
                continue
            used = getattr(self, ids)
            live = np.unique(used)
            remap = np.zeros(len(stack), dtype=np.int64)
            remap[live] = np.arange(len(live))
            setattr(self, name, TerrainStack([stack[int(k)] for k in live]))
            setattr(self, ids, remap[used])
        if shared and self._agent_maps is not self._true_maps:
            self._agent_maps, self._agent_id = self._true_maps, self._true_id.copy()

    def _reset_many(self, idx: np.ndarray, reseeded: np.ndarray) -> None:
        """Reset sub-envs ``idx`` without options: one batched mapping of their uniforms (with a
        task set: the set's next tasks, in sub-env order)."""
        if self.task_set is not None:
            for i, r in zip(idx, reseeded, strict=True):
                self._task_idx[i], self._next_task = self._next_task, self._next_task + 1
                self._reset_one(int(i), single_task_options(self.task_set[int(self._task_idx[i])]), reseeded=bool(r))
            return
        if self.config.map_noise > 0:
            for i, r in zip(idx, reseeded, strict=True):
                self._reset_one(int(i), {}, reseeded=bool(r))
            return
        u = np.stack([self._rngs[i].random(N_TASK_UNIFORMS) for i in idx])
        states, goals, params, index = tasks_from_uniforms(u, self.config)
        self._set_task(idx, states, goals, params)
        self._terrain_index[idx] = index
        for t in np.unique(index):
            terrain = self.config.terrain if t < 0 else builtin_terrain(int(t))
            map_id = self._true_maps.add(terrain)
            self._true_id[idx[index == t]] = map_id
            self._agent_id[idx[index == t]] = map_id

    def _set_task(self, idx: np.ndarray, states: np.ndarray, goals: np.ndarray, params: np.ndarray) -> None:
        self.states[idx] = states
        self._starts[idx] = states
        self.goals[idx] = goals
        self.params[idx] = params
        self.energy[idx] = 0.0
        self.steps[idx] = 0
        if self.render_mode is not None:
            for i in idx:
                self._trails[i] = [self.states[i, :2].copy()]

    def _locate(self, xy: np.ndarray) -> np.ndarray:
        """Flat index of positions (num_envs, 2) into the true maps' tables."""
        return self._true_maps.flat_index(xy, self._true_id)

    def _observe(self, drawn: np.ndarray, flat: np.ndarray, keep: np.ndarray | None = None):
        """Observations of all sub-envs.

        Observation noise is drawn for sub-envs in ``drawn``; ``flat`` is the map index of the
        true positions, reused for the colours when positions are not noised. Sub-envs in the
        mask ``keep`` (not reset by a masked reset) return their last observation unchanged.
        """
        n = self.num_envs
        phys = np.empty((n, PHYSICAL_DIMS))
        phys[:, :3] = self.states[:, :3]
        phys[:, 3] = np.cos(self.states[:, 3])
        phys[:, 4] = np.sin(self.states[:, 3])
        if self.config.observation_noise > 0:
            std = observation_noise_std(self.config.observation_noise)
            for i in drawn:
                noisy = phys[i] + self._rngs[i].normal(0.0, 1.0, size=PHYSICAL_DIMS) * std
                phys[i] = np.clip(noisy, OBS_LOW[:PHYSICAL_DIMS], OBS_HIGH[:PHYSICAL_DIMS])
        obs = np.empty((n, 10), dtype=np.float32)
        obs[:, :5] = phys
        if self._agent_maps is not self._true_maps:
            obs[:, 5:8] = self._agent_maps.feature_at(phys[:, :2], self._agent_id)
        else:
            if self.config.observation_noise > 0:
                flat = self._locate(phys[:, :2])
            obs[:, 5:8] = self._true_maps.features_flat(flat)
        obs[:, 8:] = self.goals
        if keep is not None and keep.any():
            obs[keep] = self._last_obs[keep]
        self._last_obs = obs.copy()
        if not self.config.goal_conditioned:
            return obs
        return {"observation": obs[:, :8].copy(), "achieved_goal": obs[:, :2].copy(), "desired_goal": obs[:, 8:].copy()}

    def _info(self, d: np.ndarray, mask: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Info arrays with Gymnasium's ``_key`` masks; entries outside ``mask`` are zero (as ``SyncVectorEnv``)."""
        info = {
            "distance": d,
            "throttle_energy": self.energy.copy(),
            "is_success": d < self.config.success_radius,
            "friction": self._mu.copy(),
        }
        if mask is not None and not mask.all():
            info = {k: np.where(mask, v, np.zeros_like(v)) for k, v in info.items()}
        present = np.ones(self.num_envs, dtype=bool) if mask is None else mask.copy()
        for key in list(info):
            info[f"_{key}"] = present.copy()
        return info

    @staticmethod
    def _add_goal_info(
        info: dict, throttle: np.ndarray, previous: np.ndarray, last: np.ndarray, present: np.ndarray
    ) -> None:
        """The goal env's extra entries, which ``compute_reward`` reads: the clipped ``throttle``,
        the ``previous_achieved_goal`` (float32, (n, 2)) and ``last_step``, with their masks."""
        info["throttle"] = throttle
        info["previous_achieved_goal"] = previous.astype(np.float32)
        info["last_step"] = last.copy()
        for key in ("throttle", "previous_achieved_goal", "last_step"):
            info[f"_{key}"] = present.copy()

    def close_extras(self, **kwargs: Any) -> None:
        self._true_maps = self._agent_maps = TerrainStack()
        self._noisy_cache.clear()


class TerrainUnicycleGoalVectorEnv(TerrainUnicycleVectorEnv, VectorEnv):
    """``num_envs`` copies of ``TerrainUnicycleGoalEnv`` (``gym.make_vec("TerrainUnicycleGoal-v0")``).

    ``VectorEnv`` is named among its direct bases for clients that recognise vector envs by them
    (skrl's ``wrap_env``).

    Dict observations of ``(num_envs, ...)`` arrays; ``info["throttle"]`` is each sub-env's clipped throttle.
    """

    _single_env = TerrainUnicycleGoalEnv

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """``TerrainUnicycleGoalEnv.compute_reward`` for batches: goals (..., 2), ``info["throttle"]`` (...)."""
        return goal_reward(achieved_goal, desired_goal, info, self.config)
