"""What the single and the vector env share: argument checks, task sampling, observations, noise.

Both envs draw every random number through the functions here, in the same order, from one
``numpy.random.Generator`` per (sub-)environment; that is what makes a vector sub-env's
trajectory equal the single env's bit for bit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from tradyn_env.dynamics import INTEGRATORS, PAPER_PARAM_RANGES, VELOCITY_LIMIT, RobotParams
from tradyn_env.terrain import TEST_TERRAINS, TRAIN_TERRAINS, InexactImageError, Terrain, builtin_terrain

START_LOW, START_HIGH = 0.1, 0.9
"""Start and goal positions are drawn uniformly from [START_LOW, START_HIGH)^2 m."""

OBS_LOW = np.array([0, 0, -VELOCITY_LIMIT, -1, -1, 0, 0, 0, 0, 0], dtype=np.float32)
OBS_HIGH = np.array([1, 1, VELOCITY_LIMIT, 1, 1, 1, 1, 1, 1, 1], dtype=np.float32)
"""Bounds of ``[px, py, v, cos phi, sin phi, r, g, b, gx, gy]``."""
PHYSICAL_DIMS = 5
"""The first five observation components are physical (position, velocity, heading)."""
OPTION_KEYS = frozenset({"state", "goal", "robot", "terrain"})
EPISODE_STEPS = 50
"""Steps per episode: the registered time limit (``max_episode_steps``) of both env ids."""
REWARD_MODES = ("distance", "terminal")
"""``reward_mode`` values: ``"distance"`` pays ``-d`` every step, ``"terminal"`` the decrease of ``d``."""
REWARD_SETTINGS = (
    "reward_mode",
    "distance_weight",
    "energy_weight",
    "success_bonus",
    "success_radius",
    "terminate_on_success",
)
"""The ``EnvConfig`` fields the step reward depends on."""
REWARD_DEFAULTS = {
    "distance": {"distance_weight": 1.0, "energy_weight": 0.5},
    "terminal": {"distance_weight": 25.0, "energy_weight": 0.5},
}
"""Default reward weights per ``reward_mode`` (``None`` arguments take these). The terminal mode's
were chosen on the tuning split (docs/env.md, "Rewards")."""
TERRAIN_SPLITS = {"train": TRAIN_TERRAINS, "test": TEST_TERRAINS}


@dataclass(frozen=True)
class EnvConfig:
    """Validated constructor arguments shared by ``TerrainUnicycleEnv`` and its vector version."""

    robot: RobotParams | None = None
    terrain: int | Terrain | str = "train"
    integrator: str = "exact"
    goal_conditioned: bool = False
    success_radius: float = 0.05
    terminate_on_success: bool = False
    distance_weight: float | None = None
    energy_weight: float | None = None
    success_bonus: float = 0.0
    action_noise: float = 0.0
    observation_noise: float = 0.0
    map_noise: float = 0.0
    reward_mode: str = "distance"

    def __post_init__(self) -> None:
        # Tuples and dicts become RobotParams, paths and arrays become Terrains (frozen: set once here).
        object.__setattr__(self, "robot", as_robot(self.robot, "robot"))
        object.__setattr__(self, "terrain", as_terrain(self.terrain, "terrain", allow_split=True))
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not isinstance(self.reward_mode, str) or self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {list(REWARD_MODES)}, got {self.reward_mode!r}")
        for name, default in REWARD_DEFAULTS[self.reward_mode].items():
            if getattr(self, name) is None:  # the mode's default weight (frozen: set once here)
                object.__setattr__(self, name, default)
        for name in ("goal_conditioned", "terminate_on_success"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("success_radius", "distance_weight", "energy_weight", "success_bonus"):
            _check_real(name, getattr(self, name), minimum=0.0)
        if self.success_radius <= 0:
            raise ValueError(f"success_radius must be positive, got {self.success_radius!r}")
        for name in ("action_noise", "observation_noise", "map_noise"):
            check_noise_level(name, getattr(self, name))


def _check_real(name: str, value: object, minimum: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not math.isfinite(value) or (minimum is not None and value < minimum):
        raise ValueError(f"{name} must be finite and >= {minimum}, got {value!r}")


def check_noise_level(name: str, sigma: object) -> float:
    """Validate a noise standard deviation (finite, >= 0) and return it as a float."""
    _check_real(name, sigma, minimum=0.0)
    return float(sigma)


def describe(value: object) -> str:
    """``value`` for an error message: arrays by shape and dtype, other values by a repr cut to 80 characters."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:77]}..."


def _is_real(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


def as_robot(robot: object, name: str) -> RobotParams | None:
    """``robot`` as a ``RobotParams`` (None stays None): from a ``RobotParams``, a
    ``(mass, k_throttle, k_steer)`` sequence or a dict with those keys; anything else raises."""
    if robot is None or isinstance(robot, RobotParams):
        return robot
    keys = [f.name for f in fields(RobotParams)]
    if isinstance(robot, Mapping):
        if sorted(robot) != sorted(keys):
            raise ValueError(
                f"{name} as a dict must have exactly the keys {keys} (RobotParams fields), got {sorted(robot)}"
            )
        return RobotParams(**robot)
    if isinstance(robot, (Sequence, np.ndarray)) and not isinstance(robot, str):
        values = list(np.asarray(robot).ravel()) if isinstance(robot, np.ndarray) else list(robot)
        if len(values) != 3 or not all(_is_real(v) for v in values):
            raise ValueError(
                f"{name} as a sequence must be 3 numbers (mass, k_throttle, k_steer), got {describe(robot)}"
            )
        return RobotParams(*values)
    raise TypeError(
        f"{name} must be a tradyn_env.RobotParams(mass, k_throttle, k_steer), a (mass, k_throttle, k_steer) tuple "
        f"or a dict of those, got {describe(robot)}"
    )


def _looks_like_path(text: str) -> bool:
    return bool(Path(text).suffix) or os.sep in text or "/" in text


def as_terrain(terrain: object, name: str, allow_split: bool) -> int | Terrain | str:
    """Check a terrain argument; returns a built-in index, a ``Terrain`` or (if allowed) a split name.

    Image files (a ``PathLike``, or a string with a suffix such as ``"my_map.png"``) are read with
    ``Terrain.from_png`` and arrays (H, W, 3) become ``Terrain(array)``.
    """
    if isinstance(terrain, Terrain):
        return terrain
    if isinstance(terrain, str) and terrain in TERRAIN_SPLITS:
        if allow_split:
            return terrain
        raise ValueError(
            f"{name}: split names {sorted(TERRAIN_SPLITS)} are not allowed in reset options, got {terrain!r}; "
            "give a built-in index (0..99, test layouts 50..99) or a Terrain"
        )
    if isinstance(terrain, os.PathLike) or (isinstance(terrain, str) and _looks_like_path(terrain)):
        try:
            return Terrain.from_png(terrain)
        except InexactImageError as exc:  # the remedy of this caller: a Terrain converted by from_png
            raise ValueError(
                f"{name}: {exc.problem}. Save it as an 8-bit RGB PNG, or give "
                f"Terrain.from_png({str(terrain)!r}, allow_conversion=True) as {name} to convert it (with a warning)"
            ) from None
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    if isinstance(terrain, str):
        splits = " or ".join(repr(s) for s in TERRAIN_SPLITS) if allow_split else ""
        raise ValueError(
            f"{name} must be a built-in index, a Terrain, a path to a PNG image"
            + (f" or {splits}" if splits else "")
            + f", got {terrain!r}"
        )
    if isinstance(terrain, np.ndarray):
        # ValueError, not TypeError, for a wrong dtype: gym.make repeats TypeErrors with the whole array
        if terrain.dtype != np.uint8 and not np.issubdtype(terrain.dtype, np.floating):
            raise ValueError(
                f"{name} as an array must be uint8 colours or float features in [0, 1] of shape (H, W, 3), "
                f"got {describe(terrain)}"
            )
        return Terrain(terrain, name="array")
    if isinstance(terrain, bool) or not isinstance(terrain, (int, np.integer)):
        raise TypeError(
            f"{name} must be a built-in index, a Terrain, a path to a PNG image"
            + (" or a split name" if allow_split else "")
            + f", got {describe(terrain)}"
        )
    if not 0 <= int(terrain) < 100:
        raise ValueError(f"{name}: a built-in terrain index must be in 0..99, got {terrain}")
    return int(terrain)


def resolve_terrain(terrain: int | Terrain) -> tuple[Terrain, int | None]:
    """The ``Terrain`` for an index or a Terrain, with the built-in index (None for custom maps)."""
    if isinstance(terrain, Terrain):
        return terrain, None
    return builtin_terrain(int(terrain)), int(terrain)


def check_options(options: Mapping | None) -> dict:
    """Validate ``reset`` options; returns a dict with arrays converted to float64."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict, got {type(options).__name__}")
    unknown = set(options) - OPTION_KEYS
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: {sorted(OPTION_KEYS)}")
    out: dict = {}
    if "state" in options:
        state = np.asarray(options["state"], dtype=np.float64)
        if state.shape != (4,) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"options['state'] must be 4 finite numbers [px, py, v, phi], got {describe(options['state'])}"
            )
        if not (0 <= state[0] <= 1 and 0 <= state[1] <= 1 and abs(state[2]) <= VELOCITY_LIMIT):
            raise ValueError(
                f"options['state'] must have px, py in [0, 1] and |v| <= 5, got {describe(options['state'])}"
            )
        out["state"] = state
    if "goal" in options:
        goal = np.asarray(options["goal"], dtype=np.float64)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)) or goal.min() < 0 or goal.max() > 1:
            raise ValueError(f"options['goal'] must be 2 numbers in [0, 1], got {describe(options['goal'])}")
        out["goal"] = goal
    if "robot" in options:
        if options["robot"] is None:
            raise TypeError(
                "options['robot'] must be a RobotParams, a (mass, k_throttle, k_steer) tuple or a dict, got None"
            )
        out["robot"] = as_robot(options["robot"], "options['robot']")
    if "terrain" in options:
        out["terrain"] = as_terrain(options["terrain"], "options['terrain']", allow_split=False)
    return out


def reward_settings(config: EnvConfig) -> dict[str, object]:
    """The :data:`REWARD_SETTINGS` of ``config`` by name: what its step reward depends on."""
    return {name: getattr(config, name) for name in REWARD_SETTINGS}


@dataclass
class Task:
    """One episode's setting: start state, goal, robot and terrain (the simulator's true map)."""

    state: np.ndarray  # float64 (4,): px, py, v, phi
    goal: np.ndarray  # float64 (2,)
    robot: RobotParams
    terrain: Terrain
    terrain_index: int | None


N_TASK_UNIFORMS = 9
"""Uniforms drawn per task (all of them, always); see ``tasks_from_uniforms`` for the columns."""
_PARAM_LOW = np.array([PAPER_PARAM_RANGES[k][0] for k in ("mass", "k_throttle", "k_steer")])
_PARAM_HIGH = np.array([PAPER_PARAM_RANGES[k][1] for k in ("mass", "k_throttle", "k_steer")])


def tasks_from_uniforms(u: np.ndarray, config: EnvConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Map uniforms (N, 9) in [0, 1) to tasks; batched, so single and vector env share it.

    Columns: 0-2 robot parameters, 3 terrain choice within the split, 4-5 start x, y,
    6 heading, 7-8 goal x, y.

    Returns:
        states (N, 4), goals (N, 2), params (N, 3) and built-in terrain indices (N,) (-1 for a
        custom ``Terrain``); parts fixed by ``config`` are filled in.
    """
    n = u.shape[0]
    if config.robot is None:
        params = _PARAM_LOW + (_PARAM_HIGH - _PARAM_LOW) * u[:, 0:3]
    else:
        params = np.broadcast_to(config.robot.as_array(), (n, 3)).copy()
    if isinstance(config.terrain, str):
        split = np.asarray(TERRAIN_SPLITS[config.terrain])
        index = split[np.minimum((u[:, 3] * len(split)).astype(np.int64), len(split) - 1)]
    elif isinstance(config.terrain, Terrain):
        index = np.full(n, -1, dtype=np.int64)
    else:
        index = np.full(n, int(config.terrain), dtype=np.int64)
    span = START_HIGH - START_LOW
    states = np.zeros((n, 4))
    states[:, 0:2] = START_LOW + span * u[:, 4:6]
    states[:, 3] = (2 * math.pi) * u[:, 6]
    goals = START_LOW + span * u[:, 7:9]
    return states, goals, params, index


def sample_task(rng: np.random.Generator, config: EnvConfig, options: dict) -> Task:
    """Draw a task; ``options`` (from ``check_options``) override the drawn parts.

    Always draws ``N_TASK_UNIFORMS`` uniforms from ``rng`` (also for parts that are given), so
    the random stream does not depend on the options.
    """
    states, goals, params, index = tasks_from_uniforms(rng.random((1, N_TASK_UNIFORMS)), config)
    robot = options.get("robot")
    if robot is None:
        robot = config.robot or RobotParams(*params[0].tolist())
    terrain_spec = options.get("terrain")
    if terrain_spec is None:
        terrain_spec = config.terrain if isinstance(config.terrain, Terrain) else int(index[0])
    terrain, terrain_index = resolve_terrain(terrain_spec)
    state = options["state"].copy() if "state" in options else states[0]
    goal = options["goal"].copy() if "goal" in options else goals[0]
    return Task(state=state, goal=goal, robot=robot, terrain=terrain, terrain_index=terrain_index)


def noisy_map(terrain: Terrain, sigma: float, key: int, layout_key: int) -> Terrain:
    """The agent's map with per-pixel, per-channel Gaussian noise of std ``sigma / 2``, clipped to [0, 1].

    The noise depends only on ``(key, layout_key)``: drawn once per layout and env seed.
    """
    if sigma == 0:
        return terrain
    rng = np.random.default_rng([key, layout_key])
    noise = rng.normal(0.0, sigma / 2.0, size=terrain.features.shape)
    features = np.clip(terrain.features.astype(np.float64) + noise, 0.0, 1.0).astype(np.float32)
    return Terrain(features, name=f"{terrain.name}+map-noise({sigma:g})")


def layout_key(task: Task) -> int:
    """An integer naming the task's layout: its built-in index, or a hash of a custom map."""
    if task.terrain_index is not None:
        return task.terrain_index
    return int(task.terrain.sha256()[:15], 16)


def observation_noise_std(sigma: float) -> np.ndarray:
    """Per-component std of physical observation noise, ``sigma * (max - min) / 2``, shape (5,)."""
    span = (OBS_HIGH[:PHYSICAL_DIMS] - OBS_LOW[:PHYSICAL_DIMS]).astype(np.float64)
    return sigma * span / 2.0
