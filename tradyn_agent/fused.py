"""The training step's GRU work in few, large operations (the fast path of ``elbo_loss``).

Training feeds every window step the true terrain feature, so the GRU's input gates do not depend
on the recurrence. :func:`window_hidden_states` therefore computes them once for the whole window
and shares them between the multi-step and the single-step predictions (``nn.GRU`` called twice
computes them twice, and for the beta block, which is constant over a window, once per step
instead of once per sequence). The single-step predictions and the reconstruction read the same
true hidden states, so one matrix product gives both their recurrent gates and the decoders'
hidden layers. The multi-step recurrence is :class:`GRUSequence`: a hand-written forward and
backward with one ``(B, H) x (H, 3H)`` product per step each way and the weight gradient as one
product over all steps.

Under bfloat16 autocast the GRU's matrix products run in bfloat16 with weights cast once per call
(as ``nn.GRU`` does under autocast), while gates, hidden states and both decoder layers stay
float32 (as the reference decodes).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.profiler import record_function

from tradyn_agent.model import STATE_DIM, TradynModel


def at_least_float32(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is in a narrower float type, else unchanged (float64 stays float64)."""
    return x if x.dtype in (torch.float32, torch.float64) else x.float()


def _mm(x: torch.Tensor, w: torch.Tensor, low: torch.dtype | None) -> torch.Tensor:
    """``x @ w.T`` in ``low`` precision (None: float32) with a float32 result."""
    if low is None:
        return F.linear(x, w)
    return F.linear(x.to(low), w.to(low)).float()


class GRUSequence(torch.autograd.Function):
    """GRU recurrence over precomputed input gates, with a hand-written backward.

    ``apply(gi, h0, w_hh, b_hn, low)``: input gates ``gi`` (B, N, 3H) float32 (the r and z parts
    of the recurrent bias already added), initial state ``h0`` (B, H) float32, ``w_hh`` (3H, H),
    the n part of the recurrent bias ``b_hn`` (H,), and ``low`` the matrix products' dtype (None =
    float32). Returns the hidden states after each step, (B, N, H) float32. The equations are
    ``nn.GRU``'s: ``n = tanh(gi_n + r * (W_hn h + b_hn))``, ``h' = (1 - z) n + z h``.

    Per step, each direction costs one ``(B, H) x (H, 3H)`` product and a few elementwise ops on
    (B, H) rows written into preallocated time-major buffers; the weight gradient is one product
    over all steps.
    """

    @staticmethod
    def forward(ctx, gi, h0, w_hh, b_hn, low):
        hdim = h0.shape[-1]
        b, n_steps = gi.shape[0], gi.shape[1]
        w_t = (w_hh if low is None else w_hh.to(low)).t()
        hs = h0.new_empty(n_steps + 1, b, hdim)
        rzs = h0.new_empty(n_steps, b, 2 * hdim)
        ns = h0.new_empty(n_steps, b, hdim)
        ghns = h0.new_empty(n_steps, b, hdim)
        hs[0] = h0
        for t in range(n_steps):
            h = hs[t]
            gh = torch.mm(h if low is None else h.to(low), w_t)
            g = gi[:, t]
            torch.sigmoid(torch.add(g[:, : 2 * hdim], gh[:, : 2 * hdim]), out=rzs[t])
            torch.add(gh[:, 2 * hdim :], b_hn, out=ghns[t])
            torch.tanh(torch.addcmul(g[:, 2 * hdim :], rzs[t, :, :hdim], ghns[t]), out=ns[t])
            torch.lerp(ns[t], h, rzs[t, :, hdim:], out=hs[t + 1])
        ctx.save_for_backward(hs, rzs, ns, ghns, w_t)
        ctx.low = low
        return hs[1:].transpose(0, 1)

    @staticmethod
    def backward(ctx, d_hs):
        hs, rzs, ns, ghns, w_t = ctx.saved_tensors
        low = ctx.low
        hdim = hs.shape[-1]
        n_steps = ns.shape[0]
        w = w_t.t()
        d_hs = d_hs.transpose(0, 1)  # time-major, (N, B, H)
        d_gh = hs.new_empty(n_steps, hs.shape[1], 3 * hdim)  # recurrent gates; r, z equal the input's
        d_gin = hs.new_empty(n_steps, hs.shape[1], hdim)  # the n input gate
        dh = torch.zeros_like(hs[0])
        for t in range(n_steps - 1, -1, -1):
            r, z, n = rzs[t, :, :hdim], rzs[t, :, hdim:], ns[t]
            dh = dh + d_hs[t]
            dhz = dh * z
            dn = torch.ops.aten.tanh_backward(dh * (1 - z), n)  # not dh - dhz: it cancels for z near 1
            d_gin[t] = dn
            torch.ops.aten.sigmoid_backward(dh * (hs[t] - n), z, grad_input=d_gh[t, :, hdim : 2 * hdim])
            torch.ops.aten.sigmoid_backward(dn * ghns[t], r, grad_input=d_gh[t, :, :hdim])
            torch.mul(dn, r, out=d_gh[t, :, 2 * hdim :])
            dh = torch.addmm(dhz, d_gh[t], w) if low is None else dhz + torch.mm(d_gh[t].to(low), w)
        flat_gh = d_gh.reshape(-1, 3 * hdim)
        flat_h = hs[:-1].reshape(-1, hdim)
        if low is None:
            d_w = flat_gh.t() @ flat_h
        else:
            d_w = (flat_gh.to(low).t() @ flat_h.to(low)).float()
        d_gi = torch.cat([d_gh[..., : 2 * hdim], d_gin], -1).transpose(0, 1)
        return d_gi, dh, d_w, d_gh[..., 2 * hdim :].sum((0, 1)), None


def window_hidden_states(
    model: TradynModel, obs: torch.Tensor, u: torch.Tensor, e_beta: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoder hidden layers (before ReLU) of the multi-step, single-step and reconstruction terms.

    Args:
        obs: (B, N+1, 8) target window; u: (B, N, 2); e_beta: (B, E) embedded beta.

    Returns:
        ``(pred, recon)``: (B, 2N, 2E), whose steps ``[:N]`` predict ``obs[:, 1:]`` multi-step and
        ``[N:]`` single-step, and (B, N+1, 2E) reconstructing ``obs``. Columns ``[:E]`` feed the
        mean decoder's output layer, ``[E:]`` the variance decoder's. At least float32.
    """
    c = model.config
    hdim, e_dim = c.hidden_dim, c.embed_dim
    dev_type = obs.device.type
    low = torch.get_autocast_dtype(dev_type) if torch.is_autocast_enabled(dev_type) else None
    gru = model.gru
    w_ih, b_ih, w_hh, b_hh = gru.weight_ih_l0, gru.bias_ih_l0, gru.weight_hh_l0, gru.bias_hh_l0
    steps_in = [model.e_u(u)]
    if c.terrain_lookup:
        steps_in.insert(0, model.e_tau(obs[:, :-1, STATE_DIM:]))
    k = len(steps_in) * e_dim
    dec_w = torch.cat([model.d_mean[0].weight, model.d_var[0].weight])
    dec_b = torch.cat([model.d_mean[0].bias, model.d_var[0].bias])
    h_true = model.encode_state(obs)
    with torch.autocast(device_type=dev_type, enabled=False):
        # Input gates of every step, shared by both predictions: the beta block once per sequence,
        # the r and z parts of the recurrent bias joined (its n part is scaled by r).
        b_rz = torch.cat([b_hh[: 2 * hdim], torch.zeros_like(b_hh[2 * hdim :])])
        with record_function("tradyn::gru_input_gates"):
            gi = _mm(torch.cat(steps_in, -1), w_ih[:, :k], low) + (
                _mm(e_beta, w_ih[:, k:], low) + b_ih + b_rz
            ).unsqueeze(1)
        h0 = at_least_float32(h_true)
        # Single-step recurrent gates from the true hidden states; with the decoders' hidden layers
        # in one product when no autocast dtype separates them (the decoders run in float32, as
        # in the reference: bf16 hidden layers trained to larger position errors).
        b_gh = b_hh - b_rz
        with record_function("tradyn::gru_single_step"):
            if low is None:
                # Split (not sliced) so that the backward joins the gradients in one copy.
                gh, recon = F.linear(h0, torch.cat([w_hh, dec_w]), torch.cat([b_gh, dec_b])).split(
                    [3 * hdim, 2 * e_dim], -1
                )
            else:
                gh = F.linear(h_true.to(low), w_hh.to(low), b_gh.to(low))
                recon = F.linear(h0, dec_w, dec_b)
            gh = gh[:, :-1]
            gi_rz, gi_n = gi.split([2 * hdim, hdim], -1)
            gh_rz, gh_n = gh.split([2 * hdim, hdim], -1)
            r, z = torch.sigmoid(gi_rz + gh_rz).split([hdim, hdim], -1)
            n = torch.tanh(torch.addcmul(gi_n, r, at_least_float32(gh_n)))
            single_h = torch.lerp(n, h0[:, :-1], z)
        with record_function("tradyn::gru_recurrence"):
            multi_h = GRUSequence.apply(gi, h0[:, 0], w_hh, b_hh[2 * hdim :], low)
        with record_function("tradyn::decoders"):
            both = torch.cat([multi_h, single_h], 1)
            dec = F.linear(both, dec_w, dec_b)
    return dec, recon


def decode_hidden(model: TradynModel, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoders' output layers on hidden layers from :func:`window_hidden_states`.

    Returns normalised ``(mean, var)``, each (..., 5), as :meth:`TradynModel.decode`. Both output
    layers are one product with a block-diagonal weight, so the (..., 2E) input is read once.
    """
    d_m2, d_v2 = model.d_mean[2], model.d_var[2]
    with torch.autocast(device_type=hidden.device.type, enabled=False), record_function("tradyn::decoders"):
        out = F.linear(
            torch.relu(hidden),
            torch.block_diag(d_m2.weight, d_v2.weight),
            torch.cat([d_m2.bias, d_v2.bias]),
        )
        mean, pre_var = out.split([d_m2.out_features, d_v2.out_features], -1)
        return mean, F.softplus(pre_var) + model.config.var_floor
