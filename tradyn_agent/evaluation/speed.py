"""Benchmarks of data generation, training throughput and planning latency (``tradyn benchmark``).

Each benchmark measures the fast path against a baseline in the same run and reports ratios, since
the machine is shared and noisy. Results print as a table and go to ``--out``/``benchmark.json``
(default ``results/benchmark``). The package writes no docs: ``benchmarks/bench_core.py`` in the
repository runs the same benchmarks and writes their sections of ``docs/performance.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from tradyn_agent.infra.argtypes import positive_int
from tradyn_agent.infra.files import write_json
from tradyn_agent.model.network import STATE_DIM, TradynModel, gaussian_nll, kl_diag
from tradyn_agent.training.data import DataConfig, generate_dataset, sample_batch
from tradyn_agent.training.train import TrainConfig, batch_to_torch, elbo_loss


def bench_data(n_train: int = 10_000, n_val: int = 5_000) -> dict:
    """Paper-scale dataset generation time and peak memory (in a fresh process), plus the RK45 estimate."""
    code = (
        "import time,json,resource;from tradyn_agent.training.data import DataConfig,generate_dataset;"
        f"t=time.time();generate_dataset(DataConfig(n_train={n_train},n_val={n_val}),progress=False);"
        "print(json.dumps({'seconds':time.time()-t,'peak_rss_mb':resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/1024}))"
    )
    res = json.loads(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        .stdout.strip()
        .splitlines()[-1]
    )
    from tradyn_env.dynamics import step

    rng = np.random.default_rng(0)
    n = 30
    states = np.column_stack([rng.uniform(0.2, 0.8, (n, 2)), rng.uniform(-5, 5, n), rng.uniform(0, 6, n)])
    t = time.time()
    step(
        states,
        rng.uniform(-1, 1, (n, 2)) * 0.5,
        np.tile([2.0, 700.0, 0.5], (n, 1)),
        rng.uniform(0.1, 10, n),
        integrator="rk45",
    )
    rk45_per_step = (time.time() - t) / n
    transitions = (n_train + n_val) * 2 * 100
    res |= {
        "transitions": transitions,
        "rk45_s_per_step": rk45_per_step,
        "rk45_estimate_hours": rk45_per_step * transitions / 3600,
    }
    return res


def naive_elbo_loss(
    model: TradynModel, b: dict[str, torch.Tensor], cfg: TrainConfig, generator: torch.Generator
) -> torch.Tensor:
    """The same loss computed the straightforward way: a per-step GRU-cell loop for every term."""
    obs, u = b["target_obs"], b["target_actions"]
    n_steps = u.shape[1]
    s = model.normalise(obs[..., :STATE_DIM])
    z_c = model.aggregate(
        model.transition_codes(b["context_obs"], b["context_actions"], b["context_next_obs"]), b["context_mask"]
    )
    z_post = torch.maximum(z_c, model.transition_codes(obs[:, :-1], u, obs[:, 1:]).amax(1))
    mean_c, var_c = model.belief_from_code(z_c)
    mean_p, var_p = model.belief_from_code(z_post)
    beta = mean_p + var_p.sqrt() * torch.randn(mean_p.shape, generator=generator)
    cell = torch.nn.GRUCell(model.gru.input_size, model.gru.hidden_size)
    cell.weight_ih, cell.weight_hh = model.gru.weight_ih_l0, model.gru.weight_hh_l0
    cell.bias_ih, cell.bias_hh = model.gru.bias_ih_l0, model.gru.bias_hh_l0
    h = model.encode_state(obs[:, 0])
    nll = torch.zeros(())
    for t in range(n_steps):
        parts = [model.e_u(u[:, t]), model.e_beta(beta)]
        if model.config.terrain_lookup:
            parts.insert(0, model.e_tau(obs[:, t, STATE_DIM:]))
        x = torch.cat(parts, -1)
        h = cell(x, h)
        h_true = model.encode_state(obs[:, t])
        nll = nll + gaussian_nll(*model.decode(h), s[:, t + 1]).mean()
        nll = nll + gaussian_nll(*model.decode(cell(x, h_true)), s[:, t + 1]).mean()
        nll = nll + gaussian_nll(*model.decode(h_true), s[:, t]).mean()
    kl = kl_diag(mean_p, var_p, mean_c, var_c).clamp(min=cfg.free_bits).sum(-1).mean()
    return nll + cfg.kl_weight * kl


def bench_training(batch_size: int = 64, iters: int = 6, data_settings: int = 2000) -> dict:
    """Training sequences/s: naive per-step loop vs fused GRU (float32) vs fused GRU with bf16 autocast."""
    ds = generate_dataset(DataConfig(n_train=data_settings, n_val=10), progress=False)
    cfg = TrainConfig(batch_size=batch_size)
    out = {}
    for name in ("naive", "fused_fp32", "fused_bf16"):
        torch.manual_seed(0)
        model = TradynModel(terrain_lookup=True)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3, eps=1e-4)
        rng = np.random.default_rng(0)
        gen = torch.Generator().manual_seed(0)
        times = []
        for _ in range(iters + 2):
            b = batch_to_torch(sample_batch(ds.train, rng, batch_size), torch.device("cpu"))
            t = time.time()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=name == "fused_bf16"):
                loss = naive_elbo_loss(model, b, cfg, gen) if name == "naive" else elbo_loss(model, b, cfg, gen)[0]
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.time() - t)
        out[name] = batch_size / float(np.median(times[2:]))
    out["speedup_fp32"] = out["fused_fp32"] / out["naive"]
    out["speedup_bf16"] = out["fused_bf16"] / out["naive"]
    return out


def bench_training_memory(batch_size: int = 512) -> dict:
    """Peak RSS (MB) of a fresh process training at paper scale (full dataset, batch 512) for a few steps."""
    code = (
        "import json,resource,torch;from tradyn_agent.training.data import DataConfig,generate_dataset,sample_batch;"
        "from tradyn_agent.training.train import TrainConfig,elbo_loss,batch_to_torch;from tradyn_agent.model.network import TradynModel;"
        "import numpy as np;ds=generate_dataset(DataConfig(),progress=False);m=TradynModel();o=torch.optim.Adam(m.parameters());"
        f"cfg=TrainConfig(batch_size={batch_size},bf16=True);r=np.random.default_rng(0);g=torch.Generator().manual_seed(0)\n"
        f"for _ in range(3):\n b=batch_to_torch(sample_batch(ds.train,r,{batch_size}),torch.device('cpu'))\n"
        " with torch.autocast('cpu',dtype=torch.bfloat16):\n  l=elbo_loss(m,b,cfg,g)[0]\n o.zero_grad();l.backward();o.step()\n"
        "print(json.dumps({'peak_rss_mb':resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/1024}))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_planning(presets: tuple[str, ...] = ("fast", "paper"), steps: int = 3) -> dict:
    """Latency of one control step for one task and model evaluations per step, per preset."""
    import gymnasium as gym

    import tradyn_env  # noqa: F401
    from tradyn_agent.planning.policy import MPCPolicy

    runs = [(f"{p}{'_bf16' if bf16 else ''}", p, bf16, "tradyn") for p in presets for bf16 in (False, True)]
    out = {}
    for key, preset, bf16, name in runs:
        env = gym.make("TerrainUnicycle-v0", terrain="test")
        policy = MPCPolicy.from_pretrained(env, model=name, preset=preset, bf16=bf16)
        obs, _ = env.reset(seed=0)
        policy.predict(obs)  # warm-up (terrain table, kernels)
        times = []
        n = steps if preset == "paper" else 5 * steps
        for _ in range(n):
            t = time.time()
            action, _ = policy.predict(obs)
            times.append(time.time() - t)
            obs, *_ = env.step(action)
        out[key] = {
            "ms_per_step": 1000 * float(np.median(times)),
            "evaluations_per_step": policy.planner.evaluations() * len(policy.models),
        }
    return out


BENCHMARKS = {
    "data": bench_data,
    "training": bench_training,
    "training-memory": bench_training_memory,
    "planning": bench_planning,
}


def flatten(results: dict, prefix: str = "") -> list[tuple[str, float]]:
    """``(dotted measure name, value)`` of nested results (``{"fast": {"ms_per_step": 4}}`` -> ``fast.ms_per_step``)."""
    rows = []
    for key, value in results.items():
        if isinstance(value, dict):
            rows += flatten(value, f"{prefix}{key}.")
        else:
            rows.append((f"{prefix}{key}", value))
    return rows


def results_table(results: dict) -> str:
    """Benchmark results as a text table (units are in the measure names: ``_s``, ``_ms``, ``_mb``)."""
    from tradyn_agent.infra.tables import text_table

    rows = [[name, key, f"{value:.4g}"] for name, res in results.items() for key, value in flatten(res)]
    return text_table(["benchmark", "measure", "value"], rows, left=2)


BENCHMARK_THREADS = {"data": "batched", "training": "training", "training-memory": "training", "planning": "single"}
"""The kind of work of each benchmark: its default threads (:func:`tradyn_agent.infra.runtime.default_threads`)."""


def run_benchmarks(which: str = "all", threads: int | None = None) -> tuple[dict, dict]:
    """Run the benchmark ``which`` (a key of :data:`BENCHMARKS`, or ``"all"``), each with its
    default threads unless ``threads`` is given; returns ``(results by benchmark, provenance)``."""
    from tradyn_agent.infra.provenance import run_metadata
    from tradyn_agent.infra.runtime import set_threads

    if which != "all" and which not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {which!r}; choose 'all' or one of {list(BENCHMARKS)}")
    results = {}
    for name in list(BENCHMARKS) if which == "all" else [which]:
        set_threads(threads, BENCHMARK_THREADS[name])
        t = time.time()
        results[name] = BENCHMARKS[name]()
        print(f"{name}: done in {time.time() - t:.0f} s")
    provenance = run_metadata(threads=torch.get_num_threads(), command=f"tradyn benchmark {which}")
    return results, provenance


def cmd_benchmark(args: argparse.Namespace) -> None:
    results, provenance = run_benchmarks(args.which, args.threads)
    print(results_table(results))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plain = json.loads(json.dumps(results, default=float))  # numpy scalars as numbers
    write_json(out / "benchmark.json", {**plain, "provenance": provenance})
    print(f"wrote {out / 'benchmark.json'}")


def register_cli(subparsers) -> None:
    """Add ``tradyn benchmark`` to the CLI."""
    from tradyn_agent.infra.runtime import available_cores, default_threads

    p = subparsers.add_parser("benchmark", help="benchmarks of data generation, training and planning")
    p.add_argument(
        "which", nargs="?", default="all", choices=["all", *BENCHMARKS], help="which benchmark (default: all)"
    )
    p.add_argument("--out", default="results/benchmark", help="folder for benchmark.json (default: %(default)s)")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help="torch CPU threads (default: the free cores, now "
        f"{default_threads('batched')} of {available_cores()}; see docs/performance.md#threads)",
    )
    p.set_defaults(func=cmd_benchmark)
