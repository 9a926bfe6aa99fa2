"""The documentation builds, and its Python snippets run as printed.

Every ```python block of the README and of the pages below is meant to run; signatures and
formulas use ```text fences.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


def python_blocks(path: Path, containing: str = "") -> list[str]:
    """The ```python fenced blocks of a markdown file that contain ``containing``."""
    return [b for b in FENCE.findall(path.read_text()) if containing in b]


def run_python(code: str, cwd: Path, timeout: int) -> subprocess.CompletedProcess:
    script = cwd / "snippet.py"
    script.write_text(code)
    return subprocess.run(
        [sys.executable, str(script)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )


def test_mkdocs_build_strict(tmp_path):
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (extra [docs])")
    site = tmp_path / "site"
    res = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    env_page = (site / "env" / "index.html").read_text()
    assert 'id="observation-space"' in env_page
    assert not (site / "make_figures.py").exists()


@pytest.mark.slow
def test_readme_snippet_runs(tmp_path):
    blocks = python_blocks(ROOT / "README.md", "MPCPolicy")
    assert blocks, "README.md has no python block using MPCPolicy"
    for i, code in enumerate(blocks):
        res = run_python(code, tmp_path, timeout=180)
        assert res.returncode == 0, f"README block {i} failed:\n{code}\n{res.stderr}"
        assert "final distance" in res.stdout


@pytest.mark.slow
@pytest.mark.parametrize("page", ["index.md", "env.md", "terrains.md", "agent.md"])
def test_page_snippets_run(page, tmp_path):
    """The python blocks of a page, run in order as one script (later blocks reuse earlier names)."""
    blocks = python_blocks(ROOT / "docs" / page)
    assert blocks, f"docs/{page} has no python blocks"
    res = run_python("\n\n".join(blocks), tmp_path, timeout=300)
    assert res.returncode == 0, f"docs/{page} snippets failed:\n{res.stderr}"


@pytest.mark.slow
def test_benchmark_your_agent_page_runs_with_sb3_ppo_at_a_tiny_budget(tmp_path):
    """Its heuristic and its SB3 PPO block, in order; PPO at one rollout (the page's 50,000 steps cut)."""
    pytest.importorskip("stable_baselines3")
    blocks = python_blocks(ROOT / "docs" / "benchmark-your-agent.md")
    code = "\n\n".join(blocks)
    assert "TIMESTEPS = 50_000" in code
    res = run_python(code.replace("TIMESTEPS = 50_000", "TIMESTEPS = 64"), tmp_path, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "| **heuristic** | 1 |" in res.stdout and "| **ppo (mine)** | 1 |" in res.stdout
    assert "normalised score:" in res.stdout and "success@1cm: iqm" in res.stdout
