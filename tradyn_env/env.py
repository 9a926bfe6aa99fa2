"""The ``TerrainUnicycle-v0`` Gymnasium environment."""

from __future__ import annotations

import math
import os
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from tradyn_env.dynamics import RobotParams, exact_step_scalar, step
from tradyn_env.render import REAL_TIME_FPS, draw_frame
from tradyn_env.streams import TaskStream, single_task_options
from tradyn_env.task import (
    EPISODE_STEPS,
    OBS_HIGH,
    OBS_LOW,
    PHYSICAL_DIMS,
    EnvConfig,
    Task,
    check_noise_level,
    check_options,
    layout_key,
    noisy_map,
    observation_noise_std,
    sample_task,
)
from tradyn_env.terrain import Terrain, scalar_pixel_index


def goal_distance(achieved, desired) -> np.ndarray:
    """Euclidean distance over the last axis in float64 (``compute_reward`` and goal-conditioned step rewards)."""
    diff = np.asarray(achieved, dtype=np.float64) - np.asarray(desired, dtype=np.float64)
    return np.sqrt(np.sum(diff**2, axis=-1))


def step_reward(d_before, d_after, throttle, last, config: EnvConfig):
    """The step reward under ``config.reward_mode``; numpy scalars or arrays, or torch tensors.

    Args:
        d_before, d_after: distance to the goal before and after the step (m).
        throttle: the commanded throttle clipped to [-1, 1].
        last: whether the step ends the episode (bools; read by the terminal mode's bonus only).
        config: the reward settings (``reward_mode``, weights, ``success_bonus``, ``success_radius``).

    ``"distance"``: ``-distance_weight * d_after - energy_weight * u**2 + success_bonus * (d_after < r)``.
    ``"terminal"``: ``distance_weight * (d_before - d_after) - energy_weight * u**2``, plus
    ``success_bonus`` where ``last`` and ``d_after < r``; its episode return is
    ``distance_weight * (d_0 - d_T) - energy_weight * sum u**2`` (+ the bonus): the terminal
    distance as a potential-based shaping term (Ng et al. 1999).
    """
    energy = config.energy_weight * (throttle * throttle)
    inside = d_after < config.success_radius
    if config.reward_mode == "distance":
        return -config.distance_weight * d_after - energy + config.success_bonus * inside
    return config.distance_weight * (d_before - d_after) - energy + config.success_bonus * (inside & last)


def goal_reward(achieved_goal, desired_goal, info, config: EnvConfig) -> np.ndarray:
    """The step reward for goals (..., 2) in m, from the step's ``info`` (a dict of scalars or
    arrays, or an array of dicts with the batch shape): ``throttle`` (0 where absent) and, for the
    terminal mode, ``previous_achieved_goal`` (the position before the step) and ``last_step``."""
    d = goal_distance(achieved_goal, desired_goal)
    terminal = config.reward_mode == "terminal"
    throttle = _info_values(info, "throttle", d.shape, ())
    if not terminal:
        return step_reward(d, d, throttle, False, config)
    before = _info_values(info, "previous_achieved_goal", d.shape, (2,))
    last = _info_values(info, "last_step", d.shape, ()).astype(bool)
    return step_reward(goal_distance(before, desired_goal), d, throttle, last, config)


def _info_values(info, key: str, batch: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
    """``info[key]`` as float64 of shape ``batch + tail`` (broadcast from a dict, stacked from an
    array of dicts); a missing ``throttle`` or ``last_step`` is 0, a missing position an error."""
    items = [info] if isinstance(info, dict) else list(np.asarray(info, dtype=object).ravel())
    missing = [i for i, item in enumerate(items) if key not in item]
    if missing and key == "previous_achieved_goal":
        raise ValueError(
            "compute_reward with reward_mode='terminal' needs info['previous_achieved_goal'] (the position "
            f"before the step, as the env's step info holds it); missing in info entries {missing[:10]}"
        )
    if isinstance(info, dict):
        value = np.asarray(info.get(key, 0.0), dtype=np.float64)
        return np.broadcast_to(value, batch + tail) if value.shape != batch + tail else value
    values = [item.get(key, 0.0) for item in items]
    try:  # one conversion when every entry already has the tail's shape (HER's batches: 10x faster)
        stacked = np.asarray(values, dtype=np.float64)
    except ValueError:  # entries of different shapes
        stacked = None
    if stacked is None or stacked.shape != (len(items), *tail):
        stacked = np.array([np.broadcast_to(np.asarray(v, np.float64), tail) for v in values])
    return stacked.reshape(batch + tail)


class TerrainUnicycleEnv(gym.Env[np.ndarray, np.ndarray]):
    """A unicycle robot with Coulomb friction on a terrain seen only through an RGB map.

    The robot drives on [0, 1] m x [0, 1] m; the friction coefficient ``mu`` in [0.1, 10] varies
    over the terrain and is felt by the simulator only, the agent sees the map's colour at its
    position (and may read the whole map, ``env.unwrapped.agent_terrain``). Robot parameters are
    drawn per episode from the paper's ranges unless fixed. The task is to reach a goal with little
    throttle energy. Physics: ``tradyn_env.dynamics``, integrated exactly over each 0.01 s step.

    - Actions: ``Box(-1, 1, (2,), float32)``, ``[u_throttle, u_steer]``.
    - Observations: ``Box(low, high, (10,), float32)``,
      ``[px, py, v, cos phi, sin phi, r, g, b, gx, gy]`` (``tradyn_env.task.OBS_LOW`` / ``OBS_HIGH``).
    - Reward per step (:func:`step_reward`), with ``d`` the distance to the goal after the step
      (m) and ``u`` the commanded throttle clipped to [-1, 1]: with ``reward_mode="distance"``
      (default) ``-distance_weight * d - energy_weight * u**2 + success_bonus * (d < success_radius)``;
      with ``"terminal"`` the decrease of the distance, ``distance_weight * (d_before - d)``,
      minus the energy term, so the return is the terminal distance plus energy.
    - Truncated after 50 steps (the registration's ``max_episode_steps``); terminated only with
      ``terminate_on_success=True``.
    - ``info``: ``distance`` (m), ``throttle_energy`` (sum of ``u**2``), ``friction`` (``mu`` at
      the robot) as numpy scalars, and ``is_success`` as a 0-d bool array.

    The tables of the spaces, the reset options and every argument are in the environment
    reference (``docs/env.md``). The goal-conditioned variant (dict observations and
    ``compute_reward``, for HER) is ``TerrainUnicycleGoalEnv`` (``TerrainUnicycleGoal-v0``).

    Args:
        robot: a ``RobotParams``, a ``(mass, k_throttle, k_steer)`` tuple or a dict of those, or
            None to draw one at every reset.
        terrain: a built-in index (0..99), a ``Terrain``, a path to a PNG (``Terrain.from_png``),
            an (H, W, 3) array (``Terrain(array)``), or ``"train"`` / ``"test"`` to draw a layout
            from that split at every reset; None: ``"train"`` (``"test"`` with ``task_set``).
        integrator: ``"exact"`` (closed form) or ``"rk45"`` (scipy, as in the paper; slow).
        success_radius: m; ``is_success`` is ``distance < success_radius``.
        terminate_on_success: end the episode once within ``success_radius``.
        render_mode: ``"rgb_array"`` or None.
        distance_weight, energy_weight, success_bonus: reward weights (None: the reward mode's
            defaults, ``tradyn_env.task.REWARD_DEFAULTS``).
        reward_mode: ``"distance"`` or ``"terminal"`` (see :func:`step_reward`).
        action_noise, observation_noise, map_noise: noise levels (``tradyn_env.wrappers``).
        task_set: a task-set name ``"<split>/<seed>"`` (``tradyn_env.tasks``), e.g. ``"test/0"``:
            episode ``i`` plays task ``i`` of the set (start, goal, robot, layout); a reset with a
            seed restarts the set at task 0, a reset with task options plays those instead (and
            does not advance the set). Needs ``robot`` and ``terrain`` unset.

    Example:

    >>> import gymnasium as gym
    >>> import tradyn_env
    >>> env = gym.make("TerrainUnicycle-v0", terrain=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((10,), (2,))
    >>> obs, reward, terminated, truncated, info = env.step([0.1, 0.0])
    >>> sorted(info)
    ['distance', 'friction', 'is_success', 'throttle_energy']
    >>> round(float(info["throttle_energy"]), 6)
    0.01
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": REAL_TIME_FPS}  # one frame per step: real time
    goal_conditioned: ClassVar[bool] = False
    """Dict observations and ``compute_reward`` (``TerrainUnicycleGoalEnv``), or flat ones."""

    def __init__(
        self,
        robot: RobotParams | tuple[float, float, float] | dict[str, float] | None = None,
        terrain: int | Terrain | str | os.PathLike | np.ndarray | None = None,
        integrator: str = "exact",
        success_radius: float = 0.05,
        terminate_on_success: bool = False,
        render_mode: str | None = None,
        distance_weight: float | None = None,
        energy_weight: float | None = None,
        success_bonus: float = 0.0,
        action_noise: float = 0.0,
        observation_noise: float = 0.0,
        map_noise: float = 0.0,
        reward_mode: str = "distance",
        task_set: str | None = None,
    ) -> None:
        self.task_set = None if task_set is None else TaskStream(task_set)
        if self.task_set is not None and (robot is not None or terrain is not None):
            raise ValueError(
                f"task_set={task_set!r} plays the set's robots and test layouts: leave robot and terrain unset, "
                f"got robot={robot!r}, terrain={terrain!r}"
            )
        self.config = EnvConfig(
            robot=robot,
            terrain=("train" if self.task_set is None else "test") if terrain is None else terrain,
            integrator=integrator,
            goal_conditioned=self.goal_conditioned,
            success_radius=success_radius,
            terminate_on_success=terminate_on_success,
            distance_weight=distance_weight,
            energy_weight=energy_weight,
            success_bonus=success_bonus,
            action_noise=action_noise,
            observation_noise=observation_noise,
            map_noise=map_noise,
            reward_mode=reward_mode,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}; "
                "for a window wrap an rgb_array env in gymnasium.wrappers.HumanRendering"
            )
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        flat = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        if self.goal_conditioned:
            self.observation_space = spaces.Dict(
                {
                    "observation": spaces.Box(OBS_LOW[:8], OBS_HIGH[:8], dtype=np.float32),
                    "achieved_goal": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
                    "desired_goal": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
                }
            )
        else:
            self.observation_space = flat
        self._task: Task | None = None
        self._map_key: int | None = None
        self._map_cache: dict[int, Terrain] = {}
        self._needs_reset = True
        self._next_task = 0
        self._task_index: int | None = None

    # -- public attributes ---------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """Current ``[px, py, v, phi]``, float64 (a copy)."""
        self._check_reset()
        return np.array(self._s, dtype=np.float64)

    @property
    def goal(self) -> np.ndarray:
        """Goal position ``[gx, gy]`` in m, float64."""
        self._check_reset()
        return self._task.goal.copy()

    @property
    def robot(self) -> RobotParams:
        """This episode's robot parameters."""
        self._check_reset()
        return self._task.robot

    @property
    def terrain(self) -> Terrain:
        """This episode's true terrain (the simulator's friction map)."""
        self._check_reset()
        return self._task.terrain

    @property
    def terrain_index(self) -> int | None:
        """Built-in index of this episode's layout, or None for a custom ``Terrain``."""
        self._check_reset()
        return self._task.terrain_index

    @property
    def task_index(self) -> int | None:
        """Index of this episode's task in ``task_set``; None without a task set or after a reset with task options."""
        self._check_reset()
        return self._task_index

    @property
    def agent_terrain(self) -> Terrain:
        """The map the agent may read: the true map, or a noisy copy under map noise."""
        self._check_reset()
        return self._agent_map

    @property
    def start(self) -> np.ndarray:
        """This episode's start state ``[px, py, v, phi]``, float64."""
        self._check_reset()
        return self._task.state.copy()

    @property
    def elapsed_steps(self) -> int:
        """Steps taken since the last reset."""
        self._check_reset()
        return len(self._trail) - 1

    @property
    def last_obs(self):
        """The observation returned by the last ``reset`` or ``step``."""
        self._check_reset()
        return self._last_obs

    def set_noise(
        self, action: float | None = None, observation: float | None = None, map: float | None = None
    ) -> None:
        """Change noise levels (std); used by the ``tradyn_env.wrappers``. Takes effect at the next step/reset."""
        changes = {}
        for name, value in (("action_noise", action), ("observation_noise", observation), ("map_noise", map)):
            if value is not None:
                changes[name] = check_noise_level(name, value)
        self.config = EnvConfig(**{**self.config.__dict__, **changes})
        if map is not None:
            self._map_cache.clear()

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        opts = check_options(options)
        super().reset(seed=seed)
        self._task_index = None
        if self.task_set is not None and not opts:
            if seed is not None:
                self._next_task = 0
            self._task_index, self._next_task = self._next_task, self._next_task + 1
            opts = single_task_options(self.task_set[self._task_index])
        task = sample_task(self.np_random, self.config, opts)
        self._task = task
        self._s = tuple(float(x) for x in task.state)
        self._gx, self._gy = float(task.goal[0]), float(task.goal[1])
        self._params = (task.robot.mass, task.robot.k_throttle, task.robot.k_steer)
        self._agent_map = self._agent_map_for(task, reseeded=seed is not None)
        self._fric = task.terrain.friction
        self._energy = 0.0
        self._trail = [(self._s[0], self._s[1])]
        self._needs_reset = False
        d = self._distance()
        self._last_obs = self._observe()
        return self._last_obs, self._info(d)

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise ResetNeeded("call reset() before step() (and after an episode has terminated)")
        u_t, u_s = _check_action(action)
        px, py, v, phi = self._s
        cfg = self.config
        d_before = self._distance()
        mu = float(self._fric[scalar_pixel_index(px, py, *self._fric.shape)])
        if cfg.action_noise > 0:
            n_t, n_s = self.np_random.normal(0.0, cfg.action_noise, size=2).tolist()
        else:
            n_t = n_s = 0.0
        if cfg.integrator == "exact":
            self._s = exact_step_scalar(px, py, v, phi, u_t, u_s, *self._params, mu, n_t, n_s)
        else:
            noise = None if cfg.action_noise == 0 else np.array([n_t, n_s])
            nxt = step(np.array(self._s), np.array([u_t, u_s]), np.array(self._params), mu, noise, "rk45")
            self._s = tuple(float(x) for x in nxt)
        throttle = min(max(u_t, -1.0), 1.0)
        self._energy += throttle * throttle
        self._trail.append((self._s[0], self._s[1]))
        d = self._distance()
        terminated = bool(cfg.terminate_on_success and d < cfg.success_radius)
        # The single env cannot see the TimeLimit wrapper around it: its episodes end at the
        # registered 50 steps (the vector env knows its own max_episode_steps).
        last = terminated or self.elapsed_steps >= EPISODE_STEPS
        if cfg.goal_conditioned:
            # From the float32 goals of the observation, so that compute_reward reproduces it exactly.
            goal32 = np.array((self._gx, self._gy), np.float32)
            before32 = np.array((px, py), np.float32)
            d_obs = goal_distance(np.array(self._s[:2], np.float32), goal32)
            reward = float(step_reward(goal_distance(before32, goal32), d_obs, throttle, last, cfg))
        else:
            reward = float(step_reward(d_before, d, throttle, last, cfg))
        if terminated:
            self._needs_reset = True
        self._last_obs = self._observe()
        return self._last_obs, reward, terminated, False, self._info(d, throttle, (px, py), last)

    def render(self) -> np.ndarray | None:
        """The current frame, uint8 (460, 460, 3) (a fresh, writable array), or None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        self._check_reset()
        return draw_frame(
            self._agent_map,
            state=np.array(self._s),
            goal=self._task.goal,
            trail=np.array(self._trail),
            success_radius=self.config.success_radius,
        )

    # -- helpers -------------------------------------------------------------------------------
    def _check_reset(self) -> None:
        if self._task is None:
            raise ResetNeeded("the environment has no episode yet: call reset() first")

    def _agent_map_for(self, task: Task, reseeded: bool) -> Terrain:
        if self.config.map_noise == 0:
            return task.terrain
        if reseeded or self._map_key is None:
            self._map_key = int(self.np_random.integers(2**63))
            self._map_cache.clear()
        key = layout_key(task)
        if key not in self._map_cache:
            self._map_cache[key] = noisy_map(task.terrain, self.config.map_noise, self._map_key, key)
        return self._map_cache[key]

    def _distance(self) -> float:
        dx, dy = self._s[0] - self._gx, self._s[1] - self._gy
        return math.sqrt(dx * dx + dy * dy)

    def _observe(self):
        px, py, v, phi = self._s
        cos_sin = np.cos(phi), np.sin(phi)
        phys = (px, py, v, float(cos_sin[0]), float(cos_sin[1]))
        if self.config.observation_noise > 0:
            std = observation_noise_std(self.config.observation_noise)
            noisy = np.array(phys) + self.np_random.normal(0.0, 1.0, size=PHYSICAL_DIMS) * std
            phys = tuple(np.clip(noisy, OBS_LOW[:PHYSICAL_DIMS], OBS_HIGH[:PHYSICAL_DIMS]).tolist())
        features = self._agent_map.features
        feat = features[scalar_pixel_index(phys[0], phys[1], features.shape[0], features.shape[1])]
        obs = np.empty(10, dtype=np.float32)
        obs[:5] = phys
        obs[5:8] = feat
        obs[8] = self._gx
        obs[9] = self._gy
        if not self.config.goal_conditioned:
            return obs
        return {"observation": obs[:8].copy(), "achieved_goal": obs[:2].copy(), "desired_goal": obs[8:].copy()}

    def _info(
        self, d: float, throttle: float = 0.0, previous: tuple[float, float] | None = None, last: bool = False
    ) -> dict[str, Any]:
        # numpy scalars and a 0-d bool array, so that readers of info values (TorchRL) find a dtype and
        # Gymnasium's vector info merge makes bool arrays (it makes object arrays of np.bool_ scalars)
        info = {
            "distance": np.float64(d),
            "throttle_energy": np.float64(self._energy),
            "is_success": np.array(d < self.config.success_radius),
            "friction": self._fric[scalar_pixel_index(self._s[0], self._s[1], *self._fric.shape)],
        }
        if self.config.goal_conditioned:
            # What compute_reward needs to recompute the step reward for relabelled goals (HER):
            # the energy term, and for the terminal mode the position before the step and the end flag.
            info["throttle"] = np.float64(throttle)
            info["previous_achieved_goal"] = np.array(self._s[:2] if previous is None else previous, np.float32)
            info["last_step"] = np.array(last)
        return info


class TerrainUnicycleGoalEnv(TerrainUnicycleEnv):
    """``TerrainUnicycleGoal-v0``: the same task with goal-conditioned dict observations, for HER.

    Observations are a ``Dict`` of float32 boxes (``gym.Env[dict[str, np.ndarray], np.ndarray]``):
    ``observation`` (indices 0-7 of the flat observation), ``achieved_goal`` (``px, py``) and
    ``desired_goal`` (``gx, gy``). The distance in the step reward is computed from these float32
    goals, so :meth:`compute_reward` reproduces the step reward exactly; ``info`` also holds the
    step's clipped ``throttle``. Takes the arguments of ``TerrainUnicycleEnv``.
    """

    goal_conditioned = True

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Vectorised step reward for relabelled goals (HER).

        Args:
            achieved_goal, desired_goal: positions in m, shape (..., 2).
            info: the step's info dict, or an array of info dicts with the batch shape; the
                throttle term reads ``info["throttle"]`` (0 where absent).

        Returns:
            float64 rewards of shape (...).
        """
        return goal_reward(achieved_goal, desired_goal, info, self.config)


def _check_action(action) -> tuple[float, float]:
    a = np.asarray(action, dtype=np.float64) if not isinstance(action, np.ndarray) else action
    if a.shape != (2,):
        raise ValueError(f"action must have shape (2,) [u_throttle, u_steer], got shape {a.shape}: {action!r}")
    u_t, u_s = float(a[0]), float(a[1])
    if not (math.isfinite(u_t) and math.isfinite(u_s)):
        raise ValueError(f"action must be finite, got {action!r}")
    return u_t, u_s
