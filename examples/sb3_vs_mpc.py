"""Train SAC briefly on TerrainUnicycle-v0 and compare it with TRADYN's MPC through SB3's ``evaluate_policy``.

Every agent (and a random policy) runs on the benchmark's tasks, the first ``--episodes`` tasks of
the published test set test/0: the evaluation env plays that task set (``task_set="test/0"``),
and the seeded first reset before each agent restarts it at task 0. The MPC policy calibrates
online from its own transitions (``MPCPolicy.from_pretrained(env)``); for the
paper's per-episode calibration see ``tradyn baselines evaluate``.

    python examples/sb3_vs_mpc.py --timesteps 3000 --episodes 5
"""

from __future__ import annotations

import argparse
import tempfile
import time

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import tradyn_env  # noqa: F401 - registers TerrainUnicycle-v0
from tradyn_agent import MPCPolicy
from tradyn_agent.baselines import RandomPolicy, train_baseline


def evaluate(make_policy, episodes: int, seed: int) -> dict[str, float]:
    """Mean return, success rate (5 cm), throttle energy, final distance (m) and seconds per step."""
    venv = DummyVecEnv([lambda: Monitor(gym.make("TerrainUnicycle-v0", task_set="test/0"))])
    policy = make_policy(venv.envs[0])
    venv.seed(seed)  # a seeded reset restarts the task set: episode i plays task i of test/0
    finals = []

    def record_final_info(locals_: dict, globals_: dict) -> None:
        if locals_["done"]:
            finals.append(locals_["info"])

    t0 = time.perf_counter()
    returns, lengths = evaluate_policy(
        policy, venv, n_eval_episodes=episodes, return_episode_rewards=True, callback=record_final_info
    )
    seconds = time.perf_counter() - t0
    return {
        "return": sum(returns) / len(returns),
        "success": sum(i["is_success"] for i in finals) / len(finals),
        "energy": sum(i["throttle_energy"] for i in finals) / len(finals),
        "distance": sum(i["distance"] for i in finals) / len(finals),
        "s_per_step": seconds / sum(lengths),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=3000, help="SAC training env steps (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes per agent (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="fast", choices=("fast", "paper"), help="MPC planner preset")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        path = train_baseline("sac", args.timesteps, args.seed, out, progress=False)
        print(f"trained SAC for {args.timesteps} env steps in {time.perf_counter() - t0:.1f} s")
        sac = SAC.load(path, device="cpu")

    agents = {
        "sac": lambda env: sac,
        "mpc": lambda env: MPCPolicy.from_pretrained(env, preset=args.preset),
        "random": lambda env: RandomPolicy(env.action_space, seed=args.seed),
    }
    print(f"{'agent':<8} {'return':>8} {'success@5cm':>12} {'energy':>8} {'distance':>9} {'ms/step':>8}")
    for name, make_policy in agents.items():
        m = evaluate(make_policy, args.episodes, args.seed)
        print(
            f"{name:<8} {m['return']:8.2f} {100 * m['success']:11.0f}% {m['energy']:8.2f} "
            f"{100 * m['distance']:7.1f}cm {1000 * m['s_per_step']:8.2f}"
        )


if __name__ == "__main__":
    main()
