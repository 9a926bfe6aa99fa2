"""tradyn_agent: the TRADYN dynamics model, its training, and MPC planning on TerrainUnicycle-v0.

The names below load their modules (and torch) on first use, so that importing a torch-free
module of the package, such as ``tradyn_agent.cli`` for ``tradyn info``, does not load torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import tradyn_agent._requirements  # noqa: F401  (first: a clear error where the agent extra is missing)
from tradyn_agent.infra.lazy import lazy_exports

if TYPE_CHECKING:
    from tradyn_agent.configs import PRESETS, PlannerConfig
    from tradyn_agent.infra.runtime import default_threads, set_threads
    from tradyn_agent.model.network import TradynModel
    from tradyn_agent.model.pretrained import load_model, load_pretrained
    from tradyn_agent.planning.calibration import collect_calibration
    from tradyn_agent.planning.policy import MPCPolicy, OraclePolicy

_HOMES = {
    "PRESETS": "tradyn_agent.configs",
    "MPCPolicy": "tradyn_agent.planning.policy",
    "OraclePolicy": "tradyn_agent.planning.policy",
    "PlannerConfig": "tradyn_agent.configs",
    "TradynModel": "tradyn_agent.model.network",
    "collect_calibration": "tradyn_agent.planning.calibration",
    "load_model": "tradyn_agent.model.pretrained",
    "load_pretrained": "tradyn_agent.model.pretrained",
    "default_threads": "tradyn_agent.infra.runtime",
    "set_threads": "tradyn_agent.infra.runtime",
}
"""Each public name and the module it comes from."""

__all__ = [
    "PRESETS",
    "MPCPolicy",
    "OraclePolicy",
    "PlannerConfig",
    "TradynModel",
    "collect_calibration",
    "load_model",
    "load_pretrained",
    "default_threads",
    "set_threads",
]
__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
