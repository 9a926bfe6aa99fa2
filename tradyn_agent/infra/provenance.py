"""What made a result: the models, the task set, the planner preset and the package version.

Every JSON result the package writes (``planning.json``, ``prediction.json``, ``noise.json``, the
baselines and benchmark JSON) carries a ``"provenance"`` entry from :func:`run_metadata`.

A model loaded with :meth:`TradynModel.load` remembers its file (``model.source``: path, SHA-256
of the file, safetensors metadata); :func:`describe_model` reports that file's hash and, when
the metadata has one, its ``recipe_sha256``. A model built in memory is identified by
:func:`model_fingerprint`, a hash of its config and weights.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tradyn_env

__all__ = [
    "describe_file",
    "describe_model",
    "describe_models",
    "file_sha256",
    "machine_description",
    "model_origin",
    "model_fingerprint",
    "package_version",
    "short_commit",
    "run_metadata",
]


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def model_fingerprint(model: Any) -> str:
    """SHA-256 of a model's config and weights, or of an ensemble's members in order (identifies
    the model a stored run used)."""
    if isinstance(model, (list, tuple)):
        return hashlib.sha256(" ".join(model_fingerprint(m) for m in model).encode()).hexdigest()
    digest = hashlib.sha256(json.dumps(dataclasses.asdict(model.config), sort_keys=True).encode())
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def describe_file(path: str | Path, name: str | None = None) -> dict[str, Any]:
    """``{"name", "file", "sha256"}`` of a model file of any kind (e.g. an SB3 ``.zip``)."""
    path = Path(path)
    return {"name": name or path.stem, "file": str(path), "sha256": file_sha256(path)}


def describe_model(model: Any, name: str | None = None) -> dict[str, Any]:
    """JSON-ready identity of a :class:`TradynModel` (or a list of them: an ensemble).

    Keys: ``name`` (given, else the shipped name or the file's stem, else ``"in-memory"``),
    ``file`` and ``sha256`` of the weights file (None for a model built in memory),
    ``fingerprint`` (:func:`model_fingerprint`), ``terrain_lookup``, and ``recipe_sha256`` when
    the file's metadata records one. An ensemble gives ``{"ensemble": [members...]}``.
    """
    if isinstance(model, (list, tuple)):
        return {"name": name or "ensemble", "ensemble": [describe_model(m) for m in model]}
    source = getattr(model, "source", None) or {}
    path = source.get("path")
    record = {
        "name": name or source.get("name") or (Path(path).stem if path else "in-memory"),
        "file": path,
        "sha256": source.get("sha256"),
        "fingerprint": model_fingerprint(model),
        "terrain_lookup": bool(model.config.terrain_lookup),
    }
    recipe = (source.get("metadata") or {}).get("recipe_sha256")
    if recipe:
        record["recipe_sha256"] = recipe
    return record


def model_origin(metadata: Mapping[str, str]) -> str:
    """A model file's origin for provenance lines, from its metadata (``TradynModel.metadata``):
    ``recipe `tradyn` sha256 fa12400fc2a2, seed 0``, or ``weights without recipe metadata``
    for a file that records none."""
    if "recipe_sha256" in metadata:
        return f"recipe `{metadata.get('recipe', '?')}` sha256 {metadata['recipe_sha256'][:12]}, seed {metadata.get('seed', '?')}"
    return "weights without recipe metadata"


def describe_models(models: Mapping[str, Sequence[Any]] | Sequence[Any]) -> dict[str, list] | list:
    """:func:`describe_model` of each entry of ``{"lookup": [...], "no-lookup": [...]}`` (or of a list)."""
    if isinstance(models, Mapping):
        return {key: [describe_model(m) for m in group] for key, group in models.items()}
    return [describe_model(m) for m in models]


def package_version() -> str:
    """The tradyn version: ``tradyn_env.__version__``, the one the package metadata is built from."""
    return tradyn_env.__version__


def machine_description() -> str:
    """The machine in words for provenance lines, e.g. ``2-core CPU (Intel(R) Xeon(R) ...), no GPU``:
    the CPU count, the CPU model (``/proc/cpuinfo``, else the platform's processor or
    architecture) and the first CUDA device when torch sees one."""
    cpu = platform.processor() or platform.machine() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    try:
        import torch

        gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    except ImportError:  # the env-only install has no torch
        gpu = "no GPU"
    return f"{os.cpu_count()}-core CPU ({cpu}), {gpu}"


def git_commit() -> str | None:
    """The commit of the checkout the package runs from (with ``-dirty`` if it has changes), or None."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def short_commit(commit: str | None = None) -> str:
    """A commit as provenance lines write it: 7 hex digits, ``-dirty`` kept, ``"unknown"`` for
    None; ``commit`` defaults to this checkout's (:func:`git_commit`)."""
    commit = git_commit() if commit is None else commit
    if not commit or commit == "unknown":
        return "unknown"
    sha, dirty, _ = commit.partition("-dirty")
    return sha[:7] + ("-dirty" if dirty else "")


def _preset_record(preset: Any) -> dict[str, Any]:
    from tradyn_agent.configs import get_preset

    return {"name": preset if isinstance(preset, str) else "custom", **dataclasses.asdict(get_preset(preset))}


def run_metadata(
    models: Mapping[str, Sequence[Any]] | Sequence[Any] | None = None,
    taskset: Any = None,
    preset: Any = None,
    **extra: Any,
) -> dict[str, Any]:
    """The ``"provenance"`` entry of a JSON result.

    Args:
        models: TRADYN models as for :func:`describe_models`; entries that are already dicts
            (e.g. :func:`describe_file` of an SB3 model) are kept as they are.
        taskset: a :class:`~tradyn_env.tasks.TaskSet` (its split, seed and task count).
        preset: planner preset name or :class:`~tradyn_agent.planning.optimizer.PlannerConfig`.
        extra: further JSON-ready entries (noise levels, budgets, ...).

    Returns:
        ``{"tradyn_version", "commit", "models", "tasks", "preset", **extra}`` (absent inputs
        are left out).
    """
    out: dict[str, Any] = {"tradyn_version": package_version(), "commit": git_commit()}
    if models is not None:
        if isinstance(models, Mapping):
            out["models"] = {k: [_describe_any(m) for m in group] for k, group in models.items()}
        else:
            out["models"] = [_describe_any(m) for m in models]
    if taskset is not None:
        out["tasks"] = taskset.describe()
    if preset is not None:
        out["preset"] = _preset_record(preset)
    return out | extra


def _describe_any(model: Any) -> dict[str, Any]:
    return dict(model) if isinstance(model, Mapping) else describe_model(model)
