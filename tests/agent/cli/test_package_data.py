"""The benchmark data in tradyn_env/data is what tradyn package-data makes from the repository now."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tradyn_agent.cli.package_data import PUBLISHED_SWEEPS, published_data, reference_returns
from tradyn_env.published import load_published, load_references, reward_weights

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.slow
def test_reference_returns_are_reproducible():
    data = load_references()
    assert data["weights"] == reward_weights()  # made with the env's default terminal weights
    assert sorted(data["sets"]) == ["test/0", "tuning/0"]
    for name, refs in data["sets"].items():
        split, seed = name.split("/")
        returns, _ = reference_returns(split, int(seed), "random")
        np.testing.assert_array_equal(returns, refs["random"])
        assert np.mean(refs["oracle"]) > np.mean(refs["random"])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the command ran (--threads 1)
    try:
        returns, _ = reference_returns("test", 0, "oracle")
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_array_equal(returns, data["sets"]["test/0"]["oracle"])


def test_the_published_table_data_is_made_from_the_shipped_sweep_results():
    made = published_data([ROOT / p for p in PUBLISHED_SWEEPS], ROOT / "docs/benchmarks.md")
    shipped = load_published()
    assert (
        json.loads(json.dumps(made["task_set"])) == shipped["task_set"] == {"split": "test", "seed": 0, "n_tasks": 150}
    )
    assert made["provenance"]["docs_line"] == shipped["provenance"]["docs_line"]
    assert [a["name"] for a in made["agents"]] == [a["name"] for a in shipped["agents"]]
    for a, b in zip(made["agents"], shipped["agents"], strict=True):
        assert a["success"] == b["success"] and a["energy"] == b["energy"], a["name"]
        assert np.allclose(a["returns"], b["returns"]) and a["cells"] == b["cells"], a["name"]


def test_a_page_that_is_not_the_sweeps_is_refused(tmp_path):
    page = (ROOT / "docs/benchmarks.md").read_text()
    stale = tmp_path / "stale.md"
    stale.write_text(page.replace("| sac | 3 | 100,000 | 31.0 min |", "| sac | 3 | 100,000 | 99.9 min |", 1))
    with pytest.raises(ValueError, match="row 'sac' has the cells .*write the page from this sweep first"):
        published_data([ROOT / p for p in PUBLISHED_SWEEPS], stale)
    missing = tmp_path / "missing.md"
    missing.write_text("\n".join(line for line in page.splitlines() if not line.startswith("| td3 |")))
    with pytest.raises(ValueError, match=r"no rows for the agents \['td3'\]"):
        published_data([ROOT / p for p in PUBLISHED_SWEEPS], missing)
