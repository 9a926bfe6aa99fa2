"""scripts/write_results.py: the results page's tables from planning and prediction summaries,
with one model seed and with several."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from tradyn_agent.evaluation.protocols import make_tasks, summarize_planning
from tradyn_agent.planning.optimizer import PRESETS

ROOT = Path(__file__).resolve().parents[1]
PROV = {
    "commit": "0123456789abcdef",
    "date": "2026-12-24",
    "machine": "2-core CPU (test)",
    "models": {"tradyn": {"fingerprint": "f-lookup", "origin": "recipe tradyn"}},
    "evaluated": ["tradyn"],
}


@pytest.fixture(scope="module")
def write_results():
    spec = importlib.util.spec_from_file_location("write_results", ROOT / "scripts" / "write_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _planning_folder(folder: Path, seeds: int, n: int = 30) -> Path:
    """A ``tradyn evaluate planning`` output folder of synthetic runs: +T+C with ``seeds`` models, and the oracle."""
    rng = np.random.default_rng(seeds)
    results = {}
    (folder / "runs").mkdir(parents=True)
    for variant, count in (("+T+C", seeds), ("oracle", 1)):
        for i in range(count):
            results[(variant, i)] = {
                "final_distance": np.where(rng.random(n) < 0.9, 0.01, 0.2),
                "energy": rng.uniform(0.2, 1.5, n),
                "returns": rng.normal(9.0, 1.0, n),
                "positions": rng.uniform(0, 1, (n, 51, 2)),
                "seconds": 10.0,
                "evaluations_per_step": 5.0,
            }
            config = {"preset": dataclasses.asdict(PRESETS["fast"])}
            if variant != "oracle":
                config |= {"model": "f-lookup", "bf16": False}
            np.savez(folder / "runs" / f"{variant}_seed{i}.npz", config=np.array(json.dumps(config)))
    summarize_planning(results, folder, make_tasks(n, seed=0))
    return folder


def test_planning_section_with_one_seed(write_results, tmp_path):
    text = write_results.planning_section(_planning_folder(tmp_path, 1), PROV)
    assert "`tradyn` (recipe tradyn)" in text and "preset `fast`" in text
    assert "Per model seed" not in text and "bootstrap 95 % interval over tasks " in text


def test_planning_section_with_model_seeds(write_results, tmp_path):
    folder = _planning_folder(tmp_path, 3)
    summary = json.loads((folder / "planning.json").read_text())
    text = write_results.planning_section(folder, PROV)
    rows = [line for line in text.splitlines() if line.startswith("| +T+C | ")]
    assert len(rows) == 1 + 3 + 1  # the pooled row, one per seed, the energy comparison's row
    pooled = summary["variants"]["+T+C"]
    assert f"| {pooled['runs']} |" in rows[0] and pooled["runs"] == 90
    for seed, row in enumerate(rows[1:4]):
        assert row.startswith(f"| +T+C | {seed} | {pooled['per_seed'][seed]['failures']['10cm']} |")
    assert "interval over tasks and model seeds" in text and "Per model seed, on the tasks it and the oracle" in text


def test_prediction_section_shows_the_seeds_range(write_results, tmp_path):
    summary = {
        "+T+C": {"position_m_at_50": 0.02, "seeds": 3, "range_over_seeds": {"position_m_at_50": [0.015, 0.025]}},
        "-T-C": {"position_m_at_50": 0.05, "seeds": 3, "range_over_seeds": {"position_m_at_50": [0.04, 0.06]}},
        "provenance": {"tasks": {"split": "test", "seed": 0, "n_tasks": 150}},
    }
    (tmp_path / "prediction.json").write_text(json.dumps(summary))
    text = write_results.prediction_section(tmp_path, PROV)
    assert "mean over 3 model seeds, their range in brackets" in text
    assert "| +T+C | 0.020 (0.015-0.025) |" in text and "| -T-C | 0.050 (0.040-0.060) |" in text
