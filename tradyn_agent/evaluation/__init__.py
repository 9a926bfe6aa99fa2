"""The paper's evaluation protocols (:mod:`.protocols`), model diagnostics (:mod:`.diagnostics`)
and the speed benchmarks of ``tradyn benchmark`` (:mod:`.speed`)."""

from __future__ import annotations

from tradyn_agent.infra.lazy import lazy_exports

_HOMES = dict.fromkeys(
    ["THRESHOLDS_M", "VARIANTS", "PLANNING_VARIANTS", "run_planning", "failure_counts", "compare_energies",
     "ratio_of_means_ci", "model_policy_factory", "oracle_factory", "evaluate_planning", "summarize_planning",
     "prediction_trajectories", "prediction_errors_per_step", "evaluate_prediction", "NOISE_KINDS", "noise_study"],
    "tradyn_agent.evaluation.protocols",
)  # fmt: skip
__all__ = sorted(_HOMES)
__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
