"""The scripts in examples/ run end to end with tiny budgets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).parents[1] / "examples"


@pytest.mark.slow
def test_sb3_vs_mpc_runs():
    pytest.importorskip("stable_baselines3")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "sb3_vs_mpc.py"), "--timesteps", "200", "--episodes", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith("trained SAC for 200 env steps")
    assert [line.split()[0] for line in lines[2:]] == ["sac", "mpc", "random"]
