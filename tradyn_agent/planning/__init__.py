"""Model-predictive control: the CEM / iCEM optimiser (:mod:`.optimizer`), planning costs
(:mod:`.costs`), access to the env's terrain and robot (:mod:`.envaccess`), calibration
transitions (:mod:`.calibration`) and the policies (:mod:`.policy`)."""

from __future__ import annotations

from tradyn_agent.infra.lazy import lazy_exports

_HOMES = {
    **dict.fromkeys(["PRESETS", "PlannerConfig", "get_preset"], "tradyn_agent.configs"),
    **dict.fromkeys(
        [
            "Objective",
            "colored_candidates",
            "planning_cost",
            "throttle_energy",
            "zscore",
            "PlanResult",
            "optimize",
            "shift_warm_start",
        ],
        "tradyn_agent.planning.optimizer",
    ),  # fmt: skip
    **dict.fromkeys(
        ["Cost", "PaperCost", "RewardCost", "resolve_cost", "cost_name", "evaluate_cost"], "tradyn_agent.planning.costs"
    ),
    "collect_calibration": "tradyn_agent.planning.calibration",
    **dict.fromkeys(["MPCPolicy", "OraclePolicy"], "tradyn_agent.planning.policy"),
}
__all__ = sorted(_HOMES)
__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
