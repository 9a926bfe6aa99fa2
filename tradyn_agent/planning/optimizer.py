"""Trajectory optimisation: CEM and iCEM over batches of tasks, plus the paper's planning cost.

The optimiser is pure: it sees an objective ``f(actions) -> costs`` over action sequences of
shape (tasks, candidates, horizon, 2) returning (tasks, candidates), and knows nothing of models.
Candidates are colored noise (PSD 1/f^beta along the horizon) around a per-task mean.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from colorednoise import powerlaw_psd_gaussian

from tradyn_agent.configs import PRESETS as PRESETS  # re-exported: the presets live with the configs
from tradyn_agent.configs import PlannerConfig
from tradyn_agent.configs import get_preset as get_preset

Objective = Callable[[torch.Tensor], torch.Tensor]


def colored_candidates(rng: np.random.Generator, shape: tuple[int, int, int, int], beta: float) -> np.ndarray:
    """Unit-variance colored noise of shape (tasks, candidates, horizon, dims), correlated along the horizon."""
    t, c, h, d = shape
    if h < 2 or beta == 0:
        return rng.standard_normal(shape)
    return np.moveaxis(powerlaw_psd_gaussian(beta, (t, c, d, h), random_state=rng), -1, -2)


def planning_cost(
    actions: torch.Tensor, terminal_xy: torch.Tensor, goal: torch.Tensor, std_weight: float = 0.0
) -> torch.Tensor:
    """The paper's objective: ``0.5 * sum u_throttle^2 + z-scored terminal squared distance``.

    Args:
        actions: (tasks, candidates, horizon, 2).
        terminal_xy: predicted final positions (tasks, candidates, 2), or (members, tasks,
            candidates, 2) from an ensemble, whose squared distances are averaged over the members
            (the expected terminal cost under the ensemble).
        goal: (tasks, 2).
        std_weight: with an ensemble, ``k`` of the pessimistic distance term
            ``mean_m d^2 + k * std_m d^2`` (population standard deviation over the members); 0:
            the mean alone.

    Returns:
        costs (tasks, candidates); the distance term is z-scored over each task's candidates.
    """
    if terminal_xy.ndim not in (3, 4) or terminal_xy.shape[-3:] != (*actions.shape[:2], 2):
        raise ValueError(
            f"terminal_xy must be ({actions.shape[0]}, {actions.shape[1]}, 2) or (members, ...) of it, got {tuple(terminal_xy.shape)}"
        )
    d2 = ((terminal_xy - goal[:, None, :]) ** 2).sum(-1)
    if d2.ndim == 3:
        d2 = members_aggregate(d2, std_weight)
    return 0.5 * throttle_energy(actions) + zscore(d2)


def members_aggregate(values: torch.Tensor, std_weight: float = 0.0) -> torch.Tensor:
    """``mean + std_weight * std`` over an ensemble's members of ``values`` (members, ...) -> (...);
    the population standard deviation (0 for one member), left out where ``std_weight`` is 0."""
    mean = values.mean(0)
    if std_weight == 0.0:
        return mean  # bit-equal to the plain mean
    return mean + std_weight * values.std(0, correction=0)


def throttle_energy(actions: torch.Tensor) -> torch.Tensor:
    """``sum_t u_throttle,t^2`` of plans (tasks, candidates, horizon, 2) -> (tasks, candidates)."""
    return (actions[..., 0] ** 2).sum(-1)


def zscore(values: torch.Tensor) -> torch.Tensor:
    """``values`` (tasks, candidates) z-scored over each task's candidates (0 for a single candidate)."""
    if values.shape[1] < 2:
        return torch.zeros_like(values)
    return (values - values.mean(1, keepdim=True)) / values.std(1, keepdim=True).clamp_min(1e-12)


@dataclass
class PlanResult:
    """Planner output: ``actions`` to execute (tasks, horizon, 2), the final ``mean``, and counts."""

    actions: torch.Tensor
    mean: torch.Tensor
    evaluations: int


def optimize(
    objective: Objective,
    n_tasks: int,
    horizon: int,
    config: PlannerConfig,
    rng: np.random.Generator,
    init_mean: torch.Tensor | None = None,
    device: torch.device | str = "cpu",
) -> PlanResult:
    """Minimise ``objective`` over action sequences for ``n_tasks`` tasks at once.

    Args:
        objective: maps actions (tasks, candidates, horizon, 2) to costs (tasks, candidates).
        init_mean: warm start (tasks, horizon, 2), or None for zeros.
        rng: numpy generator for the candidate noise (the only randomness).

    Returns:
        A :class:`PlanResult`; ``actions`` is the final mean (executing it rather than the best
        candidate spends less throttle: the best candidate carries its sampling noise).
    """
    dev = torch.device(device)
    mean = (
        torch.zeros(n_tasks, horizon, 2, device=dev) if init_mean is None else init_mean.to(dev, torch.float32).clone()
    )
    warm = init_mean is not None and config.warm_std is not None
    std = torch.full_like(mean, config.warm_std if warm else config.init_std)
    kept: torch.Tensor | None = None
    evaluations = 0
    icem = config.method == "icem"
    pops = config.populations()
    for it, pop in enumerate(pops):
        n_wide = int(round(config.explore_fraction * pop)) if it == 0 else 0
        if n_wide and config.explore_beta is not None:
            noise = np.concatenate(
                [
                    colored_candidates(rng, (n_tasks, pop - n_wide, horizon, 2), config.noise_beta),
                    colored_candidates(rng, (n_tasks, n_wide, horizon, 2), config.explore_beta),
                ],
                axis=1,
            )
        else:
            noise = colored_candidates(rng, (n_tasks, pop, horizon, 2), config.noise_beta)
        noise = torch.as_tensor(noise, dtype=torch.float32, device=dev)
        scale = std[:, None].expand(-1, pop, -1, -1)
        if n_wide:
            wide = config.init_std if config.explore_std is None else config.explore_std
            scale = torch.cat([scale[:, : pop - n_wide], torch.full_like(scale[:, :n_wide], wide)], dim=1)
        cand = mean[:, None] + scale * noise
        extra = []
        if icem and kept is not None:
            extra.append(kept)
        if icem and config.add_mean and it == len(pops) - 1:
            extra.append(mean[:, None])
        if extra:
            cand = torch.cat([cand, *extra], dim=1)
        cand = cand.clamp(-1.0, 1.0)
        costs = objective(cand)
        evaluations += cand.shape[1]
        if costs.shape != cand.shape[:2]:
            raise ValueError(f"objective returned shape {tuple(costs.shape)}, expected {tuple(cand.shape[:2])}")
        if not torch.isfinite(costs).all():
            bad = (~torch.isfinite(costs)).any(1).nonzero().flatten().tolist()
            raise FloatingPointError(f"objective returned non-finite costs for tasks {bad[:10]}")
        order = costs.argsort(dim=1)[:, : config.elites]
        elites = torch.gather(cand, 1, order[..., None, None].expand(-1, -1, horizon, 2))
        new_mean, new_std = elites.mean(1), elites.std(1, unbiased=False)
        mean = config.momentum * mean + (1 - config.momentum) * new_mean
        std = config.momentum * std + (1 - config.momentum) * new_std
        if icem and config.keep_elites > 0:
            kept = elites[:, : max(1, int(config.keep_elites * config.elites))]
    return PlanResult(actions=mean, mean=mean, evaluations=evaluations)


def shift_warm_start(previous: torch.Tensor, horizon: int) -> torch.Tensor:
    """Shift a plan (tasks, H, 2) one step forward, pad with zeros and cut/pad to ``horizon``."""
    shifted = torch.cat([previous[:, 1:], torch.zeros_like(previous[:, :1])], dim=1)
    if shifted.shape[1] >= horizon:
        return shifted[:, :horizon]
    pad = torch.zeros(shifted.shape[0], horizon - shifted.shape[1], 2, dtype=shifted.dtype, device=shifted.device)
    return torch.cat([shifted, pad], dim=1)
