import os

import pytest
import torch

from tradyn_agent.infra.runtime import THREAD_KINDS, available_cores, default_threads, resolve_device, set_threads


def test_default_threads_per_kind(monkeypatch):
    cores = available_cores()
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert default_threads("single") == default_threads("batched") == default_threads("training") == cores  # idle
    monkeypatch.setattr(os, "getloadavg", lambda: (cores + 3.0, 0.0, 0.0))
    assert default_threads("single") == default_threads("batched") == default_threads("training") == 1  # busy
    monkeypatch.setattr(os, "getloadavg", lambda: (1.2, 0.0, 0.0))
    assert default_threads("training") == max(1, cores - 1)
    with pytest.raises(ValueError, match="kind must be one of"):
        default_threads("planning")
    assert set(THREAD_KINDS) == {"single", "batched", "training"}


def test_set_threads_uses_the_default_unless_told(monkeypatch):
    monkeypatch.setattr(os, "getloadavg", lambda: (available_cores() + 1.0, 0.0, 0.0))
    assert set_threads(None, "single") == 1 and torch.get_num_threads() == 1
    assert set_threads(2, "single") == 2 and torch.get_num_threads() == 2
    with pytest.raises(ValueError, match="positive integer, got 0"):
        set_threads(0, "training")


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="torch device"):
        resolve_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="'cuda:1' is not available"):
            resolve_device("cuda:1")


def test_bf16_on_a_cpu_without_bf16_units_warns(monkeypatch):
    import warnings

    import tradyn_env
    from tradyn_agent.infra import runtime
    from tradyn_agent.model.pretrained import load_model
    from tradyn_agent.planning.policy import MPCPolicy

    assert isinstance(runtime.native_bf16_cpu(), bool)
    model = load_model("tradyn")
    monkeypatch.setattr(runtime, "native_bf16_cpu", lambda: False)
    with pytest.warns(UserWarning, match=r"MPCPolicy\(bf16=True\): this CPU has no bfloat16 matrix units"):
        MPCPolicy(model, tradyn_env.builtin_terrain(0), bf16=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MPCPolicy(model, tradyn_env.builtin_terrain(0))  # float32: nothing to say
        runtime.warn_if_slow_bf16("meta", "on another device", "-")  # only CPUs are checked
    monkeypatch.setattr(runtime, "native_bf16_cpu", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MPCPolicy(model, tradyn_env.builtin_terrain(0), bf16=True)
