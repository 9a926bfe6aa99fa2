"""Unicycle dynamics with Coulomb friction: one batched step function used everywhere.

Units: positions in metres over [0, 1]^2, velocity in m/s, heading in radians, time in seconds.

The step follows the paper's order exactly:

1. clip the action to [-1, 1]^2;
2. add optional action noise (before the gains);
3. steer update ``phi += (u_steer + eps_steer) * k_steer`` (a per-step increment);
4. friction ``mu`` is read at the pre-step position by the caller and held for the step;
5. integrate position and velocity over ``dt`` with constant throttle force and friction;
6. clip ``px, py`` to [0, 1] and ``v`` to [-5, 5].

Two integrators are provided. ``"exact"`` uses the closed form of the step's ODE: with the
heading fixed the velocity obeys ``dv/dt = F/m - sign(v) mu g``, a piecewise-constant
acceleration. The solution is a sliding phase until ``v`` reaches zero (if it does within the
step) followed by either sticking (``|F| <= mu m g``) or sliding in the direction of ``F``.
``"rk45"`` integrates the same ODE with scipy's ``solve_ivp`` (hard ``sign``, default
tolerances) as the paper does; it is slow and is offered only for reproduction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

DT = 0.01
"""Control period in seconds."""
GRAVITY = 9.81
"""Gravitational acceleration in m/s^2."""
VELOCITY_LIMIT = 5.0
"""Velocity is clipped to [-VELOCITY_LIMIT, VELOCITY_LIMIT] m/s after each step."""

Integrator = Literal["exact", "rk45"]
INTEGRATORS: tuple[str, ...] = ("exact", "rk45")


@dataclass(frozen=True)
class RobotParams:
    """Robot-specific physical parameters.

    Attributes:
        mass: robot mass in kg.
        k_throttle: throttle gain in N per unit throttle command.
        k_steer: steer gain in rad per unit steer command per step.
    """

    mass: float
    k_throttle: float
    k_steer: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"RobotParams.{f.name} must be a real number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"RobotParams.{f.name} must be finite and positive, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    def as_array(self) -> np.ndarray:
        """Return ``[mass, k_throttle, k_steer]`` as float64, shape (3,)."""
        return np.array([self.mass, self.k_throttle, self.k_steer], dtype=np.float64)

    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        ranges: dict[str, tuple[float, float]] | None = None,
    ) -> RobotParams:
        """Draw parameters uniformly from ``ranges`` (default: ``PAPER_PARAM_RANGES``)."""
        low, high = _range_bounds(ranges)
        return cls(*(float(x) for x in rng.uniform(low, high)))


PAPER_PARAM_RANGES: dict[str, tuple[float, float]] = {
    "mass": (1.0, 4.0),
    "k_throttle": (500.0, 1000.0),
    "k_steer": (math.pi / 8, math.pi / 4),
}
"""The paper's uniform sampling ranges for each ``RobotParams`` field."""


def _range_bounds(ranges: dict[str, tuple[float, float]] | None) -> tuple[np.ndarray, np.ndarray]:
    ranges = PAPER_PARAM_RANGES if ranges is None else ranges
    names = [f.name for f in fields(RobotParams)]
    unknown = set(ranges) - set(names)
    if unknown or set(names) - set(ranges):
        raise ValueError(f"ranges must have exactly the keys {names}, got {sorted(ranges)}")
    low = np.array([ranges[n][0] for n in names], dtype=np.float64)
    high = np.array([ranges[n][1] for n in names], dtype=np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low > 0) and np.all(high >= low)):
        raise ValueError(f"ranges must be finite, positive and low <= high, got {ranges}")
    return low, high


def sample_robot_params(
    rng: np.random.Generator,
    n: int,
    ranges: dict[str, tuple[float, float]] | None = None,
) -> np.ndarray:
    """Draw ``n`` parameter sets uniformly; returns ``[mass, k_throttle, k_steer]``, shape (n, 3)."""
    low, high = _range_bounds(ranges)
    return rng.uniform(low, high, size=(int(n), 3))


def exact_step_arrays(
    state: np.ndarray,
    action: np.ndarray,
    params: np.ndarray,
    friction: np.ndarray,
    action_noise: np.ndarray | None = None,
    dt: float = DT,
) -> np.ndarray:
    """One exact step, batched over any leading dimensions.

    Args:
        state: ``[px, py, v, phi]``, shape (..., 4), float64.
        action: ``[u_throttle, u_steer]``, shape (..., 2).
        params: ``[mass, k_throttle, k_steer]``, shape (..., 3).
        friction: friction coefficient ``mu`` at the pre-step position, shape (...).
        action_noise: additive noise on both controls, shape (..., 2), or None.
        dt: step length in s.

    Returns:
        The next state, shape (..., 4), float64.
    """
    state = np.asarray(state, dtype=np.float64)
    u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if action_noise is not None:
        u = u + action_noise
    params = np.asarray(params, dtype=np.float64)
    mass, k_throttle, k_steer = params[..., 0], params[..., 1], params[..., 2]
    px, py, v, phi = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
    phi = phi + u[..., 1] * k_steer
    a_f = u[..., 0] * k_throttle / mass  # throttle acceleration, m/s^2
    f = np.asarray(friction, dtype=np.float64) * GRAVITY  # friction deceleration magnitude

    # Phase 1: slide with the current velocity sign until v reaches zero or the step ends.
    sgn = np.sign(v)
    a1 = a_f - sgn * f
    decelerating = v * a1 < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_stop = np.where(decelerating, -v / np.where(decelerating, a1, 1.0), np.inf)
    t_stop = np.where(sgn == 0, 0.0, t_stop)
    t1 = np.minimum(t_stop, dt)
    stopped = t_stop < dt
    v1 = np.where(stopped, 0.0, v + a1 * t1)
    s1 = v * t1 + 0.5 * a1 * t1 * t1
    # Phase 2 (only after stopping): stick while |F| <= mu m g, else slide along F.
    t2 = np.where(stopped, dt - t1, 0.0)
    a2 = np.where(np.abs(a_f) <= f, 0.0, a_f - np.sign(a_f) * f)
    v2 = v1 + a2 * t2
    s = s1 + 0.5 * a2 * t2 * t2

    out = np.empty(np.broadcast(px, a_f).shape + (4,), dtype=np.float64)
    out[..., 0] = np.clip(px + np.cos(phi) * s, 0.0, 1.0)
    out[..., 1] = np.clip(py + np.sin(phi) * s, 0.0, 1.0)
    out[..., 2] = np.clip(v2, -VELOCITY_LIMIT, VELOCITY_LIMIT)
    out[..., 3] = phi
    return out


def exact_step_scalar(
    px: float,
    py: float,
    v: float,
    phi: float,
    u_throttle: float,
    u_steer: float,
    mass: float,
    k_throttle: float,
    k_steer: float,
    friction: float,
    noise_throttle: float = 0.0,
    noise_steer: float = 0.0,
    dt: float = DT,
) -> tuple[float, float, float, float]:
    """Scalar fast path of :func:`exact_step_arrays` for one robot (same formulas, Python floats).

    ``tests/env/test_dynamics.py`` proves it bit-equal to the batched step.
    Returns ``(px, py, v, phi)`` after the step.
    """
    u_t = min(max(u_throttle, -1.0), 1.0)
    u_s = min(max(u_steer, -1.0), 1.0)
    if noise_throttle or noise_steer:  # as the batched step, which adds noise only when given
        u_t += noise_throttle
        u_s += noise_steer
    phi = phi + u_s * k_steer
    a_f = u_t * k_throttle / mass
    f = friction * GRAVITY
    sgn = (v > 0) - (v < 0)
    a1 = a_f - sgn * f
    if sgn == 0:
        t_stop = 0.0
    elif v * a1 < 0:
        t_stop = -v / a1
    else:
        t_stop = math.inf
    t1 = min(t_stop, dt)
    stopped = t_stop < dt
    v1 = 0.0 if stopped else v + a1 * t1
    s = v * t1 + 0.5 * a1 * t1 * t1
    if stopped:
        t2 = dt - t1
        a2 = 0.0 if abs(a_f) <= f else a_f - ((a_f > 0) - (a_f < 0)) * f
        v1 = v1 + a2 * t2
        s = s + 0.5 * a2 * t2 * t2
    c, sn = _cos_sin(phi)
    px = min(max(px + c * s, 0.0), 1.0)
    py = min(max(py + sn * s, 0.0), 1.0)
    v1 = min(max(v1, -VELOCITY_LIMIT), VELOCITY_LIMIT)
    return px, py, v1, phi


def _cos_sin(phi: float) -> tuple[float, float]:
    # numpy's vectorised cos/sin may differ from libm in the last bit; the scalar path calls
    # numpy's ufuncs on a 1-element array so both paths share one implementation.
    a = np.array((phi,))
    return float(np.cos(a)[0]), float(np.sin(a)[0])


def _rk45_single(state: np.ndarray, a_f: float, f: float, dt: float) -> tuple[float, float, float]:
    from scipy.integrate import solve_ivp  # imported here: scipy.integrate costs 0.6 s at import

    phi = state[3]
    c, s = math.cos(phi), math.sin(phi)

    def rhs(_t, y):
        vel = y[2]
        acc = a_f - math.copysign(f, vel) if vel != 0 else a_f
        return (c * vel, s * vel, acc)

    sol = solve_ivp(rhs, (0.0, dt), (state[0], state[1], state[2]), method="RK45")
    return float(sol.y[0, -1]), float(sol.y[1, -1]), float(sol.y[2, -1])


def step(
    state: np.ndarray,
    action: np.ndarray,
    params: np.ndarray,
    friction: np.ndarray,
    action_noise: np.ndarray | None = None,
    integrator: Integrator = "exact",
    dt: float = DT,
) -> np.ndarray:
    """Advance the unicycle by one control step, batched over leading dimensions.

    Args:
        state: ``[px, py, v, phi]``, shape (..., 4).
        action: ``[u_throttle, u_steer]``, shape (..., 2); clipped to [-1, 1].
        params: ``[mass, k_throttle, k_steer]``, shape (..., 3) (see ``RobotParams.as_array``).
        friction: friction coefficient at the pre-step position, shape (...).
        action_noise: additive control noise (before the gains), shape (..., 2), or None.
        integrator: ``"exact"`` (closed form) or ``"rk45"`` (scipy ``solve_ivp``, slow).
        dt: step length in s.

    Returns:
        Next state, shape (..., 4), float64.
    """
    if integrator == "exact":
        return exact_step_arrays(state, action, params, friction, action_noise, dt)
    if integrator != "rk45":
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    state = np.asarray(state, dtype=np.float64)
    u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if action_noise is not None:
        u = u + action_noise
    params = np.asarray(params, dtype=np.float64)
    batch = np.broadcast_shapes(state.shape[:-1], u.shape[:-1], params.shape[:-1], np.shape(friction))
    state = np.broadcast_to(state, batch + (4,)).reshape(-1, 4)
    u = np.broadcast_to(u, batch + (2,)).reshape(-1, 2)
    params = np.broadcast_to(params, batch + (3,)).reshape(-1, 3)
    mu = np.broadcast_to(np.asarray(friction, dtype=np.float64), batch).reshape(-1)
    out = np.empty_like(state)
    for i in range(state.shape[0]):
        s = state[i].copy()
        s[3] = s[3] + u[i, 1] * params[i, 2]
        x, y, vel = _rk45_single(s, u[i, 0] * params[i, 1] / params[i, 0], mu[i] * GRAVITY, dt)
        out[i] = (min(max(x, 0.0), 1.0), min(max(y, 0.0), 1.0), min(max(vel, -VELOCITY_LIMIT), VELOCITY_LIMIT), s[3])
    return out.reshape(batch + (4,))
