"""tradyn_agent: the TRADYN dynamics model, its training, and MPC planning on TerrainUnicycle-v0.

The names below load their modules (and torch) on first use, so that importing a torch-free
module of the package, such as ``tradyn_agent.cli`` for ``tradyn info``, does not load torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

import tradyn_agent._requirements  # noqa: F401  (first: a clear error where the agent extra is missing)

if TYPE_CHECKING:
    from tradyn_agent.calibration import collect_calibration
    from tradyn_agent.model import TradynModel
    from tradyn_agent.planning import PRESETS, PlannerConfig
    from tradyn_agent.policy import MPCPolicy, OraclePolicy
    from tradyn_agent.pretrained import load_model, load_pretrained

_HOMES = {
    "PRESETS": "tradyn_agent.planning",
    "MPCPolicy": "tradyn_agent.policy",
    "OraclePolicy": "tradyn_agent.policy",
    "PlannerConfig": "tradyn_agent.planning",
    "TradynModel": "tradyn_agent.model",
    "collect_calibration": "tradyn_agent.calibration",
    "load_model": "tradyn_agent.pretrained",
    "load_pretrained": "tradyn_agent.pretrained",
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
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'tradyn_agent' has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOMES[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
