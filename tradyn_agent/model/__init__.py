"""The TRADYN dynamics model: the network (:mod:`.network`), its terrain lookup (:mod:`.lookup`),
its file format (:mod:`.modelfile`) and the shipped models (:mod:`.pretrained`)."""

from __future__ import annotations

from tradyn_agent.infra.lazy import lazy_exports

_NETWORK = "tradyn_agent.model.network"
_HOMES = {
    **dict.fromkeys(
        [
            "STATE_DIM",
            "TAU_DIM",
            "ACTION_DIM",
            "OBS_DIM",
            "PALETTE_EMBED_MAX",
            "ACTION_GATE_BYTES",
            "STATIC_GATE_BYTES",
            "ROW_BLOCK",
            "ModelConfig",
            "MonotoneVarianceHead",
            "TradynModel",
            "interpolate_weights",
            "gaussian_nll",
            "kl_diag",
        ],
        _NETWORK,
    ),  # fmt: skip
    "TerrainTable": "tradyn_agent.model.lookup",
    **dict.fromkeys(
        ["PRETRAINED", "load_model", "load_pretrained", "read_model_header"], "tradyn_agent.model.pretrained"
    ),
}
__all__ = sorted(_HOMES)
__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
