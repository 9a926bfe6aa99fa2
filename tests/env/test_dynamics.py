"""Dynamics: the closed-form Coulomb-friction step against independent reference integrations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tradyn_env.dynamics import (
    DT,
    GRAVITY,
    PAPER_PARAM_RANGES,
    VELOCITY_LIMIT,
    RobotParams,
    exact_step_arrays,
    exact_step_scalar,
    sample_robot_params,
    step,
)

FIELDS = ("mass", "k_throttle", "k_steer")


# ---------------------------------------------------------------------------------------------
# Reference integrators (written independently of the closed form)
# ---------------------------------------------------------------------------------------------


def reference_step(state, action, params, mu, noise=None, n_sub=1000, dt=DT):
    """Event-aware explicit integration of the step's ODE with ``n_sub`` substeps.

    A small state machine per case: a moving robot decelerates/accelerates with
    ``F/m - sign(v) mu g``; when ``v`` reaches zero inside a substep the crossing time is located
    and the rest of the substep follows the at-rest rule: stick while ``|F| <= mu m g``, else slide
    along ``F``. Positions accumulate ``cos(phi) * mean velocity * time`` substep by substep.

    Returns the next state (with the env's final clipping) and per-case flags: whether the robot
    was at rest at some instant of the step, and whether it ended stuck.
    """
    state = np.asarray(state, dtype=np.float64)
    u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if noise is not None:
        u = u + noise
    mass, k_t, k_s = params[:, 0], params[:, 1], params[:, 2]
    phi = state[:, 3] + u[:, 1] * k_s  # heading update before the integration
    force = u[:, 0] * k_t  # N
    friction_force = mu * mass * GRAVITY  # N
    can_slide_from_rest = np.abs(force) > friction_force
    rest_acc = np.where(can_slide_from_rest, (force - np.sign(force) * friction_force) / mass, 0.0)
    c, s = np.cos(phi), np.sin(phi)
    x, y, v = state[:, 0].copy(), state[:, 1].copy(), state[:, 2].copy()
    h = dt / n_sub
    touched_zero = v == 0
    for _ in range(n_sub):
        moving = v != 0
        acc = np.where(moving, (force - np.sign(v) * friction_force) / mass, rest_acc)
        # time until v = 0 for a moving robot that decelerates
        with np.errstate(divide="ignore", invalid="ignore"):
            t_zero = np.where(moving & (v * acc < 0), -v / acc, np.inf)
        hits = t_zero <= h
        t_a = np.where(hits, t_zero, h)
        v_a = np.where(hits, 0.0, v + acc * t_a)
        dist = 0.5 * (v + v_a) * t_a
        # remainder of the substep from rest
        t_b = h - t_a
        v_b = v_a + np.where(hits, rest_acc, 0.0) * t_b
        dist = dist + np.where(hits, 0.5 * (v_a + v_b) * t_b, 0.0)
        x += c * dist
        y += s * dist
        v = v_b
        touched_zero |= hits
    stuck = touched_zero & (v == 0)
    out = np.stack(
        [np.clip(x, 0.0, 1.0), np.clip(y, 0.0, 1.0), np.clip(v, -VELOCITY_LIMIT, VELOCITY_LIMIT), phi], axis=-1
    )
    return out, touched_zero, stuck


def solve_ivp_reference(state, action, params, mu, dt=DT):
    """scipy ``solve_ivp`` with tight tolerances and a terminal event at ``v = 0`` (one case)."""
    from scipy.integrate import solve_ivp

    u = np.clip(action, -1.0, 1.0)
    mass, k_t, k_s = params
    phi = state[3] + u[1] * k_s
    a_f = u[0] * k_t / mass
    f = mu * GRAVITY

    def rhs_sliding(sign):
        return lambda _t, y: (math.cos(phi) * y[2], math.sin(phi) * y[2], a_f - sign * f)

    def at_rest(_t, y):
        return y[2]

    at_rest.terminal = True
    y = np.array([state[0], state[1], state[2]], dtype=np.float64)
    t = 0.0
    tol = {"rtol": 1e-12, "atol": 1e-13, "method": "DOP853"}
    if y[2] != 0:
        sol = solve_ivp(rhs_sliding(np.sign(y[2])), (0.0, dt), y, events=at_rest, **tol)
        y, t = sol.y[:, -1].copy(), sol.t[-1]
        if sol.status == 1:  # the event fired: the robot is at rest at time t
            y[2] = 0.0
    if t < dt and y[2] == 0:
        if abs(a_f) > f:  # slides off along the force; no further sign change is possible
            sol = solve_ivp(rhs_sliding(np.sign(a_f)), (t, dt), y, **tol)
            y = sol.y[:, -1]
    return np.array([min(max(y[0], 0.0), 1.0), min(max(y[1], 0.0), 1.0), min(max(y[2], -5.0), 5.0), phi])


# ---------------------------------------------------------------------------------------------
# Random cases over the paper's ranges, built so that stops, sign changes and sticking occur
# ---------------------------------------------------------------------------------------------


def random_cases(rng: np.random.Generator, n: int):
    params = sample_robot_params(rng, n)
    mass, k_t = params[:, 0], params[:, 1]
    mu = np.where(rng.random(n) < 0.5, rng.uniform(0.1, 10.0, n), 10 ** rng.uniform(-1.0, 1.0, n))
    f = mu * GRAVITY
    kind_v = rng.integers(0, 4, n)
    v = np.select(
        [kind_v == 0, kind_v == 1, kind_v == 2],
        [rng.uniform(-5, 5, n), rng.uniform(-1.5, 1.5, n) * f * DT, np.zeros(n)],
        rng.uniform(-0.3, 0.3, n),
    )
    kind_u = rng.integers(0, 4, n)
    stick_limit = f * mass / k_t  # |u| below this cannot overcome static friction
    throttle = np.select(
        [kind_u == 0, kind_u == 1, kind_u == 2],
        [
            rng.uniform(-1, 1, n),
            rng.uniform(-1.5, 1.5, n) * stick_limit,
            np.sign(rng.uniform(-1, 1, n)) * 10 ** rng.uniform(-6, -2, n),
        ],
        rng.uniform(-1.3, 1.3, n),  # also beyond the action bounds (clipped)
    )
    throttle[rng.random(n) < 0.03] = 0.0
    steer = rng.uniform(-1.2, 1.2, n)
    state = np.stack([rng.uniform(0, 1, n), rng.uniform(0, 1, n), v, rng.uniform(-math.pi, 3 * math.pi, n)], axis=-1)
    action = np.stack([np.clip(throttle, -1.3, 1.3), steer], axis=-1)
    return state, action, params, mu


def test_exact_step_matches_fine_reference_integration():
    rng = np.random.default_rng(1234)
    state, action, params, mu = random_cases(rng, 4000)
    exact = exact_step_arrays(state, action, params, mu)
    ref, touched_zero, stuck = reference_step(state, action, params, mu)
    v0, v1 = state[:, 2], exact[:, 2]
    # the sample exercises the interesting regimes
    assert np.mean(touched_zero & (v0 != 0)) > 0.2, "too few cases reach v = 0 within the step"
    assert np.mean(v0 * v1 < 0) > 0.1, "too few velocity sign changes"
    assert np.mean(stuck) > 0.15, "too few sticking cases"
    assert np.mean((v0 == 0) & (v1 != 0)) > 0.05, "too few breakaways from rest"
    assert np.mean(np.abs(v0) > 1.0) > 0.15
    err = np.abs(exact - ref)
    assert err[:, :2].max() <= 1e-6, f"position error {err[:, :2].max()}"
    assert err[:, 2].max() <= 1e-6, f"velocity error {err[:, 2].max()}"
    assert np.array_equal(exact[:, 3], ref[:, 3])
    # sticking is exact: v stays exactly zero and the position does not move
    stick = stuck & (v0 == 0)
    assert stick.sum() > 50
    assert np.all(exact[stick, 2] == 0.0)
    assert np.array_equal(exact[stick, :2], np.clip(state[stick, :2], 0, 1))


def test_exact_step_with_action_noise_matches_reference():
    rng = np.random.default_rng(99)
    state, action, params, mu = random_cases(rng, 1500)
    noise = rng.normal(0.0, 0.1, size=(1500, 2))
    exact = exact_step_arrays(state, action, params, mu, action_noise=noise)
    ref, _, _ = reference_step(state, action, params, mu, noise=noise)
    assert np.abs(exact - ref)[:, :3].max() <= 1e-6
    # noise is added after clipping: a clipped throttle of 1 plus noise can exceed 1
    clipped_plus_noise = np.clip(action, -1, 1) + noise
    assert np.allclose(exact[:, 3], state[:, 3] + clipped_plus_noise[:, 1] * params[:, 2], rtol=0, atol=1e-12)


def test_exact_step_matches_solve_ivp_with_events():
    rng = np.random.default_rng(7)
    state, action, params, mu = random_cases(rng, 80)
    exact = exact_step_arrays(state, action, params, mu)
    ref = np.stack([solve_ivp_reference(state[i], action[i], params[i], mu[i]) for i in range(80)])
    assert np.abs(exact - ref)[:, :3].max() <= 1e-6


def test_clipping_is_applied_after_the_step():
    params = np.array([1.0, 1000.0, 0.5])
    # at the right wall driving right at full speed: x stays at 1, v clipped to 5
    nxt = exact_step_arrays(np.array([1.0, 0.5, 5.0, 0.0]), np.array([1.0, 0.0]), params, 0.1)
    assert nxt[0] == 1.0 and nxt[2] == VELOCITY_LIMIT
    # the position integrates the unclipped velocity: from 0.5 at v = 4.9 with a large push
    nxt = exact_step_arrays(np.array([0.5, 0.5, 4.9, 0.0]), np.array([1.0, 0.0]), params, 0.1)
    a = 1000.0 - 0.1 * GRAVITY
    assert nxt[0] == pytest.approx(0.5 + 4.9 * DT + 0.5 * a * DT**2, abs=1e-12)
    assert nxt[2] == VELOCITY_LIMIT
    nxt = exact_step_arrays(np.array([0.0, 0.0, -5.0, math.pi / 4]), np.array([-1.0, 0.0]), params, 0.1)
    assert nxt[0] == 0.0 and nxt[1] == 0.0 and nxt[2] == -VELOCITY_LIMIT


def test_heading_updates_before_integration():
    params = np.array([2.0, 800.0, math.pi / 4])
    nxt = exact_step_arrays(np.array([0.5, 0.5, 1.0, 0.0]), np.array([0.0, 1.0]), params, 1.0)
    s = 1.0 * DT - 0.5 * GRAVITY * DT**2  # friction decelerates, no stop within the step
    assert nxt[3] == math.pi / 4
    assert nxt[0] == pytest.approx(0.5 + math.cos(math.pi / 4) * s, abs=1e-14)
    assert nxt[1] == pytest.approx(0.5 + math.sin(math.pi / 4) * s, abs=1e-14)


def test_exact_step_batches_and_broadcasts():
    rng = np.random.default_rng(3)
    state, action, params, mu = random_cases(rng, 60)
    flat = exact_step_arrays(state, action, params, mu)
    batched = exact_step_arrays(
        state.reshape(3, 4, 5, 4), action.reshape(3, 4, 5, 2), params.reshape(3, 4, 5, 3), mu.reshape(3, 4, 5)
    )
    assert batched.shape == (3, 4, 5, 4)
    assert np.array_equal(batched.reshape(60, 4), flat)
    one = exact_step_arrays(state, action, params[0], mu[0])  # one robot, one friction for all
    assert np.array_equal(one, exact_step_arrays(state, action, np.tile(params[0], (60, 1)), np.full(60, mu[0])))
    single = exact_step_arrays(state[0], action[0], params[0], mu[0])
    assert single.shape == (4,) and single.dtype == np.float64
    assert np.array_equal(single, flat[0])
    assert np.array_equal(step(state, action, params, mu), flat)


def test_scalar_step_is_bit_equal_to_batched_step():
    rng = np.random.default_rng(2024)
    n = 4000
    state, action, params, mu = random_cases(rng, n)
    noise = rng.normal(0.0, 0.2, size=(n, 2))
    noise[rng.random(n) < 0.2] = 0.0
    noise[rng.random(n) < 0.1, 0] = 0.0  # one component zero, the other not
    batched = exact_step_arrays(state, action, params, mu)
    batched_noisy = exact_step_arrays(state, action, params, mu, action_noise=noise)
    scalar = np.empty_like(batched)
    scalar_noisy = np.empty_like(batched)
    for i in range(n):
        args = (*state[i].tolist(), *action[i].tolist(), *params[i].tolist(), float(mu[i]))
        scalar[i] = exact_step_scalar(*args)
        scalar_noisy[i] = exact_step_scalar(*args, float(noise[i, 0]), float(noise[i, 1]))
    assert scalar.dtype == np.float64
    assert np.array_equal(scalar, batched)
    assert np.array_equal(scalar_noisy, batched_noisy)
    out = exact_step_scalar(*state[0].tolist(), *action[0].tolist(), *params[0].tolist(), float(mu[0]))
    assert all(type(x) is float for x in out)


def test_rk45_agrees_with_exact_without_sign_change():
    # moving robots that keep their velocity sign for the whole step (rk45 with a hard sign is
    # fine there); a few cases only, since rk45 costs ~20 ms a step
    state = np.array(
        [
            [0.5, 0.5, 2.0, 0.3],
            [0.2, 0.7, -3.0, 1.0],
            [0.6, 0.4, 1.0, -2.0],
            [0.4, 0.4, -0.5, 2.5],
            [0.5, 0.5, 4.0, 0.0],
        ]
    )
    action = np.array([[0.5, 0.2], [-0.3, -1.0], [0.1, 0.5], [-1.0, 0.0], [-0.05, 0.7]])
    params = np.array([[1.5, 600.0, 0.5], [3.0, 900.0, 0.7], [2.0, 750.0, 0.4], [1.0, 500.0, 0.6], [4.0, 1000, 0.45]])
    mu = np.array([0.5, 3.0, 8.0, 1.0, 2.0])
    exact = step(state, action, params, mu, integrator="exact")
    rk = step(state, action, params, mu, integrator="rk45")
    assert np.all(np.sign(exact[:, 2]) == np.sign(state[:, 2]))
    assert np.abs(rk[:, 2] - exact[:, 2]).max() < 1e-2
    assert np.abs(rk[:, :2] - exact[:, :2]).max() < 1e-3
    assert np.array_equal(rk[:, 3], exact[:, 3])
    # batching: leading dims and a shared friction broadcast
    rk2 = step(state[:2].reshape(1, 2, 4), action[:2].reshape(1, 2, 2), params[0], 0.5, integrator="rk45")
    assert rk2.shape == (1, 2, 4)


def test_step_rejects_unknown_integrator():
    with pytest.raises(ValueError, match="integrator"):
        step(np.zeros(4), np.zeros(2), np.ones(3), 1.0, integrator="euler")


# ---------------------------------------------------------------------------------------------
# Property: bounded, finite states for any finite input
# ---------------------------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    px=st.floats(0.0, 1.0),
    py=st.floats(0.0, 1.0),
    v=st.floats(-VELOCITY_LIMIT, VELOCITY_LIMIT),
    phi=finite,
    u_t=finite,
    u_s=finite,
    mass=st.floats(*PAPER_PARAM_RANGES["mass"]),
    k_t=st.floats(*PAPER_PARAM_RANGES["k_throttle"]),
    k_s=st.floats(*PAPER_PARAM_RANGES["k_steer"]),
    mu=st.floats(0.1, 10.0),
    noise=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
)
def test_next_state_is_finite_and_bounded(px, py, v, phi, u_t, u_s, mass, k_t, k_s, mu, noise):
    state = np.array([px, py, v, phi])
    params = np.array([mass, k_t, k_s])
    for nxt in (
        exact_step_arrays(state, np.array([u_t, u_s]), params, mu),
        exact_step_arrays(state, np.array([u_t, u_s]), params, mu, action_noise=np.array(noise)),
        np.array(exact_step_scalar(px, py, v, phi, u_t, u_s, mass, k_t, k_s, mu, *noise)),
    ):
        assert np.all(np.isfinite(nxt))
        assert 0.0 <= nxt[0] <= 1.0 and 0.0 <= nxt[1] <= 1.0
        assert -VELOCITY_LIMIT <= nxt[2] <= VELOCITY_LIMIT


# ---------------------------------------------------------------------------------------------
# Robot parameters
# ---------------------------------------------------------------------------------------------


def test_paper_param_ranges():
    assert PAPER_PARAM_RANGES == {
        "mass": (1.0, 4.0),
        "k_throttle": (500.0, 1000.0),
        "k_steer": (math.pi / 8, math.pi / 4),
    }
    assert tuple(f.name for f in dataclasses.fields(RobotParams)) == FIELDS


def test_robot_params_valid_and_frozen():
    p = RobotParams(2, np.float32(600.0), np.int64(1))
    assert (p.mass, p.k_throttle, p.k_steer) == (2.0, 600.0, 1.0)
    assert all(type(getattr(p, f)) is float for f in FIELDS)
    assert np.array_equal(p.as_array(), [2.0, 600.0, 1.0]) and p.as_array().dtype == np.float64
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass = 3.0  # type: ignore[misc]


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -1.0, 0.0, 0, np.float64(-2.0)])
def test_robot_params_rejects_bad_values(field, bad):
    kwargs = {"mass": 2.0, "k_throttle": 700.0, "k_steer": 0.5, field: bad}
    with pytest.raises(ValueError, match=f"RobotParams.{field}"):
        RobotParams(**kwargs)


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [True, False, "2.0", None, [1.0], np.array([1.0])])
def test_robot_params_rejects_bad_types(field, bad):
    kwargs = {"mass": 2.0, "k_throttle": 700.0, "k_steer": 0.5, field: bad}
    with pytest.raises(TypeError, match=f"RobotParams.{field}"):
        RobotParams(**kwargs)


def test_robot_params_sample_stays_in_range():
    rng = np.random.default_rng(0)
    samples = [RobotParams.sample(rng) for _ in range(500)]
    for name in FIELDS:
        values = np.array([getattr(p, name) for p in samples])
        low, high = PAPER_PARAM_RANGES[name]
        assert values.min() >= low and values.max() <= high
        assert values.max() - values.min() > 0.8 * (high - low)  # actually spread over the range
    custom = {"mass": (2.0, 2.5), "k_throttle": (10.0, 10.0), "k_steer": (0.1, 0.2)}
    p = RobotParams.sample(rng, custom)
    assert 2.0 <= p.mass <= 2.5 and p.k_throttle == 10.0 and 0.1 <= p.k_steer <= 0.2
    # reproducible
    assert RobotParams.sample(np.random.default_rng(5)) == RobotParams.sample(np.random.default_rng(5))


def test_sample_robot_params_batch():
    arr = sample_robot_params(np.random.default_rng(1), 1000)
    assert arr.shape == (1000, 3) and arr.dtype == np.float64
    for j, name in enumerate(FIELDS):
        low, high = PAPER_PARAM_RANGES[name]
        assert arr[:, j].min() >= low and arr[:, j].max() <= high


@pytest.mark.parametrize(
    "ranges",
    [
        {"mass": (1.0, 2.0), "k_throttle": (500.0, 600.0)},  # missing key
        {"mass": (1.0, 2.0), "k_throttle": (500.0, 600.0), "k_steer": (0.1, 0.2), "extra": (1, 2)},
        {"mass": (2.0, 1.0), "k_throttle": (500.0, 600.0), "k_steer": (0.1, 0.2)},  # low > high
        {"mass": (-1.0, 1.0), "k_throttle": (500.0, 600.0), "k_steer": (0.1, 0.2)},
        {"mass": (1.0, math.inf), "k_throttle": (500.0, 600.0), "k_steer": (0.1, 0.2)},
    ],
)
def test_bad_sampling_ranges_raise(ranges):
    with pytest.raises(ValueError, match="ranges"):
        RobotParams.sample(np.random.default_rng(0), ranges)
    with pytest.raises(ValueError, match="ranges"):
        sample_robot_params(np.random.default_rng(0), 3, ranges)
