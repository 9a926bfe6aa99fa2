"""Pillow drawings of the terrain, the robot, the goal and the trail; animated GIFs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from os import PathLike

import numpy as np
from PIL import Image, ImageDraw

from tradyn_env.terrain import Terrain

_GOAL = (255, 255, 255)
_TRAIL = (20, 20, 20)
_ROBOT = (230, 30, 30)
_START = (30, 90, 230)


def _to_px(xy: np.ndarray, size: int) -> np.ndarray:
    """Metres (..., 2) to image coordinates: x to the right, y up (row 0 at the top)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([xy[..., 0] * size, (1.0 - xy[..., 1]) * size], axis=-1)


def terrain_image(terrain: Terrain, size: int = 460) -> Image.Image:
    """The terrain's colours as a ``size`` x ``size`` RGB image (nearest-neighbour scaling)."""
    img = Image.fromarray(np.ascontiguousarray(terrain.rgb))  # uint8 (H, W, 3): RGB
    return img if img.size == (size, size) else img.resize((size, size), Image.NEAREST)


def draw_frame(
    terrain: Terrain,
    state: np.ndarray,
    goal: np.ndarray,
    trail: np.ndarray | None = None,
    success_radius: float = 0.05,
    size: int = 460,
) -> np.ndarray:
    """Draw one frame.

    Args:
        terrain: the map to draw as background.
        state: robot state ``[px, py, v, phi]`` (m, m/s, rad).
        goal: ``[gx, gy]`` in m, drawn as a ring of radius ``success_radius``.
        trail: positions visited so far, shape (T, 2); its first row is drawn as the start.
        size: side of the output image in pixels.

    Returns:
        uint8 array of shape (size, size, 3).
    """
    img = terrain_image(terrain, size)
    draw = ImageDraw.Draw(img)
    scale = size / 460.0
    g = _to_px(goal, size)
    r = success_radius * size
    draw.ellipse([g[0] - r, g[1] - r, g[0] + r, g[1] + r], outline=_GOAL, width=max(1, round(2 * scale)))
    draw.line([g[0] - 4 * scale, g[1], g[0] + 4 * scale, g[1]], fill=_GOAL, width=max(1, round(scale)))
    draw.line([g[0], g[1] - 4 * scale, g[0], g[1] + 4 * scale], fill=_GOAL, width=max(1, round(scale)))
    if trail is not None and len(trail) > 0:
        pts = _to_px(np.asarray(trail)[:, :2], size)
        if len(pts) > 1:
            draw.line([tuple(p) for p in pts], fill=_TRAIL, width=max(1, round(2 * scale)))
        s0 = pts[0]
        q = 5 * scale
        draw.rectangle([s0[0] - q, s0[1] - q, s0[0] + q, s0[1] + q], outline=_START, width=max(1, round(2 * scale)))
    p = _to_px(np.asarray(state)[:2], size)
    phi = float(state[3])
    rr = 7 * scale
    draw.ellipse([p[0] - rr, p[1] - rr, p[0] + rr, p[1] + rr], fill=_ROBOT, outline=(0, 0, 0))
    tip = (p[0] + 2.2 * rr * math.cos(phi), p[1] - 2.2 * rr * math.sin(phi))
    draw.line([tuple(p), tip], fill=(0, 0, 0), width=max(1, round(3 * scale)))
    return np.asarray(img, dtype=np.uint8)


def save_gif(frames: Sequence[np.ndarray], path: str | PathLike, fps: int = 20) -> None:
    """Write frames (each uint8 (H, W, 3)) as an animated GIF that loops forever."""
    if len(frames) == 0:
        raise ValueError("save_gif needs at least one frame")
    if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
        raise ValueError(f"fps must be a positive integer, got {fps!r}")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def record_episode_gif(
    env, policy, path: str | PathLike, seed: int | None = None, options: dict | None = None, fps: int = 20
) -> dict:
    """Run one episode of ``env`` (render_mode ``"rgb_array"``) and save it as a GIF.

    ``policy`` is anything with Stable-Baselines3's ``predict(obs) -> (action, state)`` (an SB3
    model, ``MPCPolicy``) or a plain callable ``policy(obs) -> action``. Returns the last step's ``info``.
    """
    if hasattr(policy, "predict"):
        state, start = None, np.ones(1, dtype=bool)

        def act(obs):
            nonlocal state, start
            action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
            start = np.zeros(1, dtype=bool)
            return action
    elif callable(policy):
        act = policy
    else:
        raise TypeError(f"policy must have a predict(obs) method or be callable, got {type(policy).__name__}")
    obs, info = env.reset(seed=seed, options=options)
    frames = [env.render()]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(act(obs))
        frames.append(env.render())
        done = terminated or truncated
    save_gif(frames, path, fps=fps)
    return info
