import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from tradyn_agent.infra import plots  # noqa: E402


def test_importing_plots_keeps_the_callers_backend():
    code = "import matplotlib; matplotlib.use('svg'); import tradyn_agent.infra.plots; print(matplotlib.get_backend())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "svg"


def test_wilson_interval_brackets_the_rate():
    low, high = plots.wilson_interval(np.array([0, 5, 10]), 10)
    assert low[0] == pytest.approx(0, abs=1e-12) and 0 < high[0] < 0.35
    assert low[1] < 0.5 < high[1] and high[2] == pytest.approx(1)


def test_noise_and_prediction_figures_are_written(tmp_path):
    summary = {"action": {"0.1": {"+T-C": 0.8, "+T+C": 0.9, "mean_energy_+T+C": 1.0}}}
    plots.plot_noise(summary, tmp_path / "noise.png", n_tasks=30, caption="30 tasks")
    rng = np.random.default_rng(0)
    curves = {"+T+C": {k: np.abs(rng.normal(size=(5, 20))) for k in ("position_m", "velocity_mps", "angle_deg")}}
    plots.plot_prediction(curves, tmp_path / "prediction.png", caption="5 tasks")
    assert (tmp_path / "noise.png").stat().st_size > 1000 and (tmp_path / "prediction.png").stat().st_size > 1000
