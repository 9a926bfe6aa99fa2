"""docs/env.md states the spaces, arguments and info keys of the code (its tables are written by hand)."""

from __future__ import annotations

import inspect
from pathlib import Path

import gymnasium as gym
import numpy as np

from tradyn_env import ENV_ID, GOAL_ENV_ID
from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.task import OBS_HIGH, OBS_LOW

PAGE = (Path(__file__).resolve().parents[2] / "docs" / "env.md").read_text()


def table(heading: str) -> list[list[str]]:
    """Rows (cells without the surrounding backticks) of the first table after ``## heading``."""
    section = PAGE.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]
    lines = [line for line in section.splitlines() if line.startswith("|")]
    return [[c.strip().strip("`") for c in line.strip("|").split("|")] for line in lines[2:]]


def test_observation_table_matches_the_bounds():
    rows = table("Observation space")
    assert [int(r[0]) for r in rows] == list(range(10))
    np.testing.assert_array_equal([float(r[2]) for r in rows], OBS_LOW)
    np.testing.assert_array_equal([float(r[3]) for r in rows], OBS_HIGH)
    assert gym.make(ENV_ID).observation_space.shape == (10,)


def test_action_table_matches_the_space():
    space = gym.make(ENV_ID).action_space
    rows = table("Action space")
    np.testing.assert_array_equal([float(r[2]) for r in rows], space.low)
    np.testing.assert_array_equal([float(r[3]) for r in rows], space.high)


def test_argument_table_lists_every_argument_with_its_default():
    rows = {r[0]: r[1] for r in table("`gymnasium.make` keyword arguments")}
    params = inspect.signature(TerrainUnicycleEnv.__init__).parameters
    assert set(rows) == set(params) - {"self"}
    for name, p in params.items():
        if name != "self":
            assert rows[name] == repr(p.default).replace("'", '"'), name


def test_reward_formula_and_info_keys():
    assert "r = -distance_weight * d - energy_weight * u**2 + success_bonus * (d < success_radius)" in PAGE
    keys = [r[0] for r in table("Episode end and info")]
    env = gym.make(GOAL_ENV_ID)
    _, info = env.reset(seed=0)
    assert sorted(keys) == sorted(info)
