"""Colored-noise action sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tradyn_env.noise import COLORED_NOISE_BETA, COLORED_NOISE_SCALE, colored_noise_actions


def lag1_autocorrelation(x: np.ndarray) -> float:
    """Lag-1 autocorrelation along the time axis (-2), pooled over batch and action components."""
    x = x - x.mean(axis=-2, keepdims=True)
    return float((x[..., 1:, :] * x[..., :-1, :]).sum() / (x * x).sum())


@pytest.mark.parametrize(
    ("batch", "steps", "dim"), [((), 10, 2), ((3,), 25, 2), ((2, 4), 7, 2), ((5,), 1, 2), ((), 2, 3)]
)
def test_shape_and_range(batch, steps, dim):
    a = colored_noise_actions(np.random.default_rng(0), steps, batch, action_dim=dim)
    assert a.shape == (*batch, steps, dim)
    assert a.dtype == np.float64
    assert np.all(a >= -1.0) and np.all(a <= 1.0)
    assert np.all(np.isfinite(a))


def test_deterministic_with_seed():
    a = colored_noise_actions(np.random.default_rng(42), 30, (4,))
    b = colored_noise_actions(np.random.default_rng(42), 30, (4,))
    c = colored_noise_actions(np.random.default_rng(43), 30, (4,))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    rng = np.random.default_rng(42)
    first, second = colored_noise_actions(rng, 30, (4,)), colored_noise_actions(rng, 30, (4,))
    np.testing.assert_array_equal(first, a)
    assert not np.array_equal(first, second)  # the generator advances


def test_time_correlation_exceeds_white_noise():
    rng = np.random.default_rng(1)
    colored = colored_noise_actions(rng, 200, (64,))
    white = colored_noise_actions(rng, 200, (64,), beta=0.0)
    assert COLORED_NOISE_BETA == 0.5
    assert lag1_autocorrelation(colored) > 0.1
    assert abs(lag1_autocorrelation(white)) < 0.05
    assert lag1_autocorrelation(colored_noise_actions(rng, 200, (64,), beta=2.0)) > lag1_autocorrelation(colored)
    # components and batch items are independent sequences
    assert abs(np.corrcoef(colored[..., 0].ravel(), colored[..., 1].ravel())[0, 1]) < 0.05


def test_scale():
    rng = np.random.default_rng(2)
    a = colored_noise_actions(rng, 256, (64,))
    assert COLORED_NOISE_SCALE == 0.5
    # unit-variance noise times 0.5, slightly reduced by clipping at 2 standard deviations
    assert 0.44 < a.std() < 0.5
    assert np.mean(np.abs(a) == 1.0) == pytest.approx(2 * (1 - 0.97725), abs=0.01)  # P(|z| > 2)
    small = colored_noise_actions(rng, 256, (64,), scale=0.1)
    assert small.std() == pytest.approx(0.1, rel=0.05) and np.abs(small).max() < 1.0
    np.testing.assert_array_equal(colored_noise_actions(rng, 16, (3,), scale=0.0), 0.0)


@pytest.mark.parametrize(
    ("kwargs", "exc"),
    [
        ({"n_steps": 0}, ValueError),
        ({"n_steps": -3}, ValueError),
        ({"n_steps": 2.5}, ValueError),
        ({"n_steps": True}, ValueError),
        ({"n_steps": 5, "scale": -0.1}, ValueError),
        ({"n_steps": 5, "scale": math.inf}, ValueError),
        ({"n_steps": 5, "beta": math.nan}, ValueError),
    ],
)
def test_bad_arguments_raise(kwargs, exc):
    with pytest.raises(exc):
        colored_noise_actions(np.random.default_rng(0), **kwargs)


@pytest.mark.parametrize("rng", [0, None, np.random.RandomState(0)])
def test_rng_must_be_a_generator(rng):
    with pytest.raises(TypeError, match="Generator"):
        colored_noise_actions(rng, 5)
