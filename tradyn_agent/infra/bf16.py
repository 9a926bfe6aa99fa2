"""bfloat16 autocast that keeps its numerics on CPUs without bf16 matrix units.

A bf16 matrix product, in oneDNN's hardware kernels (AVX-512, AMX) and in torch's reference
kernel alike, multiplies bf16 operands, accumulates in float32 and rounds the result to bf16
once. A float32 product of the same (exactly representable) operands, rounded once, is that
result up to the order of accumulation. On an AVX2-only CPU the reference kernel is many times
slower than a float32 product, so :func:`bf16_autocast` computes the bf16 products there as float32
products, rounded: every other op (gates, activations, their gradients) still runs in bf16 as
under plain autocast. ``tests/agent/infra/test_bf16.py`` checks that more than 99.9 % of a product's
outputs are bit-identical to the bf16 kernel's (the rest one bf16 unit apart) and that a training
step's loss and gradients stay within 1e-4 and 1 % of the kernel's, at most a tenth of float32's
distance. Measurements of speed and numerics: docs/bf16.md.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from tradyn_agent.infra import runtime

_aten = torch.ops.aten
# The functional forms of the matrix products that autocast and their backward formulas call
# (``linear`` and ``matmul`` reach the mode undecomposed under ``torch.inference_mode``).
_PRODUCTS = frozenset(
    {
        _aten.linear.default,
        _aten.matmul.default,
        _aten.mm.default,
        _aten.addmm.default,
        _aten.bmm.default,
        _aten.baddbmm.default,
        _aten.mv.default,
        _aten.addmv.default,
        _aten.dot.default,
    }
)


class Bf16ProductsInFloat32(TorchDispatchMode):
    """Within this mode, a matrix product of bf16 tensors runs as the float32 product of the same
    values and returns its result rounded to bf16 (what a bf16 kernel with float32 accumulation
    returns, up to the order of accumulation). Every other op, and products in other dtypes, run
    unchanged. Active in forward and backward alike (enter it around both)."""

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in _PRODUCTS and any(isinstance(a, torch.Tensor) and a.dtype == torch.bfloat16 for a in args):
            wide = [a.float() if isinstance(a, torch.Tensor) and a.dtype == torch.bfloat16 else a for a in args]
            return func(*wide, **kwargs).to(torch.bfloat16)
        return func(*args, **kwargs)


def products_in_float32(device: torch.device | str) -> bool:
    """Whether :func:`bf16_autocast` on ``device`` computes bf16 products as rounded float32
    products: on a CPU without bf16 matrix units (:func:`~tradyn_agent.infra.runtime.native_bf16_cpu`)."""
    return torch.device(device).type == "cpu" and not runtime.native_bf16_cpu()


@contextlib.contextmanager
def bf16_products(device: torch.device | str, enabled: bool = True) -> Iterator[bool]:
    """Within it, bf16 matrix products on ``device`` run as :class:`Bf16ProductsInFloat32` where
    :func:`products_in_float32` says so, natively elsewhere; yields whether they are emulated.
    Enter it around a training step's forward *and* backward (the backward's products too)."""
    emulate = enabled and products_in_float32(device)
    with Bf16ProductsInFloat32() if emulate else contextlib.nullcontext():
        yield emulate


@contextlib.contextmanager
def bf16_autocast(device: torch.device | str, enabled: bool = True) -> Iterator[None]:
    """``torch.autocast(device's type, dtype=torch.bfloat16, enabled=enabled)`` inside
    :func:`bf16_products`: for forward-only work (planning, validation)."""
    dev = torch.device(device)
    with bf16_products(dev, enabled), torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=enabled):
        yield
