"""Model-free RL baselines (Stable-Baselines3) against TRADYN's MPC on ``TerrainUnicycle-v0``.

Every agent is asked for one objective, :data:`REWARD_MODE` (``reward_mode="terminal"``): the
baselines train on it and are scored by its return; the MPC agents and the oracle plan with
``cost="reward"`` for it.

- :data:`HYPERPARAMS`: SAC, PPO, TD3 and SAC+HER settings, adapted from rl-zoo3's tuned presets.
- :func:`train_baseline`: resumable training on the training terrains (random robot per episode).
- :func:`evaluate_agents`: one evaluation loop over the same test tasks for every agent (SB3
  models, MPC with and without calibration, the oracle planner, :class:`RandomPolicy`).
- :func:`write_report`: a markdown table and a bar plot (``tradyn baselines evaluate`` writes them
  under ``--out``, default ``results/baselines/``; docs/benchmarks.md is written by
  ``tradyn sweep report --write-docs`` from the baselines sweep).
- :func:`register_cli`: the ``tradyn baselines train|evaluate`` subcommands.

One module per job: ``hyperparams`` (settings and their checks), ``training``, ``agents``
(adapters to one ``predict`` contract), ``evaluation``, ``report`` and ``cli``; every public name
is importable from ``tradyn_agent.baselines``.

Stable-Baselines3 (extra ``tradyn[sb3]``) and matplotlib (``tradyn[plot]``) are imported only
where needed, so importing this module (and registering the CLI) works without them.

The same presets ship in rl-zoo3's format in ``tradyn_agent/zoo_hyperparams/`` (``sac.yml``,
``sac_her.yml``, ``td3.yml``, ``ppo.yml``) for ``python -m rl_zoo3.train ... -conf FILE``.
"""

from __future__ import annotations

from tradyn_agent.baselines.agents import (
    Agent,
    NormalizedPolicy,
    RandomPolicy,
    calibrate_on_reset,
    load_sb3_agents,
    mpc_agent,
    oracle_agent,
)
from tradyn_agent.baselines.cli import register_cli, results_table
from tradyn_agent.baselines.evaluation import CallablePolicy, evaluate_agents, evaluate_run
from tradyn_agent.baselines.hyperparams import (
    ACTIVATIONS,
    ALGOS,
    ENV_ID,
    EPISODE_STEPS,
    GOAL_ENV_ID,
    HYPERPARAMS,
    REWARD_MODE,
    PolicyLike,
    check_hyperparams,
    normalize_kwargs,
)
from tradyn_agent.baselines.report import MARKER_END, MARKER_START, write_between_markers, write_report
from tradyn_agent.baselines.training import (
    planned_env_steps,
    rollout_steps,
    run_name,
    train_baseline,
    vecnormalize_path,
)

__all__ = [
    "ACTIVATIONS",
    "ALGOS",
    "Agent",
    "CallablePolicy",
    "ENV_ID",
    "EPISODE_STEPS",
    "GOAL_ENV_ID",
    "HYPERPARAMS",
    "MARKER_END",
    "MARKER_START",
    "NormalizedPolicy",
    "PolicyLike",
    "REWARD_MODE",
    "RandomPolicy",
    "calibrate_on_reset",
    "check_hyperparams",
    "evaluate_agents",
    "evaluate_run",
    "load_sb3_agents",
    "mpc_agent",
    "normalize_kwargs",
    "oracle_agent",
    "planned_env_steps",
    "register_cli",
    "results_table",
    "run_name",
    "rollout_steps",
    "train_baseline",
    "vecnormalize_path",
    "write_between_markers",
    "write_report",
]
