"""Terrain lookup in torch: the convention of ``tradyn_env.terrain.pixel_index`` on a stack of maps.

Maps are stored as a palette of distinct colours plus a per-pixel colour code, so a network that
embeds colours (the model's ``e_tau``) can embed a small palette once and gather rows per query.
8-bit maps are deduplicated (a few hundred colours); float maps keep one entry per pixel.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from tradyn_env.terrain import Terrain


def _pack(rgb: np.ndarray) -> np.ndarray:
    c = rgb.reshape(-1, 3).astype(np.int64)
    return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


class TerrainTable:
    """A stack of terrain maps on one device, indexed by map id.

    Args:
        terrains: the maps (any sizes; smaller ones are padded, with their own size kept).
        device: torch device for the tables.
    """

    def __init__(self, terrains: Sequence[Terrain], device: torch.device | str = "cpu") -> None:
        if len(terrains) == 0:
            raise ValueError("TerrainTable needs at least one terrain")
        for t in terrains:
            if not isinstance(t, Terrain):
                raise TypeError(f"expected tradyn_env.Terrain objects, got {type(t).__name__}")
        self.device = torch.device(device)
        h_max = max(t.shape[0] for t in terrains)
        w_max = max(t.shape[1] for t in terrains)
        if all(t.is_8bit for t in terrains):
            # 8-bit maps: unique over packed 24-bit colours is far faster than unique over rows.
            packed = np.concatenate([_pack(t.rgb) for t in terrains])
            keys, inverse = np.unique(packed, return_inverse=True)
            rgb = np.stack([(keys >> 16) & 255, (keys >> 8) & 255, keys & 255], axis=1).astype(np.uint8)
            palette = rgb.astype(np.float32) / np.float32(255.0)
        else:
            # Float maps (e.g. noisy agent maps) have about one colour per pixel: deduplicating
            # would cost a sort of every pixel for nothing, so each pixel is its own palette entry.
            palette = np.concatenate([t.features.reshape(-1, 3) for t in terrains]).astype(np.float32)
            inverse = np.arange(palette.shape[0])
        codes = np.zeros((len(terrains), h_max, w_max), dtype=np.int64)
        offset = 0
        for i, t in enumerate(terrains):
            h, w = t.shape
            codes[i, :h, :w] = inverse.reshape(-1)[offset : offset + h * w].reshape(h, w)
            offset += h * w
        self.palette = torch.as_tensor(palette, dtype=torch.float32, device=self.device)  # (P, 3)
        self.codes = torch.as_tensor(codes, device=self.device)  # (M, H, W)
        self.sizes = torch.as_tensor([t.shape for t in terrains], dtype=torch.int64, device=self.device)  # (M, 2)
        # Flat pixel index = col - row_from_bottom * W_max + base[map]; the per-map constants are
        # float64 so that one affine product gives the index exactly (few ops per query matters in
        # the planner's step-by-step rollout).
        hw = self.sizes.to(torch.float64)
        self._wh = hw.flip(-1)  # (M, 2): [w, h]
        m = torch.arange(len(terrains), dtype=torch.float64, device=self.device)
        self._base = m * (h_max * w_max) + (hw[:, 0] - 1) * w_max  # (M,)
        self._coef = torch.tensor([1.0, -float(w_max)], dtype=torch.float64, device=self.device)
        self._flat_codes = self.codes.reshape(-1)

    def __len__(self) -> int:
        return self.codes.shape[0]

    def locator(self, map_id: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """Palette-index lookup for fixed maps ``map_id`` (...): returns ``f(xy (..., 2)) -> int64 (...)``.

        The per-map constants are gathered once, so repeated queries on the same rows (a rollout)
        cost seven small ops each.
        """
        map_id = torch.as_tensor(map_id, dtype=torch.int64, device=self.device)
        wh = self._wh[map_id]
        hi = wh - 1
        base = self._base[map_id]
        zero = torch.zeros((), dtype=torch.float64, device=self.device)
        coef, flat = self._coef, self._flat_codes

        def code_at(xy: torch.Tensor) -> torch.Tensor:
            # Same convention and float64 rounding as ``tradyn_env.terrain.pixel_index``.
            cell = torch.clamp(torch.floor(xy.detach().to(torch.float64) * wh), min=zero, max=hi)
            return torch.take(flat, torch.addcmul(base, cell[..., 1], coef[1]).add_(cell[..., 0]).to(torch.int64))

        return code_at

    def code_at(self, xy: torch.Tensor, map_id: torch.Tensor) -> torch.Tensor:
        """Palette index at positions ``xy`` (..., 2) in metres on maps ``map_id`` (...) -> int64 (...)."""
        return self.locator(map_id)(xy)

    def feature_at(self, xy: torch.Tensor, map_id: torch.Tensor) -> torch.Tensor:
        """Features at ``xy`` (..., 2) on maps ``map_id`` (...) -> float32 (..., 3)."""
        return self.palette[self.code_at(xy, map_id)]
