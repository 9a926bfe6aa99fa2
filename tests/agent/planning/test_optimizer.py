import numpy as np
import pytest
import torch

from tradyn_agent.planning.optimizer import (
    PRESETS,
    PlannerConfig,
    get_preset,
    optimize,
    planning_cost,
    shift_warm_start,
)


def _quadratic(target):
    def objective(actions):
        return ((actions - target[:, None]) ** 2).sum((-1, -2))

    return objective


def _recorded(objective):
    """``objective`` that also appends every batch of candidates it scores to the returned list."""
    seen = []

    def recording(actions):
        seen.append(actions)
        return objective(actions)

    return seen, recording


@pytest.mark.parametrize("method", ["cem", "icem"])
def test_finds_the_minimum(method):
    target = torch.tensor([[[0.3, -0.2]] * 5, [[-0.5, 0.1]] * 5])
    cfg = PlannerConfig(
        method=method,
        horizon=5,
        population=200,
        elites=20,
        iterations=12,
        noise_beta=0.0,
        momentum=0.1 if method == "icem" else 0.0,
    )
    res = optimize(_quadratic(target), 2, 5, cfg, np.random.default_rng(0))
    assert res.actions.shape == (2, 5, 2)
    assert torch.allclose(res.actions, target, atol=0.08)
    assert res.evaluations == cfg.evaluations() == sum(cfg.populations())  # no kept elites, no mean added


def test_seeded():
    target = torch.zeros(1, 4, 2)
    a = optimize(_quadratic(target), 1, 4, PRESETS["fast"], np.random.default_rng(3)).actions
    b = optimize(_quadratic(target), 1, 4, PRESETS["fast"], np.random.default_rng(3)).actions
    assert torch.equal(a, b)


def test_nan_costs_are_an_error():
    def objective(actions):
        c = actions.sum((-1, -2))
        c[0, 3] = float("nan")
        return c

    with pytest.raises(FloatingPointError, match="tasks \\[0\\]"):
        optimize(objective, 2, 3, PRESETS["fast"], np.random.default_rng(0))


def test_candidates_within_bounds():
    seen, objective = _recorded(lambda actions: actions[..., 0].sum(-1))

    optimize(objective, 3, 6, PRESETS["fast"], np.random.default_rng(0), init_mean=torch.full((3, 6, 2), 0.9))
    assert all(a.abs().max() <= 1 for a in seen)


def test_presets():
    assert (
        PRESETS["paper"].method == "cem" and PRESETS["paper"].population == 1000 and PRESETS["paper"].iterations == 20
    )
    assert PRESETS["paper"].evaluations() >= 20 * PRESETS["fast"].evaluations()
    assert get_preset("fast") is PRESETS["fast"]
    with pytest.raises(ValueError, match="unknown planner preset"):
        get_preset("slow")
    with pytest.raises(ValueError, match="elites"):
        PlannerConfig(population=10, elites=20)


def test_planning_cost_zscores_distance():
    actions = torch.zeros(1, 3, 4, 2)
    actions[0, 1, :, 0] = 1.0
    final = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]])
    cost = planning_cost(actions, final, torch.zeros(1, 2))
    d2 = torch.tensor([0.0, 0.25, 1.0])
    z = (d2 - d2.mean()) / d2.std()
    assert torch.allclose(cost[0], z + torch.tensor([0.0, 2.0, 0.0]))


def test_planning_cost_averages_an_ensembles_distances():
    actions = torch.zeros(1, 3, 4, 2)
    a = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]])
    b = torch.tensor([[[0.2, 0.0], [0.0, 0.3], [1.0, 1.0]]])
    cost = planning_cost(actions, torch.stack([a, b]), torch.zeros(1, 2))
    d2 = torch.tensor([(0.0 + 0.04) / 2, (0.25 + 0.09) / 2, (1.0 + 2.0) / 2])
    assert torch.allclose(cost[0], (d2 - d2.mean()) / d2.std())
    # equal members are the single model
    assert torch.allclose(
        planning_cost(actions, torch.stack([a, a]), torch.zeros(1, 2)), planning_cost(actions, a, torch.zeros(1, 2))
    )
    with pytest.raises(ValueError, match="terminal_xy"):
        planning_cost(actions, torch.zeros(1, 2, 2), torch.zeros(1, 2))


def test_shift_warm_start():
    plan = torch.arange(12.0).reshape(1, 6, 2)
    s = shift_warm_start(plan, 4)
    assert s.shape == (1, 4, 2) and torch.equal(s[0, 0], plan[0, 1])
    assert torch.equal(shift_warm_start(plan, 8)[0, -3:], torch.zeros(3, 2))


def test_executes_the_mean_and_warm_std():
    target = torch.full((1, 4, 2), 0.2)
    seen, objective = _recorded(_quadratic(target))

    base = dict(method="icem", horizon=4, population=64, elites=8, iterations=3, noise_beta=0.0)
    result = optimize(objective, 1, 4, PlannerConfig(**base), np.random.default_rng(0))
    assert torch.equal(result.actions, result.mean)
    assert (result.mean - target).abs().max() < 0.1  # the refitted mean approaches the optimum
    # warm_std replaces init_std only when a warm start is given
    seen.clear()
    init = torch.zeros(1, 4, 2)
    optimize(objective, 1, 4, PlannerConfig(**base, init_std=0.5, warm_std=0.01), np.random.default_rng(0), init)
    assert seen[0].std() < 0.02
    seen.clear()
    optimize(objective, 1, 4, PlannerConfig(**base, init_std=0.5, warm_std=0.01), np.random.default_rng(0))
    assert seen[0].std() > 0.3
    for bad in ({"warm_std": -0.1}, {"warm_std": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PlannerConfig(**bad)


def test_explore_fraction_widens_some_first_candidates():
    seen, objective = _recorded(lambda actions: (actions**2).sum((-1, -2)))

    cfg = PlannerConfig(
        method="icem", horizon=6, population=400, elites=8, iterations=2, noise_beta=0.0, init_std=0.5,
        warm_std=0.01, explore_fraction=0.25, explore_std=0.3,
    )  # fmt: skip
    optimize(objective, 1, 6, cfg, np.random.default_rng(0), torch.zeros(1, 6, 2))
    first = seen[0][0]
    assert first[:300].std() < 0.02 and 0.25 < first[300:].std() < 0.35  # the last quarter explores
    assert seen[1].std() < 0.05  # later iterations refit to the elites only
    for bad in ({"explore_fraction": 1.5}, {"explore_fraction": float("nan")}, {"explore_std": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PlannerConfig(**bad)


def test_explore_beta_makes_the_exploring_candidates_coherent_pushes():
    seen, objective = _recorded(lambda actions: (actions**2).sum((-1, -2)))

    base = dict(
        method="icem", horizon=30, population=400, elites=8, iterations=1, noise_beta=0.0, init_std=0.01,
        explore_fraction=0.5, explore_std=0.3,
    )  # fmt: skip

    def wide(**extra):
        seen.clear()
        optimize(objective, 1, 30, PlannerConfig(**base, **extra), np.random.default_rng(0), torch.zeros(1, 30, 2))
        return seen[0][0, 200:]  # the exploring half, unclipped at this std

    white, brown = wide(), wide(explore_beta=2.0)
    # same spread, but brown noise barely changes from step to step: a push that lasts the horizon
    assert 0.25 < white.std() < 0.35 and 0.2 < brown.std() < 0.4
    assert brown.diff(dim=1).abs().mean() < 0.5 * white.diff(dim=1).abs().mean()
    assert torch.equal(wide(explore_beta=None), white)  # None: the preset's noise, the same draws
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="explore_beta"):
            PlannerConfig(explore_beta=bad)
