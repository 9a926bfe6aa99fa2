"""Terrain maps: friction formula, lookup convention, PNG I/O, built-in layouts, TerrainStack."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import warnings
import zlib

import numpy as np
import pytest
from PIL import Image

from tradyn_env.terrain import (
    FRICTION_MAX,
    FRICTION_MIN,
    LAYOUT_SIZE,
    TEST_TERRAINS,
    TRAIN_TERRAINS,
    InexactImageError,
    Terrain,
    TerrainStack,
    builtin_terrain,
    friction_from_rgb,
    generate_layout,
    pixel_index,
    scalar_pixel_index,
)

# sha256 of built-in layouts, recorded once: the layouts must never change.
LAYOUT_SHA256 = {
    0: "9814e111712d9aa01904d6e98f4bb438fbdaaaeaf421694c2a2433357784cbf0",
    49: "beea180187c7dce8ae4b7b7a9aa8400e6c61347658b2d8468538dcd38838058f",
    50: "f65b1fab05875997bc34ecb3644c18f1a710792ba8b5954e75c17f9d4c1c38a8",
    99: "aa0f8143197ff56246bcc3e09aebf798ba84f595f4f86d3e71d70e997236210c",
}


# -- friction -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("rgb", "mu"),
    [
        ((0, 0, 0), 0.1),
        ((255, 255, 255), 10.0),
        ((128, 0, 0), 2.5750003),  # eta = 2**23 / (2**24 - 1) ~ 0.50000003
        ((64, 0, 0), 0.71875007),  # eta ~ 0.25000001
        ((255, 0, 0), 9.9228085),  # eta = 255 * 2**16 / (2**24 - 1) ~ 0.99609381
        ((0, 255, 0), 0.10014988),  # eta ~ 0.00389099
        ((0, 0, 255), 0.1000000023),
    ],
)
def test_friction_of_hand_computed_colours(rgb, mu):
    got = friction_from_rgb(np.array(rgb, dtype=np.uint8))
    assert got.dtype == np.float64 and got.shape == ()
    assert float(got) == pytest.approx(mu, rel=1e-7)


def test_friction_is_monotone_and_bounded():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(2000, 3)).astype(np.uint8)
    mu = friction_from_rgb(rgb)
    assert mu.min() >= FRICTION_MIN and mu.max() <= FRICTION_MAX
    code = (rgb[:, 0].astype(np.int64) << 16) + (rgb[:, 1].astype(np.int64) << 8) + rgb[:, 2]
    order = np.argsort(code)
    assert np.all(np.diff(mu[order]) >= 0)  # red dominates, then green, then blue
    with pytest.raises(TypeError, match="uint8"):
        friction_from_rgb(rgb.astype(np.int64))


# -- lookup convention ----------------------------------------------------------------------------


def small_terrain() -> Terrain:
    """2 rows x 3 columns; row 0 is the top of the image."""
    rgb = np.array(
        [
            [[10, 0, 0], [20, 0, 0], [30, 0, 0]],  # top row (y in [0.5, 1])
            [[40, 0, 0], [50, 0, 0], [60, 0, 0]],  # bottom row (y in [0, 0.5))
        ],
        dtype=np.uint8,
    )
    return Terrain(rgb, name="small")


@pytest.mark.parametrize(
    ("xy", "red"),
    [
        ((0.0, 0.0), 40),  # bottom-left pixel
        ((1.0, 1.0), 30),  # top-right pixel
        ((0.0, 1.0), 10),  # top-left
        ((1.0, 0.0), 60),  # bottom-right
        ((0.5, 0.25), 50),  # bottom middle
        ((0.34, 0.75), 20),  # top middle
        ((0.333, 0.5), 10),  # y = 0.5 belongs to the top row; x < 1/3 to the first column
        ((0.99, 0.49), 60),
        ((-3.0, 7.0), 10),  # outside: clipped to the nearest edge pixel
        ((2.0, -1.0), 60),
    ],
)
def test_feature_and_friction_convention(xy, red):
    t = small_terrain()
    assert t.shape == (2, 3)
    colour = np.array([red, 0, 0], dtype=np.uint8)
    np.testing.assert_array_equal(t.feature_at(np.array(xy)), colour.astype(np.float32) / np.float32(255))
    assert t.friction_at(np.array(xy)) == friction_from_rgb(colour)
    row, col = pixel_index(np.array(xy), 2, 3)
    assert t.rgb[row, col, 0] == red


def test_lookup_is_batched():
    t = small_terrain()
    xy = np.array([[[0.0, 0.0], [1.0, 1.0]], [[0.5, 0.25], [0.9, 0.9]]])
    assert t.feature_at(xy).shape == (2, 2, 3) and t.feature_at(xy).dtype == np.float32
    assert t.friction_at(xy).shape == (2, 2)
    np.testing.assert_array_equal(t.feature_at(xy)[..., 0] * 255, np.array([[40, 30], [50, 30]], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        t.friction_at(np.zeros(3))


def test_scalar_pixel_index_equals_pixel_index():
    rng = np.random.default_rng(1)
    for height, width in [(1, 1), (2, 3), (7, 5), (460, 460), (13, 200)]:
        xy = np.concatenate(
            [
                rng.uniform(-0.2, 1.2, size=(300, 2)),
                rng.integers(0, max(height, width) + 1, size=(100, 2)) / np.array([width, height]),  # pixel edges
                np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [np.nextafter(1.0, 0), 1e-300]]),
            ]
        )
        rows, cols = pixel_index(xy, height, width)
        for (x, y), r, c in zip(xy.tolist(), rows, cols, strict=True):
            got = scalar_pixel_index(x, y, height, width)
            assert got == (r, c)
            assert all(type(v) is int for v in got)


def test_float_features_and_validation():
    rng = np.random.default_rng(2)
    feats = rng.uniform(0, 1, size=(4, 5, 3))
    t = Terrain(feats)
    assert t.features.dtype == np.float32 and not t.is_8bit
    np.testing.assert_array_equal(t.rgb, np.rint(feats * 255).astype(np.uint8))
    np.testing.assert_array_equal(t.friction, friction_from_rgb(t.rgb))
    assert Terrain(t.rgb.astype(np.float64) / 255).is_8bit
    assert small_terrain().is_8bit
    for arr in (t.features, t.rgb, t.friction):
        assert not arr.flags.writeable
    with pytest.raises(ValueError, match="shape"):
        Terrain(np.zeros((4, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match="shape"):
        Terrain(np.zeros((4, 4, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match="shape"):
        Terrain(np.zeros((0, 4, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        Terrain(np.full((2, 2, 3), 1.5))
    with_nan = np.full((2, 2, 3), 0.5)
    with_nan[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        Terrain(with_nan)
    with pytest.raises(TypeError, match="dtype"):
        Terrain(np.zeros((2, 2, 3), dtype=np.int32))
    assert "small" in repr(small_terrain())


# -- PNG I/O --------------------------------------------------------------------------------------


def test_png_round_trip(tmp_path):
    t = generate_layout(5, size=32)
    path = tmp_path / "t.png"
    t.to_png(path)
    back = Terrain.from_png(path)
    assert back.rgb.dtype == np.uint8
    np.testing.assert_array_equal(back.rgb, t.rgb)
    np.testing.assert_array_equal(back.friction, t.friction)
    assert back.sha256() == t.sha256()
    assert back.name == str(path)


def write_png16_rgb(path, values):
    """A 16-bit-per-channel RGB PNG (Pillow cannot write one): values uint16 (H, W, 3)."""
    h, w, _ = values.shape
    raw = b"".join(b"\x00" + values[r].astype(">u2").tobytes() for r in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    )


RGB = np.random.default_rng(3).integers(0, 256, size=(6, 9, 3)).astype(np.uint8)


@pytest.mark.parametrize("mode", ["RGB", "RGBA", "P"])
def test_exact_8bit_pngs_load_without_conversion(tmp_path, mode):
    img = Image.fromarray(RGB)
    if mode == "RGBA":
        img = img.convert("RGBA")  # opaque: alpha 255 everywhere
    elif mode == "P":
        img = img.convert("P", palette=Image.Palette.ADAPTIVE, colors=256)
    path = tmp_path / f"img-{mode}.png"
    img.save(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = Terrain.from_png(path)
    expected = np.asarray(Image.open(path).convert("RGB"))
    np.testing.assert_array_equal(t.rgb, expected)
    if mode != "P":
        np.testing.assert_array_equal(t.rgb, RGB)


def _save(tmp_path, kind):
    path = tmp_path / f"{kind}.png"
    if kind == "gray":
        Image.fromarray(RGB).convert("L").save(path)
    elif kind == "gray-alpha":
        Image.fromarray(RGB).convert("LA").save(path)
    elif kind == "transparent":
        img = Image.fromarray(RGB).convert("RGBA")
        img.putalpha(17)
        img.save(path)
    elif kind == "16-bit-gray":
        Image.fromarray(np.full((5, 4), 40000, dtype=np.uint16)).save(path)
    elif kind == "16-bit-rgb":
        write_png16_rgb(path, RGB.astype(np.uint16) * 256 + 255)  # high byte: RGB
    elif kind == "jpeg":
        path = tmp_path / "map.jpg"
        Image.fromarray(RGB).save(path, quality=90)
    elif kind == "bmp":
        path = tmp_path / "map.bmp"
        Image.fromarray(RGB).save(path)
    return path


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("gray", "grayscale"),
        ("gray-alpha", "grayscale"),
        ("transparent", "transparency dropped"),
        ("16-bit-gray", "16 bits per channel"),
        ("16-bit-rgb", "16 bits per channel"),
        ("jpeg", "JPEG is lossy"),
        ("bmp", "not PNG"),
    ],
)
def test_inexact_images_are_refused_unless_converted(tmp_path, kind, reason):
    path = _save(tmp_path, kind)
    with pytest.raises(InexactImageError, match=reason) as err:
        Terrain.from_png(path)
    assert str(err.value).endswith("or pass allow_conversion=True to convert it (with a warning)")
    assert reason in err.value.problem and "allow_conversion" not in err.value.problem
    with pytest.warns(UserWarning, match=reason):
        t = Terrain.from_png(path, allow_conversion=True)
    assert t.rgb.dtype == np.uint8 and t.rgb.shape[2] == 3
    if kind == "16-bit-gray":  # the high byte, not Pillow's clipping to 255 (friction 10)
        np.testing.assert_array_equal(t.rgb, np.full((5, 4, 3), 40000 >> 8, dtype=np.uint8))
    elif kind == "16-bit-rgb":
        np.testing.assert_array_equal(t.rgb, RGB)
    elif kind in ("transparent", "bmp"):
        np.testing.assert_array_equal(t.rgb, RGB)
    elif kind == "gray":
        gray = np.asarray(Image.open(path))
        np.testing.assert_array_equal(t.rgb, np.repeat(gray[..., None], 3, axis=2))
    with pytest.raises(TypeError, match="allow_conversion"):
        Terrain.from_png(path, allow_conversion="yes")


def test_bad_image_files(tmp_path):
    good = tmp_path / "good.png"
    generate_layout(1, size=64).to_png(good)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot read terrain image"):
        Terrain.from_png(truncated)
    header_only = tmp_path / "header.png"
    header_only.write_bytes(data[:40])
    with pytest.raises(ValueError, match="cannot read terrain image"):
        Terrain.from_png(header_only)
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"this is not an image at all" * 10)
    with pytest.raises(ValueError, match="cannot read terrain image"):
        Terrain.from_png(garbage)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError):
        Terrain.from_png(empty)
    with pytest.raises(FileNotFoundError, match="not found"):
        Terrain.from_png(tmp_path / "missing.png")


# -- built-in layouts -----------------------------------------------------------------------------


@pytest.mark.parametrize("index", sorted(LAYOUT_SHA256))
def test_builtin_layouts_never_change(index):
    t = builtin_terrain(index)
    assert t.shape == (LAYOUT_SIZE, LAYOUT_SIZE)
    assert t.sha256() == LAYOUT_SHA256[index]
    assert builtin_terrain(index) is t  # cached
    # the generator is deterministic and independent of the cache
    rebuilt = generate_layout(np.random.default_rng([20230531, index]))
    assert rebuilt.sha256() == LAYOUT_SHA256[index]


def test_generate_layout_is_deterministic():
    a, b, c = generate_layout(11, size=40), generate_layout(11, size=40), generate_layout(12, size=40)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert a.sha256() != c.sha256()
    assert generate_layout(np.random.default_rng(11), size=40).sha256() == a.sha256()
    for bad in (4, 7.5, True, "64"):
        with pytest.raises(ValueError, match="size"):
            generate_layout(0, size=bad)


@pytest.mark.parametrize(("bad", "exc"), [(-1, ValueError), (100, ValueError), (1.0, TypeError), (True, TypeError)])
def test_builtin_bad_index(bad, exc):
    with pytest.raises(exc, match="terrain index"):
        builtin_terrain(bad)
    with pytest.raises(TypeError):
        builtin_terrain("3")


def test_train_and_test_splits():
    assert TRAIN_TERRAINS == tuple(range(50))
    assert TEST_TERRAINS == tuple(range(50, 100))
    assert not set(TRAIN_TERRAINS) & set(TEST_TERRAINS)


def test_layouts_span_the_friction_range():
    both = 0
    lows, highs = [], []
    for i in range(100):
        f = builtin_terrain(i).friction
        low, high = (f < 0.5).mean(), (f > 4.0).mean()
        moderate = ((f >= 0.5) & (f <= 4.0)).mean()
        assert moderate > 0.5, f"layout {i}: background is not moderate"
        both += (low > 0) and (high > 0)
        lows.append(f.min())
        highs.append(f.max())
    assert both >= 85, f"only {both} of 100 layouts have both slippery and sticky patches"
    assert min(lows) < 0.15 and max(highs) > 9.5
    # no two layouts are the same
    assert len({builtin_terrain(i).sha256() for i in range(100)}) == 100


def test_import_is_lazy():
    """Importing the package builds no layout and pulls in none of the heavy modules.

    (The import time itself depends on the machine: not a unit test.)
    """
    code = (
        "import json, sys\n"
        "import tradyn_env\n"
        "from tradyn_env.terrain import builtin_terrain\n"
        "heavy = [m for m in ('scipy.integrate', 'torch', 'matplotlib', 'stable_baselines3') if m in sys.modules]\n"
        "print(json.dumps({'heavy': heavy, 'cached': builtin_terrain.cache_info().currsize}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["cached"] == 0
    assert result["heavy"] == []


# -- TerrainStack ---------------------------------------------------------------------------------


def test_terrain_stack_matches_terrain_lookups():
    rng = np.random.default_rng(4)
    maps = [
        Terrain(rng.integers(0, 256, size=(h, w, 3)).astype(np.uint8), name=f"m{h}x{w}")
        for h, w in [(1, 1), (2, 3), (7, 5), (13, 29), (40, 8)]
    ]
    maps.append(Terrain(rng.uniform(0, 1, size=(9, 11, 3))))  # float features
    stack = TerrainStack(maps[:2])
    for m in maps[2:]:
        stack.add(m)
    assert len(stack) == len(maps)
    assert stack.add(maps[3]) == 3  # identity: no duplicate
    assert stack[4] is maps[4]
    n = 3000
    ids = rng.integers(0, len(maps), size=n)
    xy = rng.uniform(-0.1, 1.1, size=(n, 2))
    xy[:200] = rng.integers(0, 14, size=(200, 2)) / 13.0  # on pixel edges of some maps
    fr = stack.friction_at(xy, ids)
    ft = stack.feature_at(xy, ids)
    assert fr.shape == (n,) and ft.shape == (n, 3) and ft.dtype == np.float32
    for k, m in enumerate(maps):
        sel = ids == k
        np.testing.assert_array_equal(fr[sel], m.friction_at(xy[sel]))
        np.testing.assert_array_equal(ft[sel], m.feature_at(xy[sel]))
    # adding a map later invalidates the concatenated tables
    extra = Terrain(np.full((3, 3, 3), 255, dtype=np.uint8))
    k = stack.add(extra)
    assert stack.friction_at(np.array([[0.5, 0.5]]), np.array([k]))[0] == 10.0
    np.testing.assert_array_equal(stack.feature_at(xy, ids), ft)
    with pytest.raises(TypeError, match="Terrain"):
        stack.add(np.zeros((2, 2, 3)))
