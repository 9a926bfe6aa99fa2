"""The ``TerrainUnicycle-v0`` Gymnasium environment."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from tradyn_env.dynamics import RobotParams, exact_step_scalar, step
from tradyn_env.render import draw_frame
from tradyn_env.task import (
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


def reward_terms(distance, throttle, config: EnvConfig):
    """Reward from the post-step distance (m) and the commanded throttle; scalars or arrays."""
    return (
        -config.distance_weight * distance
        - config.energy_weight * (throttle * throttle)
        + config.success_bonus * (distance < config.success_radius)
    )


class TerrainUnicycleEnv(gym.Env):
    """A unicycle robot with Coulomb friction on a terrain seen only through an RGB map.

    ## Description

    The robot drives on [0, 1] m x [0, 1] m. The friction coefficient ``mu`` in [0.1, 10] varies
    over the terrain and is felt by the simulator only; the agent sees the map's colour at its
    position (and may read the whole map, ``env.unwrapped.agent_terrain``). Robot parameters
    (mass, throttle gain, steer gain) are drawn per episode from the paper's ranges unless fixed.
    The task is to reach a goal with little throttle energy. Physics as in Achterhold et al.,
    *Learning a Terrain- and Robot-Aware Dynamics Model for Autonomous Mobile Robot Navigation*,
    integrated exactly over each 0.01 s step (see ``tradyn_env.dynamics``).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: ``[u_throttle, u_steer]``. The throttle force is
    ``u_throttle * k_throttle`` (N); the heading changes by ``u_steer * k_steer`` (rad) per step.
    Actions outside [-1, 1] are clipped by the dynamics.

    ## Observation Space

    ``Box(low, high, (10,), float32)`` (or a ``Dict`` with ``goal_conditioned=True``):

    | Index | Observation                       | Min | Max | Unit |
    |-------|-----------------------------------|-----|-----|------|
    | 0     | position x                        | 0   | 1   | m    |
    | 1     | position y                        | 0   | 1   | m    |
    | 2     | directional velocity v            | -5  | 5   | m/s  |
    | 3     | cos of heading                    | -1  | 1   |      |
    | 4     | sin of heading                    | -1  | 1   |      |
    | 5-7   | terrain colour r, g, b at (x, y)  | 0   | 1   |      |
    | 8     | goal x                            | 0   | 1   | m    |
    | 9     | goal y                            | 0   | 1   | m    |

    With ``goal_conditioned=True`` the observation is a ``Dict`` with ``observation`` (indices
    0-7), ``achieved_goal`` (x, y) and ``desired_goal`` (goal x, y), and ``compute_reward`` is
    vectorised for hindsight experience replay.

    ## Rewards

    Per step, with ``d`` the distance to the goal after the step and ``u`` the commanded throttle
    (clipped to [-1, 1])::

        r = -distance_weight * d - energy_weight * u**2 + success_bonus * (d < success_radius)

    Defaults ``distance_weight=1``, ``energy_weight=0.5``, ``success_bonus=0``: a dense form of the
    paper's planning objective (terminal distance plus half the summed squared throttle). With
    ``goal_conditioned=True``, ``d`` is computed from the float32 positions of the observation's
    goals, so ``compute_reward`` reproduces the step reward exactly.

    ## Starting State

    Start and goal uniform in [0.1, 0.9)^2 m, ``v = 0``, heading uniform in [0, 2 pi). ``reset``
    accepts ``options`` with any of ``state`` ([px, py, v, phi]), ``goal`` ([gx, gy]), ``robot``
    (``RobotParams``) and ``terrain`` (index or ``Terrain``); other keys raise ``ValueError``.

    ## Episode End

    Truncated after 50 steps (``max_episode_steps`` of the registration). Not terminated by
    default, since the paper scores the distance at the last step; with
    ``terminate_on_success=True`` the episode terminates once ``d < success_radius``.
    ``info`` at every step holds ``distance`` (m), ``throttle_energy`` (sum of ``u**2`` so far),
    ``is_success`` and ``friction`` (``mu`` at the robot).

    ## Arguments

    - ``robot``: a ``RobotParams``, or None to draw one at every reset.
    - ``terrain``: a built-in index (0..99), a ``Terrain``, or ``"train"`` / ``"test"`` to draw a
      layout from that split at every reset (default ``"train"``).
    - ``integrator``: ``"exact"`` (closed form, default) or ``"rk45"`` (scipy, as in the paper; slow).
    - ``goal_conditioned``, ``success_radius`` (m, default 0.05), ``terminate_on_success``.
    - ``distance_weight``, ``energy_weight``, ``success_bonus``: reward weights.
    - ``action_noise``, ``observation_noise``, ``map_noise``: noise levels (see
      ``tradyn_env.wrappers``; default 0).
    - ``render_mode``: ``"rgb_array"``, or None. For a window use
      ``gymnasium.wrappers.HumanRendering`` on an ``"rgb_array"`` env.

    ## Version History

    - v0: first release.

    ## Example

    >>> import gymnasium as gym
    >>> import tradyn_env
    >>> env = gym.make("TerrainUnicycle-v0", terrain=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((10,), (2,))
    >>> obs, reward, terminated, truncated, info = env.step([0.1, 0.0])
    >>> sorted(info)
    ['distance', 'friction', 'is_success', 'throttle_energy']
    >>> round(info["throttle_energy"], 6)
    0.01
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        robot: RobotParams | None = None,
        terrain: int | Terrain | str = "train",
        integrator: str = "exact",
        goal_conditioned: bool = False,
        success_radius: float = 0.05,
        terminate_on_success: bool = False,
        render_mode: str | None = None,
        distance_weight: float = 1.0,
        energy_weight: float = 0.5,
        success_bonus: float = 0.0,
        action_noise: float = 0.0,
        observation_noise: float = 0.0,
        map_noise: float = 0.0,
    ) -> None:
        self.config = EnvConfig(
            robot=robot,
            terrain=terrain,
            integrator=integrator,
            goal_conditioned=goal_conditioned,
            success_radius=success_radius,
            terminate_on_success=terminate_on_success,
            distance_weight=distance_weight,
            energy_weight=energy_weight,
            success_bonus=success_bonus,
            action_noise=action_noise,
            observation_noise=observation_noise,
            map_noise=map_noise,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}; "
                "for a window wrap an rgb_array env in gymnasium.wrappers.HumanRendering"
            )
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        flat = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        if goal_conditioned:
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
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        opts = check_options(options)
        super().reset(seed=seed)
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

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("call reset() before step() (and after an episode has terminated)")
        u_t, u_s = _check_action(action)
        px, py, v, phi = self._s
        cfg = self.config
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
        if cfg.goal_conditioned:
            # From the float32 goals of the observation, so that compute_reward reproduces it exactly.
            d_obs = goal_distance(np.array(self._s[:2], np.float32), np.array((self._gx, self._gy), np.float32))
            reward = float(reward_terms(d_obs, throttle, cfg))
        else:
            reward = float(reward_terms(d, throttle, cfg))
        terminated = bool(cfg.terminate_on_success and d < cfg.success_radius)
        if terminated:
            self._needs_reset = True
        self._last_obs = self._observe()
        return self._last_obs, reward, terminated, False, self._info(d, throttle)

    def render(self):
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

    @property
    def compute_reward(self):
        """Vectorised reward for goal relabelling (HER), only with ``goal_conditioned=True``.

        ``compute_reward(achieved_goal, desired_goal, info)``: shapes (..., 2) -> (...). The throttle
        term is read from ``info["throttle"]`` (a dict or an array of dicts). Without goal
        conditioning the attribute does not exist, so tools that detect goal envs by
        ``hasattr(env, "compute_reward")`` (e.g. Stable-Baselines3) treat the env as a plain one.
        """
        if not self.config.goal_conditioned:
            raise AttributeError("compute_reward is only defined for goal_conditioned=True")
        return self._compute_reward

    def _compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        d = goal_distance(achieved_goal, desired_goal)
        if isinstance(info, dict):
            throttle = np.asarray(info.get("throttle", 0.0), dtype=np.float64)
        else:
            throttle = np.array([i.get("throttle", 0.0) for i in np.asarray(info, dtype=object).ravel()])
            throttle = throttle.reshape(d.shape)
        return reward_terms(d, throttle, self.config)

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

    def _info(self, d: float, throttle: float = 0.0) -> dict[str, Any]:
        info = {
            "distance": d,
            "throttle_energy": self._energy,
            "is_success": bool(d < self.config.success_radius),
            "friction": float(self._fric[scalar_pixel_index(self._s[0], self._s[1], *self._fric.shape)]),
        }
        if self.config.goal_conditioned:
            info["throttle"] = throttle  # lets compute_reward recompute the energy term under HER
        return info


def _check_action(action) -> tuple[float, float]:
    a = np.asarray(action, dtype=np.float64) if not isinstance(action, np.ndarray) else action
    if a.shape != (2,):
        raise ValueError(f"action must have shape (2,) [u_throttle, u_steer], got shape {a.shape}: {action!r}")
    u_t, u_s = float(a[0]), float(a[1])
    if not (math.isfinite(u_t) and math.isfinite(u_s)):
        raise ValueError(f"action must be finite, got {action!r}")
    return u_t, u_s
