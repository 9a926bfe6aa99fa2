"""What every clone carries: no training checkpoints, and results only where the sweeps ship them."""

from __future__ import annotations

import subprocess
from pathlib import Path, PurePosixPath

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT_SUFFIXES = {".pt", ".pth", ".ckpt"}
RESULTS_HOME = PurePosixPath("benchmarks/sweeps/results")


def tracked_files() -> list[PurePosixPath]:
    res = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip("not a git checkout")
    return [PurePosixPath(line) for line in res.stdout.splitlines()]


def test_no_training_checkpoint_is_tracked():
    checkpoints = [str(p) for p in tracked_files() if p.suffix in CHECKPOINT_SUFFIXES]
    assert not checkpoints, f"training checkpoints are tracked (ship model.safetensors instead): {checkpoints[:10]}"


def test_results_folders_lie_only_where_the_sweeps_ship_them():
    stray = [
        str(p)
        for p in tracked_files()
        if any(part.startswith("results") for part in p.parts[:-1]) and not p.is_relative_to(RESULTS_HOME)
    ]
    assert not stray, f"tracked results outside {RESULTS_HOME}/: {stray[:10]}"
