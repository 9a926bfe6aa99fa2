"""Pillow drawings of the terrain, the robot, the goal and the trail; animated GIFs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from os import PathLike

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from tradyn_env.checks import positive_int
from tradyn_env.dynamics import DT
from tradyn_env.terrain import Terrain

REAL_TIME_FPS = round(1 / DT)
"""One frame per 0.01 s step: 100 frames per second is real time."""
GIF_MAX_FPS = 50
"""GIF delays are whole centiseconds and browsers play delays under 2 cs at 10 cs, so above this
rate ``save_gif`` keeps every k-th frame, each shown k times as long: still real time."""

_GOAL = (255, 255, 255)
_TRAIL = (20, 20, 20)
_ROBOT = (230, 30, 30)
_START = (30, 90, 230)
_HALO = (255, 255, 255)
_INK = (0, 0, 0)
_PANEL = (245, 245, 245)


def _to_px(xy: np.ndarray, size: int) -> np.ndarray:
    """Metres (..., 2) to image coordinates: x to the right, y up (row 0 at the top)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([xy[..., 0] * size, (1.0 - xy[..., 1]) * size], axis=-1)


def terrain_image(terrain: Terrain, size: int = 460) -> Image.Image:
    """The terrain's colours as a ``size`` x ``size`` RGB image (nearest-neighbour scaling)."""
    img = Image.fromarray(np.ascontiguousarray(terrain.rgb))  # uint8 (H, W, 3): RGB
    return img if img.size == (size, size) else img.resize((size, size), Image.NEAREST)


def _draw_scene(
    draw: ImageDraw.ImageDraw,
    origin: tuple[float, float],
    size: int,
    state: np.ndarray,
    goal: np.ndarray,
    trail: np.ndarray | None,
    success_radius: float,
) -> None:
    """Goal ring, trail, start and robot over a map of ``size`` px whose corner (0, 1) m is at ``origin``.

    Every marker has a contrasting outline (white around dark ink, black around white) so that it
    stays visible on light and dark maps alike.
    """
    scale = size / 460.0
    w1, w2 = max(1, round(scale)), max(1, round(2 * scale))

    def px(xy: np.ndarray) -> np.ndarray:
        return _to_px(xy, size) + np.asarray(origin)

    g = px(goal)
    r = success_radius * size
    draw.ellipse([g[0] - r - w1, g[1] - r - w1, g[0] + r + w1, g[1] + r + w1], outline=_INK, width=w2 + 2 * w1)
    draw.ellipse([g[0] - r, g[1] - r, g[0] + r, g[1] + r], outline=_GOAL, width=w2)
    q = 5 * scale
    for width, colour in ((w2 + 2 * w1, _INK), (w1, _GOAL)):
        draw.line([g[0] - q, g[1], g[0] + q, g[1]], fill=colour, width=width)
        draw.line([g[0], g[1] - q, g[0], g[1] + q], fill=colour, width=width)
    if trail is not None and len(trail) > 0:
        pts = px(np.asarray(trail)[:, :2])
        if len(pts) > 1:
            line = [tuple(p) for p in pts]
            draw.line(line, fill=_HALO, width=w2 + 2 * w1 + 1, joint="curve")
            draw.line(line, fill=_TRAIL, width=w2, joint="curve")
        s0 = pts[0]
        q = 6 * scale
        draw.rectangle([s0[0] - q, s0[1] - q, s0[0] + q, s0[1] + q], fill=_START, outline=_HALO, width=w2)
    p = px(np.asarray(state)[:2])
    phi = float(state[3])
    rr = 7 * scale
    tip = (p[0] + 2.2 * rr * math.cos(phi), p[1] - 2.2 * rr * math.sin(phi))
    draw.line([tuple(p), tip], fill=_HALO, width=max(1, round(3 * scale)) + 2 * w1)
    draw.ellipse([p[0] - rr, p[1] - rr, p[0] + rr, p[1] + rr], fill=_ROBOT, outline=_HALO, width=w1)
    draw.line([tuple(p), tip], fill=_INK, width=max(1, round(3 * scale)))


def draw_frame(
    terrain: Terrain,
    state: np.ndarray,
    goal: np.ndarray,
    trail: np.ndarray | None = None,
    success_radius: float = 0.05,
    size: int = 460,
) -> np.ndarray:
    """Draw one frame: the map and its markers only (see :func:`draw_annotated_frame` for a
    frame with title, numbers and a friction legend).

    Args:
        terrain: the map to draw as background.
        state: robot state ``[px, py, v, phi]`` (m, m/s, rad).
        goal: ``[gx, gy]`` in m, drawn as a ring of radius ``success_radius``.
        trail: positions visited so far, shape (T, 2); its first row is drawn as the start.
        size: side of the output image in pixels.

    Returns:
        uint8 array of shape (size, size, 3), writable.
    """
    img = terrain_image(terrain, size)
    _draw_scene(ImageDraw.Draw(img), (0.0, 0.0), size, state, goal, trail, success_radius)
    return np.array(img, dtype=np.uint8)  # a copy: np.asarray of a PIL image is read-only


def _font(px: int):
    try:
        return ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: one fixed bitmap size
        return ImageFont.load_default()


def friction_legend(terrain: Terrain, max_entries: int = 10) -> list[tuple[tuple[int, int, int], float]]:
    """``(colour, friction)`` pairs for a legend, by increasing friction: every colour of the map
    when it has at most ``max_entries``, else the colours at evenly spaced friction quantiles."""
    colours, first = np.unique(terrain.rgb.reshape(-1, 3), axis=0, return_index=True)
    friction = terrain.friction.reshape(-1)[first]
    order = np.argsort(friction)
    if len(order) > max_entries:
        order = order[np.round(np.linspace(0, len(order) - 1, max_entries)).astype(int)]
    return [(tuple(int(c) for c in colours[i]), float(friction[i])) for i in order]


def draw_annotated_frame(
    terrain: Terrain,
    state: np.ndarray,
    goal: np.ndarray,
    trail: np.ndarray | None = None,
    success_radius: float = 0.05,
    size: int = 460,
    *,
    title: str = "",
    step: int | None = None,
    distance: float | None = None,
    energy: float | None = None,
    dt: float | None = None,
) -> np.ndarray:
    """A frame that explains itself: a title line, step (and time), distance to goal (cm) and
    throttle energy so far above the map; a margin so the robot stays inside the frame at a
    wall; a legend of the map's colours with their friction coefficients on the right.

    Returns:
        uint8 array of shape (size + header + 2 * margin, size + 2 * margin + legend, 3).
    """
    scale = size / 460.0
    margin = round(18 * scale)
    header = round(46 * scale)
    legend_w = round(120 * scale)
    font, small = _font(max(8, round(15 * scale))), _font(max(8, round(12 * scale)))
    width, height = size + 2 * margin + legend_w, size + header + 2 * margin
    img = Image.new("RGB", (width, height), _PANEL)
    draw = ImageDraw.Draw(img)
    draw.rectangle([margin - 1, header + margin - 1, margin + size, header + margin + size], outline=_INK)
    img.paste(terrain_image(terrain, size), (margin, header + margin))
    _draw_scene(draw, (margin, header + margin), size, state, goal, trail, success_radius)
    draw.text((margin, round(4 * scale)), title, fill=_INK, font=font)
    parts = []
    if step is not None:
        parts.append(f"step {step}" + (f" ({step * dt:.2f} s)" if dt else ""))
    if distance is not None:
        hit = "inside" if distance < success_radius else "outside"
        parts.append(f"distance to goal {100 * distance:.1f} cm ({hit} the {100 * success_radius:g} cm ring)")
    if energy is not None:
        parts.append(f"energy {energy:.2f} (sum of throttle^2)")
    draw.text((margin, round(24 * scale)), "   ".join(parts), fill=_INK, font=small)
    x0 = size + 2 * margin
    draw.text((x0, header + margin), "friction coef.", fill=_INK, font=small)
    box = round(14 * scale)
    y = header + margin + round(20 * scale)
    for colour, mu in friction_legend(terrain):
        draw.rectangle([x0, y, x0 + box, y + box], fill=colour, outline=_INK)
        draw.text((x0 + box + round(6 * scale), y), f"{mu:.2f}", fill=_INK, font=small)
        y += box + round(6 * scale)
    y += round(10 * scale)
    keys = (("start", _START), ("goal ring", _GOAL), ("robot", _ROBOT), ("path", _TRAIL))
    for name, colour in keys:
        draw.rectangle([x0, y, x0 + box, y + box], fill=colour, outline=_INK)
        draw.text((x0 + box + round(6 * scale), y), name, fill=_INK, font=small)
        y += box + round(6 * scale)
    return np.array(img, dtype=np.uint8)  # a copy: np.asarray of a PIL image is read-only


def save_gif(frames: Sequence[np.ndarray], path: str | PathLike, fps: int = REAL_TIME_FPS) -> None:
    """Write frames (each uint8 (H, W, 3)), taken ``fps`` per second, as an animated GIF that loops forever.

    The GIF plays at that rate (default: real time for one frame per env step). Above
    ``GIF_MAX_FPS`` every k-th frame is kept (``k = ceil(fps / GIF_MAX_FPS)``, the last frame
    always), each shown ``k / fps`` s, because browsers slow shorter GIF delays down.
    """
    if len(frames) == 0:
        raise ValueError("save_gif needs at least one frame")
    fps = positive_int("fps", fps)
    stride = math.ceil(fps / GIF_MAX_FPS)
    kept = list(frames[::stride])
    if (len(frames) - 1) % stride:
        kept.append(frames[-1])
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in kept]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 * stride / fps), loop=0)


def record_episode_gif(
    env, policy, path: str | PathLike, seed: int | None = None, options: dict | None = None, fps: int | None = None
) -> dict:
    """Run one episode of ``env`` (render_mode ``"rgb_array"``) and save it as a GIF.

    ``policy`` is anything with Stable-Baselines3's ``predict(obs) -> (action, state)`` (an SB3
    model, ``MPCPolicy``) or a plain callable ``policy(obs) -> action``. ``fps`` defaults to the env's ``metadata["render_fps"]`` (real time).
    Returns the last step's ``info``.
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
    save_gif(frames, path, fps=int(env.metadata.get("render_fps", REAL_TIME_FPS)) if fps is None else fps)
    return info
