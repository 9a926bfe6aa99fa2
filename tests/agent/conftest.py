import functools

import numpy as np
import pytest
import torch

from tradyn_agent.model.network import TradynModel
from tradyn_agent.model.pretrained import load_pretrained
from tradyn_agent.planning.optimizer import PlannerConfig
from tradyn_agent.training.data import DataConfig, generate_dataset

TINY_PLANNER = PlannerConfig(
    method="icem", horizon=8, population=16, elites=4, iterations=2, warm_start=True, add_mean=True
)


@pytest.fixture(autouse=True)
def _one_thread():
    # Tests share the machine with other work; one thread keeps timings predictable.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def tiny_dataset():
    return generate_dataset(DataConfig(n_train=40, n_val=12, n_steps=60, seed=3), progress=False)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def perturbed(model: TradynModel, scale: float = 0.02, seed: int = 0) -> TradynModel:
    """A copy of ``model`` with Gaussian noise of std ``scale`` on every weight (a distinct member)."""
    other = TradynModel(**vars(model.config))
    other.load_state_dict(model.state_dict())
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(scale * torch.randn(p.shape, generator=gen))
    return other.eval()


@functools.cache
def shipped(name: str = "tradyn") -> TradynModel:
    """A shipped model, loaded once per test run and shared (tests must not change its weights)."""
    return load_pretrained(name)
