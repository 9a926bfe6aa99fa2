"""Draw your own terrain (or load a PNG), pick a robot, and plan on it with the model and the oracle.

python examples/custom_terrain.py --png my_map.png
"""

import argparse

import gymnasium as gym
import numpy as np

import tradyn_env  # noqa: F401
from tradyn_agent import MPCPolicy, OraclePolicy, collect_calibration
from tradyn_agent.planning.optimizer import PlannerConfig
from tradyn_env import RobotParams, Terrain


def draw_terrain(size: int = 200) -> Terrain:
    """A moderate background (red 110: mu ~ 1.9) with a slippery river and a sticky square."""
    rgb = np.zeros((size, size, 3), dtype=np.uint8)
    rgb[:] = (110, 140, 90)
    rows, cols = np.mgrid[0:size, 0:size]
    y, x = 1 - (rows + 0.5) / size, (cols + 0.5) / size  # metres; y points up
    rgb[np.abs(y - (0.5 + 0.15 * np.sin(6 * x))) < 0.06] = (20, 120, 220)  # river: mu ~ 0.16
    rgb[(np.abs(x - 0.75) < 0.12) & (np.abs(y - 0.25) < 0.12)] = (235, 80, 40)  # sticky: mu ~ 8.5
    return Terrain(rgb, name="river")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--png", default=None, help="load this image instead of drawing one")
    parser.add_argument("--tiny", action="store_true", help="a tiny planner budget (for tests)")
    args = parser.parse_args()

    terrain = Terrain.from_png(args.png) if args.png else draw_terrain()
    robot = RobotParams(mass=2.0, k_throttle=800.0, k_steer=0.5)
    env = gym.make("TerrainUnicycle-v0", terrain=terrain, robot=robot)
    preset = PlannerConfig(method="icem", horizon=8, population=16, elites=4, iterations=1) if args.tiny else "fast"
    task = {"state": [0.15, 0.15, 0.0, 0.0], "goal": [0.8, 0.85]}
    for name in ("tradyn", "oracle"):
        obs, _ = env.reset(seed=0, options=task)
        if name == "oracle":
            policy = OraclePolicy.from_env(env, preset=preset)
        else:
            policy = MPCPolicy.from_pretrained(env, preset=preset, online_calibration=False)
            policy.calibrate(*collect_calibration(env, n=10, seed=0))
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        print(f"{name:7s}: distance {100 * info['distance']:.1f} cm, energy {info['throttle_energy']:.2f}")


if __name__ == "__main__":
    main()
