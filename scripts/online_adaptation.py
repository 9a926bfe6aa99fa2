"""Does refining the belief by gradient steps on the episode's own transitions save energy?

The amortised context encoder barely changes its belief when the policy's own transitions are
added (online calibration). This experiment instead refines beta at every control step: starting
from the previous step's estimate (the calibrated belief at the first), a few Adam steps minimise
the open-loop position error of the model over windows of the episode so far (every start in the
last ``2 * window`` steps, predicting ``window`` steps) plus the belief's prior,
``sum |x_pred - x_true|^2 / sigma^2 + prior_weight * sum (beta - mean)^2 / var``.
Compares lookup + calibration with and without it (``fast``, bf16) on tasks of a tuning seed.

    python scripts/online_adaptation.py --seed 8 --tasks 40 [--window 5 --prior-weight 1 --iters 20]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tradyn_agent.argtypes import tuning_seed
from tradyn_agent.evaluation import failure_counts, make_tasks, model_policy_factory, run_planning
from tradyn_agent.policy import MPCPolicy
from tradyn_agent.pretrained import load_model


class AdaptiveMPC(MPCPolicy):
    """``MPCPolicy`` (one model) whose belief is refined on the episode's transitions at each step."""

    def __init__(self, *args, window: int, prior_weight: float, iters: int, sigma_m: float = 0.01, **kwargs):
        super().__init__(*args, **kwargs)
        self.window, self.prior_weight, self.iters, self.sigma_m = window, prior_weight, iters, sigma_m

    def reset(self, n_envs: int | None = None) -> None:
        n = self._n if n_envs is None else n_envs
        self._seen = [[] for _ in range(n)]  # observations (8,) of the episode
        self._done = [[] for _ in range(n)]  # actions (2,) executed between them
        self._estimate = [None] * n
        super().reset(n_envs)

    def _start(self, rows: np.ndarray) -> None:
        for r in rows:
            self._seen[r], self._done[r], self._estimate[r] = [], [], None
        super()._start(rows)

    def _observe(self, obs: np.ndarray) -> None:
        prev = self._prev_obs
        super()._observe(obs)
        for r in range(self._n):
            continuing = prev is not None and np.isfinite(prev[r, 0]) and bool(self._seen[r])
            if continuing:
                self._done[r].append(self._last_actions[r].copy())
            if continuing or not self._seen[r]:
                self._seen[r].append(obs[r, :8].astype(np.float32).copy())

    def belief(self, rows: np.ndarray, member: int = 0) -> torch.Tensor:
        prior, var = self.belief_distribution(rows, member)
        steps = min(len(self._done[r]) for r in rows)
        length = min(self.window, steps)
        if length < 3 or self._calibration is None:
            return prior
        starts = range(max(0, steps - 2 * self.window), steps - length + 1)
        x0 = np.stack([np.stack([self._seen[r][s] for s in starts]) for r in rows])  # (R, S, 8)
        u = np.stack([np.stack([np.stack(self._done[r][s : s + length]) for s in starts]) for r in rows])
        y = np.stack([np.stack([np.stack(self._seen[r][s + 1 : s + length + 1])[:, :2] for s in starts]) for r in rows])
        n_rows, n_starts = x0.shape[:2]
        m = self.model
        with torch.inference_mode(False), torch.enable_grad():
            mean, var = prior.clone(), var.clone()
            init = torch.stack(
                [mean[i] if self._estimate[r] is None else self._estimate[r] for i, r in enumerate(rows)]
            )
            beta = init.clone().requires_grad_(True)
            opt = torch.optim.Adam([beta], lr=0.05)
            ids = torch.as_tensor(self._map_ids[rows]).repeat_interleave(n_starts)
            index = torch.arange(n_rows).repeat_interleave(n_starts)
            x0_t, u_t = torch.as_tensor(x0.reshape(-1, 8)), torch.as_tensor(u.reshape(-1, length, 2))
            y_t = torch.as_tensor(y)
            for _ in range(self.iters):
                opt.zero_grad()
                pred, _ = m.predict(x0_t, u_t, beta, self._table, ids, return_var=False, beta_index=index)
                xy = (pred[..., :2] * m.state_scale[:2] + m.state_offset[:2]).reshape(y_t.shape)
                fit = ((xy - y_t) ** 2).sum((-1, -2, -3)) / self.sigma_m**2 / n_starts
                loss = fit + self.prior_weight * ((beta - mean) ** 2 / var).sum(-1)
                loss.sum().backward()
                opt.step()
            out = beta.detach()
        for i, r in enumerate(rows):
            self._estimate[r] = out[i].clone()
        return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=tuning_seed, default=8)
    p.add_argument("--tasks", type=int, default=40)
    p.add_argument("--model", default="tradyn", help="shipped name or .safetensors file")
    p.add_argument("--window", type=int, default=5)
    p.add_argument("--prior-weight", type=float, default=1.0)
    p.add_argument("--iters", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model)
    for w in model.parameters():
        w.requires_grad_(False)
    taskset = make_tasks(args.tasks, seed=args.seed)
    plain = model_policy_factory(model, True, "fast", args.seed, bf16=True)

    def adaptive(env):
        return AdaptiveMPC(
            model,
            lambda: env.agent_terrains,
            seed=args.seed,
            bf16=True,
            window=args.window,
            prior_weight=args.prior_weight,
            iters=args.iters,
        )

    print(f"{args.tasks} tasks of seed {args.seed}; +T+C, fast, bf16")
    print("belief | mean energy | energy in steps 25-50 | failures 10 / 5 / 1 cm | wall s")
    for name, factory in (("calibrated (as shipped)", plain), ("refined online", adaptive)):
        r = run_planning(factory, taskset, calibrate=True, progress=False)
        fails = " / ".join(str(v) for v in failure_counts(r["final_distance"]).values())
        late = (r["actions"][:, 25:, 0] ** 2).sum(1).mean()
        print(f"{name} | {r['energy'].mean():.3f} | {late:.3f} | {fails} | {float(r['seconds']):.0f}")


if __name__ == "__main__":
    main()
