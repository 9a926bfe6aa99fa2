"""Where torch runs: CPU threads per kind of work, and devices checked before use.

Torch's worker threads wait for each other at every operation, so a thread that shares its core
with another busy process stalls all of them. Every kind of work therefore gets the cores that are free
when the command starts: all of them on an idle machine, one on a busy one (measurements of
``benchmarks/bench_threads.py``: docs/performance.md, "Threads").
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from tradyn_env.checks import positive_int

if TYPE_CHECKING:
    import torch

THREAD_KINDS = ("single", "batched", "training")
"""``single``: one task's planning (demo, one MPC step); ``batched``: many tasks planned at once
(evaluations, data generation); ``training``: gradient steps (train, fine-tuning, SB3 baselines)."""


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def free_cores() -> int:
    """Available cores minus those busy now (the 1-minute load average, rounded), at least 1."""
    cores = available_cores()
    try:
        busy = round(os.getloadavg()[0])
    except (AttributeError, OSError):  # no load average (Windows)
        busy = 0
    return max(1, cores - busy)


def default_threads(kind: str) -> int:
    """The torch CPU threads a ``kind`` of work uses unless told otherwise (see :data:`THREAD_KINDS`):
    :func:`free_cores` for each kind (the kinds name the work, so a command states what it runs)."""
    if kind not in THREAD_KINDS:
        raise ValueError(f"kind must be one of {list(THREAD_KINDS)}, got {kind!r}")
    return free_cores()


def set_threads(threads: int | None, kind: str) -> int:
    """Set torch's CPU threads to ``threads``, or to :func:`default_threads` of ``kind`` if None; returns it."""
    import torch

    n = default_threads(kind) if threads is None else threads
    n = positive_int("threads", n)
    torch.set_num_threads(n)
    return n


def native_bf16_cpu() -> bool:
    """Whether this CPU runs bfloat16 matrix products in hardware (oneDNN's bf16 path: AVX-512 or
    AMX). Where it does not (e.g. AVX2-only CPUs), torch falls back to a reference kernel, many
    times slower than a float32 product (docs/bf16.md); :mod:`tradyn_agent.infra.bf16` then computes
    bf16 products as rounded float32 products."""
    import torch

    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return True if check is None else bool(check())  # an unknown torch: assume native, do not warn


BF16_SLOW_HINT = (
    "this CPU has no bfloat16 matrix units (AVX-512 or AMX), so bf16 matrix products run as float32 "
    "products rounded to bf16 (tradyn_agent.infra.bf16), with bf16 conversions on top: slower than float32 here (1.2-1.5x in docs/bf16.md)"
)


def warn_if_slow_bf16(device: torch.device | str, what: str, float32_hint: str) -> None:
    """Warn (``UserWarning``) that ``what`` asks for bf16 on a CPU without bf16 matrix units, and
    name the float32 alternative ``float32_hint``; silent on other devices and on CPUs with them."""
    import warnings

    import torch

    if torch.device(device).type == "cpu" and not native_bf16_cpu():
        warnings.warn(f"{what}: {BF16_SLOW_HINT}; {float32_hint}", UserWarning, stacklevel=3)


def resolve_device(device: str | torch.device) -> torch.device:
    """``device`` as a torch device this build and machine can use (ValueError in one line otherwise)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda', got {device!r} ({exc})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        why = "this torch build has no CUDA" if torch.version.cuda is None else "no CUDA GPU is visible"
        raise ValueError(f"device {str(device)!r} is not available: {why}; use 'cpu'")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device {str(device)!r} is not available: {torch.cuda.device_count()} CUDA device(s) visible")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device {str(device)!r} is not available on this machine; use 'cpu'")
    return dev
