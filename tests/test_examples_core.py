"""Each example runs end to end with a tiny budget."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(
    "script,args",
    [
        ("quickstart.py", ["--out", "{tmp}/q.gif"]),
        ("plan_with_pretrained.py", ["--episodes", "1", "--tiny"]),
        ("custom_terrain.py", ["--tiny"]),
        ("vector_env.py", ["--num-envs", "8", "--steps", "5"]),
        ("plan_with_cost.py", ["--tiny", "--out", "{tmp}/cost"]),
    ],
)
def test_example_runs(script, args, tmp_path):
    cmd = [sys.executable, str(EXAMPLES / script), *[a.format(tmp=tmp_path) for a in args]]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip()
    if script == "quickstart.py":
        assert (tmp_path / "q.gif").stat().st_size > 1000
    if script == "plan_with_cost.py":
        assert [line.split(":")[0] for line in res.stdout.splitlines()] == ["paper", "keep-out"]
        assert all((tmp_path / "cost" / f"{name}.gif").stat().st_size > 1000 for name in ("paper", "keep-out"))
