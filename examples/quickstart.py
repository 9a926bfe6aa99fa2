"""Make the env, drive it with random actions, and render the episode as a GIF.

python examples/quickstart.py --out quickstart.gif
"""

import argparse

import gymnasium as gym
import numpy as np

import tradyn_env  # noqa: F401  (registers TerrainUnicycle-v0)
from tradyn_env.render import save_gif


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="quickstart.gif")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = gym.make("TerrainUnicycle-v0", terrain="test", render_mode="rgb_array")
    obs, info = env.reset(seed=args.seed)
    env.action_space.seed(args.seed)
    frames = [env.render()]
    total_reward, done = 0.0, False
    while not done:
        action = env.action_space.sample() * np.array([0.2, 1.0], dtype=np.float32)  # gentle throttle
        obs, reward, terminated, truncated, info = env.step(action)
        frames.append(env.render())
        total_reward += reward
        done = terminated or truncated
    save_gif(frames, args.out)
    print(
        f"return {total_reward:.2f}, final distance {info['distance']:.3f} m, energy {info['throttle_energy']:.2f}; wrote {args.out}"
    )


if __name__ == "__main__":
    main()
