"""The planner's plans against those recorded with the rollout before the speed-ups of issue 34.

``data/fast_plans_211291d.npz`` holds the plans of :func:`fast_plans` with
``TradynModel.predict_normalised`` as of commit 211291d, recorded on the CPU and torch that it
names (regenerate: ``python tests/agent/test_plans.py COMMIT`` in a checkout).
"""

import platform
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import shipped

from tradyn_agent import MPCPolicy
from tradyn_agent.infra.provenance import machine_description
from tradyn_agent.infra.runtime import native_bf16_cpu
from tradyn_env.tasks import make_env, make_tasks

FIXTURE = Path(__file__).parent / "data" / "fast_plans_211291d.npz"


def machine() -> str:
    """What the bits of a plan depend on: the CPU and its vector and bf16 units (the kernels
    torch picks), and torch."""
    units = f"{torch.backends.cpu.get_cpu_capability()}, bf16 units: {native_bf16_cpu()}"
    return f"{machine_description()}, {platform.machine()}, {units}, torch {torch.__version__}"


@pytest.fixture(scope="module")
def recorded():
    rec = np.load(FIXTURE)
    if str(rec["machine"]) != machine():
        pytest.skip(f"the recorded bits are those of {rec['machine']}, not of this machine")
    return rec


def fast_plans(bf16: bool, model=None, steps: int = 3) -> dict[str, np.ndarray]:
    """Executed actions (steps, 2, 2) and plan means (steps, 2, 30, 2) of ``fast`` on the first two
    tuning tasks (calibrated, online calibration, seed 0): 512 rollouts per call, two row blocks."""
    tasks = make_tasks(2, seed=0, split="tuning")
    env = make_env(2)
    obs, _ = env.reset(seed=tasks.env_seed, options=tasks.options())
    policy = MPCPolicy.from_pretrained(env, model or shipped("tradyn"), bf16=bf16, seed=0)
    policy.calibrate(*tasks.calibration)
    actions, means = [], []
    for _ in range(steps):
        a, _ = policy.predict(obs)
        actions.append(a)
        means.append(np.stack([p.numpy() for p in policy._plans]))  # the warm starts: whole plans
        obs, *_ = env.step(a)
    return {"actions": np.stack(actions), "means": np.stack(means)}


def test_float32_plans_are_bit_equal_to_the_recorded_ones(recorded):
    got = fast_plans(bf16=False)
    np.testing.assert_array_equal(got["actions"], recorded["float32_actions"])
    np.testing.assert_array_equal(got["means"], recorded["float32_means"])


def test_bf16_plans_stay_near_the_recorded_bf16_plans(recorded):
    # bf16 now computes the n gate's tanh as 2 sigmoid(2x) - 1 (rounding ~1e-7, far below the
    # bf16 products'); over three replanning steps the plans stay within 0.01 of the recorded ones.
    got = fast_plans(bf16=True)
    np.testing.assert_allclose(got["actions"], recorded["bf16_actions"], atol=0.01)
    np.testing.assert_allclose(got["means"], recorded["bf16_means"], atol=0.01)


if __name__ == "__main__":  # record the fixture with the rollout of the commit given
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
    from bench_planning_step import baseline_class

    torch.set_num_threads(1)
    model = shipped("tradyn")
    model.__class__ = baseline_class(sys.argv[1])
    plans = {f"{k}_{q}": v for k in ("float32", "bf16") for q, v in fast_plans(k == "bf16", model).items()}
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez(FIXTURE, machine=np.array(machine()), **plans)
