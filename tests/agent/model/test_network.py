import numpy as np
import pytest
import torch

import tradyn_env
from tradyn_agent import TradynModel, load_model, load_pretrained
from tradyn_agent.model import network as model_module
from tradyn_agent.model.lookup import TerrainTable
from tradyn_agent.model.network import interpolate_weights, kl_diag


@pytest.fixture(params=[True, False], ids=["lookup", "no-lookup"])
def model(request):
    torch.manual_seed(0)
    return TradynModel(terrain_lookup=request.param).eval()


def _obs(rng, b, k=None):
    shape = (b,) if k is None else (b, k)
    o = np.zeros(shape + (8,), np.float32)
    o[..., :2] = rng.uniform(0, 1, shape + (2,))
    o[..., 2] = rng.uniform(-5, 5, shape)
    phi = rng.uniform(0, 2 * np.pi, shape)
    o[..., 3], o[..., 4] = np.cos(phi), np.sin(phi)
    o[..., 5:] = rng.uniform(0, 1, shape + (3,))
    return o


def test_context_belief_shapes_and_empty(model, rng):
    mean, var = model.context_belief(_obs(rng, 3, 0), np.zeros((3, 0, 2)), _obs(rng, 3, 0))
    assert mean.shape == (3, 16) and var.shape == (3, 16)
    assert torch.allclose(mean, mean[:1].expand(3, -1))  # the empty set gives one belief
    m5, v5 = model.context_belief(_obs(rng, 3, 5), rng.uniform(-1, 1, (3, 5, 2)), _obs(rng, 3, 5))
    assert m5.shape == (3, 16) and torch.all(v5 > 0)


def test_more_context_never_increases_variance(model, rng):
    o, a, n = _obs(rng, 4, 20), rng.uniform(-1, 1, (4, 20, 2)), _obs(rng, 4, 20)
    prev = model.context_belief(o[:, :0], a[:, :0], n[:, :0])[1]
    for k in (1, 3, 10, 20):
        var = model.context_belief(o[:, :k], a[:, :k], n[:, :k])[1]
        assert torch.all(var <= prev + 1e-7)
        prev = var


def test_rollout_shapes_and_units(model, rng):
    terrain = tradyn_env.builtin_terrain(50)
    mean, var = model.rollout(_obs(rng, 2), rng.uniform(-1, 1, (2, 7, 2)), terrain)
    assert mean.shape == (2, 7, 5) and var.shape == (2, 7, 5)
    assert torch.all(var > 0)
    ctx = (_obs(rng, 2, 4), rng.uniform(-1, 1, (2, 4, 2)), _obs(rng, 2, 4))
    mean_c, _ = model.rollout(
        torch.as_tensor(_obs(rng, 2)), torch.rand(2, 7, 2), [terrain, tradyn_env.builtin_terrain(51)], context=ctx
    )
    assert mean_c.shape == (2, 7, 5)


def test_rollout_sampling_uses_generator(model, rng):
    x0, u, t = _obs(rng, 2), rng.uniform(-1, 1, (2, 5, 2)), tradyn_env.builtin_terrain(0)
    a = model.rollout(x0, u, t, sample=True, generator=torch.Generator().manual_seed(1))[0]
    b = model.rollout(x0, u, t, sample=True, generator=torch.Generator().manual_seed(1))[0]
    assert torch.equal(a, b)


def test_prediction_loop_matches_fused_gru(rng):
    """The step-by-step prediction loop computes the same GRU as nn.GRU used in training."""
    torch.manual_seed(1)
    m = TradynModel(terrain_lookup=False).eval()
    x0 = torch.as_tensor(_obs(rng, 3))
    u = torch.as_tensor(rng.uniform(-1, 1, (3, 6, 2)), dtype=torch.float32)
    beta = torch.randn(3, 16)
    table = TerrainTable([tradyn_env.builtin_terrain(0)])
    with torch.no_grad():
        mean, var = m.predict_normalised(x0, u, beta, table, torch.zeros(3, dtype=torch.int64))
        gin = torch.cat([m.e_u(u), m.e_beta(beta)[:, None].expand(-1, 6, -1)], -1)
        out, _ = m.gru(gin, m.encode_state(x0)[None])
        ref_mean, ref_var = m.decode(out)
    torch.testing.assert_close(mean, ref_mean, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(var, ref_var, atol=1e-5, rtol=1e-5)


def test_torch_lookup_equals_numpy(rng):
    terrains = [tradyn_env.builtin_terrain(i) for i in (0, 7)] + [
        tradyn_env.Terrain(rng.integers(0, 256, (5, 9, 3), dtype=np.uint8))
    ]
    table = TerrainTable(terrains)
    xy = np.concatenate([rng.uniform(-0.1, 1.1, (500, 2)), np.array([[0, 0], [1, 1], [0.5, 0.5], [1 / 460, 0.999999]])])
    ids = rng.integers(0, 3, len(xy))
    got = table.feature_at(torch.as_tensor(xy, dtype=torch.float32), torch.as_tensor(ids)).numpy()
    want = np.stack([terrains[i].feature_at(np.float32(p).astype(np.float64)) for p, i in zip(xy, ids, strict=True)])
    assert np.array_equal(got, want)
    # float64 positions too, and noisy (non 8-bit) maps
    noisy = tradyn_env.Terrain(np.clip(terrains[0].features + 0.01, 0, 1))
    t2 = TerrainTable([noisy])
    got = t2.feature_at(torch.as_tensor(xy, dtype=torch.float64), torch.zeros(len(xy), dtype=torch.int64)).numpy()
    assert np.array_equal(got, noisy.feature_at(xy))


def test_save_load_round_trip(model, tmp_path, rng):
    path = model.save(tmp_path / "m.safetensors")
    back = TradynModel.load(path)
    assert back.config == model.config
    x0, u = _obs(rng, 2), rng.uniform(-1, 1, (2, 4, 2))
    t = tradyn_env.builtin_terrain(3)
    assert torch.equal(model.rollout(x0, u, t)[0], back.rollout(x0, u, t)[0])


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        TradynModel.load(tmp_path / "nope.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a readable"):
        TradynModel.load(bad)
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"), metadata={"format": "other"})
    with pytest.raises(ValueError, match="not a tradyn model"):
        TradynModel.load(tmp_path / "foreign.safetensors")


def test_bad_inputs(model, rng):
    t = tradyn_env.builtin_terrain(0)
    with pytest.raises(ValueError, match="initial_obs"):
        model.rollout(np.zeros((2, 5)), np.zeros((2, 3, 2)), t)
    with pytest.raises(ValueError, match="non-finite"):
        model.rollout(np.full((2, 8), np.nan), np.zeros((2, 3, 2)), t)
    with pytest.raises(ValueError, match="terrain must be one Terrain or 2"):
        model.rollout(_obs(rng, 2), np.zeros((2, 3, 2)), [t])
    with pytest.raises(ValueError, match="context shapes"):
        model.context_belief(np.zeros((2, 3, 8)), np.zeros((2, 4, 2)), np.zeros((2, 3, 8)))
    with pytest.raises(TypeError, match="terrain_lookup"):
        TradynModel(terrain_lookup="yes")


def test_pretrained_models_load():
    a, b = load_pretrained("tradyn"), load_pretrained("tradyn-no-lookup")
    assert a.config.terrain_lookup and not b.config.terrain_lookup
    with pytest.raises(ValueError, match="unknown pretrained"):
        load_pretrained("nope")


def test_load_model_takes_names_and_files(tmp_path):
    shipped = load_pretrained("tradyn")
    by_name = load_model("tradyn")
    path = tmp_path / "m.safetensors"
    shipped.save(path)
    by_file = load_model(str(path))
    for a, b in ((shipped, by_name), (shipped, by_file)):
        for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
            assert torch.equal(x, y), k
    with pytest.raises(FileNotFoundError, match="'nope' is neither a shipped model"):
        load_model("nope")


def test_a_mistyped_name_lists_the_shipped_names_only():
    with pytest.raises(ValueError) as exc:
        load_pretrained("tradyn-no-lookpu")
    msg = str(exc.value)
    assert (
        msg
        == "unknown pretrained model 'tradyn-no-lookpu'; shipped: tradyn, tradyn-no-lookup; did you mean 'tradyn-no-lookup'?"
    )
    with pytest.raises(FileNotFoundError) as exc:
        load_model("tradyn.")
    assert str(exc.value) == (
        "'tradyn.' is neither a shipped model (tradyn, tradyn-no-lookup; did you mean 'tradyn'?) "
        "nor an existing model file"
    )  # one pair of parentheses


def test_a_folder_is_not_a_model_file(tmp_path):
    load_pretrained("tradyn").save(tmp_path / "best.safetensors")
    with pytest.raises(IsADirectoryError, match="is a folder; expected a .safetensors model file.*best.safetensors"):
        TradynModel.load(tmp_path)
    with pytest.raises(IsADirectoryError, match="is a folder"):
        load_model(tmp_path)


def test_kl_is_zero_for_equal_gaussians():
    m, v = torch.randn(4, 3), torch.rand(4, 3) + 0.1
    assert torch.allclose(kl_diag(m, v, m, v), torch.zeros(4, 3), atol=1e-6)
    assert torch.all(kl_diag(m, v, m + 1, v) > 0)


def test_final_only_matches_full_rollout(model, rng):
    x0 = torch.as_tensor(_obs(rng, 3))
    u = torch.as_tensor(rng.uniform(-1, 1, (3, 6, 2)), dtype=torch.float32)
    table = TerrainTable([tradyn_env.builtin_terrain(0)])
    ids = torch.zeros(3, dtype=torch.int64)
    beta = torch.randn(3, 16)
    with torch.no_grad():
        full, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False)
        last, var = model.predict_normalised(x0, u, beta, table, ids, return_var=False, final_only=True)
    assert var is None and last.shape == (3, 1, 5)
    torch.testing.assert_close(last[:, 0], full[:, -1])
    with pytest.raises(ValueError, match="final_only"):
        model.predict_normalised(x0, u, beta, table, ids, final_only=True)


def test_float_map_rollout_matches_embedded_palette(model, rng, monkeypatch):
    # A noisy (float) map has a palette row per pixel, so predict embeds the looked-up colours
    # per step instead of the whole palette; both paths must give the same rollout.
    noisy = tradyn_env.Terrain(
        np.clip(tradyn_env.builtin_terrain(3).features + rng.normal(0, 0.05, (460, 460, 3)), 0, 1)
    )
    table = TerrainTable([noisy])
    assert table.palette.shape[0] == 460 * 460 > model_module.PALETTE_EMBED_MAX
    x0 = torch.as_tensor(_obs(rng, 6))
    u = torch.as_tensor(rng.uniform(-1, 1, (6, 12, 2)), dtype=torch.float32)
    beta = torch.zeros(6, model.config.beta_dim)
    ids = torch.zeros(6, dtype=torch.int64)
    with torch.no_grad():
        per_step, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False)
        monkeypatch.setattr(model_module, "PALETTE_EMBED_MAX", 10**7)
        embedded, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False)
    torch.testing.assert_close(per_step, embedded, rtol=1e-5, atol=1e-6)


def test_bf16_rollout_stays_close_to_float32(rng):
    # Under bf16 autocast only the GRU's products are rounded; the rollout must stay float32 and
    # within millimetres of the float32 one (measured: mean 2 mm, max 13 mm after 30 steps).
    model = load_pretrained("tradyn")
    table = TerrainTable([tradyn_env.builtin_terrain(3)])
    x0 = torch.as_tensor(_obs(rng, 64))
    x0[:, :2] = x0[:, :2] * 0.6 + 0.2
    x0[:, 2] = 0.0
    ids = torch.zeros(64, dtype=torch.int64)
    x0[:, 5:] = table.feature_at(x0[:, :2], ids)
    u = torch.as_tensor(rng.uniform(-1, 1, (64, 30, 2)), dtype=torch.float32)
    beta = torch.as_tensor(rng.normal(0, 0.5, (64, model.config.beta_dim)), dtype=torch.float32)
    with torch.inference_mode():
        exact, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False)
    assert low.dtype == torch.float32
    err_m = ((low - exact)[..., :2] * model.state_scale[:2]).norm(dim=-1)[:, -1]
    assert err_m.mean() < 0.005 and err_m.max() < 0.03


def _lookup_batch(rng, layouts: tuple[int, ...], rows: int, steps: int, beta_std: float, beta_dim: int):
    """A rollout batch on built-in ``layouts``: (table, x0 (rows, 8) with the map's colours, map ids
    (rows,), actions (rows, steps, 2), three betas (3, beta_dim))."""
    table = TerrainTable([tradyn_env.builtin_terrain(i) for i in layouts])
    x0 = torch.as_tensor(_obs(rng, rows))
    ids = torch.as_tensor(rng.integers(len(layouts), size=rows))
    x0[:, 5:] = table.feature_at(x0[:, :2], ids)
    u = torch.as_tensor(rng.uniform(-1, 1, (rows, steps, 2)), dtype=torch.float32)
    beta = torch.as_tensor(rng.normal(0, beta_std, (3, beta_dim)), dtype=torch.float32)
    return table, x0, ids, u, beta


def test_grouped_beta_matches_per_row_beta(model, rng):
    # Planning passes one beta per task and each row's task index; that must equal giving every
    # row its own copy of its task's beta (the gates are tabulated per task instead).
    table, x0, ids, u, beta = _lookup_batch(rng, (0, 4), rows=12, steps=9, beta_std=1.0, beta_dim=model.config.beta_dim)
    index = torch.arange(3).repeat_interleave(4)
    with torch.no_grad():
        grouped, _ = model.predict_normalised(x0, u, beta, table, ids, return_var=False, beta_index=index)
        per_row, _ = model.predict_normalised(x0, u, beta[index], table, ids, return_var=False)
    torch.testing.assert_close(grouped, per_row, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="beta_index"):
        model.predict_normalised(x0, u, beta, table, ids, beta_index=index[:5])
    with pytest.raises(ValueError, match="beta_index must lie"):
        model.predict_normalised(x0, u, beta, table, ids, beta_index=index + 1)


def test_interpolate_weights():
    torch.manual_seed(0)
    a, b = TradynModel(terrain_lookup=True), TradynModel(terrain_lookup=True)
    half = interpolate_weights(a, b, 0.5)
    for name, w in half.state_dict().items():
        assert torch.allclose(w, 0.5 * (a.state_dict()[name] + b.state_dict()[name]))
    assert all(torch.equal(w, a.state_dict()[k]) for k, w in interpolate_weights(a, b, 0.0).state_dict().items())
    with pytest.raises(ValueError, match="alpha"):
        interpolate_weights(a, b, 1.5)
    with pytest.raises(ValueError, match="config"):
        interpolate_weights(a, TradynModel(terrain_lookup=False), 0.5)


@pytest.mark.parametrize("bf16", [False, True], ids=["float32", "bf16"])
def test_row_blocks_roll_out_bit_for_bit_like_one_block(rng, monkeypatch, bf16):
    # Rows run in blocks of ROW_BLOCK for the caches; per-row results must not depend on the block
    # (one thread, as in the tests: with several, torch splits elementwise ops differently anyway).
    model = load_pretrained("tradyn")
    table, x0, ids, u, beta = _lookup_batch(
        rng, (3, 7), rows=300, steps=12, beta_std=0.5, beta_dim=model.config.beta_dim
    )
    index = torch.as_tensor(rng.integers(3, size=300))
    runs = []
    for rows in (64, 10**6):
        monkeypatch.setattr(model_module, "ROW_BLOCK", rows)
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            full = model.predict_normalised(x0, u, beta, table, ids, beta_index=index)
            last, _ = model.predict_normalised(
                x0, u, beta, table, ids, return_var=False, final_only=True, beta_index=index
            )
        runs.append((*full, last))
    for blocked, whole in zip(*runs, strict=True):
        assert torch.equal(blocked, whole)
