"""Collect colored-noise transitions with the natively batched vector env.

python examples/vector_env.py --num-envs 1024 --steps 100
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import tradyn_env
from tradyn_env import colored_noise_actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()

    envs = gym.make_vec("TerrainUnicycle-v0", num_envs=args.num_envs, max_episode_steps=args.steps + 1)
    obs, _ = envs.reset(seed=0)
    actions = colored_noise_actions(np.random.default_rng(0), args.steps, (args.num_envs,))
    observations = [obs]
    t0 = time.time()
    for t in range(args.steps):
        obs, reward, terminated, truncated, info = envs.step(actions[:, t])
        observations.append(obs)
    seconds = time.time() - t0
    data = np.stack(observations, axis=1)  # (num_envs, steps + 1, 10)
    print(f"collected {data.shape} in {seconds:.2f} s ({args.num_envs * args.steps / seconds:,.0f} env-steps/s)")
    print(
        f"terrains used: {sorted({t.terrain_index for t in envs.unwrapped.tasks})[:10]}... of {tradyn_env.TRAIN_TERRAINS[-1] + 1}"
    )


if __name__ == "__main__":
    main()
