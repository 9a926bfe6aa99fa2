"""Rendering: rgb_array frames, GIFs, and the vector env's frames."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from PIL import Image

from tradyn_env import ENV_ID
from tradyn_env.env import TerrainUnicycleEnv
from tradyn_env.render import draw_frame, record_episode_gif, save_gif
from tradyn_env.terrain import builtin_terrain
from tradyn_env.vector import TerrainUnicycleVectorEnv

ROBOT = np.array([230, 30, 30], dtype=np.uint8)
GOAL = np.array([255, 255, 255], dtype=np.uint8)


def colour_mask(frame, colour):
    return np.all(frame == colour, axis=-1)


def test_rgb_array_frame():
    env = gym.make(ENV_ID, render_mode="rgb_array", terrain=7)
    env.reset(seed=0, options={"state": [0.25, 0.75, 0.0, 0.0], "goal": [0.7, 0.3]})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (460, 460, 3)
    # the background is the layout, top row of the image at y = 1 (corners far from robot and goal)
    terrain = builtin_terrain(7)
    np.testing.assert_array_equal(frame[0, 0], terrain.rgb[0, 0])
    np.testing.assert_array_equal(frame[-1, -1], terrain.rgb[-1, -1])
    np.testing.assert_array_equal(frame[-1, 0], terrain.rgb[-1, 0])
    # the robot is drawn around pixel (x * 460, (1 - y) * 460) = (col 115, row 115)
    rows, cols = np.nonzero(colour_mask(frame, ROBOT))
    assert len(rows) > 50
    assert abs(rows.mean() - 115) < 3 and abs(cols.mean() - 115) < 4
    # the goal ring (radius success_radius * 460 = 23 px) around (col 322, row 322)
    rows, cols = np.nonzero(colour_mask(frame[262:382, 262:382], GOAL))
    dist = np.hypot(rows + 262 - 322, cols + 262 - 322)
    assert len(dist) > 50 and np.median(dist) == pytest.approx(23, abs=2)


def test_frames_change_as_the_robot_moves():
    env = gym.make(ENV_ID, render_mode="rgb_array", terrain=1)
    env.reset(seed=0, options={"state": [0.3, 0.3, 0.0, 0.5]})
    first = env.render()
    assert np.array_equal(first, env.render())  # rendering has no side effects
    for _ in range(10):
        env.step([1.0, 0.0])
    moved = env.render()
    assert not np.array_equal(first, moved)
    before = np.argwhere(colour_mask(first, ROBOT)).mean(axis=0)
    after = np.argwhere(colour_mask(moved, ROBOT)).mean(axis=0)
    assert after[1] > before[1] + 5 and after[0] < before[0] - 2  # to the right and up (phi = 0.5)


def test_render_without_mode_warns_and_returns_none():
    env = TerrainUnicycleEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    with pytest.raises(ResetNeeded):
        TerrainUnicycleEnv(render_mode="rgb_array").render()


def test_frames_are_writable_arrays():
    env = gym.make(ENV_ID, render_mode="rgb_array", terrain=1)
    env.reset(seed=0)
    frame = env.render()
    assert frame.flags.writeable and frame.flags.owndata
    frame[:] = 0  # a caller's frame is its own: the next render is unaffected
    assert env.render().any()
    venv = TerrainUnicycleVectorEnv(num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    assert all(f.flags.writeable for f in venv.render())


def test_render_fps_is_real_time():
    from tradyn_env.dynamics import DT

    assert TerrainUnicycleEnv.metadata["render_fps"] == round(1 / DT) == 100
    assert TerrainUnicycleVectorEnv(num_envs=1).metadata["render_fps"] == 100


def test_save_gif_keeps_real_time_above_50_fps(tmp_path):
    frames = [np.full((8, 8, 3), k, dtype=np.uint8) for k in range(0, 250, 10)]  # 25 frames
    for fps, n_frames, duration in ((100, 13, 20), (50, 25, 20), (200, 7, 20), (25, 25, 40)):
        save_gif(frames, tmp_path / "a.gif", fps=fps)
        with Image.open(tmp_path / "a.gif") as gif:
            assert (gif.n_frames, gif.info.get("duration")) == (n_frames, duration), fps
            gif.seek(gif.n_frames - 1)
            assert np.asarray(gif.convert("RGB"))[0, 0, 0] == 240  # the last frame is kept


def test_draw_frame_size():
    frame = draw_frame(builtin_terrain(0), np.array([0.5, 0.5, 0.0, 1.0]), np.array([0.2, 0.2]), size=120)
    assert frame.shape == (120, 120, 3) and frame.dtype == np.uint8


def test_save_gif(tmp_path):
    env = gym.make(ENV_ID, render_mode="rgb_array", terrain=2)
    env.reset(seed=1)
    frames = [env.render()]
    for _ in range(7):
        env.step([0.8, 0.2])
        frames.append(env.render())
    path = tmp_path / "episode.gif"
    save_gif(frames, path, fps=10)
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.is_animated
        assert gif.n_frames == 8 and gif.size == (460, 460)
        assert gif.info.get("loop") == 0 and gif.info.get("duration") == 100
    with pytest.raises(ValueError, match="frame"):
        save_gif([], tmp_path / "empty.gif")
    for fps in (0, -5, 2.5, True):
        with pytest.raises(ValueError, match="fps"):
            save_gif(frames, tmp_path / "bad.gif", fps=fps)


def test_record_episode_gif(tmp_path):
    env = gym.make(ENV_ID, render_mode="rgb_array", terrain=2, max_episode_steps=6)
    path = tmp_path / "rec.gif"
    info = record_episode_gif(env, lambda obs: np.array([0.5, 0.0], dtype=np.float32), path, seed=0)
    assert set(info) >= {"distance", "throttle_energy", "is_success", "friction"}
    assert info["throttle_energy"] == pytest.approx(6 * 0.25)
    with Image.open(path) as gif:
        # real time at render_fps = 100: every 2nd of the 7 frames, 20 ms each (browsers slow shorter delays)
        assert env.metadata["render_fps"] == 100
        assert gif.n_frames == 4 and gif.info.get("duration") == 20


def test_vector_render_matches_single_env_frames():
    n = 3
    venv = TerrainUnicycleVectorEnv(num_envs=n, render_mode="rgb_array", terrain="train")
    venv.reset(seed=10)
    singles = [TerrainUnicycleEnv(render_mode="rgb_array", terrain="train") for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(seed=10 + i)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(4, n, 2))
    for a in actions:
        venv.step(a)
        for i, e in enumerate(singles):
            e.step(a[i])
    frames = venv.render()  # a tuple of frames, as Gymnasium's VectorEnv.render
    assert type(frames) is tuple and len(frames) == n
    assert all(f.shape == (460, 460, 3) and f.dtype == np.uint8 for f in frames)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(frames[i], e.render())
    assert TerrainUnicycleVectorEnv(num_envs=2).render() is None


def test_annotated_frame_keeps_the_robot_inside_and_has_a_legend():
    from tradyn_env.render import draw_annotated_frame, friction_legend

    terrain = builtin_terrain(50)
    state = np.array([0.0, 0.5, 0.0, np.pi])  # on the left wall, facing it
    frame = draw_annotated_frame(
        terrain, state, np.array([0.7, 0.3]), np.array([[0.2, 0.5], [0.0, 0.5]]), title="t", step=3, distance=0.4
    )
    plain = draw_frame(terrain, state, np.array([0.7, 0.3]))
    assert frame.shape[0] > plain.shape[0] and frame.shape[1] > plain.shape[1]
    rows, cols = np.nonzero(colour_mask(frame, ROBOT))
    assert len(rows) > 100 and cols.min() > 0  # the whole disc is drawn, left of the map edge
    legend = friction_legend(terrain)
    assert len(legend) == len(np.unique(terrain.rgb.reshape(-1, 3), axis=0)) <= 10
    assert [mu for _, mu in legend] == sorted(mu for _, mu in legend)
    # every legend swatch appears in the panel right of the map
    panel = frame[:, plain.shape[1] + 20 :]
    assert all(colour_mask(panel, np.array(c, dtype=np.uint8)).sum() > 50 for c, _ in legend)
