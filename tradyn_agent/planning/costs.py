"""Planning costs: the objective the MPC and the oracle minimise over candidate action sequences.

A cost is any callable ``cost(actions, states, goal) -> costs``, batched over tasks and candidates
(:class:`Cost`); lower is better. The policies take one as ``cost=``: ``"paper"``
(:class:`PaperCost`, the default), ``"reward"`` (:class:`RewardCost`: minus the episode return
under the env's reward settings) or a callable of your own. A cost with ``final_only = True``
reads only the current and the final state, and the planner then keeps its cheaper rollout that
decodes no intermediate states.

Building blocks for costs of your own: :func:`throttle_energy`, :func:`goal_distances` and
:func:`zscore`. The paper's distance term is z-scored over each task's candidates, so it is
unit-free (about 1 per unit of candidate spread) while the energy term is ``0.5 * sum u^2``; a
penalty added to :class:`PaperCost` competes with these two, not with metres (see docs/agent.md,
"Planning costs").
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import torch

from tradyn_agent.configs import COST_NAMES as COST_NAMES  # re-exported
from tradyn_agent.configs import COST_PRESETS as COST_PRESETS  # re-exported
from tradyn_agent.planning.envaccess import env_config
from tradyn_agent.planning.optimizer import members_aggregate, planning_cost, throttle_energy, zscore
from tradyn_env.checks import nonneg_float
from tradyn_env.env import step_reward
from tradyn_env.task import REWARD_SETTINGS, EnvConfig, reward_settings


@runtime_checkable
class Cost(Protocol):
    """A planning cost over candidate plans, batched over tasks and candidates.

    Args:
        actions: (tasks, candidates, horizon, 2), the clipped commands ``[u_throttle, u_steer]``.
        states: (tasks, candidates, horizon + 1, 4), the predicted physical states along the
            plan, ``[x (m), y (m), v (m/s), heading (rad)]``, index 0 being the current state.
            A cost whose attribute ``final_only`` is True gets (tasks, candidates, 2, 4): the
            current and the final state.
        goal: (tasks, 2), the goal positions in m.

    Returns:
        A float tensor (tasks, candidates); lower is better.
    """

    def __call__(self, actions: torch.Tensor, states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor: ...


def reads_final_only(cost: Cost) -> bool:
    """Whether ``cost`` declares (``final_only = True``) that it reads only the current and final state."""
    return getattr(cost, "final_only", False) is True


def goal_distances(states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Distance (m) of every state (tasks, candidates, steps, 4) to its task's goal (tasks, 2) ->
    (tasks, candidates, steps)."""
    return torch.linalg.vector_norm(states[..., :2] - goal[:, None, None, :], dim=-1)


def check_std_weight(value: object) -> float:
    """``ensemble_std_weight`` checked: a finite real number >= 0, returned as a float (a value
    that is not a real number is a TypeError, as the env's checks have it)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"ensemble_std_weight must be a real number >= 0, got {value!r}")
    return float(nonneg_float("ensemble_std_weight", value))


class PaperCost:
    """The paper's objective: ``0.5 * sum u_throttle^2`` plus the squared terminal distance to the
    goal, z-scored over each task's candidates (:func:`~tradyn_agent.planning.optimizer.planning_cost`).

    With an ensemble, the squared distances are aggregated over the members before the z-score
    (:meth:`ensemble`): their mean (the expected terminal cost under the ensemble), plus
    ``ensemble_std_weight`` times their standard deviation (a pessimistic cost that penalises the
    candidates the members disagree on).

    Args:
        ensemble_std_weight: ``k`` in ``mean_m d^2 + k * std_m d^2``; 0 (default): the mean.
    """

    final_only = True

    def __init__(self, ensemble_std_weight: float = 0.0) -> None:
        self.ensemble_std_weight = check_std_weight(ensemble_std_weight)

    def __call__(self, actions: torch.Tensor, states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return planning_cost(actions, states[:, :, -1, :2], goal)

    def ensemble(self, actions: torch.Tensor, member_states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The cost under an ensemble's predictions ``member_states`` (members, tasks, candidates, steps, 4)."""
        return planning_cost(actions, member_states[:, :, :, -1, :2], goal, self.ensemble_std_weight)

    def __repr__(self) -> str:
        k = self.ensemble_std_weight
        return f"PaperCost(ensemble_std_weight={k!r})" if k else "PaperCost()"


class RewardCost:
    """Minus the return the env would pay over the plan: the sum of its step rewards
    (:func:`tradyn_env.env.step_reward`) under its reward settings.

    The plan's last step is taken as the episode's last step (the terminal mode's
    ``success_bonus``); that is exact once the horizon reaches the time limit (the policies shrink
    it to the steps left), before that the bonus is a terminal value. With
    ``terminate_on_success`` no reward is counted after the first step within ``success_radius``,
    as the env pays none. In the terminal mode without ``terminate_on_success`` the shaping terms
    telescope to ``distance_weight * (d_0 - d_T)``, so the cost reads only the final state.

    With an ensemble (:meth:`ensemble`) the cost is the mean of the members' costs plus
    ``ensemble_std_weight`` times their standard deviation.

    Args:
        config: the env's settings (``env.unwrapped.config``); None: ``TerrainUnicycle-v0``'s defaults.
        ensemble_std_weight: ``k`` in ``mean_m cost + k * std_m cost``; 0 (default): the mean.
        overrides: reward settings that replace the config's (``reward_mode``, ``distance_weight``,
            ``energy_weight``, ``success_bonus``, ``success_radius``, ``terminate_on_success``).
    """

    def __init__(
        self, config: EnvConfig | None = None, *, ensemble_std_weight: float = 0.0, **overrides: object
    ) -> None:
        self.ensemble_std_weight = check_std_weight(ensemble_std_weight)
        if config is not None and not isinstance(config, EnvConfig):
            raise TypeError(f"config must be a tradyn_env EnvConfig (env.unwrapped.config) or None, got {config!r}")
        unknown = sorted(set(overrides) - set(REWARD_SETTINGS))
        if unknown:
            raise ValueError(f"unknown reward settings {unknown}; RewardCost takes {list(REWARD_SETTINGS)}")
        base = {} if config is None else reward_settings(config)
        if "reward_mode" in overrides and config is not None:
            # weights left out take the new mode's defaults, not the old mode's values
            base = {k: v for k, v in base.items() if k not in ("distance_weight", "energy_weight")}
        self.config = EnvConfig(**{**base, **overrides})  # validates, fills the mode's default weights
        c = self.config
        self.final_only = c.reward_mode == "terminal" and not c.terminate_on_success

    @classmethod
    def from_env(cls, env: object) -> RewardCost:
        """The reward cost of a ``TerrainUnicycle-v0`` env, single or vector, wrapped or not."""
        return cls(env_config(env))

    def settings(self) -> Mapping[str, object]:
        """The reward settings this cost follows."""
        return reward_settings(self.config)

    def __call__(self, actions: torch.Tensor, states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        c = self.config
        d = goal_distances(states, goal)
        u = actions[..., 0]
        if self.final_only:
            # The shaping terms telescope: distance_weight * (d_0 - d_T), the bonus on the final state.
            shaped = step_reward(d[..., 0], d[..., -1], torch.zeros_like(d[..., 0]), True, c)
            return -(shaped - c.energy_weight * throttle_energy(actions))
        if states.shape[2] != actions.shape[2] + 1:
            raise ValueError(
                f"RewardCost reads the whole plan: states must have horizon + 1 = {actions.shape[2] + 1} steps, "
                f"got {states.shape[2]}"
            )
        last = torch.zeros_like(u, dtype=torch.bool)
        last[..., -1] = True
        alive = torch.ones_like(u)
        if c.terminate_on_success:
            inside = d[..., 1:] < c.success_radius
            last = last | inside
            # a step pays only while no earlier step ended the episode
            ended_before = torch.cumsum(inside.to(u.dtype), dim=-1) - inside.to(u.dtype)
            alive = (ended_before == 0).to(u.dtype)
        rewards = step_reward(d[..., :-1], d[..., 1:], u, last, c)
        return -(rewards * alive).sum(-1)

    def ensemble(self, actions: torch.Tensor, member_states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The cost under an ensemble's predictions ``member_states`` (members, tasks, candidates, steps, 4)."""
        return members_aggregate(torch.stack([self(actions, s, goal) for s in member_states]), self.ensemble_std_weight)

    def __repr__(self) -> str:
        settings = dict(self.settings())
        if self.ensemble_std_weight:
            settings["ensemble_std_weight"] = self.ensemble_std_weight
        return f"RewardCost({', '.join(f'{k}={v!r}' for k, v in settings.items())})"


def default_preset(cost: str | Cost) -> str:
    """The preset a policy plans ``cost`` with when it is given none (:data:`~tradyn_agent.configs.COST_PRESETS`):
    ``"fast-reward"`` for ``"reward"`` and every :class:`RewardCost`, ``"fast"`` otherwise."""
    if isinstance(cost, RewardCost):
        return COST_PRESETS["reward"]
    return COST_PRESETS.get(cost, "fast") if isinstance(cost, str) else "fast"


def resolve_cost(cost: str | Cost, config: EnvConfig | None = None, ensemble_std_weight: float = 0.0) -> Cost:
    """A cost from a name (:data:`COST_NAMES`) or a callable; ``config`` gives ``"reward"`` its
    settings and ``ensemble_std_weight`` a named cost its ensemble aggregation (a callable has its own)."""
    ensemble_std_weight = check_std_weight(ensemble_std_weight)
    if isinstance(cost, str):
        if cost == "paper":
            return PaperCost(ensemble_std_weight)
        if cost == "reward":
            return RewardCost(config, ensemble_std_weight=ensemble_std_weight)
        raise ValueError(f"unknown cost {cost!r}; choose one of {list(COST_NAMES)} or pass a callable")
    if ensemble_std_weight:
        raise ValueError(
            f"ensemble_std_weight={ensemble_std_weight} applies to the named costs {list(COST_NAMES)}; "
            "a callable cost aggregates an ensemble in its own ensemble(actions, member_states, goal) method"
        )
    if not callable(cost):
        raise TypeError(
            f"cost must be one of {list(COST_NAMES)} or a callable cost(actions, states, goal) -> (tasks, "
            f"candidates), got {type(cost).__name__}"
        )
    return cost


def cost_name(cost: Cost) -> str:
    """How error messages name a cost: its function name or its repr."""
    name = getattr(cost, "__qualname__", None) or getattr(cost, "__name__", None)
    return f"cost {name}" if name else f"cost {cost!r}"


def evaluate_cost(cost: Cost, actions: torch.Tensor, states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """``cost(actions, states, goal)``, or with ``states`` (members, tasks, candidates, steps, 4) of an
    ensemble the cost's ``ensemble`` method or else the mean of the members' costs; checked.

    Raises:
        TypeError: the cost returned no tensor.
        ValueError: the result is not (tasks, candidates) or holds non-finite values.
    """
    if states.ndim == 5:
        if hasattr(cost, "ensemble"):
            out = _checked(cost, cost.ensemble(actions, states, goal), actions)
        else:
            out = torch.stack([_checked(cost, cost(actions, s, goal), actions) for s in states]).mean(0)
    else:
        out = _checked(cost, cost(actions, states, goal), actions)
    return out.float()


def _checked(cost: Cost, out: object, actions: torch.Tensor) -> torch.Tensor:
    want = tuple(actions.shape[:2])
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"{cost_name(cost)} must return a torch.Tensor of shape {want}, got {type(out).__name__}")
    if tuple(out.shape) != want:
        raise ValueError(f"{cost_name(cost)} returned shape {tuple(out.shape)}; expected (tasks, candidates) = {want}")
    if not out.is_floating_point():
        raise TypeError(f"{cost_name(cost)} must return a float tensor, got dtype {out.dtype}")
    if not torch.isfinite(out).all():
        bad = (~torch.isfinite(out)).any(1).nonzero().flatten().tolist()
        example = out[~torch.isfinite(out)][0].item()
        raise ValueError(f"{cost_name(cost)} returned non-finite values ({example}) for tasks {bad[:10]}")
    return out


__all__ = [
    "COST_NAMES",
    "COST_PRESETS",
    "Cost",
    "PaperCost",
    "RewardCost",
    "check_std_weight",
    "cost_name",
    "default_preset",
    "evaluate_cost",
    "goal_distances",
    "reads_final_only",
    "resolve_cost",
    "throttle_energy",
    "zscore",
]
