"""The fused training step (tradyn_agent.fused) against the reference step (TrainConfig.fused_step=False)."""

import copy

import pytest
import torch

from tradyn_agent.data import sample_batch
from tradyn_agent.fused import GRUSequence
from tradyn_agent.model import TradynModel
from tradyn_agent.train import TrainConfig, batch_to_torch, elbo_loss


def _loss_and_grad(model, b, fused, bf16=False):
    model.zero_grad(set_to_none=True)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss, terms = elbo_loss(model, b, TrainConfig(fused_step=fused), torch.Generator().manual_seed(0), step=2000)
    loss.backward()
    return terms, torch.cat([p.grad.double().flatten() for p in model.parameters()])


def _rel(a, b):
    return ((a - b).norm() / b.norm()).item()


@pytest.fixture(params=[True, False], ids=["lookup", "no-lookup"])
def setup(request, tiny_dataset, rng):
    torch.manual_seed(0)
    model = TradynModel(terrain_lookup=request.param)
    b = batch_to_torch(sample_batch(tiny_dataset.train, rng, 6, 20, 10), torch.device("cpu"))
    model64 = copy.deepcopy(model).double()
    b64 = {k: v.double() if v.is_floating_point() else v for k, v in b.items()}
    return model, b, model64, b64


def test_gru_sequence_matches_nn_gru_in_float64():
    torch.manual_seed(0)
    b, n, h = 3, 7, 5
    gru = torch.nn.GRU(3 * h, h, batch_first=True).double()
    x = torch.randn(b, n, 3 * h, dtype=torch.float64, requires_grad=True)
    h0 = torch.randn(b, h, dtype=torch.float64, requires_grad=True)
    weights = [gru.weight_ih_l0, gru.weight_hh_l0, gru.bias_ih_l0, gru.bias_hh_l0]
    out, _ = gru(x, h0[None])
    g = torch.randn_like(out)
    ref = torch.autograd.grad((out * g).sum(), [x, h0, *weights])
    w_ih, w_hh, b_ih, b_hh = weights
    b_rz = torch.cat([b_hh[: 2 * h], torch.zeros(h, dtype=torch.float64)])
    hs = GRUSequence.apply(x @ w_ih.t() + b_ih + b_rz, h0, w_hh, b_hh[2 * h :], None)
    torch.testing.assert_close(hs, out, rtol=1e-12, atol=1e-12)
    new = torch.autograd.grad((hs * g).sum(), [x, h0, *weights])
    for a, r in zip(new, ref, strict=True):
        torch.testing.assert_close(a, r, rtol=1e-10, atol=1e-12)


def test_fused_step_equals_reference_in_float64(setup):
    _, _, model64, b64 = setup
    t_ref, g_ref = _loss_and_grad(model64, b64, fused=False)
    t_new, g_new = _loss_and_grad(model64, b64, fused=True)
    for k in ("loss", "nll_multi", "nll_single", "nll_recon"):
        assert t_new[k] == pytest.approx(t_ref[k], rel=1e-12)
    assert _rel(g_new, g_ref) < 1e-10


def test_fused_step_float32_loss_and_gradients(setup):
    # Loss to 1e-5 relative. Gradients: float32 rounding alone puts the reference's gradient about
    # 3e-5 (relative, whole vector) away from float64, so both are compared with the float64 value.
    model, b, model64, b64 = setup
    _, g64 = _loss_and_grad(model64, b64, fused=False)
    t_ref, g_ref = _loss_and_grad(model, b, fused=False)
    t_new, g_new = _loss_and_grad(model, b, fused=True)
    for k in ("loss", "nll_multi", "nll_single", "nll_recon"):
        assert t_new[k] == pytest.approx(t_ref[k], rel=1e-5)
    assert _rel(g_new, g64) < 1e-4
    assert _rel(g_new, g64) < 3 * max(_rel(g_ref, g64), 1e-6)


def test_fused_step_bf16_stays_as_close_as_the_reference(setup):
    # Under bf16 autocast both paths round the matrix products; the fused one keeps gates and h in
    # float32 but rounds the decoders' hidden layers to bf16. Tolerance: loss 1e-4 relative to
    # float64, gradient no further from float64 than twice the bf16 reference's distance.
    model, b, model64, b64 = setup
    t64, g64 = _loss_and_grad(model64, b64, fused=False)
    _, g_ref = _loss_and_grad(model, b, fused=False, bf16=True)
    t_new, g_new = _loss_and_grad(model, b, fused=True, bf16=True)
    assert t_new["loss"] == pytest.approx(t64["loss"], rel=1e-4)
    assert _rel(g_new, g64) < 2 * _rel(g_ref, g64)
    assert _rel(g_new, g64) < 3e-2
