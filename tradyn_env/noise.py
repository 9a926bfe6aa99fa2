"""Time-correlated (colored) Gaussian action sequences, as used for data, calibration and planning."""

from __future__ import annotations

import numpy as np
from colorednoise import powerlaw_psd_gaussian

from tradyn_env.checks import positive_int

COLORED_NOISE_BETA = 0.5
"""Exponent of the power spectral density 1/f^beta used throughout the paper."""
COLORED_NOISE_SCALE = 0.5
"""Standard deviation the unit-variance noise is scaled by before clipping to [-1, 1]."""


def colored_noise_actions(
    rng: np.random.Generator,
    n_steps: int,
    batch_shape: tuple[int, ...] = (),
    action_dim: int = 2,
    beta: float = COLORED_NOISE_BETA,
    scale: float = COLORED_NOISE_SCALE,
) -> np.ndarray:
    """Sample colored-noise action sequences, correlated along time.

    Args:
        rng: numpy random generator (the only source of randomness).
        n_steps: sequence length T (>= 1).
        batch_shape: leading batch dimensions.
        action_dim: number of action components (2 for throttle, steer).
        beta: PSD exponent (0 = white noise).
        scale: standard deviation before clipping.

    Returns:
        float64 array of shape (*batch_shape, T, action_dim) in [-1, 1].
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n_steps = positive_int("n_steps", n_steps)
    if not np.isfinite(beta) or not np.isfinite(scale) or scale < 0:
        raise ValueError(f"beta must be finite and scale finite and >= 0, got beta={beta!r}, scale={scale!r}")
    shape = tuple(int(b) for b in batch_shape) + (int(action_dim),)
    if n_steps == 1:
        # powerlaw_psd_gaussian needs at least two samples along time; one step is white noise.
        noise = rng.standard_normal(shape + (1,))
    else:
        noise = powerlaw_psd_gaussian(beta, shape + (int(n_steps),), random_state=rng)
    return np.clip(np.moveaxis(noise, -1, -2) * scale, -1.0, 1.0)
