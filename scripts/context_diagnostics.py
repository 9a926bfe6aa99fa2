"""What a model's context belief knows about the robot: linear probes and a throttle test.

Usage: python scripts/context_diagnostics.py [MODEL ...]   (names of shipped models or .safetensors files;
default: the two shipped models)

1. Probe: 10 context transitions from each of 3,000 validation settings (data/tradyn-data.npz)
   are encoded; a least-squares linear map from the belief mean (and from the aggregated code)
   to each robot quantity is fitted on 2,000 settings and scored (R^2) on the other 1,000.
2. Throttle test (lookup models): on 30 test tasks, three robots with k_throttle / mass = 125,
   333 and 1000 N/kg (k_steer 0.5) drive 8 steps of throttle 0.3, steer 0, from the task's start
   state; the model predicts the distance travelled from each robot's 10 calibration transitions
   and from an empty context.

Used for docs/training.md and docs/results.md.
"""

import sys

import gymnasium as gym
import numpy as np
import torch

import tradyn_env  # noqa: F401  (registers the env)
from tradyn_agent import collect_calibration
from tradyn_agent.data import load_dataset
from tradyn_agent.model import TradynModel
from tradyn_agent.pretrained import PRETRAINED, load_model
from tradyn_agent.tasksets import draw_tasks
from tradyn_env.dynamics import RobotParams


def probe(model: TradynModel, split, n: int = 3000, k: int = 10, seed: int = 0) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(seed)
    obs, act, par = split.obs[:n], split.actions[:n], split.params[:n]
    idx = rng.integers(act.shape[2], size=(len(obs), k))
    o = np.take_along_axis(obs[:, 1, :-1], idx[..., None], 1)
    no = np.take_along_axis(obs[:, 1, 1:], idx[..., None], 1)
    a = np.take_along_axis(act[:, 1], idx[..., None], 1)
    with torch.no_grad():
        z = model.aggregate(model.transition_codes(*(torch.as_tensor(x) for x in (o, a, no))))
        mean = model.belief_from_code(z)[0]
    targets = {
        "log(k_throttle/mass)": np.log(par[:, 1] / par[:, 0]),
        "k_steer": par[:, 2],
        "log mass": np.log(par[:, 0]),
        "log k_throttle": np.log(par[:, 1]),
    }
    out = {}
    for feature, x in (("belief mean", mean.numpy()), ("code", z.numpy())):
        x1 = np.column_stack([x, np.ones(len(x))])
        fit, test = slice(0, 2 * n // 3), slice(2 * n // 3, None)
        out[feature] = {}
        for name, y in targets.items():
            w = np.linalg.lstsq(x1[fit], y[fit], rcond=None)[0]
            out[feature][name] = float(1 - ((x1[test] @ w - y[test]) ** 2).mean() / y[test].var())
    return out


def throttle_test(model: TradynModel, n_tasks: int = 30, throttle: float = 0.3, steps: int = 8) -> dict:
    env = gym.make("TerrainUnicycle-v0", terrain="test")
    robots = {125: RobotParams(4.0, 500.0, 0.5), 333: RobotParams(2.4, 800.0, 0.5), 1000: RobotParams(1.0, 1000.0, 0.5)}
    rows = {r: {"true": [], "calibrated": [], "empty": []} for r in robots}
    u = np.tile(np.array([throttle, 0.0], np.float32), (1, steps, 1))
    for task, drawn in enumerate(draw_tasks(n_tasks, seed=0, split="tuning")):
        start = dict(state=drawn.state, goal=drawn.goal, terrain=drawn.terrain_index)
        base = env.unwrapped
        for ratio, robot in robots.items():
            env.reset(options=dict(start, robot=robot))
            ctx = collect_calibration(env, 10, seed=task)
            x0 = ctx[0][:1, :8]
            for _ in range(steps):
                env.step(u[0, 0])
            rows[ratio]["true"].append(float(np.linalg.norm(base.state[:2] - base.start[:2])))
            for key, context in (("calibrated", tuple(x[None, :, :8] for x in ctx)), ("empty", None)):
                with torch.no_grad():
                    mean, _ = model.rollout(x0, u, base.terrain, context=context)
                rows[ratio][key].append(float(np.linalg.norm(mean[0, -1, :2].numpy() - x0[0, :2])))
    return {r: {k: float(np.mean(v)) for k, v in d.items()} for r, d in rows.items()}


def main() -> None:
    torch.set_num_threads(2)
    names = sys.argv[1:] or list(PRETRAINED)
    val = load_dataset("data/tradyn-data.npz").val
    for name in names:
        model = load_model(name)
        for feature, scores in probe(model, val).items():
            print(f"{name}: probe R^2 from the {feature}: " + ", ".join(f"{k} {v:.2f}" for k, v in scores.items()))
        if model.config.terrain_lookup:
            for ratio, d in throttle_test(model).items():
                print(
                    f"{name}: ratio {ratio} N/kg: travelled {100 * d['true']:.1f} cm, predicted calibrated "
                    f"{100 * d['calibrated']:.1f} cm, empty context {100 * d['empty']:.1f} cm"
                )


if __name__ == "__main__":
    main()
