"""ELBO training of :class:`TradynModel` with validation, best/last checkpoints and exact resume.

Loss per item (negative ELBO, reference notes "Model and training"): Gaussian negative
log-likelihoods of reconstruction (``x_n`` from ``e_x(x_n)``), single-step prediction and
multi-step open-loop prediction over the 50-step window, summed over steps and state dimensions,
plus ``kl_weight * sum_d max(KL_d(q(beta|C u D) || q(beta|C)), free_bits)`` and
``prior_weight * sum_d max(KL_d(q(beta|{}) || N(0, I)), prior_free_bits)``; mean over the batch.

During training the terrain features come from the true states, so the GRU's input gates are
known for the whole window before the recurrence runs, and the single-step and reconstruction
terms batch over all time steps.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import time
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.profiler import record_function
from tqdm.auto import tqdm

from tradyn_agent.configs import TrainConfig
from tradyn_agent.infra.bf16 import bf16_autocast, bf16_products
from tradyn_agent.infra.files import atomic_path
from tradyn_agent.infra.interrupts import JobInterrupted, stop_on_signals, stop_requested, stop_signal
from tradyn_agent.model.lookup import TerrainTable
from tradyn_agent.model.network import STATE_DIM, TradynModel, gaussian_nll, kl_diag
from tradyn_agent.training.data import Batch, Dataset, load_dataset, sample_batch
from tradyn_env.dynamics import PAPER_PARAM_RANGES
from tradyn_env.terrain import builtin_terrain


def batch_to_torch(batch: Batch, device: torch.device) -> dict[str, torch.Tensor]:
    """Numpy batch -> float32 tensors on ``device``."""
    out = {k: torch.as_tensor(getattr(batch, k), device=device) for k in batch.__dataclass_fields__}
    out["context_mask"] = out["context_mask"].bool()
    return out


def warmup_fraction(cfg: TrainConfig, step: int | None) -> float:
    """Progress of the warm-up in [0, 1] at a training step (None or no warm-up: 1)."""
    if step is None or cfg.kl_warmup_steps == 0:
        return 1.0
    return min(max(step / cfg.kl_warmup_steps, 0.0), 1.0)


def kl_weight_at(cfg: TrainConfig, step: int | None) -> float:
    """The KL weight at a training step (None: the final weight), following the warm-up schedule."""
    frac = warmup_fraction(cfg, step)
    return cfg.kl_weight * (cfg.kl_warmup_start + (1.0 - cfg.kl_warmup_start) * frac)


def lr_at(cfg: TrainConfig, step: int) -> float:
    """Learning rate for the update after ``step`` updates: a cosine from ``lr`` at step 0 to
    ``lr_final`` at ``steps`` (constant ``lr`` when ``lr_final`` is None)."""
    if cfg.lr_final is None:
        return cfg.lr
    frac = min(step / cfg.steps, 1.0)
    return cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1.0 + math.cos(math.pi * frac))


def param_targets(params: torch.Tensor) -> torch.Tensor:
    """Robot parameters (B, 3) ``[mass, k_throttle, k_steer]`` -> standardised
    ``[log(k_throttle / mass), k_steer]`` (B, 2), each mapped from the paper's sampling range to [-1, 1]."""
    r = PAPER_PARAM_RANGES
    lo = math.log(r["k_throttle"][0] / r["mass"][1])
    hi = math.log(r["k_throttle"][1] / r["mass"][0])
    ratio = torch.log(params[:, 1] / params[:, 0])
    s_lo, s_hi = r["k_steer"]
    return torch.stack([(2 * ratio - (lo + hi)) / (hi - lo), (2 * params[:, 2] - (s_lo + s_hi)) / (s_hi - s_lo)], -1)


def context_codes(model: TradynModel, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Aggregated codes of a batch's context set C and of C plus the target window D, each (B, code_dim)."""
    z_c = model.aggregate(
        model.transition_codes(b["context_obs"], b["context_actions"], b["context_next_obs"]), b["context_mask"]
    )
    obs = b["target_obs"]
    z_t = model.transition_codes(obs[:, :-1], b["target_actions"], obs[:, 1:]).amax(dim=1)
    return z_c, torch.maximum(z_c, z_t)


def _belief_means(model: TradynModel, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Belief means from C alone and from C u D, each (B, beta_dim)."""
    z_c, z_post = context_codes(model, b)
    return model.belief_from_code(z_c)[0], model.belief_from_code(z_post)[0]


def pretrain_context(
    model: TradynModel,
    dataset: Dataset,
    steps: int,
    batch_size: int = 128,
    lr: float = 1e-3,
    seed: int = 0,
    window: int = 50,
    max_context: int = 50,
) -> list[float]:
    """Train only the context path (transition encoder, belief-mean head) of ``model`` in place.

    The first two belief-mean dimensions learn :func:`param_targets`; the others are held at
    their values before the call (squared error to a frozen copy), so a trained decoder keeps
    working. The context-only belief's parameter error is weighted by the share of the maximum
    context size it saw (an empty set cannot know the robot). Returns the parameter error of the
    posterior belief per step (mean over both dimensions).
    """
    frozen = copy.deepcopy(model).eval()
    params = list(model.e_trans.parameters()) + list(model.d_beta_mean.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    rng = np.random.default_rng([seed, 17])
    dev = model.device
    history = []
    for _ in range(steps):
        b = batch_to_torch(sample_batch(dataset.train, rng, batch_size, window, max_context), dev)
        y = param_targets(b["params"]).float()
        mean_c, mean_p = _belief_means(model, b)
        with torch.no_grad():
            old_c, old_p = _belief_means(frozen, b)
        share = b["context_mask"].float().mean(1, keepdim=True)
        fit_p = ((mean_p[:, :2] - y) ** 2).mean()
        fit = fit_p + (share * (mean_c[:, :2] - y) ** 2).mean()
        keep = ((mean_p[:, 2:] - old_p[:, 2:]) ** 2).mean() + ((mean_c[:, 2:] - old_c[:, 2:]) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        (fit + keep).backward()
        opt.step()
        history.append(fit_p.item())
    return history


def _at_least_float32(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is in a narrower float type, else unchanged (float64 stays float64)."""
    return x if x.dtype in (torch.float32, torch.float64) else x.float()


def _window_nll(
    model: TradynModel, obs: torch.Tensor, u: torch.Tensor, e_beta: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Multi-step, single-step and reconstruction NLL (each a mean over the batch) through ``nn.GRU``."""
    n_batch, n_steps = u.shape[0], u.shape[1]
    inputs = [model.e_u(u), e_beta.unsqueeze(1).expand(-1, n_steps, -1)]
    if model.config.terrain_lookup:
        inputs.insert(0, model.e_tau(obs[:, :-1, STATE_DIM:]))
    gin = torch.cat(inputs, dim=-1)  # (B, N, 3E)
    h_all = model.encode_state(obs)  # (B, N+1, H)
    with record_function("tradyn::gru_recurrence"):
        multi, _ = model.gru(gin, h_all[:, 0].unsqueeze(0).contiguous())
    with record_function("tradyn::gru_single_step"):
        single, _ = model.gru(
            gin.reshape(n_batch * n_steps, 1, -1), h_all[:, :-1].reshape(1, n_batch * n_steps, -1).contiguous()
        )
    single = single.reshape(n_batch, n_steps, -1)

    # Decoders run in float32 even under bf16 autocast: bf16 outputs would quantise positions.
    with torch.autocast(device_type=obs.device.type, enabled=False), record_function("tradyn::decoders"):
        nll_multi = gaussian_nll(*model.decode(_at_least_float32(multi)), target[:, 1:]).sum(1).mean()
        nll_single = gaussian_nll(*model.decode(_at_least_float32(single)), target[:, 1:]).sum(1).mean()
        nll_recon = gaussian_nll(*model.decode(_at_least_float32(h_all)), target).sum(1).mean()
    return nll_multi, nll_single, nll_recon


def elbo_loss(
    model: TradynModel,
    b: dict[str, torch.Tensor],
    cfg: TrainConfig,
    generator: torch.Generator,
    step: int | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Negative ELBO of a batch (mean over items) and its terms; ``step`` sets the KL warm-up."""
    kl_weight = kl_weight_at(cfg, step)
    obs, u = b["target_obs"], b["target_actions"]
    s = model.normalise(obs[..., :STATE_DIM])
    # The context path runs in float32 even under bf16 autocast: bf16 rounding of the belief means
    # (resolution ~0.4 %) would hide the small differences between robots the encoder must learn.
    with torch.autocast(device_type=obs.device.type, enabled=False):
        z_c, z_post = context_codes(model, b)
        mean_c, var_c = model.belief_from_code(z_c)
        mean_p, var_p = model.belief_from_code(z_post)
        mean_0, var_0 = model.belief_from_code(torch.zeros_like(z_c[:1]))
        # During the warm-up the sampling noise of beta ramps up from zero: with noisy beta from the
        # start, the decoder learns to ignore beta before the encoder makes it informative (observed:
        # belief means constant across robots, calibration useless).
        noise_scale = warmup_fraction(cfg, step) if cfg.beta_noise_warmup else 1.0
        eps = torch.randn(mean_p.shape, generator=generator, device=mean_p.device)
        beta = mean_p + noise_scale * var_p.sqrt() * eps
        e_beta = model.e_beta(beta)

    target = s.float()
    nll_multi, nll_single, nll_recon = _window_nll(model, obs, u, e_beta, target)
    kl_ctx = kl_diag(mean_p.float(), var_p.float(), mean_c.float(), var_c.float())
    kl_prior = kl_diag(mean_0.float(), var_0.float(), torch.zeros_like(mean_0).float(), torch.ones_like(var_0).float())
    kl_ctx_term = torch.clamp(kl_ctx, min=cfg.free_bits).sum(-1).mean()
    kl_prior_term = torch.clamp(kl_prior, min=cfg.prior_free_bits).sum(-1).mean()
    loss = nll_multi + nll_single + nll_recon + kl_weight * kl_ctx_term + cfg.prior_weight * kl_prior_term
    param_mse = ((mean_p[:, :2].float() - param_targets(b["params"]).float()) ** 2).sum(-1).mean()
    if cfg.param_weight > 0:
        loss = loss + cfg.param_weight * param_mse
    terms = {
        "loss": loss.item(),
        "nll_multi": nll_multi.item(),
        "nll_single": nll_single.item(),
        "nll_recon": nll_recon.item(),
        "kl_ctx": kl_ctx.sum(-1).mean().item(),
        "kl_prior": kl_prior.sum(-1).mean().item(),
        "param_mse": param_mse.item(),
    }
    return loss, terms


@torch.no_grad()
def prediction_errors(
    model: TradynModel, split, table: TerrainTable, settings: np.ndarray, horizon: int, n_context: int, seed: int
) -> dict[str, float]:
    """Mean final-position error (m) of open-loop predictions with terrain lookup, with and without
    ``n_context`` calibration transitions from the other trajectory of the same setting."""
    rng = np.random.default_rng(seed)
    dev = model.device
    x0 = torch.as_tensor(split.obs[settings, 0, 0], device=dev)
    u = torch.as_tensor(split.actions[settings, 0, :horizon], device=dev)
    truth = torch.as_tensor(split.obs[settings, 0, horizon, :2], device=dev)
    ids = torch.as_tensor(split.terrain[settings], device=dev)
    ct = rng.integers(split.actions.shape[2], size=(len(settings), n_context))
    ctx = tuple(
        torch.as_tensor(a, device=dev)
        for a in (
            split.obs[settings[:, None], 1, ct],
            split.actions[settings[:, None], 1, ct],
            split.obs[settings[:, None], 1, ct + 1],
        )
    )
    out = {}
    for name, context in (("calibrated", ctx), ("uncalibrated", None)):
        mean, _ = model.rollout(x0, u, table, context=context, map_ids=ids)
        out[f"pos_err_{name}"] = (mean[:, -1, :2] - truth).norm(dim=-1).mean().item()
    # Diagnostics of a collapsed context: how much calibrated beliefs differ between settings, and
    # the share of e_beta's output units that respond at all (0 means beta cannot reach the GRU).
    belief = model.context_belief(*ctx)[0]
    out["belief_spread"] = belief.std(0).mean().item()
    out["beta_units_alive"] = (model.e_beta(belief) > 0).any(0).float().mean().item()
    return out


def validation_errors(
    model: TradynModel, dataset: Dataset, n_settings: int = 2000, split: str = "val"
) -> dict[str, float]:
    """Mean 50-step final-position error (m) on the first ``n_settings`` settings of a dataset split,
    with 10 context transitions from each setting's other trajectory (``pos_err_calibrated``) and
    without (``pos_err_uncalibrated``), plus the context diagnostics of :func:`prediction_errors`."""
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    data = getattr(dataset, split)
    if len(data) == 0:
        raise ValueError(f"the dataset's {split} split is empty")
    settings = np.arange(min(int(n_settings), len(data)))
    table = TerrainTable([builtin_terrain(t) for t in range(int(data.terrain.max()) + 1)], model.device)
    return prediction_errors(model, data, table, settings, 50, 10, seed=1)


class Trainer:
    """Runs (or resumes) a training run into ``cfg.out``.

    Files: ``last.pt`` (model, optimiser, RNG states, step; loadable with
    ``torch.load(weights_only=True)``), ``best.safetensors`` / ``last.safetensors`` (model weights
    via :meth:`TradynModel.save`), ``log.csv``, ``config.json``.
    """

    def __init__(self, cfg: TrainConfig, dataset: Dataset | None = None) -> None:
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.device = torch.device(cfg.device)
        self.dataset = dataset if dataset is not None else load_dataset(cfg.data)
        torch.manual_seed(cfg.seed)  # weight init only; everything later uses explicit generators
        self.model = TradynModel(terrain_lookup=cfg.terrain_lookup).to(self.device)
        if cfg.init_from:
            init = TradynModel.load(cfg.init_from)
            if init.config != self.model.config:
                raise ValueError(
                    f"--init-from {cfg.init_from} has config {init.config}, the run needs {self.model.config}"
                )
            self.model.load_state_dict(init.state_dict())
        # fused=True: one kernel updates all parameters (the default updates them one by one).
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, eps=cfg.adam_eps, fused=True)
        self.rng = np.random.default_rng([cfg.seed, 11])
        self.gen = torch.Generator(device=self.device).manual_seed(cfg.seed)
        self.step = 0
        self.best_val = math.inf
        val = self.dataset.val
        vrng = np.random.default_rng([cfg.seed, 13])
        self.val_batch = batch_to_torch(
            sample_batch(val, vrng, min(cfg.val_size, len(val)), cfg.window, cfg.max_context), self.device
        )
        self.val_settings = vrng.choice(len(val), size=min(cfg.val_size, len(val)), replace=False)
        terrains = sorted(set(int(t) for t in val.terrain))
        self.table = TerrainTable([builtin_terrain(t) for t in range(max(terrains) + 1)], self.device)

    @property
    def ckpt_path(self) -> Path:
        return self.out / "last.pt"

    def save_checkpoint(self) -> None:
        state = {
            "model": self.model.state_dict(),
            "opt": self.opt.state_dict(),
            "step": self.step,
            "best_val": self.best_val,
            "rng": json.dumps(self.rng.bit_generator.state),
            "gen": self.gen.get_state(),
            "config": json.dumps(asdict(self.cfg)),
        }
        with atomic_path(self.ckpt_path) as tmp:
            torch.save(state, tmp)
        self.model.save(self.out / "last.safetensors")

    def load_checkpoint(self) -> None:
        state = torch.load(self.ckpt_path, map_location=self.device, weights_only=True)
        saved = json.loads(state["config"])
        mine = asdict(self.cfg)
        changed = {k for k in ("terrain_lookup", "batch_size", "window", "seed", "data") if saved.get(k) != mine.get(k)}
        if changed:
            raise ValueError(f"cannot resume {self.ckpt_path}: settings {sorted(changed)} differ from the run's")
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.step = int(state["step"])
        self.best_val = float(state["best_val"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        self.gen.set_state(state["gen"])

    def validate(self) -> dict[str, float]:
        self.model.eval()
        with torch.no_grad(), self._autocast():
            _, terms = elbo_loss(
                self.model, self.val_batch, self.cfg, torch.Generator(device=self.device).manual_seed(0)
            )
        errs = prediction_errors(
            self.model, self.dataset.val, self.table, self.val_settings, self.cfg.window, 10, seed=1
        )
        self.model.train()
        return {"val_" + k: v for k, v in terms.items()} | {"val_" + k: v for k, v in errs.items()}

    def _autocast(self):
        return bf16_autocast(self.device, enabled=self.cfg.bf16)

    def run(self, resume: bool = False, progress: bool = True, desc: str = "train") -> Path:
        """Train to ``cfg.steps`` (from the checkpoint with ``resume``); returns the run folder.

        On SIGINT/SIGTERM the current step finishes, a checkpoint is written and
        :class:`~tradyn_agent.infra.interrupts.JobInterrupted` is raised (``resume=True`` continues).
        """
        with stop_on_signals():
            return self._run(resume, progress, desc)

    def _run(self, resume: bool, progress: bool, desc: str) -> Path:
        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        if resume and self.ckpt_path.exists():
            self.load_checkpoint()
            if self.step >= cfg.steps:
                warnings.warn(
                    f"nothing left to do: the run in {self.out} is at step {self.step} and steps={cfg.steps}; "
                    "raise TrainConfig.steps to train on",
                    stacklevel=2,
                )
                return self.out
        elif self.ckpt_path.exists() and not resume:
            raise FileExistsError(f"{self.ckpt_path} exists: pass resume=True to continue it, or choose another out")
        if self.step == 0 and cfg.pretrain_context_steps > 0:
            errs = pretrain_context(
                self.model,
                self.dataset,
                cfg.pretrain_context_steps,
                cfg.batch_size,
                seed=cfg.seed,
                window=cfg.window,
                max_context=cfg.max_context,
            )
            (self.out / "pretrain_context.csv").write_text(
                "step,param_mse\n" + "".join(f"{i + 1},{e}\n" for i, e in enumerate(errs))
            )
        (self.out / "config.json").write_text(json.dumps(asdict(cfg), indent=2))
        log_path = self.out / "log.csv"
        fields = ["step", "time_s", "loss", "nll_multi", "nll_single", "nll_recon", "kl_ctx", "kl_prior", "param_mse"]
        val_fields = [
            "val_loss",
            "val_pos_err_calibrated",
            "val_pos_err_uncalibrated",
            "val_belief_spread",
            "val_beta_units_alive",
        ]
        kept = []
        if self.step > 0 and log_path.exists():
            # Rows written after the checkpoint we resume from are dropped: they will be redone.
            with open(log_path, newline="") as f:
                kept = [r for r in csv.DictReader(f) if int(r["step"]) <= self.step]
        log = open(log_path, "w", newline="")
        writer = csv.DictWriter(log, fieldnames=fields + val_fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
        bar = tqdm(total=cfg.steps, initial=self.step, desc=desc, unit="step", disable=not progress)
        t_start = time.time()
        # ``time_s`` is training time over all invocations: a resumed run continues the clock of
        # the last kept row (steps redone after a stop are counted once).
        t_offset = float(kept[-1]["time_s"]) if kept else 0.0
        try:
            while self.step < cfg.steps:
                if cfg.time_budget_s and time.time() - t_start > cfg.time_budget_s:
                    self.save_checkpoint()
                    break
                batch = batch_to_torch(
                    sample_batch(self.dataset.train, self.rng, cfg.batch_size, cfg.window, cfg.max_context), self.device
                )
                # The backward's bf16 products run where the forward's do (bf16.bf16_products).
                with bf16_products(self.device, enabled=cfg.bf16):
                    with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                        loss, terms = elbo_loss(self.model, batch, cfg, self.gen, step=self.step)
                    if not math.isfinite(terms["loss"]):
                        raise FloatingPointError(
                            f"non-finite loss at step {self.step}: {terms}; last checkpoint kept in {self.out}"
                        )
                    self.opt.zero_grad(set_to_none=True)
                    loss.backward()
                for group in self.opt.param_groups:
                    # Set every step (also after a resume, which may change --lr or the schedule).
                    group["lr"] = lr_at(cfg, self.step)
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
                self.opt.step()
                self.step += 1
                row = {"step": self.step, "time_s": round(t_offset + time.time() - t_start, 2)} | terms
                if self.step % cfg.val_every == 0 or self.step == cfg.steps:
                    row |= self.validate()
                    if row["val_loss"] < self.best_val:
                        self.best_val = row["val_loss"]
                        best = copy.deepcopy(self.model)  # a real copy, never a reference to live weights
                        best.save(self.out / "best.safetensors")
                    bar.set_postfix(
                        loss=f"{terms['loss']:.1f}",
                        val=f"{row['val_loss']:.1f}",
                        cal=f"{row['val_pos_err_calibrated']:.3f}",
                    )
                writer.writerow(row)
                stopping = stop_requested()
                if stopping or self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                    log.flush()
                    self.save_checkpoint()
                bar.update(1)
                if stopping:
                    raise JobInterrupted(
                        stop_signal(),
                        f"training stopped at step {self.step} of {cfg.steps}; checkpoint {self.ckpt_path}",
                    )
        finally:
            bar.close()
            log.close()
        return self.out


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True, dataset: Dataset | None = None) -> Path:
    """Train (or resume) a model as configured; returns the run folder."""
    return Trainer(cfg, dataset).run(resume=resume, progress=progress)
