"""Plan with the shipped TRADYN model (MPC) in a plain Gymnasium loop.

python examples/plan_with_pretrained.py --episodes 3
"""

import argparse

import gymnasium as gym

import tradyn_env  # noqa: F401
from tradyn_agent import MPCPolicy, collect_calibration
from tradyn_agent.planning.optimizer import PlannerConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--tiny", action="store_true", help="a tiny planner budget (for tests)")
    args = parser.parse_args()

    env = gym.make("TerrainUnicycle-v0", terrain="test")
    preset = PlannerConfig(method="icem", horizon=8, population=16, elites=4, iterations=1) if args.tiny else "fast"
    policy = MPCPolicy.from_pretrained(env, preset=preset, online_calibration=False)
    for episode in range(args.episodes):
        obs, info = env.reset(seed=episode)
        policy.calibrate(*collect_calibration(env, n=10, seed=episode))  # paper protocol: 10 transitions
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        print(
            f"episode {episode}: distance {100 * info['distance']:.1f} cm, energy {info['throttle_energy']:.2f}, success {info['is_success']}"
        )


if __name__ == "__main__":
    main()
