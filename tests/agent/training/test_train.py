import csv
from dataclasses import replace

import numpy as np
import pytest
import torch

from tradyn_agent.model.network import TradynModel
from tradyn_agent.training.data import sample_batch
from tradyn_agent.training.train import (
    TrainConfig,
    Trainer,
    batch_to_torch,
    elbo_loss,
    lr_at,
    param_targets,
    pretrain_context,
    train,
)


def _cfg(tmp_path, **kw):
    base = dict(
        out=str(tmp_path / "run"),
        steps=6,
        batch_size=8,
        val_every=3,
        val_size=8,
        checkpoint_every=2,
        window=20,
        max_context=10,
    )
    return TrainConfig(**(base | kw))


def test_loss_is_finite_and_has_all_terms(tiny_dataset, rng):
    model = TradynModel()
    b = batch_to_torch(sample_batch(tiny_dataset.train, rng, 4, 20, 10), torch.device("cpu"))
    loss, terms = elbo_loss(model, b, TrainConfig(), torch.Generator().manual_seed(0))
    assert torch.isfinite(loss)
    assert set(terms) == {"loss", "nll_multi", "nll_single", "nll_recon", "kl_ctx", "kl_prior", "param_mse"}
    loss.backward()
    assert all(p.grad is not None for p in model.e_trans.parameters())


@pytest.mark.slow
def test_training_reduces_loss(tiny_dataset, tmp_path):
    out = train(_cfg(tmp_path, steps=40, val_every=40, lr=3e-3), progress=False, dataset=tiny_dataset)
    rows = list(csv.DictReader(open(out / "log.csv")))
    first = np.mean([float(r["loss"]) for r in rows[:5]])
    last = np.mean([float(r["loss"]) for r in rows[-5:]])
    assert last < first
    assert (out / "best.safetensors").exists() and (out / "last.safetensors").exists()
    assert rows[-1]["val_pos_err_calibrated"] != ""


@pytest.mark.slow
def test_resume_is_exact(tiny_dataset, tmp_path):
    straight = train(_cfg(tmp_path / "a", steps=6), progress=False, dataset=tiny_dataset)
    # an interrupted run: stop after 4 steps (a checkpoint at step 4), then resume to 6
    train(_cfg(tmp_path / "b", steps=4), progress=False, dataset=tiny_dataset)
    resumed = train(_cfg(tmp_path / "b", steps=6), resume=True, progress=False, dataset=tiny_dataset)
    a = TradynModel.load(straight / "last.safetensors").state_dict()
    b = TradynModel.load(resumed / "last.safetensors").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = list(csv.DictReader(open(resumed / "log.csv")))
    assert [int(r["step"]) for r in rows] == list(range(1, 7))
    # the clock goes on across the resume instead of restarting at zero
    times = [float(r["time_s"]) for r in rows]
    assert times == sorted(times)


@pytest.mark.slow
def test_existing_run_needs_resume(tiny_dataset, tmp_path):
    train(_cfg(tmp_path, steps=2), progress=False, dataset=tiny_dataset)
    with pytest.raises(FileExistsError, match="resume"):
        train(_cfg(tmp_path, steps=2), progress=False, dataset=tiny_dataset)
    with pytest.raises(ValueError, match="batch_size"):
        train(_cfg(tmp_path, steps=4, batch_size=4), resume=True, progress=False, dataset=tiny_dataset)


@pytest.mark.slow
def test_resume_with_nothing_left_says_so(tiny_dataset, tmp_path):
    train(_cfg(tmp_path, steps=2), progress=False, dataset=tiny_dataset)
    with pytest.raises(FileExistsError, match="resume=True") as exc:
        train(_cfg(tmp_path, steps=2), progress=False, dataset=tiny_dataset)
    assert "--resume" not in str(exc.value)  # Python advice in Python, CLI advice in the CLI
    with pytest.warns(UserWarning, match="nothing left to do.*at step 2 and steps=1"):
        train(_cfg(tmp_path, steps=1), resume=True, progress=False, dataset=tiny_dataset)


def test_best_checkpoint_is_a_copy(tiny_dataset, tmp_path):
    out = train(_cfg(tmp_path, steps=9, val_every=3, lr=0.05), progress=False, dataset=tiny_dataset)
    rows = [r for r in csv.DictReader(open(out / "log.csv")) if r["val_loss"]]
    best_step = min(rows, key=lambda r: float(r["val_loss"]))["step"]
    best = TradynModel.load(out / "best.safetensors").state_dict()
    last = TradynModel.load(out / "last.safetensors").state_dict()
    same = all(torch.equal(best[k], last[k]) for k in best)
    assert same == (best_step == "9")


def test_init_from(tiny_dataset, tmp_path):
    src = TradynModel().save(tmp_path / "init.safetensors")
    t = Trainer(_cfg(tmp_path, init_from=str(src)), tiny_dataset)
    ref = TradynModel.load(src).state_dict()
    assert all(torch.equal(t.model.state_dict()[k], ref[k]) for k in ref)
    with pytest.raises(ValueError, match="init-from"):
        Trainer(_cfg(tmp_path, init_from=str(src), terrain_lookup=False), tiny_dataset)


def test_param_targets_span_the_sampling_ranges():
    # [mass, k_throttle, k_steer]: the extreme ratios and steer gains map to -1 and +1.
    p = torch.tensor([[4.0, 500.0, np.pi / 8], [1.0, 1000.0, np.pi / 4]], dtype=torch.float64)
    torch.testing.assert_close(param_targets(p), torch.tensor([[-1.0, -1.0], [1.0, 1.0]], dtype=torch.float64))


def test_param_weight_adds_the_auxiliary_term(tiny_dataset, rng):
    model = TradynModel()
    b = batch_to_torch(sample_batch(tiny_dataset.train, rng, 4, 20, 10), torch.device("cpu"))
    off, t_off = elbo_loss(model, b, TrainConfig(), torch.Generator().manual_seed(0))
    on, t_on = elbo_loss(model, b, TrainConfig(param_weight=10.0), torch.Generator().manual_seed(0))
    assert t_on["param_mse"] == pytest.approx(t_off["param_mse"]) and t_off["param_mse"] > 0
    assert on.item() == pytest.approx(off.item() + 10.0 * t_off["param_mse"], rel=1e-5)
    with pytest.raises(ValueError, match="param_weight"):
        TrainConfig(param_weight=-1.0)


def test_pretrain_context_fits_the_parameters_and_keeps_the_rest(tiny_dataset):
    torch.manual_seed(0)
    model = TradynModel()
    decoder = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith(("e_trans", "d_beta_mean"))}
    errs = pretrain_context(model, tiny_dataset, steps=60, batch_size=16, lr=3e-3, window=20, max_context=10)
    assert len(errs) == 60 and np.mean(errs[-10:]) < 0.7 * np.mean(errs[:10])  # measured: 0.23 -> 0.14
    # Only the context path moved.
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in decoder.items())


def test_run_with_pretrain_context_logs_it(tiny_dataset, tmp_path):
    out = train(_cfg(tmp_path, pretrain_context_steps=5, param_weight=1.0), progress=False, dataset=tiny_dataset)
    rows = (out / "pretrain_context.csv").read_text().splitlines()
    assert rows[0] == "step,param_mse" and len(rows) == 6


def test_bad_config():
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="lr"):
        TrainConfig(lr=float("nan"))


def test_lr_schedule_is_a_cosine_over_the_run():
    cfg = TrainConfig(steps=100, lr=1e-3, lr_final=1e-4)
    assert lr_at(cfg, 0) == 1e-3
    assert lr_at(cfg, 50) == pytest.approx(5.5e-4)
    assert lr_at(cfg, 100) == pytest.approx(1e-4)
    assert lr_at(TrainConfig(lr=1e-3), 4000) == 1e-3
    with pytest.raises(ValueError, match="lr_final"):
        TrainConfig(lr=1e-3, lr_final=2e-3)
    with pytest.raises(TypeError, match="lr_final"):
        TrainConfig(lr_final="1e-4")


def test_resumed_run_follows_the_new_schedule(tiny_dataset, tmp_path):
    cfg = _cfg(tmp_path, steps=4)
    Trainer(cfg, tiny_dataset).run(progress=False)
    cfg2 = replace(cfg, steps=8, lr_final=0.0)
    trainer = Trainer(cfg2, tiny_dataset)
    trainer.run(resume=True, progress=False)
    assert trainer.step == 8
    assert trainer.opt.param_groups[0]["lr"] == pytest.approx(lr_at(cfg2, 7))
