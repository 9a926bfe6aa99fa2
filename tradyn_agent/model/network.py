"""TRADYN: a context-conditional recurrent dynamics model with terrain lookup.

Notation (paper, "Background" and "Method"): state ``x = [px, py, v, cos phi, sin phi]`` (5),
terrain feature ``tau = [r, g, b]`` (3), action ``u`` (2), latent context ``beta`` (16).

- ``e_x``: initial state -> GRU hidden state (tanh output); without terrain lookup it also sees
  the initial terrain feature (the ablation concatenates terrain and robot observation).
- ``e_u``, ``e_tau``, ``e_beta``: embeddings fed to the GRU at every step.
- ``d_x``: Gaussian state decoder (mean, and variance ``softplus + 1e-4``).
- context encoder: transition encoder (18 -> 200 -> 128, ReLU), max aggregation, a mean head and
  a variance head with non-negative weights, so more context never increases the variance.

States are normalised internally (``(x - offset) / scale``); the public API speaks physical
units. Observations passed in are the env's first 8 components ``[x, tau]``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from os import PathLike
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from tradyn_agent.model.lookup import TerrainTable
from tradyn_agent.model.modelfile import FORMAT_NAME, FORMAT_VERSION, RESERVED_KEYS, check_header
from tradyn_env.checks import PositiveInt, check_fields
from tradyn_env.terrain import Terrain

STATE_DIM, TAU_DIM, ACTION_DIM, OBS_DIM = 5, 3, 2, 8
_OFFSET = (0.5, 0.5, 0.0, 0.0, 0.0)
_SCALE = (0.5, 0.5, 5.0, 1.0, 1.0)
PALETTE_EMBED_MAX = 65_536
"""Palettes up to this size (or the batch size) are embedded once per rollout, larger ones per step."""
ACTION_GATE_BYTES = 64 * 2**20
"""Memory for the action gates that :meth:`TradynModel.predict_normalised` precomputes per block of steps."""
STATIC_GATE_BYTES = 64 * 2**20
"""Largest (beta rows x palette) gate table that :meth:`TradynModel.predict_normalised` builds per rollout."""
ROW_BLOCK = 256
"""Rows that :meth:`TradynModel.predict_normalised` rolls out together (larger batches run in
blocks). A multiple of 32 rows, so that each block's elementwise ops meet the same vector lanes as
one block's would: torch computes the end of a contiguous run without vectors, which rounds
differently, so other sizes (e.g. 101) change float32 results in the last bit."""


@dataclass(frozen=True)
class ModelConfig:
    """Constructor arguments of :class:`TradynModel` (saved as JSON next to the weights)."""

    terrain_lookup: bool = True
    """Read the terrain map at predicted positions (True) or only at the given state (ablation)."""
    embed_dim: PositiveInt = 200
    hidden_dim: PositiveInt = 200
    beta_dim: PositiveInt = 16
    code_dim: PositiveInt = 128
    var_floor: float = 1e-4
    """Floor of the state decoder's variance (normalised units)."""
    beta_var_floor: float = 1e-2
    """Floor of the context belief's variance. With a tiny floor both beliefs in
    KL(q(beta|C u D) || q(beta|C)) shrink to it, any difference of their means then costs a lot,
    and training settles on a constant, unused beta; 1e-2 keeps the KL soft enough to learn."""

    def __post_init__(self) -> None:
        if not isinstance(self.terrain_lookup, bool):
            raise TypeError(f"terrain_lookup must be a bool, got {self.terrain_lookup!r}")
        check_fields(self)
        for name in ("var_floor", "beta_var_floor"):
            v = getattr(self, name)
            if not (isinstance(v, float) and v > 0):
                raise ValueError(f"{name} must be a positive float, got {v!r}")


def _mlp(d_in: int, d_hidden: int, d_out: int, out_act: nn.Module | None) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out)]
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class MonotoneVarianceHead(nn.Module):
    """``var = softplus(-(W2+ relu(W1+ z + b1) + b2)) + floor`` with non-negative ``W1+``, ``W2+``.

    With ``z >= 0`` growing element-wise as context is added (max aggregation of ReLU codes), the
    variance can only shrink.
    """

    def __init__(self, d_in: int, d_hidden: int, d_out: int, floor: float) -> None:
        super().__init__()
        self.w1 = nn.Parameter(torch.randn(d_hidden, d_in) * 0.05 - 2.0)
        self.b1 = nn.Parameter(torch.zeros(d_hidden))
        self.w2 = nn.Parameter(torch.randn(d_out, d_hidden) * 0.05 - 2.0)
        self.b2 = nn.Parameter(torch.zeros(d_out))
        self.floor = floor

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = F.relu(F.linear(z, F.softplus(self.w1), self.b1))
        return F.softplus(-F.linear(h, F.softplus(self.w2), self.b2)) + self.floor


def _as_tensor(x, device, name: str, shape_tail: tuple[int, ...], ndim: int) -> torch.Tensor:
    t = (
        torch.as_tensor(x, dtype=torch.float32, device=device)
        if not isinstance(x, torch.Tensor)
        else x.to(device, torch.float32)
    )
    if t.ndim != ndim or tuple(t.shape[-len(shape_tail) :]) != shape_tail:
        raise ValueError(
            f"{name} must have shape {('B',) * (ndim - len(shape_tail)) + shape_tail}, got {tuple(t.shape)}"
        )
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} holds non-finite values")
    return t


@dataclass
class _Gates:
    """The input-gate terms of a rollout that do not depend on the hidden state."""

    static: torch.Tensor
    """(B, 3H): each row's beta-dependent gates with the biases."""
    action: tuple[torch.Tensor, ...]
    """``e_u``'s weights and biases and the GRU's input weights on ``e_u``, in the products' dtype."""
    w_tau: torch.Tensor | None
    features: torch.Tensor | None = None
    """(P, 3) palette colours, embedded per step when there are too many to tabulate."""
    palette: torch.Tensor | None = None
    """(P, 3H) gates of every palette colour."""
    table: torch.Tensor | None = None
    """(G * P, 3H) gates of every (beta, colour) pair."""
    row_base: torch.Tensor | None = None
    """(B,) each row's first entry in ``table``."""

    def rows(self, start: int, stop: int) -> _Gates:
        """The terms of rows ``start:stop``."""
        base = None if self.row_base is None else self.row_base[start:stop]
        return replace(self, static=self.static[start:stop], row_base=base)


class TradynModel(nn.Module):
    """The TRADYN dynamics model (``terrain_lookup=True``) or its no-lookup ablation.

    Example:
        >>> model = TradynModel(terrain_lookup=True)
        >>> mean, var = model.context_belief(np.zeros((2, 0, 8)), np.zeros((2, 0, 2)), np.zeros((2, 0, 8)))
        >>> tuple(mean.shape)
        (2, 16)
    """

    def __init__(self, terrain_lookup: bool = True, **kwargs) -> None:
        super().__init__()
        self.config = ModelConfig(terrain_lookup=terrain_lookup, **kwargs)
        self.metadata: dict[str, str] = {}
        """Provenance read from the model file's header (recipe, seed, version, ...; empty if none)."""
        c = self.config
        x_in = STATE_DIM if c.terrain_lookup else STATE_DIM + TAU_DIM
        self.e_x = _mlp(x_in, c.embed_dim, c.hidden_dim, nn.Tanh())
        self.e_u = _mlp(ACTION_DIM, c.embed_dim, c.embed_dim, nn.ReLU())
        self.e_beta = _mlp(c.beta_dim, c.embed_dim, c.embed_dim, nn.ReLU())
        self.e_tau = _mlp(TAU_DIM, c.embed_dim, c.embed_dim, nn.ReLU()) if c.terrain_lookup else None
        n_inputs = 3 if c.terrain_lookup else 2
        self.gru = nn.GRU(n_inputs * c.embed_dim, c.hidden_dim, batch_first=True)
        self.d_mean = _mlp(c.hidden_dim, c.embed_dim, STATE_DIM, None)
        self.d_var = _mlp(c.hidden_dim, c.embed_dim, STATE_DIM, nn.Softplus())
        transition_dim = 2 * (STATE_DIM + TAU_DIM) + ACTION_DIM
        self.e_trans = _mlp(transition_dim, c.embed_dim, c.code_dim, nn.ReLU())
        self.d_beta_mean = _mlp(c.code_dim, c.embed_dim, c.beta_dim, None)
        self.d_beta_var = MonotoneVarianceHead(c.code_dim, c.embed_dim, c.beta_dim, c.beta_var_floor)
        self.register_buffer("state_offset", torch.tensor(_OFFSET), persistent=False)
        self.register_buffer("state_scale", torch.tensor(_SCALE), persistent=False)

    @property
    def device(self) -> torch.device:
        return self.state_scale.device

    # -- pieces ---------------------------------------------------------------------------------
    def normalise(self, state: torch.Tensor) -> torch.Tensor:
        """Physical state (..., 5) -> normalised."""
        return (state - self.state_offset) / self.state_scale

    def decode(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden state (..., H) -> normalised Gaussian (mean, var), each (..., 5)."""
        return self.d_mean(h), self.d_var(h) + self.config.var_floor

    def encode_state(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations (..., 8) -> GRU hidden state (..., H)."""
        x = self.normalise(obs[..., :STATE_DIM])
        if not self.config.terrain_lookup:
            x = torch.cat([x, obs[..., STATE_DIM:OBS_DIM]], dim=-1)
        return self.e_x(x)

    def transition_codes(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """Per-transition codes (B, K, code) of ``(x, tau, u, x+, tau+)``."""
        feats = torch.cat(
            [
                self.normalise(obs[..., :STATE_DIM]),
                obs[..., STATE_DIM:],
                actions,
                self.normalise(next_obs[..., :STATE_DIM]),
                next_obs[..., STATE_DIM:],
            ],
            dim=-1,
        )
        return self.e_trans(feats)

    @staticmethod
    def aggregate(codes: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Max over transitions of non-negative codes (B, K, D) -> (B, D); empty sets give zeros."""
        if mask is not None:
            codes = codes * mask.unsqueeze(-1).to(codes.dtype)
        if codes.shape[1] == 0:
            return codes.new_zeros(codes.shape[0], codes.shape[2])
        return codes.amax(dim=1).clamp(min=0)

    def belief_from_code(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Aggregated code (B, D) -> Gaussian belief over beta (mean, var), each (B, beta_dim)."""
        return self.d_beta_mean(z), self.d_beta_var(z)

    def gru_input_parts(self) -> tuple[torch.Tensor, ...]:
        """Split ``W_ih`` of the GRU into the blocks acting on (e_tau,) e_u and e_beta."""
        e = self.config.embed_dim
        w = self.gru.weight_ih_l0
        return tuple(w[:, i * e : (i + 1) * e] for i in range(w.shape[1] // e))

    # -- public API -----------------------------------------------------------------------------
    def context_belief(self, obs, actions, next_obs) -> tuple[torch.Tensor, torch.Tensor]:
        """Belief over beta from context transitions.

        Args:
            obs: (B, K, 8) observations ``[px, py, v, cos, sin, r, g, b]``; K may be 0.
            actions: (B, K, 2).
            next_obs: (B, K, 8).

        Returns:
            ``(mean, var)``, each (B, beta_dim) torch tensors.
        """
        dev = self.device
        obs = _as_tensor(obs, dev, "obs", (OBS_DIM,), 3)
        actions = _as_tensor(actions, dev, "actions", (ACTION_DIM,), 3)
        next_obs = _as_tensor(next_obs, dev, "next_obs", (OBS_DIM,), 3)
        if not (obs.shape[:2] == actions.shape[:2] == next_obs.shape[:2]):
            raise ValueError(
                f"context shapes disagree: obs {tuple(obs.shape)}, actions {tuple(actions.shape)}, next_obs {tuple(next_obs.shape)}"
            )
        return self.belief_from_code(self.aggregate(self.transition_codes(obs, actions, next_obs)))

    def rollout(
        self,
        initial_obs,
        actions,
        terrain: Terrain | Sequence[Terrain] | TerrainTable,
        context=None,
        sample: bool = False,
        generator: torch.Generator | None = None,
        map_ids: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Open-loop prediction.

        Args:
            initial_obs: (B, 8) first 8 env observation components.
            actions: (B, T, 2) action sequences.
            terrain: a ``Terrain`` for all items, a sequence of B of them, or a ``TerrainTable``
                with ``map_ids`` (B,).
            context: ``(obs, actions, next_obs)`` as for :meth:`context_belief` (B or 1 leading),
                or None for the empty context.
            sample: draw beta from the belief instead of using its mean.
            generator: torch generator for ``sample``.

        Returns:
            ``(mean, var)`` of the per-step Gaussians over ``[px, py, v, cos phi, sin phi]``,
            each (B, T, 5), physical units.
        """
        dev = self.device
        x0 = _as_tensor(initial_obs, dev, "initial_obs", (OBS_DIM,), 2)
        u = _as_tensor(actions, dev, "actions", (ACTION_DIM,), 3)
        b = x0.shape[0]
        if u.shape[0] != b:
            raise ValueError(f"actions has batch {u.shape[0]} but initial_obs has {b}")
        table, ids = self.terrain_table(terrain, b, map_ids)
        if context is None:
            empty = torch.zeros(b, 0, OBS_DIM, device=dev)
            context = (empty, torch.zeros(b, 0, ACTION_DIM, device=dev), empty)
        if not (isinstance(context, (tuple, list)) and len(context) == 3):
            raise TypeError("context must be a tuple (obs, actions, next_obs) or None")
        mean_b, var_b = self.context_belief(*context)
        if mean_b.shape[0] not in (1, b):
            raise ValueError(f"context has batch {mean_b.shape[0]}; expected 1 or {b}")
        beta = mean_b
        if sample:
            eps = torch.randn(mean_b.shape, generator=generator, device=dev)
            beta = mean_b + var_b.sqrt() * eps
        beta = beta.expand(b, -1)
        mean, var = self.predict_normalised(x0, u, beta, table, ids)
        return mean * self.state_scale + self.state_offset, var * self.state_scale**2

    def terrain_table(
        self, terrain, batch: int, map_ids: torch.Tensor | None = None
    ) -> tuple[TerrainTable, torch.Tensor]:
        """Normalise the ``terrain`` argument of :meth:`rollout` to a table and per-item map ids."""
        dev = self.device
        if isinstance(terrain, TerrainTable):
            if map_ids is None:
                if len(terrain) != 1:
                    raise ValueError("map_ids is required with a TerrainTable of several maps")
                map_ids = torch.zeros(batch, dtype=torch.int64, device=dev)
            return terrain, torch.as_tensor(map_ids, dtype=torch.int64, device=dev)
        if isinstance(terrain, Terrain):
            return TerrainTable([terrain], dev), torch.zeros(batch, dtype=torch.int64, device=dev)
        terrains = list(terrain)
        if len(terrains) != batch:
            raise ValueError(f"terrain must be one Terrain or {batch} of them, got {len(terrains)}")
        unique: dict[int, int] = {}
        ids = [unique.setdefault(id(t), len(unique)) for t in terrains]
        maps = list({id(t): t for t in terrains}.values())
        return TerrainTable(maps, dev), torch.as_tensor(ids, dtype=torch.int64, device=dev)

    def predict_normalised(
        self,
        x0: torch.Tensor,
        u: torch.Tensor,
        beta: torch.Tensor,
        table: TerrainTable,
        map_ids: torch.Tensor,
        return_var: bool = True,
        final_only: bool = False,
        beta_index: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Step-by-step open-loop rollout in normalised units (the one prediction loop).

        With terrain lookup, the feature at each predicted mean position is read from ``table``
        (palette embedded once, rows gathered per step).

        Args:
            x0: (B, 8) initial observations; u: (B, T, 2).
            beta: (B, beta_dim), or (G, beta_dim) with ``beta_index`` (B,) naming each row's
                beta (planning: one beta per task for all its candidates, which lets the
                beta-dependent gates be tabulated per task instead of added per row and step).

        Returns:
            normalised mean (B, T, 5) and variance (B, T, 5) (None unless ``return_var``); with
            ``final_only`` (planning, ``return_var=False``) only the last step's mean, (B, 1, 5).
        """
        c = self.config
        if final_only and return_var:
            raise ValueError("final_only needs return_var=False")
        b = u.shape[0]
        if beta_index is None:
            beta_index = torch.arange(beta.shape[0], device=beta.device)
        if beta_index.shape != (b,):
            raise ValueError(f"beta_index must have shape ({b},), got {tuple(beta_index.shape)}")
        if b and (int(beta_index.min()) < 0 or int(beta_index.max()) >= beta.shape[0]):
            raise ValueError(f"beta_index must lie in [0, {beta.shape[0]}), got {beta_index.min()}..{beta_index.max()}")
        hdim = c.hidden_dim
        parts = self.gru_input_parts()
        w_hh, b_ih, b_hh = self.gru.weight_hh_l0, self.gru.bias_ih_l0, self.gru.bias_hh_l0
        # Gate terms that do not change over the rollout, per beta row. The r and z parts of b_hh
        # are plain sums and join them; its n part is scaled by r and stays with the product.
        b_rz = torch.cat([b_hh[: 2 * hdim], torch.zeros_like(b_hh[2 * hdim :])])
        const = (F.linear(self.e_beta(beta), parts[-1], b_ih) + b_rz).float()  # (G, 3H)
        dev_type = x0.device.type
        low = torch.get_autocast_dtype(dev_type) if torch.is_autocast_enabled(dev_type) else None
        # The action path's weights in the products' dtype once per rollout, not per block of
        # steps as autocast would cast them (the same values: autocast rounds them alike).
        action = (self.e_u[0].weight, self.e_u[0].bias, self.e_u[2].weight, self.e_u[2].bias, parts[-2])
        action = tuple(w if low is None else w.to(low) for w in action)
        w_tau = parts[0] if c.terrain_lookup else None
        gates = _Gates(static=const[beta_index], action=action, w_tau=w_tau)
        if c.terrain_lookup:
            gates.features = table.palette
            n_pal = table.palette.shape[0]
            # Embed the palette once when it is small (8-bit maps), else the looked-up colours
            # per step: a float map's palette has a row per pixel, too many for (P, 3H) gates.
            if n_pal <= max(PALETTE_EMBED_MAX, b):
                gates.palette = F.linear(self.e_tau(table.palette), gates.w_tau).float()  # (P, 3H)
                # Few betas (planning) and a small palette: one table of every (beta, colour) sum,
                # so a step gathers one row instead of gathering and adding.
                if const.shape[0] * n_pal * 3 * hdim * 4 <= STATIC_GATE_BYTES:
                    gates.table = (const[:, None] + gates.palette[None]).reshape(-1, 3 * hdim)
                    gates.row_base = beta_index * n_pal
        # One product per step: h -> [recurrent gates (3H) | decoder hidden layers], since the
        # decoders read the same h that the next step's recurrent gates do.
        decode_every_step = c.terrain_lookup or not final_only
        w_rows, b_rows = [w_hh], [torch.cat([torch.zeros_like(b_hh[: 2 * hdim]), b_hh[2 * hdim :]])]
        if decode_every_step:
            w_rows.append(self.d_mean[0].weight)
            b_rows.append(self.d_mean[0].bias)
        if return_var:
            w_rows.append(self.d_var[0].weight)
            b_rows.append(self.d_var[0].bias)
        # Under autocast, only the matrix products run in low precision and with explicit casts:
        # the fused weights are cast once (not on every step), the gates and h stay float32 so
        # that rounding does not accumulate along the rollout, and the decoders' output layers
        # stay float32 (bf16 outputs would quantise positions to ~4 mm at 1 m).
        w_cat, b_cat = torch.cat(w_rows), torch.cat(b_rows)
        if low is not None:
            w_cat, b_cat = w_cat.to(low), b_cat.to(low)
        fused = (w_cat, b_cat, low, decode_every_step)
        # Rows are independent: blocks of ROW_BLOCK rows run the whole rollout in turn, so that a
        # step's gates and hidden states stay in the CPU's caches instead of streaming through
        # memory once per op (large batches: many tasks at once).
        blocks = [
            self._rollout_rows(x0[s : s + ROW_BLOCK], u[s : s + ROW_BLOCK], gates.rows(s, s + ROW_BLOCK),
                               table.locator(map_ids[s : s + ROW_BLOCK]) if c.terrain_lookup else None,
                               fused, return_var, final_only)
            for s in range(0, b, ROW_BLOCK)
        ]  # fmt: skip
        if len(blocks) == 1:
            return blocks[0]
        mean = torch.cat([m for m, _ in blocks])
        return mean, (torch.cat([v for _, v in blocks]) if return_var else None)

    def _rollout_rows(
        self,
        x0: torch.Tensor,
        u: torch.Tensor,
        gates: _Gates,
        locate: Callable[[torch.Tensor], torch.Tensor] | None,
        fused: tuple[torch.Tensor, torch.Tensor, torch.dtype | None, bool],
        return_var: bool,
        final_only: bool,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`predict_normalised` for one block of rows (R, ...), its per-row gates in ``gates``."""
        c = self.config
        hdim, e_dim = c.hidden_dim, c.embed_dim
        w_cat, b_cat, low, decode_every_step = fused
        b, n_steps = u.shape[0], u.shape[1]
        dev_type = x0.device.type
        static = gates.static
        gx = static
        if locate is not None:
            # The first step uses the given observation's feature, the rest the map at predictions.
            gx = static + F.linear(self.e_tau(x0[:, STATE_DIM:OBS_DIM]), gates.w_tau).float()
        h = self.encode_state(x0).float()
        d_m2 = self.d_mean[2]
        d_v2 = self.d_var[2]
        means, variances = [], []
        scale, offset = self.state_scale, self.state_offset
        # The action gates do not depend on h: compute them for blocks of steps at once (larger
        # matrix products, fewer ops), step-major so that each step's gates are one contiguous
        # block, and few enough steps per block to stay in the caches.
        block = max(1, ACTION_GATE_BYTES // (4 * 3 * hdim * b))
        # (T, R, 2), in the products' dtype; bf16 products of strided rows round differently.
        u_steps = u.transpose(0, 1).contiguous().to(low or u.dtype)
        w1, b1, w2, b2, w_u = gates.action
        with torch.autocast(device_type=dev_type, enabled=False):
            # Products in low precision convert to float32 once, not in each mixed-dtype op.
            prod = F.linear(h if low is None else h.to(low), w_cat, b_cat).float()
            for t in range(n_steps):
                if t % block == 0:
                    u_emb = torch.relu(F.linear(torch.relu(F.linear(u_steps[t : t + block], w1, b1)), w2, b2))
                    u_gates = F.linear(u_emb, w_u).float()  # (block, R, 3H)
                gx = u_gates[t % block] + gx
                rz = torch.sigmoid(gx[:, : 2 * hdim] + prod[:, : 2 * hdim])
                r, z = rz[:, :hdim], rz[:, hdim:]
                pre_n = torch.addcmul(gx[:, 2 * hdim :], r, prod[:, 2 * hdim : 3 * hdim])
                if low is None:
                    n = torch.tanh(pre_n)
                else:
                    # tanh(x) = 2 sigmoid(2x) - 1: on CPUs torch's float32 tanh ran 3-6x slower
                    # than its sigmoid (measured); the identity's rounding (~1e-7) is far below
                    # that of the bf16 products (~4e-3).
                    n = torch.sigmoid(pre_n.mul_(2)).mul_(2).sub_(1)
                h = torch.lerp(n, h, z)  # (1 - z) * n + z * h in one op
                prod = F.linear(h if low is None else h.to(low), w_cat, b_cat).float()
                last = t + 1 == n_steps
                if final_only and not (last or locate is not None):
                    gx = static
                    continue  # without lookup, intermediate positions are not needed
                col = 3 * hdim
                if decode_every_step:
                    m = F.linear(torch.relu(prod[:, col : col + e_dim]), d_m2.weight, d_m2.bias)
                    col += e_dim
                else:
                    m = self.d_mean(h)
                if not final_only or last:
                    means.append(m)
                if return_var:
                    v = F.softplus(F.linear(torch.relu(prod[:, col : col + e_dim]), d_v2.weight, d_v2.bias))
                    variances.append(v + c.var_floor)
                if locate is None:
                    gx = static
                elif not last:
                    code = locate(torch.addcmul(offset[:2], m[:, :2], scale[:2]))
                    if gates.table is not None:
                        gx = gates.table.index_select(0, gates.row_base + code)  # ~3x faster than [] here (measured)
                    elif gates.palette is not None:
                        gx = static + gates.palette.index_select(0, code)
                    else:
                        gx = static + F.linear(self.e_tau(gates.features[code]), gates.w_tau).float()
        mean = torch.stack(means, dim=1)
        return mean, (torch.stack(variances, dim=1) if return_var else None)

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path: str | PathLike, metadata: dict[str, str] | None = None) -> Path:
        """Write weights (safetensors) with the JSON config and format version in its header.

        ``metadata``: extra header entries (str -> str), e.g. the provenance that
        :mod:`tradyn_agent.training.recipes` writes; read back as :attr:`metadata` by :meth:`load`.
        """
        from safetensors.torch import save_file

        path = Path(path)
        extra = dict(self.metadata if metadata is None else metadata)
        bad = {k: v for k, v in extra.items() if not (isinstance(k, str) and isinstance(v, str))}
        if bad:
            raise TypeError(f"metadata must map str to str, got {bad!r}")
        reserved = sorted(set(extra) & set(RESERVED_KEYS))
        if reserved:
            raise ValueError(f"metadata keys {reserved} are reserved for the file format")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format": FORMAT_NAME, "format_version": str(FORMAT_VERSION), "config": json.dumps(asdict(self.config))}
        meta |= extra
        tensors = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        tmp = path.with_name(path.name + ".tmp")
        save_file(tensors, str(tmp), metadata=meta)
        os.chmod(tmp, 0o666 & ~_umask())  # safetensors creates 0600 files; give the usual permissions
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | PathLike, device: torch.device | str = "cpu") -> TradynModel:
        """Rebuild a model written by :meth:`save` (never unpickles anything)."""
        from safetensors import safe_open

        path = Path(path)
        if path.is_dir():
            inside = sorted(q.name for q in path.glob("*.safetensors"))
            hint = f" (it holds {', '.join(inside)})" if inside else ""
            raise IsADirectoryError(f"{path} is a folder; expected a .safetensors model file{hint}")
        if not path.exists():
            raise FileNotFoundError(f"model file not found: {path}")
        try:
            with safe_open(str(path), framework="pt", device="cpu") as f:
                meta = f.metadata() or {}
                tensors = {k: f.get_tensor(k) for k in f.keys()}
        except Exception as exc:  # safetensors raises its own error types for damaged files
            raise ValueError(f"{path} is not a readable safetensors model file: {exc}") from None
        check_header(meta, path)
        config = json.loads(meta["config"])
        model = cls(**config)
        model.metadata = {k: v for k, v in meta.items() if k not in RESERVED_KEYS}
        missing, unexpected = model.load_state_dict(tensors, strict=False)
        if missing or unexpected:
            raise ValueError(f"{path}: weights do not match the config (missing {missing}, unexpected {unexpected})")
        # Where the weights came from, for the provenance of results (tradyn_agent.infra.provenance).
        model.source = {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "metadata": meta}
        return model.to(device).eval()


def _umask() -> int:
    """The process's file-creation mask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def interpolate_weights(base: TradynModel, tuned: TradynModel, alpha: float) -> TradynModel:
    """A new model with weights ``(1 - alpha) * base + alpha * tuned`` (WiSE-FT, Wortsman et al. 2022).

    ``tuned`` must be a fine-tuned copy of ``base`` (same config); interpolating the two keeps
    much of what fine-tuning on a shifted data mix adds while undoing some of what it costs.
    """
    if not isinstance(alpha, (int, float)) or not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
    if base.config != tuned.config:
        raise ValueError(f"models differ in config: {base.config} vs {tuned.config}")
    mixed = TradynModel(**asdict(base.config))
    other = tuned.state_dict()
    state = {k: v * (1.0 - alpha) + other[k] * alpha for k, v in base.state_dict().items()}
    mixed.load_state_dict(state)
    return mixed.to(base.device).eval()


def gaussian_nll(mean: torch.Tensor, var: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood of ``target`` under diagonal Gaussians, summed over the last axis."""
    return 0.5 * (torch.log(2 * np.pi * var) + (target - mean) ** 2 / var).sum(-1)


def kl_diag(mean_q, var_q, mean_p, var_p) -> torch.Tensor:
    """KL(q || p) per dimension for diagonal Gaussians, shape (..., D)."""
    return 0.5 * (torch.log(var_p / var_q) + (var_q + (mean_q - mean_p) ** 2) / var_p - 1.0)
