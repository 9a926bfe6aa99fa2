"""Dataset generation through the vector env, the ``.npz`` file format, and training batches.

File format (``.npz``, written by :func:`save_dataset`): for each split ``s`` in
``train`` / ``val``:

- ``{s}_obs``: float32 (S, 2, T + 1, 8), the env observations without the goal
  ``[px, py, v, cos phi, sin phi, r, g, b]``, two trajectories per setting;
- ``{s}_actions``: float32 (S, 2, T, 2), the commanded ``[u_throttle, u_steer]``;
- ``{s}_params``: float64 (S, 3), ``[mass, k_throttle, k_steer]`` per setting;
- ``{s}_terrain``: int64 (S,), built-in terrain index per setting;

and ``metadata``: a JSON string with ``format_version``, ``package_version``, ``seed``, the noise
levels, ``n_steps`` and the split sizes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from os import PathLike
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

import tradyn_env
from tradyn_agent.configs import PLANNED_EPISODE_STEPS, DataConfig
from tradyn_agent.infra.files import atomic_path
from tradyn_agent.model.network import ACTION_DIM, OBS_DIM
from tradyn_agent.planning.calibration import record_calibration
from tradyn_env.noise import COLORED_NOISE_SCALE, colored_noise_actions
from tradyn_env.task import noisy_map
from tradyn_env.tasks import N_CALIBRATION
from tradyn_env.terrain import N_BUILTIN, TerrainStack, builtin_terrain
from tradyn_env.vector import TerrainUnicycleVectorEnv

FORMAT_VERSION = 1
SPLITS = ("train", "val")


@dataclass
class Split:
    """One split of a dataset; shapes as in the module docstring."""

    obs: np.ndarray
    actions: np.ndarray
    params: np.ndarray
    terrain: np.ndarray

    def __len__(self) -> int:
        return self.obs.shape[0]


@dataclass
class Dataset:
    """A generated dataset: ``train`` and ``val`` splits plus the metadata record."""

    train: Split
    val: Split
    metadata: dict


def _generate_split(n_settings: int, cfg: DataConfig, seed: int, desc: str, progress: bool, chunk: int = 4096) -> Split:
    rng = np.random.default_rng([seed, 1])
    n_steps = cfg.n_steps
    obs = np.empty((n_settings, 2, n_steps + 1, OBS_DIM), dtype=np.float32)
    actions = np.empty((n_settings, 2, n_steps, ACTION_DIM), dtype=np.float32)
    params = tradyn_env.sample_robot_params(rng, n_settings)
    terrain = np.asarray(cfg.terrains, dtype=np.int64)[rng.integers(len(cfg.terrains), size=n_settings)]
    noisy, noisy_id = _shared_noisy_maps(np.unique(terrain), cfg.map_noise, seed)
    bar = tqdm(total=n_settings, desc=desc, unit="setting", disable=not progress)
    for start in range(0, n_settings, chunk):
        sl = slice(start, min(start + chunk, n_settings))
        k = sl.stop - sl.start
        n_envs = 2 * k
        env = TerrainUnicycleVectorEnv(
            num_envs=n_envs,
            max_episode_steps=n_steps + 1,
            action_noise=cfg.action_noise,
            observation_noise=cfg.observation_noise,
        )
        # Initial states as in the paper: px, py in [0, 1), v in [-5, 5), phi in [0, 2 pi).
        init = np.column_stack(
            [
                rng.uniform(0, 1, n_envs),
                rng.uniform(0, 1, n_envs),
                rng.uniform(-5, 5, n_envs),
                rng.uniform(0, 2 * np.pi, n_envs),
            ]
        )
        # A separate stream for these options keeps the default dataset bit-identical.
        extra = np.random.default_rng([seed, 2, start])
        if cfg.rest_fraction > 0:
            init[extra.random(n_envs) < cfg.rest_fraction, 2] = 0.0
        robots = [tradyn_env.RobotParams(*p) for p in np.repeat(params[sl], 2, axis=0).tolist()]
        options = {
            "state": init,
            "robot": robots,
            "terrain": np.repeat(terrain[sl], 2).tolist(),
            "goal": np.full((n_envs, 2), 0.5),
        }
        first, _ = env.reset(seed=seed * 1_000_003 + 2 * start, options=options)
        acts = colored_noise_actions(rng, n_steps, (n_envs,))
        if cfg.action_scale_min < 1:
            # Rescaling the clipped noise (std 0.5, so clipping is rare) keeps actions in [-1, 1].
            acts = acts * extra.uniform(cfg.action_scale_min, 1.0, (n_envs, 1, 1))
        traj = np.empty((n_envs, n_steps + 1, OBS_DIM), dtype=np.float32)
        traj[:, 0] = first[:, :OBS_DIM]
        for t in range(n_steps):
            o, *_ = env.step(acts[:, t])
            traj[:, t + 1] = o[:, :OBS_DIM]
        env.close()
        if cfg.planned_fraction > 0:
            planned = np.flatnonzero(np.repeat(extra.random(k) < cfg.planned_fraction, 2))
            if planned.size:
                traj[planned], acts[planned] = _planned_trajectories(
                    np.repeat(params[sl], 2, axis=0)[planned],
                    np.repeat(terrain[sl], 2)[planned],
                    cfg,
                    np.random.default_rng([seed, 4, start]),
                )
        if noisy is not None:
            # The agent reads its map at the observed position, as the env does under map noise.
            ids = noisy_id[np.repeat(terrain[sl], 2)]
            xy = traj[..., :2].reshape(-1, 2).astype(np.float64)
            traj[..., 5:8] = noisy.feature_at(xy, np.repeat(ids, n_steps + 1)).reshape(n_envs, n_steps + 1, 3)
        obs[sl] = traj.reshape(k, 2, n_steps + 1, OBS_DIM)
        actions[sl] = acts.reshape(k, 2, n_steps, ACTION_DIM)
        bar.update(k)
    bar.close()
    return Split(obs=obs, actions=actions, params=params, terrain=terrain)


def _planned_trajectories(
    params: np.ndarray, terrain: np.ndarray, cfg: DataConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories of the oracle or of ``cfg.planned_model``'s MPC (see ``DataConfig.planned_fraction``).

    Args:
        params: (n, 3) robot parameters, one trajectory each.
        terrain: (n,) built-in layout indices.
    Returns:
        observations (n, n_steps + 1, 8) float32 and actions (n, n_steps, 2) float32.
    """
    # These import torch; paper-style data needs neither.
    from tradyn_agent.model.pretrained import load_model
    from tradyn_agent.planning.policy import MPCPolicy, OraclePolicy

    model = load_model(cfg.planned_model) if cfg.planned_model else None
    n, n_steps = len(params), cfg.n_steps
    env = TerrainUnicycleVectorEnv(
        num_envs=n,
        max_episode_steps=n_steps + 1,
        action_noise=cfg.action_noise,
        observation_noise=cfg.observation_noise,
    )
    robots = [tradyn_env.RobotParams(*p) for p in params.tolist()]
    scale = rng.uniform(0, cfg.planned_perturbation, (n, 1, 1)) / COLORED_NOISE_SCALE
    perturbation = colored_noise_actions(rng, n_steps, (n,)) * scale
    traj = np.empty((n, n_steps + 1, OBS_DIM), dtype=np.float32)
    acts = np.empty((n, n_steps, ACTION_DIM), dtype=np.float32)
    # Without "state" and "goal" options the env draws them as it draws evaluation tasks
    # (start at rest, start and goal uniform in [0.1, 0.9)^2 m, heading uniform).
    options = {"robot": robots, "terrain": terrain.tolist()}
    t = 0
    while t < n_steps:
        steps = min(PLANNED_EPISODE_STEPS, n_steps - t)
        obs, _ = env.reset(seed=int(rng.integers(2**31)), options=options)
        if t == 0:
            traj[:, 0] = obs[:, :OBS_DIM]
        plan_seed = int(rng.integers(2**31))
        if model is None:
            policy = OraclePolicy.from_env(env, seed=plan_seed, episode_length=steps)
        else:
            policy = MPCPolicy(
                model,
                lambda: env.agent_terrains,
                seed=plan_seed,
                online_calibration=False,
                episode_length=steps,
                bf16=True,
            )
            cal_actions = colored_noise_actions(rng, N_CALIBRATION, (n,)).astype(np.float32)
            policy.calibrate(*record_calibration(env, obs, cal_actions))
        start = np.ones(n, dtype=bool)
        for _ in range(steps):
            planned, _ = policy.predict(obs, episode_start=start)
            start[:] = False
            acts[:, t] = np.clip(planned + perturbation[:, t], -1.0, 1.0)
            obs, *_ = env.step(acts[:, t])
            traj[:, t + 1] = obs[:, :OBS_DIM]
            t += 1
        # The next episode starts where this one ended (near its goal, usually at rest).
        options = {**options, "state": env.states.copy()}
    env.close()
    return traj, acts


def _shared_noisy_maps(layouts: np.ndarray, sigma: float, seed: int) -> tuple[TerrainStack | None, np.ndarray]:
    """One noisy agent map per built-in layout (``noisy_map`` keyed by ``seed``), and layout -> stack id."""
    if sigma == 0:
        return None, np.zeros(0, dtype=np.int64)
    key = int(np.random.default_rng([seed, 3]).integers(2**63))
    stack = TerrainStack()
    ids = np.full(N_BUILTIN, -1, dtype=np.int64)
    for layout in layouts.tolist():
        ids[layout] = stack.add(noisy_map(builtin_terrain(layout), sigma, key, layout))
    return stack, ids


def generate_dataset(config: DataConfig | None = None, progress: bool = True) -> Dataset:
    """Generate training and validation data through the vector env (deterministic given the seed)."""
    cfg = config or DataConfig()
    train = _generate_split(cfg.n_train, cfg, cfg.seed, "train settings", progress)
    val = _generate_split(cfg.n_val, cfg, cfg.seed + 7_919, "val settings", progress)
    meta = {
        "format_version": FORMAT_VERSION,
        "package_version": tradyn_env.__version__,
        **{k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
    }
    return Dataset(train=train, val=val, metadata=meta)


def merge_datasets(parts: Sequence[Dataset], repeats: Sequence[int] | None = None) -> Dataset:
    """Concatenate datasets setting-wise, training settings of ``parts[i]`` repeated ``repeats[i]``
    times (weights a small dataset, e.g. on-policy data, in the uniform training batches).

    The parts must share ``n_steps`` and the noise levels. Validation splits are concatenated once.
    The metadata is the first part's plus ``merged_from``: each part's metadata and repeat.
    """
    parts = list(parts)
    repeats = [1] * len(parts) if repeats is None else list(repeats)
    if not parts:
        raise ValueError("merge_datasets needs at least one dataset")
    if len(repeats) != len(parts):
        raise ValueError(f"got {len(repeats)} repeats for {len(parts)} datasets")
    for r in repeats:
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
            raise ValueError(f"repeats must be positive integers, got {r!r}")
    keys = ("n_steps", "action_noise", "observation_noise", "map_noise")
    first = parts[0].metadata
    for d in parts[1:]:
        differ = {k: (first.get(k), d.metadata.get(k)) for k in keys if first.get(k) != d.metadata.get(k)}
        if differ:
            raise ValueError(f"datasets differ in {differ} (first vs other); they cannot be merged")

    def cat(name: str, reps: Sequence[int]) -> Split:
        splits = [getattr(d, name) for d in parts]
        return Split(
            **{
                key: np.concatenate(
                    [np.concatenate([getattr(sp, key)] * r) for sp, r in zip(splits, reps, strict=True)]
                )
                for key in ("obs", "actions", "params", "terrain")
            }
        )

    meta = {**first, "merged_from": [{"repeat": int(r), **d.metadata} for d, r in zip(parts, repeats, strict=True)]}
    return Dataset(train=cat("train", repeats), val=cat("val", [1] * len(parts)), metadata=meta)


def save_dataset(dataset: Dataset, path: str | PathLike) -> Path:
    """Write ``dataset`` as one ``.npz`` file (see the module docstring); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"metadata": np.array(json.dumps(dataset.metadata))}
    for name in SPLITS:
        split: Split = getattr(dataset, name)
        for key in ("obs", "actions", "params", "terrain"):
            arrays[f"{name}_{key}"] = getattr(split, key)
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return path


def load_dataset(path: str | PathLike) -> Dataset:
    """Load and validate a dataset written by :func:`save_dataset`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"dataset not found: {path} (create one with `tradyn generate-data`)")
    try:
        with np.load(path, allow_pickle=False) as f:
            contents = {k: f[k] for k in f.files}
    except Exception as exc:  # zipfile / numpy raise many types for a damaged file
        raise ValueError(f"{path} is not a readable tradyn dataset (.npz): {exc}") from None
    if "metadata" not in contents:
        raise ValueError(f"{path} has no 'metadata' record: not a tradyn dataset")
    meta = json.loads(str(contents["metadata"]))
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has dataset format version {meta.get('format_version')!r}; this tradyn reads {FORMAT_VERSION}"
        )
    splits = {}
    for name in SPLITS:
        missing = [k for k in ("obs", "actions", "params", "terrain") if f"{name}_{k}" not in contents]
        if missing:
            raise ValueError(f"{path} lacks arrays {[f'{name}_{k}' for k in missing]}")
        obs, actions = contents[f"{name}_obs"], contents[f"{name}_actions"]
        params, terrain = contents[f"{name}_params"], contents[f"{name}_terrain"]
        s = obs.shape[0]
        t = meta["n_steps"]
        expected = {
            "obs": (obs, (s, 2, t + 1, OBS_DIM)),
            "actions": (actions, (s, 2, t, ACTION_DIM)),
            "params": (params, (s, 3)),
            "terrain": (terrain, (s,)),
        }
        for key, (arr, shape) in expected.items():
            if arr.shape != shape:
                raise ValueError(f"{path}: {name}_{key} has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(obs)) or not np.all(np.isfinite(actions)):
            raise ValueError(f"{path}: {name} split holds non-finite values")
        splits[name] = Split(obs=obs, actions=actions, params=params, terrain=terrain)
    return Dataset(train=splits["train"], val=splits["val"], metadata=meta)


@dataclass
class Batch:
    """A training batch. Shapes: B items, K context transitions, N window steps."""

    context_obs: np.ndarray  # (B, K, 8)
    context_actions: np.ndarray  # (B, K, 2)
    context_next_obs: np.ndarray  # (B, K, 8)
    context_mask: np.ndarray  # (B, K) bool: False pads items with fewer than K transitions
    target_obs: np.ndarray  # (B, N + 1, 8)
    target_actions: np.ndarray  # (B, N, 2)
    params: np.ndarray  # (B, 3) float64 [mass, k_throttle, k_steer] (only the auxiliary loss reads it)


def sample_batch(
    split: Split,
    rng: np.random.Generator,
    batch_size: int,
    window: int = 50,
    max_context: int = 50,
    settings: np.ndarray | None = None,
) -> Batch:
    """Draw a batch: a target window of ``window`` steps from one trajectory of each setting and
    K ~ U{0..max_context} context transitions (with replacement) from the other trajectory."""
    s_count, _, t_plus_1, _ = split.obs.shape
    n_steps = t_plus_1 - 1
    if window > n_steps:
        raise ValueError(f"window {window} is longer than the trajectories ({n_steps} steps)")
    idx = rng.integers(s_count, size=batch_size) if settings is None else np.asarray(settings)
    b = idx.shape[0]
    target_traj = rng.integers(2, size=b)  # which of the two trajectories is the target
    context_traj = 1 - target_traj
    t0 = rng.integers(n_steps - window + 1, size=b)
    steps = t0[:, None] + np.arange(window + 1)[None, :]
    target_obs = split.obs[idx[:, None], target_traj[:, None], steps]
    target_actions = split.actions[idx[:, None], target_traj[:, None], steps[:, :-1]]
    k = rng.integers(max_context + 1, size=b)
    ct = rng.integers(n_steps, size=(b, max_context))
    mask = np.arange(max_context)[None, :] < k[:, None]
    c_obs = split.obs[idx[:, None], context_traj[:, None], ct]
    c_next = split.obs[idx[:, None], context_traj[:, None], ct + 1]
    c_act = split.actions[idx[:, None], context_traj[:, None], ct]
    return Batch(c_obs, c_act, c_next, mask, target_obs, target_actions, split.params[idx])
