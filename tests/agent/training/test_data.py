import gymnasium as gym
import numpy as np
import pytest

import tradyn_env
from tradyn_agent.training.data import (
    DataConfig,
    generate_dataset,
    load_dataset,
    merge_datasets,
    sample_batch,
    save_dataset,
)
from tradyn_env.terrain import pixel_index


def test_shapes_and_ranges(tiny_dataset):
    tr = tiny_dataset.train
    assert tr.obs.shape == (40, 2, 61, 8) and tr.actions.shape == (40, 2, 60, 2)
    assert tr.params.shape == (40, 3) and tr.terrain.shape == (40,)
    assert set(tr.terrain.tolist()) <= set(tradyn_env.TRAIN_TERRAINS)
    lo = np.array([1.0, 500.0, np.pi / 8])
    hi = np.array([4.0, 1000.0, np.pi / 4])
    assert np.all(tr.params >= lo) and np.all(tr.params <= hi)
    assert np.all(np.abs(tr.actions) <= 1)
    assert np.all(np.abs(tr.obs[..., 2]) <= 5)
    assert len(tiny_dataset.val) == 12


def test_deterministic():
    cfg = DataConfig(n_train=6, n_val=2, n_steps=10, seed=5)
    a, b = generate_dataset(cfg, progress=False), generate_dataset(cfg, progress=False)
    assert np.array_equal(a.train.obs, b.train.obs) and np.array_equal(a.val.actions, b.val.actions)
    c = generate_dataset(DataConfig(n_train=6, n_val=2, n_steps=10, seed=6), progress=False)
    assert not np.array_equal(a.train.obs, c.train.obs)


def test_trajectory_matches_single_env(tiny_dataset):
    """A stored trajectory is what the single env produces for the same setting and actions."""
    tr = tiny_dataset.train
    k, j = 3, 1
    env = gym.make("TerrainUnicycle-v0", max_episode_steps=1000)
    first = tr.obs[k, j, 0]
    # Recover the float64 start from the float32 observation is not exact; instead check one step
    # at a time from the env's own state, using the stored actions.
    obs, _ = env.reset(
        seed=0,
        options={
            "state": [first[0], first[1], first[2], np.arctan2(first[4], first[3])],
            "robot": tradyn_env.RobotParams(*tr.params[k]),
            "terrain": int(tr.terrain[k]),
        },
    )
    for t in range(5):
        obs, *_ = env.step(tr.actions[k, j, t])
        np.testing.assert_allclose(obs[:8], tr.obs[k, j, t + 1], atol=1e-5)


def test_both_trajectories_share_the_setting(tiny_dataset):
    obs = tiny_dataset.train.obs
    assert not np.array_equal(obs[:, 0, 0], obs[:, 1, 0])  # independent initial states


def test_round_trip(tmp_path, tiny_dataset):
    path = save_dataset(tiny_dataset, tmp_path / "d.npz")
    back = load_dataset(path)
    assert np.array_equal(back.train.obs, tiny_dataset.train.obs)
    assert back.metadata["seed"] == 3 and back.metadata["format_version"] == 1


def test_bad_files(tmp_path, tiny_dataset):
    with pytest.raises(FileNotFoundError, match="generate-data"):
        load_dataset(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        load_dataset(bad)
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="metadata"):
        load_dataset(tmp_path / "foreign.npz")
    path = save_dataset(tiny_dataset, tmp_path / "d.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["train_obs"] = arrays["train_obs"][:, :, :10]
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(ValueError, match="train_obs has shape"):
        load_dataset(tmp_path / "cut.npz")


def test_bad_config():
    with pytest.raises(ValueError, match="n_train"):
        DataConfig(n_train=0)
    with pytest.raises(ValueError, match="action_noise"):
        DataConfig(action_noise=-1.0)
    with pytest.raises(ValueError, match="terrains"):
        DataConfig(terrains=(120,))


def test_sample_batch(tiny_dataset, rng):
    b = sample_batch(tiny_dataset.train, rng, 16, window=50, max_context=50)
    assert b.target_obs.shape == (16, 51, 8) and b.target_actions.shape == (16, 50, 2)
    assert b.context_obs.shape == (16, 50, 8) and b.context_mask.shape == (16, 50)
    # the mask is a prefix and K spans 0..50
    k = b.context_mask.sum(1)
    assert np.all(b.context_mask == (np.arange(50)[None] < k[:, None]))
    # windows are consecutive steps of one stored trajectory
    tr = tiny_dataset.train
    found = any(
        np.array_equal(tr.obs[s, j, t : t + 51], b.target_obs[0])
        for s in range(40)
        for j in range(2)
        for t in range(11)
    )
    assert found
    with pytest.raises(ValueError, match="window"):
        sample_batch(tiny_dataset.train, rng, 4, window=100)


def test_noise_options_change_data():
    base = generate_dataset(DataConfig(n_train=4, n_val=1, n_steps=10), progress=False)
    noisy = generate_dataset(DataConfig(n_train=4, n_val=1, n_steps=10, observation_noise=0.1), progress=False)
    assert not np.array_equal(base.train.obs, noisy.train.obs)
    assert noisy.metadata["observation_noise"] == 0.1


def test_map_noise_shares_one_noisy_map_per_layout():
    cfg = DataConfig(n_train=12, n_val=2, n_steps=10, map_noise=0.2, terrains=(0, 1), seed=4)
    data = generate_dataset(cfg, progress=False)
    clean = generate_dataset(DataConfig(n_train=12, n_val=2, n_steps=10, terrains=(0, 1), seed=4), progress=False)
    tr = data.train
    # The physics is untouched; only the colours the agent reads change.
    assert np.array_equal(tr.obs[..., :5], clean.train.obs[..., :5])
    assert not np.array_equal(tr.obs[..., 5:], clean.train.obs[..., 5:])
    # Every setting on a layout reads the same noisy map: equal pixels give equal colours.
    for layout in (0, 1):
        terrain = tradyn_env.builtin_terrain(layout)
        xy = tr.obs[tr.terrain == layout][..., :2].reshape(-1, 2).astype(np.float64)
        rgb = tr.obs[tr.terrain == layout][..., 5:8].reshape(-1, 3)
        row, col = pixel_index(xy, *terrain.shape)
        key = row * terrain.shape[1] + col
        order = np.argsort(key, kind="stable")
        k, c = key[order], rgb[order]
        same = k[1:] == k[:-1]
        assert same.any() and np.array_equal(c[1:][same], c[:-1][same])
    assert np.all((tr.obs[..., 5:8] >= 0) & (tr.obs[..., 5:8] <= 1))
    again = generate_dataset(cfg, progress=False)
    assert np.array_equal(again.train.obs, tr.obs)


def test_rest_starts_and_small_actions():
    base_cfg = dict(n_train=40, n_val=2, n_steps=10, seed=3)
    base = generate_dataset(DataConfig(**base_cfg), progress=False)
    data = generate_dataset(DataConfig(**base_cfg, rest_fraction=0.5, action_scale_min=0.2), progress=False)
    v0 = data.train.obs[:, :, 0, 2]
    assert 0.2 < np.mean(v0 == 0) < 0.8 and np.mean(base.train.obs[:, :, 0, 2] == 0) == 0
    # The actions are the default noise scaled by one factor in [0.2, 1] per trajectory.
    ratio = data.train.actions / np.where(base.train.actions == 0, 1, base.train.actions)
    per_traj = ratio.reshape(40, 2, -1)
    assert np.allclose(per_traj, per_traj[..., :1], atol=1e-5)
    assert per_traj.min() >= 0.2 - 1e-6 and per_traj.max() <= 1 + 1e-6
    assert data.metadata["rest_fraction"] == 0.5 and data.metadata["action_scale_min"] == 0.2
    for bad in ({"rest_fraction": 1.5}, {"rest_fraction": float("nan")}, {"action_scale_min": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DataConfig(**bad)


def test_planned_settings():
    """Planned settings start at rest, follow the true dynamics, and leave the other settings alone."""
    base_cfg = dict(n_train=8, n_val=2, n_steps=60, seed=4)
    base = generate_dataset(DataConfig(**base_cfg), progress=False)
    data = generate_dataset(DataConfig(**base_cfg, planned_fraction=0.5, planned_perturbation=0.0), progress=False)
    assert np.array_equal(data.train.params, base.train.params)
    assert np.array_equal(data.train.terrain, base.train.terrain)
    planned = np.any(data.train.obs != base.train.obs, axis=(1, 2, 3))
    assert 0 < planned.sum() < 8
    obs, acts = data.train.obs[planned], data.train.actions[planned]
    assert np.all(obs[:, :, 0, 2] == 0)  # the first planning episode starts from rest
    assert np.all((obs[:, :, 0, :2] >= 0.1) & (obs[:, :, 0, :2] < 0.9))
    assert np.all(np.abs(acts) <= 1)
    # The planner brakes for its goal: far slower at the end of its first episode (step 50)
    # than the paper-style trajectories, and its throttle is much smaller than theirs.
    assert np.abs(obs[:, :, 50, 2]).mean() < 0.5 * np.abs(base.train.obs[:, :, 50, 2]).mean()
    assert np.abs(acts[..., 0]).mean() < 0.5 * np.abs(base.train.actions[..., 0]).mean()
    # One step of the single env from a stored state with the stored action gives the stored next state.
    k = int(np.flatnonzero(planned)[0])
    env = gym.make("TerrainUnicycle-v0", max_episode_steps=1000)
    o = data.train.obs[k, 0, 0]
    env.reset(
        seed=0,
        options={
            "state": [o[0], o[1], o[2], np.arctan2(o[4], o[3])],
            "robot": tradyn_env.RobotParams(*data.train.params[k]),
            "terrain": int(data.train.terrain[k]),
        },
    )
    for t in range(5):
        nxt, *_ = env.step(data.train.actions[k, 0, t])
        np.testing.assert_allclose(nxt[:8], data.train.obs[k, 0, t + 1], atol=1e-5)
    noisy = generate_dataset(DataConfig(**base_cfg, planned_fraction=0.5, planned_perturbation=0.3), progress=False)
    assert not np.array_equal(noisy.train.actions[planned], acts)
    assert data.metadata["planned_fraction"] == 0.5
    for bad in ({"planned_fraction": 1.5}, {"planned_fraction": -0.1}, {"planned_perturbation": float("inf")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DataConfig(**bad)


def test_model_planned_settings():
    """With ``planned_model`` the learned model's MPC drives the planned settings (on-policy data)."""
    cfg = dict(n_train=2, n_val=0, n_steps=20, seed=3, planned_fraction=1.0, planned_perturbation=0.0)
    oracle = generate_dataset(DataConfig(**cfg), progress=False)
    data = generate_dataset(DataConfig(**cfg, planned_model="tradyn"), progress=False)
    assert data.metadata["planned_model"] == "tradyn"
    obs = data.train.obs
    np.testing.assert_array_equal(obs[:, :, 0], oracle.train.obs[:, :, 0])  # same tasks ...
    assert not np.array_equal(data.train.actions, oracle.train.actions)  # ... other planner
    assert np.all(obs[:, :, 0, 2] == 0)
    assert np.linalg.norm(obs[:, :, -1, :2] - obs[:, :, 0, :2], axis=-1).min() > 0.01  # it drives
    assert np.all(np.abs(data.train.actions) <= 1)
    env = gym.make("TerrainUnicycle-v0", max_episode_steps=1000)
    o = obs[1, 1, 0]
    env.reset(
        seed=0,
        options={
            "state": [o[0], o[1], o[2], np.arctan2(o[4], o[3])],
            "robot": tradyn_env.RobotParams(*data.train.params[1]),
            "terrain": int(data.train.terrain[1]),
        },
    )
    for t in range(5):  # the calibration transitions are not part of the trajectory
        nxt, *_ = env.step(data.train.actions[1, 1, t])
        np.testing.assert_allclose(nxt[:8], obs[1, 1, t + 1], atol=1e-5)
    with pytest.raises(TypeError, match="planned_model"):
        DataConfig(planned_model=3)
    with pytest.raises(ValueError, match="no effect with planned_fraction 0"):
        DataConfig(planned_model="tradyn")
    with pytest.raises(FileNotFoundError, match="no-such.safetensors. is neither a shipped model"):
        generate_dataset(DataConfig(**{**cfg, "n_train": 1}, planned_model="no-such.safetensors"), progress=False)


def test_merge_datasets(tmp_path):
    a = generate_dataset(DataConfig(n_train=3, n_val=2, n_steps=10, seed=1), progress=False)
    b = generate_dataset(DataConfig(n_train=2, n_val=1, n_steps=10, seed=2, rest_fraction=1.0), progress=False)
    m = merge_datasets([a, b], [1, 3])
    assert len(m.train) == 3 + 2 * 3 and len(m.val) == 2 + 1
    np.testing.assert_array_equal(m.train.obs[:3], a.train.obs)
    for r in range(3):
        np.testing.assert_array_equal(m.train.obs[3 + 2 * r : 5 + 2 * r], b.train.obs)
        np.testing.assert_array_equal(m.train.params[3 + 2 * r : 5 + 2 * r], b.train.params)
    np.testing.assert_array_equal(m.val.actions[2:], b.val.actions)
    assert [p["repeat"] for p in m.metadata["merged_from"]] == [1, 3]
    assert m.metadata["merged_from"][1]["rest_fraction"] == 1.0
    again = load_dataset(save_dataset(m, tmp_path / "m.npz"))  # a merged file loads like any other
    np.testing.assert_array_equal(again.train.obs, m.train.obs)
    c = generate_dataset(DataConfig(n_train=1, n_val=1, n_steps=12), progress=False)
    with pytest.raises(ValueError, match="n_steps"):
        merge_datasets([a, c])
    with pytest.raises(ValueError, match="repeats must be positive integers, got 0"):
        merge_datasets([a, b], [1, 0])
    with pytest.raises(ValueError, match="2 datasets"):
        merge_datasets([a, b], [1])
    with pytest.raises(ValueError, match="at least one"):
        merge_datasets([])
