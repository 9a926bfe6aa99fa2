"""Control-step latency of the planning costs: the paper cost (final state only) against costs that
read the whole predicted trajectory, and optionally the paper cost of another commit (A/B).

    python benchmarks/bench_costs.py --baseline b51275e --write-docs

Every measurement runs in its own process (``--worker``), with the variants interleaved round by
round, so that a busy machine slows all of them alike; the table gives the median over rounds of
each process's median step time, and the ratio to the paper cost of this tree. With
``--baseline REV`` the paper cost is also timed on commit ``REV`` (checked out into a temporary
git worktree): the same planner before a change. Writes the ``bench-costs`` section of
docs/performance.md with ``--write-docs``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COSTS = {
    "paper": "the paper cost (final state only)",
    "reward-terminal": '`cost="reward"`, `reward_mode="terminal"` (final state only)',
    "reward-distance": '`cost="reward"`, `reward_mode="distance"` (the whole trajectory)',
    "keep-out": "paper cost + a keep-out disc (the whole trajectory; examples/plan_with_cost.py)",
}


def worker(cost: str, tasks: int, steps: int, threads: int) -> list[float]:
    """Seconds of ``steps`` control steps (after one warm-up step) of ``fast`` MPC on ``tasks`` tasks."""
    import gymnasium as gym
    import torch

    import tradyn_env  # noqa: F401
    from tradyn_agent import MPCPolicy

    torch.set_num_threads(threads)
    reward_mode = "distance" if cost == "reward-distance" else "terminal" if cost == "reward-terminal" else None
    kwargs = {"terrain": "test"} | ({} if reward_mode is None else {"reward_mode": reward_mode})
    env = gym.make_vec("TerrainUnicycle-v0", num_envs=tasks, **kwargs) if tasks > 1 else gym.make(ENV, **kwargs)
    extra = {}
    if cost.startswith("reward"):
        extra["cost"] = "reward"
    elif cost == "keep-out":
        sys.path.insert(0, str(ROOT / "examples"))
        from plan_with_cost import CENTRE, RADIUS, KeepOut

        extra["cost"] = KeepOut(CENTRE, RADIUS)
    # "paper" passes no cost (older commits have none); float32 on every CPU, as the table says
    policy = MPCPolicy.from_pretrained(env, bf16=False, **extra)
    obs, _ = env.reset(seed=0)
    times = []
    for i in range(steps + 1):
        t = time.perf_counter()
        action, _ = policy.predict(obs)
        if i:  # the first step builds the terrain table and warms the kernels
            times.append(time.perf_counter() - t)
        obs, *_ = env.step(action)
    return times


ENV = "TerrainUnicycle-v0"


def measure(tree: Path, cost: str, tasks: int, steps: int, threads: int) -> float:
    """Median step time (ms) of one worker process that imports tradyn from ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": str(threads)}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", cost, str(tasks), str(steps), str(threads)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree, check=True).stdout
    return 1000 * statistics.median(json.loads(out.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", nargs=4, metavar=("COST", "TASKS", "STEPS", "THREADS"), help=argparse.SUPPRESS)
    parser.add_argument("--baseline", default=None, help="also time the paper cost at this commit (A/B)")
    parser.add_argument("--tasks", type=int, nargs="+", default=[1, 150], help="tasks planned at once")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    if args.worker:
        cost, tasks, steps, threads = args.worker
        print(json.dumps(worker(cost, int(tasks), int(steps), int(threads))))
        return

    from tradyn_agent.infra.files import write_marked_section
    from tradyn_agent.infra.provenance import machine_description, short_commit

    with tempfile.TemporaryDirectory() as tmp:
        trees = {name: ROOT for name in COSTS}
        if args.baseline:
            base = Path(tmp) / "baseline"
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.baseline], check=True
            )
            trees = {f"paper @ {args.baseline}": base, **trees}
        try:
            results: dict[tuple[str, int], list[float]] = {}
            for r in range(args.rounds):
                for tasks in args.tasks:
                    steps = 10 if tasks == 1 else 2
                    for name, tree in trees.items():
                        cost = "paper" if name.startswith("paper @") else name
                        ms = measure(tree, cost, tasks, steps, args.threads)
                        results.setdefault((name, tasks), []).append(ms)
                        print(f"round {r}: {name}, {tasks} task(s): {ms:.1f} ms", flush=True)
        finally:
            if args.baseline:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    lines = [
        f"*`fast` preset, shipped `tradyn` model, float32, {args.threads} thread(s), {args.rounds} interleaved rounds "
        f"(one process per measurement) · commit {short_commit()} · {machine_description()}.*",
        "",
        "| cost | "
        + " | ".join(f"{t} task{'s' if t > 1 else ''}: ms per step (ratio) [quartiles over rounds]" for t in args.tasks)
        + " |",
        "|---|" + "---:|" * len(args.tasks),
    ]
    for name in trees:
        cells = []
        for tasks in args.tasks:
            rounds = results[(name, tasks)]
            ms, ref = statistics.median(rounds), statistics.median(results[("paper", tasks)])
            q1, _, q3 = statistics.quantiles(rounds, n=4) if len(rounds) > 1 else (ms, ms, ms)
            cells.append(f"{ms:.1f} ({ms / ref:.2f}) [{q1:.0f}-{q3:.0f}]")
        label = f"the paper cost at commit {name.split('@ ')[1]}" if name.startswith("paper @") else COSTS[name]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    print(table)
    if args.write_docs:
        write_marked_section(ROOT / "docs" / "performance.md", "bench-costs", table)


if __name__ == "__main__":
    main()
