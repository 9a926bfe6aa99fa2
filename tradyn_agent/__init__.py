"""tradyn_agent: the TRADYN dynamics model, its training, and MPC planning on TerrainUnicycle-v0."""

import tradyn_agent._requirements  # noqa: F401  (first: a clear error where the agent extra is missing)
from tradyn_agent.calibration import collect_calibration
from tradyn_agent.model import TradynModel
from tradyn_agent.planning import PRESETS, PlannerConfig
from tradyn_agent.policy import MPCPolicy, OraclePolicy
from tradyn_agent.pretrained import load_model, load_pretrained

__all__ = [
    "PRESETS",
    "MPCPolicy",
    "OraclePolicy",
    "PlannerConfig",
    "TradynModel",
    "collect_calibration",
    "load_model",
    "load_pretrained",
]
