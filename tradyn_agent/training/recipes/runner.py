"""Run a recipe end to end from nothing, resumably, and write the model with its provenance.

Run folder layout (``out``)::

    recipe.toml              the recipe's bytes (its sha256 names the run with the seed)
    run.json                 recipe name, sha256, seed, and each finished stage
    data/<dataset>.npz       generated datasets
    stages/<stage>/          a training stage's run folder (see tradyn_agent.training.train.Trainer)
    stages/<stage>.safetensors  an interpolation stage's weights
    model.safetensors        the recipe's model, with provenance in its header

A killed run resumes where it stopped: finished datasets and stages are kept, an unfinished
training stage continues from its last checkpoint (same batches and random draws). A folder made by
another recipe or seed is refused.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from tradyn_agent.infra.files import write_text
from tradyn_agent.infra.provenance import git_commit, package_version
from tradyn_agent.model.network import TradynModel, interpolate_weights
from tradyn_agent.training.data import Dataset, generate_dataset, load_dataset, save_dataset
from tradyn_agent.training.recipes.spec import InterpolateStage, Recipe, TrainStage, load_recipe
from tradyn_agent.training.train import Trainer, validation_errors


def run_recipe(
    recipe: str | Path | Recipe,
    out: str | Path,
    seed: int | None = None,
    progress: bool = True,
    device: str = "cpu",
) -> Path:
    """Train the model of ``recipe`` (a shipped name, a TOML file or a parsed :class:`Recipe`).

    Args:
        recipe: the recipe.
        out: the run folder (created; an existing run of the same recipe and seed is resumed).
        seed: run seed (default: the recipe's); seeds the datasets (unless a dataset fixes its
            own) and every training stage.
        progress: a progress bar per stage.
        device: torch device of the training stages.

    Returns:
        The path of ``out/model.safetensors``, whose header holds the provenance
        (:func:`provenance`).
    """
    rec = recipe if isinstance(recipe, Recipe) else load_recipe(recipe)
    run_seed = rec.seed if seed is None else seed
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or run_seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {run_seed!r}")
    out = Path(out).resolve()
    state = _open_run(rec, out, run_seed)
    _record_invocation(out, state)
    datasets: dict[str, Dataset] = {}
    outputs: dict[str, Path] = {}
    for stage in rec.stages:
        recorded = state["stages"].get(stage.name)
        if recorded and (out / recorded["output"]).is_file():  # finished by an earlier invocation
            outputs[stage.name] = out / recorded["output"]
            continue
        if isinstance(stage, TrainStage):
            data_path = _dataset(rec, stage.data, out, run_seed, state, progress, datasets)
            outputs[stage.name] = _train_stage(
                rec, stage, out, run_seed, data_path, datasets, outputs, progress, device
            )
        else:
            outputs[stage.name] = _interpolate_stage(stage, out, outputs)
        state["stages"][stage.name] = {"output": str(outputs[stage.name].relative_to(out))}
        _write_state(out, state)
    for name in rec.datasets:  # every dataset enters the fingerprint, also one no stage used
        _dataset(rec, name, out, run_seed, state, progress, datasets)
    final = TradynModel.load(outputs[rec.output])
    metadata = provenance(rec, run_seed, final, datasets, state.get("invocations", []))
    return final.save(out / "model.safetensors", metadata=metadata)


def _invocation() -> dict[str, str]:
    return {
        "git_commit": git_commit() or "unknown",
        "tradyn_version": package_version(),
        "torch_threads": str(torch.get_num_threads()),
    }


def _record_invocation(out: Path, state: dict) -> None:
    """Append this process's code version and thread count to ``run.json`` when they differ from
    the last invocation's: a run resumed under other code says so in its model's provenance."""
    runs = state.setdefault("invocations", [])
    now = _invocation()
    if not runs or runs[-1] != now:
        runs.append(now)
        _write_state(out, state)


def provenance(
    rec: Recipe,
    seed: int,
    model: TradynModel,
    datasets: dict[str, Dataset],
    invocations: Sequence[Mapping[str, str]] = (),
) -> dict[str, str]:
    """Header entries of a recipe's model: recipe name and sha256, seed, versions, steps, data
    fingerprint and validation errors (m) on the first dataset's validation split.

    ``invocations``: the code version and thread count of each process that ran part of the run,
    in order (``run.json``); ``git_commit``, ``tradyn_version`` and ``torch_threads`` are the
    first's, or space-separated lists of all distinct values when they changed between resumes.
    """
    runs = list(invocations) or [_invocation()]

    def values(key: str) -> str:
        return " ".join(dict.fromkeys(r[key] for r in runs))

    errors = validation_errors(model, datasets[next(iter(rec.datasets))])
    return {
        "recipe": rec.name,
        "recipe_sha256": rec.sha256,
        "seed": str(seed),
        "tradyn_version": values("tradyn_version"),
        "git_commit": values("git_commit"),
        "train_steps": str(rec.train_steps()),
        "data_fingerprint": data_fingerprint([datasets[n] for n in rec.datasets]),
        "val_pos_err_calibrated_m": f"{errors['pos_err_calibrated']:.6f}",
        "val_pos_err_uncalibrated_m": f"{errors['pos_err_uncalibrated']:.6f}",
        "torch_threads": values("torch_threads"),
    }


def data_fingerprint(datasets: list[Dataset]) -> str:
    """SHA-256 of the datasets' arrays (train and val, in order): equal data, equal fingerprint."""
    digest = hashlib.sha256()
    for ds in datasets:
        for split in (ds.train, ds.val):
            for arr in (split.obs, split.actions, split.params, split.terrain):
                digest.update(str(arr.dtype).encode() + str(arr.shape).encode())
                digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


def _open_run(rec: Recipe, out: Path, seed: int) -> dict:
    """Create the run folder, or check that it holds a run of the same recipe and seed."""
    state_path = out / "run.json"
    if state_path.exists():
        state = json.loads(state_path.read_text())
        if state.get("recipe_sha256") != rec.sha256 or state.get("seed") != seed:
            raise ValueError(
                f"{out} holds a run of recipe {state.get('recipe')!r} (sha256 {str(state.get('recipe_sha256'))[:12]}) "
                f"with seed {state.get('seed')}, not {rec.name!r} (sha256 {rec.sha256[:12]}) with seed {seed}; "
                "choose another output folder"
            )
        return state
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty and holds no recipe run; choose another output folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / "recipe.toml").write_bytes(rec.text)
    state = {"recipe": rec.name, "recipe_sha256": rec.sha256, "seed": seed, "datasets": {}, "stages": {}}
    _write_state(out, state)
    return state


def _write_state(out: Path, state: dict) -> None:
    write_text(out / "run.json", json.dumps(state, indent=2) + "\n")


def _dataset(
    rec: Recipe, name: str, out: Path, seed: int, state: dict, progress: bool, cache: dict[str, Dataset]
) -> Path:
    """Generate (once) and cache the dataset ``name``; returns its file.

    A dataset file deleted from a run (e.g. a run folder kept without its data) is generated
    again; if it differs from the one the run recorded, the run stops with a ``ValueError``
    rather than resume training on other data."""
    path = out / "data" / f"{name}.npz"
    if name not in state["datasets"] or not path.is_file():
        data = generate_dataset(rec.data_config(name, seed), progress=progress)
        fingerprint = data_fingerprint([data])
        recorded = state["datasets"].get(name, {}).get("fingerprint")
        if recorded is not None and recorded != fingerprint:
            raise ValueError(
                f"dataset {name!r} of {out} was generated again ({path} is missing) and differs from the "
                f"one the run recorded: fingerprint {fingerprint[:12]}, recorded {recorded[:12]}; "
                "restore the original file or start the run in a new folder"
            )
        cache[name] = data
        save_dataset(data, path)
        state["datasets"][name] = {"file": str(path.relative_to(out)), "fingerprint": fingerprint}
        _write_state(out, state)
    elif name not in cache:
        cache[name] = load_dataset(path)
    return path


def _train_stage(
    rec: Recipe,
    stage: TrainStage,
    out: Path,
    seed: int,
    data_path: Path,
    datasets: dict[str, Dataset],
    outputs: dict[str, Path],
    progress: bool,
    device: str,
) -> Path:
    folder = out / "stages" / stage.name
    init = str(outputs[stage.init_from]) if stage.init_from else ""
    cfg = stage.train_config(data=str(data_path), out=str(folder), seed=seed, init_from=init, device=device)
    trainer = Trainer(cfg, datasets[stage.data])
    trainer.run(resume=trainer.ckpt_path.exists(), progress=progress, desc=f"{rec.name}: {stage.name}")
    if trainer.step < cfg.steps:
        raise RuntimeError(
            f"stage {stage.name!r} stopped at step {trainer.step} of {cfg.steps}; "
            "run the same recipe into the same folder again to resume"
        )
    return folder / f"{stage.weights}.safetensors"


def _interpolate_stage(stage: InterpolateStage, out: Path, outputs: dict[str, Path]) -> Path:
    path = out / "stages" / f"{stage.name}.safetensors"
    mixed = interpolate_weights(
        TradynModel.load(outputs[stage.base]), TradynModel.load(outputs[stage.tuned]), stage.alpha
    )
    return mixed.save(path)
