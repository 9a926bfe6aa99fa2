"""tradyn_env: the ``TerrainUnicycle-v0`` Gymnasium environment of the TRADYN paper.

Importing the package registers ``TerrainUnicycle-v0`` and its goal-conditioned variant
``TerrainUnicycleGoal-v0`` (safe to import twice). Terrain layouts are built lazily on first use.
"""

from gymnasium.envs.registration import register, registry

from tradyn_env.dynamics import PAPER_PARAM_RANGES, RobotParams, sample_robot_params, step
from tradyn_env.noise import colored_noise_actions
from tradyn_env.task import EPISODE_STEPS, REWARD_MODES
from tradyn_env.terrain import TEST_TERRAINS, TRAIN_TERRAINS, Terrain, builtin_terrain, generate_layout

__version__ = "0.1.0"
ENV_ID = "TerrainUnicycle-v0"
GOAL_ENV_ID = "TerrainUnicycleGoal-v0"
MAX_EPISODE_STEPS = EPISODE_STEPS

for _id, _env, _vector in (
    (ENV_ID, "TerrainUnicycleEnv", "TerrainUnicycleVectorEnv"),
    (GOAL_ENV_ID, "TerrainUnicycleGoalEnv", "TerrainUnicycleGoalVectorEnv"),
):
    if _id not in registry:
        register(
            id=_id,
            entry_point=f"tradyn_env.env:{_env}",
            vector_entry_point=f"tradyn_env.vector:{_vector}",
            max_episode_steps=MAX_EPISODE_STEPS,
        )
del _id, _env, _vector

__all__ = [
    "ENV_ID",
    "GOAL_ENV_ID",
    "MAX_EPISODE_STEPS",
    "PAPER_PARAM_RANGES",
    "REWARD_MODES",
    "TEST_TERRAINS",
    "TRAIN_TERRAINS",
    "RobotParams",
    "Terrain",
    "builtin_terrain",
    "colored_noise_actions",
    "generate_layout",
    "sample_robot_params",
    "step",
]
