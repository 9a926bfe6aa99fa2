from unittest import mock

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.utils._python_dispatch import TorchDispatchMode

from tradyn_agent.infra import bf16, runtime
from tradyn_agent.model.pretrained import load_model
from tradyn_agent.training.data import sample_batch
from tradyn_agent.training.train import TrainConfig, Trainer, batch_to_torch, elbo_loss

PRODUCTS = {"aten.mm.default", "aten.addmm.default", "aten.linear.default", "aten.bmm.default"}


class ProductDtypes(TorchDispatchMode):
    """Records the operand dtypes of every matrix product that reaches it (entered outside the
    mode under test, it sees the products that mode passes on)."""

    def __init__(self):
        super().__init__()
        self.seen: list[tuple[str, torch.dtype]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if str(func) in PRODUCTS:
            self.seen.append((str(func), next(a.dtype for a in args if isinstance(a, torch.Tensor))))
        return func(*args, **(kwargs or {}))


def _operands(seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(64, 200, generator=g).bfloat16()
    w = torch.randn(300, 200, generator=g).bfloat16()
    b = torch.randn(300, generator=g).bfloat16()
    return x, w, b


def _bf16_unit(x: torch.Tensor) -> torch.Tensor:
    """One bf16 unit (last place of the 8-bit significand) at each value of ``x``."""
    return 2.0 ** (torch.floor(torch.log2(x.abs().clamp_min(1e-30))) - 7)


@pytest.mark.parametrize("grad_mode", ["grad", "no_grad", "inference_mode"])
def test_bf16_products_run_as_rounded_float32_products(grad_mode):
    x, w, b = _operands()
    ctx = {"grad": torch.enable_grad, "no_grad": torch.no_grad, "inference_mode": torch.inference_mode}[grad_mode]
    spy = ProductDtypes()
    with ctx(), spy, bf16.Bf16ProductsInFloat32():
        out = F.linear(x, w, b)
        prod = x @ w.T
    assert out.dtype == prod.dtype == torch.bfloat16
    assert spy.seen and all(dtype == torch.float32 for _, dtype in spy.seen), spy.seen
    # Exactly the float32 product of the same values, rounded once.
    assert torch.equal(out, F.linear(x.float(), w.float(), b.float()).bfloat16())
    assert torch.equal(prod, (x.float() @ w.float().T).bfloat16())


def test_bf16_products_match_the_bf16_kernel_up_to_one_unit():
    # The bf16 kernel (oneDNN's or torch's reference one) also accumulates in float32 and rounds
    # once: only the order of accumulation differs, so outputs agree or sit one bf16 unit apart.
    x, w, b = _operands(1)
    native = F.linear(x, w, b).float()
    with bf16.Bf16ProductsInFloat32():
        mine = F.linear(x, w, b).float()
    same = (native == mine).float().mean().item()
    assert same > 0.999, same
    assert torch.all((native - mine).abs() <= _bf16_unit(native))


@pytest.mark.parametrize("k", [1600, 6400])
def test_long_sums_match_the_bf16_kernel(k):
    # Weight gradients sum over batch x steps terms (6,400 at batch 128): the kernel must not
    # round partial sums to bf16 either, or training would see larger errors than emulated.
    g = torch.Generator().manual_seed(k)
    a = torch.randn(64, k, generator=g).bfloat16()
    b = torch.randn(k, 64, generator=g).bfloat16()
    exact = a.double() @ b.double()
    native = (a @ b).double()
    with bf16.Bf16ProductsInFloat32():
        mine = (a @ b).double()
    # Only the order of accumulation differs: at most one bf16 unit apart, same error as a whole.
    assert torch.all((native - mine).abs() <= _bf16_unit(native))
    err = [((x - exact).norm() / exact.norm()).item() for x in (native, mine)]
    assert err[0] == pytest.approx(err[1], rel=0.02), err


def test_other_ops_and_float32_products_are_untouched():
    g = torch.Generator().manual_seed(2)
    a, c = torch.randn(30, 40, generator=g), torch.randn(40, 20, generator=g)
    spy = ProductDtypes()
    with spy, bf16.Bf16ProductsInFloat32():
        f32 = a @ c
        gate = torch.sigmoid(a.bfloat16())
    assert spy.seen == [("aten.mm.default", torch.float32)]
    assert torch.equal(f32, a @ c) and f32.dtype == torch.float32
    assert torch.equal(gate, torch.sigmoid(a.bfloat16())) and gate.dtype == torch.bfloat16


def test_the_products_are_emulated_only_on_cpus_without_bf16_units(monkeypatch):
    monkeypatch.setattr(runtime, "native_bf16_cpu", lambda: False)
    assert bf16.products_in_float32("cpu") and not bf16.products_in_float32("meta")
    with bf16.bf16_products("cpu") as emulated:
        assert emulated
    with bf16.bf16_products("cpu", enabled=False) as emulated:
        assert not emulated
    x, w, b = _operands()
    spy = ProductDtypes()
    with spy, bf16.bf16_autocast("cpu"):
        F.linear(x.float(), w.float(), b.float())  # autocast makes it a bf16 product
    assert spy.seen and all(dtype == torch.float32 for _, dtype in spy.seen)
    monkeypatch.setattr(runtime, "native_bf16_cpu", lambda: True)
    assert not bf16.products_in_float32("cpu")
    spy = ProductDtypes()
    with spy, bf16.bf16_autocast("cpu"):
        F.linear(x.float(), w.float(), b.float())
    assert spy.seen and all(dtype == torch.bfloat16 for _, dtype in spy.seen)


def _loss_and_grad(model, batch, autocast: bool, emulate: bool):
    model.zero_grad()
    with mock.patch.object(bf16, "products_in_float32", lambda _device: emulate):
        with bf16.bf16_products("cpu", enabled=autocast):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                loss, _ = elbo_loss(model, batch, TrainConfig(), torch.Generator().manual_seed(0))
            loss.backward()
    return loss.item(), torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])


def test_training_loss_and_gradients_match_the_bf16_kernels(tiny_dataset):
    # Stated tolerance: loss within 1e-4 and gradients within 1 % (relative norm) of the bf16
    # kernels' (measured: 1e-7-6e-6 and 0.003-0.4 % over three batches of the shipped model), and
    # at most a tenth of float32's distance from them (float32: 0.2-0.5 % and 19-31 %).
    model = load_model("tradyn")
    batch = batch_to_torch(sample_batch(tiny_dataset.train, np.random.default_rng(0), 8), torch.device("cpu"))
    l_native, g_native = _loss_and_grad(model, batch, autocast=True, emulate=False)
    l_emu, g_emu = _loss_and_grad(model, batch, autocast=True, emulate=True)
    l_f32, g_f32 = _loss_and_grad(model, batch, autocast=False, emulate=False)
    loss_err, f32_loss_err = abs(l_emu - l_native) / abs(l_native), abs(l_f32 - l_native) / abs(l_native)
    grad_err = ((g_emu - g_native).norm() / g_native.norm()).item()
    f32_grad_err = ((g_f32 - g_native).norm() / g_native.norm()).item()
    assert loss_err < 1e-4 and loss_err <= f32_loss_err / 10, (loss_err, f32_loss_err)
    assert grad_err < 0.01 and grad_err <= f32_grad_err / 10, (grad_err, f32_grad_err)


def test_trainer_runs_its_bf16_products_in_float32_on_such_a_cpu(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setattr(runtime, "native_bf16_cpu", lambda: False)
    cfg = TrainConfig(out=str(tmp_path), steps=1, batch_size=2, bf16=True, val_every=10, val_size=4)
    spy = ProductDtypes()
    with spy:
        Trainer(cfg, tiny_dataset).run(progress=False)
    dtypes = {dtype for _, dtype in spy.seen}
    assert dtypes == {torch.float32}, dtypes  # forward, backward and validation: no bf16 kernel
