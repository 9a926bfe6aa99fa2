"""Noise wrappers: action noise inside the dynamics, physical observation noise, terrain-map noise.

Each wrapper sets the noise level on the unwrapped env, whose step draws the noise from its own
seeded generator. The same levels are constructor arguments of both the single and the vector env
(``action_noise``, ``observation_noise``, ``map_noise``), so both draw the same numbers.
"""

from __future__ import annotations

import gymnasium as gym

from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.task import check_noise_level


def _base(env: gym.Env) -> TerrainUnicycleEnv:
    base = env.unwrapped
    if not isinstance(base, TerrainUnicycleEnv):
        raise TypeError(f"noise wrappers need a TerrainUnicycleEnv underneath, got {type(base).__name__}")
    return base


class ActionNoise(gym.Wrapper):
    """Gaussian noise of std ``sigma`` on both controls, added after clipping and before the gains.

    The throttle energy in ``info`` counts the commanded action, not the noisy one.
    """

    def __init__(self, env: gym.Env, sigma: float) -> None:
        super().__init__(env)
        self.sigma = check_noise_level("sigma", sigma)
        _base(env).set_noise(action=self.sigma)


class PhysicalObservationNoise(gym.Wrapper):
    """Gaussian noise on ``px, py, v, cos phi, sin phi``: std ``sigma * (max - min) / 2`` per component.

    Noisy components are clipped to their bounds; the terrain colour in the observation is read at
    the noisy position. The goal is not noised.
    """

    def __init__(self, env: gym.Env, sigma: float) -> None:
        super().__init__(env)
        self.sigma = check_noise_level("sigma", sigma)
        _base(env).set_noise(observation=self.sigma)


class TerrainMapNoise(gym.Wrapper):
    """Per-pixel, per-channel Gaussian noise of std ``sigma / 2`` on the agent's map, clipped to [0, 1].

    The noisy map is ``env.unwrapped.agent_terrain`` and gives the colours in observations; it is
    drawn once per layout and seed. The simulator keeps the true friction.
    """

    def __init__(self, env: gym.Env, sigma: float) -> None:
        super().__init__(env)
        self.sigma = check_noise_level("sigma", sigma)
        _base(env).set_noise(map=self.sigma)
