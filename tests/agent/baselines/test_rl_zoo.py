"""rl-zoo3 trains on the env with the shipped hyperparameter file (tiny budget)."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")
CONF = Path(__file__).resolve().parents[3] / "tradyn_agent" / "zoo_hyperparams" / "sac.yml"


@pytest.mark.slow
def test_rl_zoo_trains_sac(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "sac",
        "--env",
        "TerrainUnicycle-v0",
        "--gym-packages",
        "tradyn_env",
    ]
    cmd += ["-conf", str(CONF), "-n", "300", "--log-folder", str(tmp_path), "--seed", "0"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert list(tmp_path.rglob("TerrainUnicycle-v0.zip"))
