"""Teach a trained model's context encoder the robot's throttle-to-mass ratio before fine-tuning.

Usage: python scripts/pretrain_context.py IN.safetensors OUT.safetensors [--steps 600] [--data PATH]

Why: the shipped models' context belief encoded the steer gain and nothing of
``k_throttle / mass`` (linear-probe R^2 0.00), and an auxiliary loss in joint training
(``tradyn train --param-weight``) did not move it: the decoder, tuned to the old belief, pushes
back. This script trains only the context path (transition encoder and belief-mean head) so that
the first two belief dimensions give the standardised ``log(k_throttle / mass)`` and ``k_steer``
(``tradyn_agent.train.param_targets``), while the other dimensions are held at the input model's
values (distillation), so the decoder keeps working. The result is the starting point of a
``tradyn train --init-from OUT --param-weight ...`` run (docs/training.md).
"""

import argparse

import numpy as np
import torch

from tradyn_agent.data import load_dataset, sample_batch
from tradyn_agent.model import TradynModel
from tradyn_agent.train import batch_to_torch, param_targets


def beliefs(model: TradynModel, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Belief means from the context set alone and from context plus target window, each (B, beta_dim)."""
    z_c = model.aggregate(
        model.transition_codes(b["context_obs"], b["context_actions"], b["context_next_obs"]), b["context_mask"]
    )
    z_t = model.transition_codes(b["target_obs"][:, :-1], b["target_actions"], b["target_obs"][:, 1:]).amax(1)
    return model.belief_from_code(z_c)[0], model.belief_from_code(torch.maximum(z_c, z_t))[0]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model_in")
    p.add_argument("model_out")
    p.add_argument("--data", default="data/tradyn-data.npz")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.manual_seed(args.seed)
    data = load_dataset(args.data)
    model = TradynModel.load(args.model_in).train()
    frozen = TradynModel.load(args.model_in).eval()
    params = list(model.e_trans.parameters()) + list(model.d_beta_mean.parameters())
    opt = torch.optim.Adam(params, lr=args.lr)
    rng = np.random.default_rng([args.seed, 17])
    dev = torch.device("cpu")
    for step in range(args.steps + 1):
        b = batch_to_torch(sample_batch(data.train, rng, args.batch_size), dev)
        y = param_targets(b["params"]).float()
        mean_c, mean_p = beliefs(model, b)
        with torch.no_grad():
            old_c, old_p = beliefs(frozen, b)
        # The context-only belief cannot know the robot from an empty or tiny set: weight its
        # parameter error by the share of the maximum context size it saw.
        share = b["context_mask"].float().mean(1, keepdim=True)
        fit = ((mean_p[:, :2] - y) ** 2).mean() + (share * (mean_c[:, :2] - y) ** 2).mean()
        keep = ((mean_p[:, 2:] - old_p[:, 2:]) ** 2).mean() + ((mean_c[:, 2:] - old_c[:, 2:]) ** 2).mean()
        loss = fit + keep
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 100 == 0:
            err = ((mean_p[:, :2] - y) ** 2).mean(0).tolist()
            print(
                f"step {step}: posterior mse ratio {err[0]:.4f} steer {err[1]:.4f} (target var {y.var(0)[0]:.3f}); keep {keep.item():.4f}"
            )
    model.eval().save(args.model_out)
    print(f"wrote {args.model_out}")


if __name__ == "__main__":
    main()
