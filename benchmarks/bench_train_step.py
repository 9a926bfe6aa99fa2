"""One training step (loss, backward, gradient clipping, Adam) profiled and timed, per Adam update.

    python benchmarks/bench_train_step.py --batch 128 512 --threads 2 --repeats 8

The step is the one ``tradyn train --bf16`` runs (lookup model, paper architecture, 50-step
windows). Variants, timed interleaved in one process (each step of each variant in turn, median
over ``--repeats``), so that load from other jobs hits all of them alike:

- ``reference``: ``torch.optim.Adam`` with its default (for-loop) update;
- ``fused_adam``: ``Adam(fused=True)``, one kernel for all parameters (what ``Trainer`` runs
  where the CPU has bf16 matrix units);
- ``emulated``: ``fused_adam`` with the bf16 products computed as float32 products rounded to
  bf16 (``tradyn_agent.infra.bf16``; what ``Trainer`` runs on CPUs without bf16 matrix units);
- ``float32``: ``fused_adam`` without autocast.

The profile (``torch.profiler``, two steps per variant) attributes each operator's own time to the
model part whose forward created it (backward operators through their autograd sequence number)
and to a kind of work: matrix products, elementwise math (gates, activations, their gradients and
reductions), precision conversions (``aten::_to_copy``), other copies and allocation. During
training the terrain features come from the true states: the "terrain lookup" is the embedding
``e_tau`` of those features. It then replays the profiled step's own matrix products (same ops,
shapes, layouts and dtypes) back to back: their time is the step's product limit, the time it
would take if everything else were free, with the largest products by replayed time.
``--profile`` names the variants to profile (default: the first). Writes the section
``bench-train-step`` of docs/performance.md, or ``--section`` of ``--page`` (the sections measured
on a CPU without bf16 units, ``bench-train-step-avx2*``, are in docs/bf16.md).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import time
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile, record_function

from tradyn_agent.infra.bf16 import Bf16ProductsInFloat32
from tradyn_agent.infra.files import write_marked_section
from tradyn_agent.infra.provenance import machine_description, short_commit
from tradyn_agent.model.network import TradynModel
from tradyn_agent.training.data import DataConfig, generate_dataset, sample_batch
from tradyn_agent.training.train import TrainConfig, batch_to_torch, elbo_loss

VARIANTS = {
    "reference": {"adam_fused": False, "bf16": True},
    "fused_adam": {"adam_fused": True, "bf16": True},
    # bf16 autocast with the products as float32 products rounded to bf16 (tradyn_agent.infra.bf16):
    # what Trainer runs on CPUs without bf16 matrix units.
    "emulated": {"adam_fused": True, "bf16": True, "emulate": True},
    # The same step without autocast.
    "float32": {"adam_fused": True, "bf16": False},
}
MODULE_PART = {
    "e_trans": "context encoder",
    "d_beta_mean": "context encoder",
    "d_beta_var": "context encoder",
    "e_tau": "terrain embedding (e_tau)",
    "e_u": "action / beta embeddings",
    "e_beta": "action / beta embeddings",
    "e_x": "state encoder (e_x)",
}
SCOPE_PART = {
    "tradyn::gru_recurrence": "GRU multi-step recurrence",
    "tradyn::gru_single_step": "GRU single step",
    "tradyn::decoders": "decoders",
    "bench::data": "batch sampling",
    "bench::optimiser": "optimiser (zero_grad, clip, Adam)",
}
MATMUL = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::addmv", "aten::mv", "aten::dot"}
MEMORY = {
    "aten::copy_",
    "aten::cat",
    "aten::fill_",
    "aten::zero_",
    "aten::empty",
    "aten::empty_strided",
    "aten::clone",
    "aten::stack",
    "aten::index_select",
    "aten::index",
    "aten::repeat",
    "aten::contiguous",
    "aten::new_empty",
    "aten::new_zeros",
    "aten::zeros",
    "aten::zeros_like",
    "aten::resize_",
}
KINDS = ("matmul", "elementwise", "conversion", "copy/alloc", "other")


def _scope_hooks(model: TradynModel) -> list:
    """Forward hooks that put each module's forward into a named profiler range."""
    handles = []
    for name, part in MODULE_PART.items():
        module = getattr(model, name)
        ranges = []

        def pre(_m, _i, part=part, ranges=ranges):
            r = record_function(f"part::{part}")
            r.__enter__()
            ranges.append(r)

        def post(_m, _i, _o, ranges=ranges):
            ranges.pop().__exit__(None, None, None)

        handles += [module.register_forward_pre_hook(pre), module.register_forward_hook(post)]
    return handles


def _part_of(name: str) -> str | None:
    if name.startswith("part::"):
        return name[len("part::") :]
    return SCOPE_PART.get(name)


def _kind(event, conversion: bool) -> str:
    name = event.name
    if name in MATMUL:
        return "matmul"
    if conversion or name == "aten::_to_copy":
        return "conversion"
    if name in MEMORY:
        return "copy/alloc"
    if name.startswith("aten::"):
        return "elementwise"
    return "other"


def attribute(events, n_steps: int) -> dict[str, dict[str, float]]:
    """Own CPU time per (model part, kind of work) in ms per step.

    A forward operator belongs to the innermost named range around it; a backward operator to the
    part of the forward operator with the same autograd sequence number.
    """
    seq_part: dict[int, str] = {}

    def ancestors(e):
        p = e.cpu_parent
        while p is not None:
            yield p
            p = p.cpu_parent

    # Forward ops first: their sequence numbers name the part of their backward.
    for e in events:
        if e.sequence_nr is not None and e.sequence_nr >= 0 and not e.name.startswith("autograd::"):
            part = next((pt for a in ancestors(e) if (pt := _part_of(a.name))), None)
            if part is not None and e.sequence_nr not in seq_part:
                seq_part[e.sequence_nr] = part
    table: dict[str, dict[str, float]] = collections.defaultdict(lambda: dict.fromkeys(KINDS, 0.0))
    for e in events:
        if e.name == "bench::data":  # numpy indexing: no torch operators inside
            table[SCOPE_PART[e.name]]["other"] += e.cpu_time_total / 1000.0 / n_steps
            continue
        if e.self_cpu_time_total <= 0:
            continue
        part = None
        chain = list(ancestors(e))
        if any(a.name == "bench::data" for a in chain):
            continue
        conversion = any(a.name in ("aten::_to_copy", "aten::to") for a in chain)
        for a in chain:
            if (pt := _part_of(a.name)) is not None:
                part = pt
                break
            if a.name.startswith("autograd::engine::evaluate_function") and a.sequence_nr in seq_part:
                part = seq_part[a.sequence_nr]
                break
        if part is None:
            part = (
                "loss, KL terms, other" if not any("evaluate_function" in a.name for a in chain) else "backward, other"
            )
        table[part][_kind(e, conversion)] += e.self_cpu_time_total / 1000.0 / n_steps
    return table


def make_step(model, opt, cfg, ds, rng, gen, batch_size, emulate: bool = False):
    def step() -> None:
        with record_function("bench::data"):
            b = batch_to_torch(sample_batch(ds.train, rng, batch_size), torch.device("cpu"))
        with Bf16ProductsInFloat32() if emulate else contextlib.nullcontext():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
                loss = elbo_loss(model, b, cfg, gen, step=0)[0]
            with record_function("bench::optimiser"):
                opt.zero_grad(set_to_none=True)
            loss.backward()
        with record_function("bench::optimiser"):
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()

    return step


def leaf_products(events) -> list:
    """The matrix-product events that run a kernel themselves (under ``Bf16ProductsInFloat32`` a
    bf16 product's event holds the float32 product it runs: only the inner one counts)."""

    def has_product_below(e) -> bool:
        return any(c.name in MATMUL or has_product_below(c) for c in e.cpu_children)

    return [e for e in events if e.name in MATMUL and not has_product_below(e)]


def matmul_gflop(events, n_steps: int) -> float:
    return sum(e.flops for e in leaf_products(events) if e.flops) / 1e9 / n_steps


_DTYPES = {"float": torch.float32, "c10::BFloat16": torch.bfloat16, "double": torch.float64}
_PRODUCT_FN = {
    "aten::mm": torch.mm,
    "aten::addmm": torch.addmm,
    "aten::bmm": torch.bmm,
    "aten::baddbmm": torch.baddbmm,
    "aten::mv": torch.mv,
    "aten::addmv": torch.addmv,
    "aten::dot": torch.dot,
}


def _operand(shape: list[int], stride: list[int], dtype: torch.dtype) -> torch.Tensor:
    """A random tensor of the recorded shape, strides (transposed operands stay transposed) and dtype."""
    extent = 1 + sum((n - 1) * st for n, st in zip(shape, stride, strict=True) if n > 0)
    return torch.randn(extent).to(dtype).as_strided(shape, stride)


def _signature(e) -> str:
    """A product's op and operand shapes, e.g. ``mm 6400x600 @ 600x600``."""
    mats = ["x".join(map(str, shape)) for shape in e.input_shapes if len(shape) >= 2]
    return f"{e.name.removeprefix('aten::')} {' @ '.join(mats)}"


def product_limit(events, n_steps: int, repeats: int = 3) -> tuple[float, dict[str, tuple[float, float]]]:
    """Seconds per step that the step's own matrix products (same ops, shapes, strides and dtypes)
    take alone, back to back: the step's time if everything but its products were free. Also, per
    product signature (:func:`_signature`), its seconds and GFLOP per step."""
    calls = []
    for e in leaf_products(events):
        tensors = [
            _operand(shape, stride, _DTYPES[dt])
            for shape, stride, dt in zip(e.input_shapes, e.structured_input_strides, e.input_dtypes, strict=False)
            if dt in _DTYPES
        ]
        calls.append((_PRODUCT_FN[e.name], tensors, _signature(e), (e.flops or 0) / 1e9))
    per_call = np.zeros((repeats, len(calls)))  # seconds of each call in each repeat
    for r in range(repeats):
        for i, (fn, tensors, _, _) in enumerate(calls):
            t = time.perf_counter()
            fn(*tensors)
            per_call[r, i] = time.perf_counter() - t
    typical = np.median(per_call, axis=0)
    groups: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0])
    for (_, _, sig, gflop), sec in zip(calls, typical, strict=True):
        groups[sig][0] += sec / n_steps
        groups[sig][1] += gflop / n_steps
    return float(np.median(per_call.sum(axis=1))) / n_steps, {k: (v[0], v[1]) for k, v in groups.items()}


def run(batch_size: int, repeats: int, ds, variants: list[str], profiled: tuple[str, ...]) -> dict:
    torch.manual_seed(0)
    base = TradynModel(terrain_lookup=True)
    steps = {}
    for name in variants:
        v = VARIANTS[name]
        model = TradynModel(terrain_lookup=True)
        model.load_state_dict(base.state_dict())
        opt = torch.optim.Adam(model.parameters(), lr=1e-3, eps=1e-4, fused=v["adam_fused"] or None)
        cfg = TrainConfig(batch_size=batch_size, bf16=v["bf16"])
        steps[name] = (
            model,
            make_step(
                model,
                opt,
                cfg,
                ds,
                np.random.default_rng(0),
                torch.Generator().manual_seed(0),
                batch_size,
                emulate=v.get("emulate", False),
            ),
        )
    for _, step in steps.values():
        step()
        step()
    times = {name: [] for name in variants}
    for _ in range(repeats):
        for name, (_, step) in steps.items():
            t = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - t)
    out = {"batch": batch_size, "seconds": {k: float(np.median(v)) for k, v in times.items()}}
    out["profiles"] = {}
    for name in profiled:
        if name not in steps:
            continue
        model, step = steps[name]
        handles = _scope_hooks(model)
        with profile(activities=[ProfilerActivity.CPU], with_flops=True, record_shapes=True) as prof:
            step()
            step()
        for h in handles:
            h.remove()
        events = prof.events()
        limit_s, groups = product_limit(events, 2)
        out["profiles"][name] = {
            "table": attribute(events, 2),
            "gflop": matmul_gflop(events, 2),
            "product_limit_s": limit_s,
            "product_groups": groups,
        }
    return out


def _profile_table(tables: dict[str, dict], name: str) -> list[str]:
    table = tables[name]["table"]
    total = sum(sum(r.values()) for r in table.values())
    lines = [
        f"Profile of `{name}` (ms per step of own operator time, under the profiler; share of the step):",
        "",
        "| part | " + " | ".join(KINDS) + " | total | share |",
        "|---|" + "---:|" * (len(KINDS) + 2),
    ]
    for part, row in sorted(table.items(), key=lambda kv: -sum(kv[1].values())):
        s = sum(row.values())
        lines.append(
            f"| {part} | " + " | ".join(f"{row[k]:.1f}" for k in KINDS) + f" | {s:.1f} | {100 * s / total:.0f} % |"
        )
    col = {k: sum(r[k] for r in table.values()) for k in KINDS}
    lines.append("| **all** | " + " | ".join(f"**{col[k]:.1f}**" for k in KINDS) + f" | **{total:.1f}** | 100 % |")
    return lines


def _profile_flags(args: argparse.Namespace) -> str:
    if args.no_profile:
        return " --no-profile"
    return f" --profile {' '.join(args.profile)}" if args.profile else ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[128, 512])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--no-profile", action="store_true", help="timing only")
    parser.add_argument("--profile", nargs="+", help="variants to profile (default: the first one)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--section", default="bench-train-step", help="section of --page to write")
    parser.add_argument(
        "--page",
        default="docs/performance.md",
        help="page that holds --section, relative to the repository (default: %(default)s; the "
        "bench-train-step-avx2* sections are in docs/bf16.md)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    commit = short_commit()  # as the run starts: the tree may change while it runs
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    ds = generate_dataset(DataConfig(n_train=1000, n_val=10), progress=False)
    profiled = () if args.no_profile else tuple(args.profile or args.variants[:1])
    unknown = sorted(set(profiled) - set(args.variants))
    if unknown:
        raise ValueError(f"--profile names variants that are not run: {unknown} (--variants {args.variants})")
    results = [run(b, args.repeats, ds, args.variants, profiled) for b in args.batch]
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        f"`python benchmarks/bench_train_step.py --batch {' '.join(map(str, args.batch))} --threads {args.threads} "
        f"--repeats {args.repeats} --variants {' '.join(args.variants)}{_profile_flags(args)}` at commit {commit}; "
        f"{machine_description()}, torch "
        f"{torch.__version__}, {args.threads} threads, load average (1/5/15 min) {' / '.join(load_before)} "
        f"before and {' / '.join(load_after)} after. One step = bf16-autocast loss, backward, gradient "
        "clipping and Adam; median of the interleaved repeats.",
        "",
        f"| batch | variant | s / step | sequences / s | speed-up vs {args.variants[0]} (same run) |",
        "|---|---|---:|---:|---:|",
    ]
    for r in results:
        base = r["seconds"][args.variants[0]]
        for name, sec in r["seconds"].items():
            ratio = f"{base / sec:.2f}x"
            lines.append(f"| {r['batch']} | {name} | {sec:.3f} | {r['batch'] / sec:.0f} | {ratio} |")
    lines.append("")
    for r in results:
        for name, prof in r["profiles"].items():
            sec = r["seconds"][name]
            limit = prof["product_limit_s"]
            lines.append(
                f"Batch {r['batch']}, `{name}`: {prof['gflop']:.1f} GFLOP of matrix products per step, "
                f"{prof['gflop'] / sec:.0f} GFLOP/s over the whole step. The same products alone, back to back "
                f"(same shapes, layouts and dtypes): {limit:.3f} s, {prof['gflop'] / limit:.0f} GFLOP/s; the step "
                f"runs at {100 * limit / sec:.0f} % of that product limit."
            )
            groups = sorted(prof["product_groups"].items(), key=lambda kv: -kv[1][0])[:4]
            total = sum(g[0] for g in prof["product_groups"].values())
            lines.append("")
            lines.append(
                "| largest products (op, operand shapes) | replayed s / step | share of replay | GFLOP / step |"
            )
            lines.append("|---|---:|---:|---:|")
            for sig, (g_sec, g_flop) in groups:
                lines.append(f"| `{sig}` | {g_sec:.3f} | {100 * g_sec / total:.0f} % | {g_flop:.1f} |")
            lines.append("")
            lines += _profile_table(r["profiles"], name)
            lines.append("")
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_marked_section(Path(__file__).resolve().parents[1] / args.page, args.section, body)


if __name__ == "__main__":
    main()
