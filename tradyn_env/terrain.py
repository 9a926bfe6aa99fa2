"""Terrain maps: RGB features, friction, the one lookup convention, and the layout generator.

Lookup convention (used by the simulator, the vector env, the data generator and the model):
the map covers [0, 1] m x [0, 1] m with ``x`` along image columns (left to right) and ``y`` along
image rows from the *bottom* row up, so the image reads like a plot with the origin in the lower
left. A position ``(x, y)`` reads the pixel that contains it (truncation, no interpolation)::

    col = clip(floor(x * W), 0, W - 1)
    row = H - 1 - clip(floor(y * H), 0, H - 1)

Friction from the 8-bit colour ``(r, g, b)`` (paper, eq. tau_to_mu)::

    eta = ((r << 16) + (g << 8) + b) / (2**24 - 1),   mu = 0.1 + 9.9 * eta**2
"""

from __future__ import annotations

import functools
import hashlib
import math
import warnings
from collections.abc import Sequence
from os import PathLike

import numpy as np
from PIL import Image, UnidentifiedImageError

LAYOUT_SIZE = 460
"""Side of a generated layout in pixels."""
N_BUILTIN = 100
TRAIN_TERRAINS: tuple[int, ...] = tuple(range(50))
"""Indices of the built-in training layouts."""
TEST_TERRAINS: tuple[int, ...] = tuple(range(50, 100))
"""Indices of the built-in test layouts."""
FRICTION_MIN = 0.1
FRICTION_MAX = 10.0
_LAYOUT_SEED = 20230531  # fixed root seed of the built-in layouts; changing it changes every layout


def friction_from_rgb(rgb: np.ndarray) -> np.ndarray:
    """Friction coefficient from 8-bit colours, shape (..., 3) uint8 -> (...) float64 in [0.1, 10]."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        raise TypeError(f"friction_from_rgb expects uint8 colours, got dtype {rgb.dtype}")
    c = rgb.astype(np.int64)
    eta = ((c[..., 0] << 16) + (c[..., 1] << 8) + c[..., 2]) / float(2**24 - 1)
    return FRICTION_MIN + (FRICTION_MAX - FRICTION_MIN) * eta**2


def pixel_index(xy: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the pixels containing positions ``xy`` (..., 2) in metres."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.shape[-1:] != (2,):
        raise ValueError(f"positions must have shape (..., 2), got {xy.shape}")
    col = np.clip(np.floor(xy[..., 0] * width), 0, width - 1).astype(np.intp)
    row = (height - 1) - np.clip(np.floor(xy[..., 1] * height), 0, height - 1).astype(np.intp)
    return row, col


def scalar_pixel_index(x: float, y: float, height: int, width: int) -> tuple[int, int]:
    """``pixel_index`` for one position given as Python floats (the env's fast path)."""
    col = min(max(math.floor(x * width), 0), width - 1)
    row = (height - 1) - min(max(math.floor(y * height), 0), height - 1)
    return row, col


class Terrain:
    """A terrain map over [0, 1]^2 m: RGB features seen by the agent and friction felt by the robot.

    Args:
        image: either 8-bit colours, uint8 of shape (H, W, 3), or features as floats in [0, 1] of
            shape (H, W, 3) (e.g. a noisy map). For float features the friction is computed from
            the nearest 8-bit colour ``round(255 * features)``.
        name: a label used in ``repr`` and plots.

    Attributes:
        features: float32 (H, W, 3) in [0, 1], the agent's view (``rgb / 255``).
        friction: float64 (H, W) in [0.1, 10].
        rgb: uint8 (H, W, 3), the 8-bit colours.
        is_8bit: whether ``features == rgb / 255`` exactly.
    """

    def __init__(self, image: np.ndarray, name: str = "terrain") -> None:
        arr = np.asarray(image)
        if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"terrain image must have shape (H, W, 3), got {arr.shape}")
        if arr.dtype == np.uint8:
            self.rgb = np.ascontiguousarray(arr)
            self.features = self.rgb.astype(np.float32) / np.float32(255.0)
        elif np.issubdtype(arr.dtype, np.floating):
            if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
                raise ValueError(
                    f"float terrain features must be finite and in [0, 1], got range [{np.nanmin(arr)}, {np.nanmax(arr)}]"
                )
            self.features = np.ascontiguousarray(arr, dtype=np.float32)
            self.rgb = np.rint(arr.astype(np.float64) * 255.0).astype(np.uint8)
        else:
            raise TypeError(f"terrain image must be uint8 colours or float features, got dtype {arr.dtype}")
        # True when the features are exactly rgb / 255 (lets lookups work on 8-bit colour codes).
        self.is_8bit = arr.dtype == np.uint8 or bool(
            np.array_equal(self.features, self.rgb.astype(np.float32) / np.float32(255.0))
        )
        self.features.setflags(write=False)
        self.rgb.setflags(write=False)
        self.friction = friction_from_rgb(self.rgb)
        self.friction.setflags(write=False)
        self.name = str(name)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return self.features.shape[0], self.features.shape[1]

    def feature_at(self, xy: np.ndarray) -> np.ndarray:
        """Terrain features at positions ``xy`` (..., 2) in metres -> float32 (..., 3)."""
        row, col = pixel_index(xy, *self.shape)
        return self.features[row, col]

    def friction_at(self, xy: np.ndarray) -> np.ndarray:
        """Friction coefficients at positions ``xy`` (..., 2) in metres -> float64 (...)."""
        row, col = pixel_index(xy, *self.shape)
        return self.friction[row, col]

    def sha256(self) -> str:
        """Hex digest of the 8-bit colours and shape, to check that layouts are reproduced."""
        h = hashlib.sha256(np.asarray(self.shape, dtype=np.int64).tobytes())
        h.update(self.rgb.tobytes())
        return h.hexdigest()

    @classmethod
    def from_png(cls, path: str | PathLike, allow_conversion: bool = False) -> Terrain:
        """Load a terrain from an image file.

        Without ``allow_conversion`` only images whose 8-bit colours are read exactly are taken:
        PNGs with 8 bits per channel in RGB, in RGBA with every pixel opaque (alpha is dropped),
        or with a palette without transparency. Anything else raises ``ValueError`` saying why: a
        16-bit PNG (colours would lose their low byte), grayscale (expanded to r = g = b),
        transparency, JPEG (lossy: the colours, and so the friction, differ from the map that was
        saved) and other formats (an :class:`InexactImageError`). With ``allow_conversion=True`` such images are converted to
        8-bit RGB (16-bit values keep their high byte) with a ``UserWarning`` that says what changed.
        """
        if not isinstance(allow_conversion, bool):
            raise TypeError(f"allow_conversion must be a bool, got {allow_conversion!r}")
        try:
            with Image.open(path) as img:
                img.load()
                rgb, changes = _image_to_rgb(img, _png_header(path))
        except FileNotFoundError:
            raise FileNotFoundError(f"terrain image not found: {path}") from None
        except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
            raise ValueError(f"cannot read terrain image {path}: {exc}") from None
        if changes and not allow_conversion:
            raise InexactImageError(path, changes)
        if changes:
            warnings.warn(
                f"terrain image {path} converted to 8-bit RGB: {'; '.join(changes)}", UserWarning, stacklevel=2
            )
        return cls(rgb, name=str(path))

    def to_png(self, path: str | PathLike) -> None:
        """Write the 8-bit colours as an RGB PNG (lossless: ``from_png`` gives the same terrain)."""
        Image.fromarray(np.ascontiguousarray(self.rgb)).save(path, format="PNG")  # uint8 (H, W, 3): RGB

    def __repr__(self) -> str:
        h, w = self.shape
        return f"Terrain(name={self.name!r}, shape=({h}, {w}), friction=[{self.friction.min():.2f}, {self.friction.max():.2f}])"


class InexactImageError(ValueError):
    """A terrain image whose colours cannot be read exactly as 8-bit RGB (raised by
    :meth:`Terrain.from_png` without ``allow_conversion``).

    The message ends with the remedy for callers of ``from_png``; :attr:`problem` is the message
    without it, for callers that reach ``from_png`` another way (an env's ``terrain=``, the
    ``tradyn`` command) and word the remedy for theirs.
    """

    def __init__(self, path: str | PathLike, reasons: Sequence[str]) -> None:
        self.path = str(path)
        self.reasons = tuple(reasons)
        """What reading the image as 8-bit RGB would change."""
        super().__init__(
            f"{self.problem}. Save it as an 8-bit RGB PNG, or pass allow_conversion=True to convert it (with a warning)"
        )

    @property
    def problem(self) -> str:
        """What is wrong with the image, without a remedy."""
        return f"terrain image {self.path} is not an 8-bit RGB PNG whose colours can be read exactly: {'; '.join(self.reasons)}"


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_LOSSY_FORMATS = frozenset({"JPEG", "MPO", "WEBP", "JPEG2000"})
_PALETTE = 3  # PNG colour type of palette images


def _png_header(path: str | PathLike) -> tuple[int, int] | None:
    """``(bit depth, colour type)`` from a PNG's IHDR chunk (always the first), or None for other files.

    Read from the file because Pillow reports a 16-bit RGB PNG as mode ``"RGB"``, already reduced to 8 bits.
    """
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        return None
    return head[24], head[25]


def _image_to_rgb(img: Image.Image, header: tuple[int, int] | None) -> tuple[np.ndarray, list[str]]:
    """8-bit RGB colours of an opened image, uint8 (H, W, 3), and what reading them changed (empty: exact)."""
    changes = []
    if img.format != "PNG" or header is None:
        if img.format in _LOSSY_FORMATS:
            changes.append(f"{img.format} is lossy, so colours (and friction) differ from the map that was saved")
        else:
            changes.append(f"{img.format} file, not PNG")
    bit_depth, colour_type = header or (8, None)
    if bit_depth == 16:
        changes.append("16 bits per channel reduced to 8 (the high byte of each value)")
    elif bit_depth != 8 and colour_type != _PALETTE:
        changes.append(f"{bit_depth} bits per channel expanded to 8")
    mode = img.mode
    if mode.startswith("I") or mode == "F":
        if bit_depth != 16:
            raise ValueError(f"cannot convert image mode {mode!r} to 8-bit colours")
        gray = (np.asarray(img).astype(np.int64) >> 8).astype(np.uint8)
        rgb = np.repeat(gray[..., None], 3, axis=2)
    else:
        rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    if mode in ("1", "L", "LA", "La") or mode.startswith("I"):
        changes.append("grayscale expanded to r = g = b")
    elif mode not in ("RGB", "RGBA", "RGBa", "P", "PA"):
        changes.append(f"colour mode {mode} converted to RGB")
    if "A" in mode or "a" in mode or "transparency" in img.info:
        alpha = np.asarray(img.convert("RGBA"))[..., 3]
        if (alpha < 255).any():
            changes.append(f"transparency dropped ({int((alpha < 255).sum())} of {alpha.size} pixels not opaque)")
    return rgb, changes


# ---------------------------------------------------------------------------------------------
# Layout generator
# ---------------------------------------------------------------------------------------------

# Friction bands as ranges of the red channel (which dominates eta): the background is moderate
# (mu ~ 0.9 .. 3.1), patches are mostly slippery (mu ~ 0.1 .. 0.35) or sticky (mu ~ 4.9 .. 10).
_BACKGROUND_RED = (75, 141)
_PATCH_RED = {"low": (0, 48), "moderate": (75, 141), "high": (178, 256)}
_PATCH_KIND_P = {"low": 0.45, "moderate": 0.1, "high": 0.45}


def _closed_bezier(anchors: np.ndarray, samples_per_segment: int = 16) -> np.ndarray:
    """Closed piecewise cubic Bezier through ``anchors`` (n, 2), Catmull-Rom tangents -> (n*s, 2)."""
    prev_a = np.roll(anchors, 1, axis=0)
    next_a = np.roll(anchors, -1, axis=0)
    next2_a = np.roll(anchors, -2, axis=0)
    c1 = anchors + (next_a - prev_a) / 6.0
    c2 = next_a - (next2_a - anchors) / 6.0
    t = (np.arange(samples_per_segment) / samples_per_segment)[None, :, None]
    p = (
        (1 - t) ** 3 * anchors[:, None]
        + 3 * (1 - t) ** 2 * t * c1[:, None]
        + 3 * (1 - t) * t**2 * c2[:, None]
        + t**3 * next_a[:, None]
    )
    return p.reshape(-1, 2)


def _fill_polygon(mask_shape: tuple[int, int], poly: np.ndarray) -> np.ndarray:
    """Even-odd fill of a polygon (n, 2) in metres at pixel centres -> bool (H, W).

    Written with numpy rather than Pillow's rasteriser so the bytes do not depend on the
    Pillow version.
    """
    height, width = mask_shape
    y_c = 1.0 - (np.arange(height) + 0.5) / height  # centre of each image row, in metres
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0[None, :] <= y_c[:, None]) != (y1[None, :] <= y_c[:, None])  # (H, E)
    dy = np.where(y1 == y0, 1.0, y1 - y0)
    x_cross = x0[None, :] + (y_c[:, None] - y0[None, :]) * ((x1 - x0) / dy)[None, :]
    rows, edges = np.nonzero(crosses)
    cols = np.clip(np.floor(x_cross[rows, edges] * width - 0.5).astype(np.int64) + 1, 0, width)
    toggles = np.zeros((height, width + 1), dtype=np.int64)
    np.add.at(toggles, (rows, cols), 1)
    return (np.cumsum(toggles[:, :width], axis=1) % 2).astype(bool)


def _random_colour(rng: np.random.Generator, red_range: tuple[int, int]) -> np.ndarray:
    red = rng.integers(*red_range)
    green, blue = rng.integers(0, 256, size=2)
    return np.array([red, green, blue], dtype=np.uint8)


def generate_layout(seed: int | np.random.Generator, size: int = LAYOUT_SIZE, name: str | None = None) -> Terrain:
    """Generate a layout: a random moderate background, then 4-10 Bezier patches drawn in order.

    Args:
        seed: an integer seed or a numpy ``Generator``.
        size: side of the square image in pixels.
        name: label of the terrain.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 8:
        raise ValueError(f"size must be an integer >= 8, got {size!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = _random_colour(rng, _BACKGROUND_RED)
    kinds = list(_PATCH_KIND_P)
    probs = np.array([_PATCH_KIND_P[k] for k in kinds])
    for _ in range(int(rng.integers(4, 11))):
        kind = kinds[int(rng.choice(len(kinds), p=probs))]
        centre = rng.uniform(0.0, 1.0, size=2)
        radius = rng.uniform(0.07, 0.22)
        n_anchors = int(rng.integers(4, 8))
        angles = np.sort(rng.uniform(0.0, 2 * math.pi, size=n_anchors))
        radii = radius * rng.uniform(0.5, 1.3, size=n_anchors)
        anchors = centre + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        mask = _fill_polygon((size, size), _closed_bezier(anchors))
        image[mask] = _random_colour(rng, _PATCH_RED[kind])
    return Terrain(image, name=name or "generated")


@functools.cache
def builtin_terrain(index: int) -> Terrain:
    """Built-in layout ``index`` in 0..99 (0..49 training, 50..99 test), built once and cached."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise TypeError(f"terrain index must be an integer, got {index!r}")
    if not 0 <= index < N_BUILTIN:
        raise ValueError(f"terrain index must be in 0..{N_BUILTIN - 1}, got {index}")
    return generate_layout(np.random.default_rng([_LAYOUT_SEED, int(index)]), name=f"builtin-{int(index)}")


class TerrainStack:
    """Many terrains behind one batched lookup: ``friction_at`` / ``feature_at`` for items on
    different maps, with the convention of :func:`pixel_index` (used by the vector env and the
    oracle planner). Tables are concatenated lazily, only for the quantity that is looked up.
    """

    def __init__(self, terrains: list[Terrain] | tuple[Terrain, ...] = ()) -> None:
        self._maps: list[Terrain] = []
        self._ids: dict[int, int] = {}
        self._friction: np.ndarray | None = None
        self._features: np.ndarray | None = None
        for t in terrains:
            self.add(t)

    def __len__(self) -> int:
        return len(self._maps)

    def __getitem__(self, map_id: int) -> Terrain:
        return self._maps[map_id]

    def add(self, terrain: Terrain) -> int:
        """Id of ``terrain`` in the stack, adding it if new (identity, not equality)."""
        if not isinstance(terrain, Terrain):
            raise TypeError(f"expected a Terrain, got {type(terrain).__name__}")
        map_id = self._ids.get(id(terrain))
        if map_id is None:
            map_id = len(self._maps)
            self._ids[id(terrain)] = map_id
            self._maps.append(terrain)  # the reference keeps the id unique
            self._friction = self._features = None
            shapes = np.array([m.shape for m in self._maps], dtype=np.int64)
            self._hw = shapes
            self._offsets = np.concatenate([[0], np.cumsum(shapes[:, 0] * shapes[:, 1])[:-1]])
        return map_id

    def flat_index(self, xy: np.ndarray, map_ids: np.ndarray) -> np.ndarray:
        """Index into the concatenated tables of positions ``xy`` (N, 2) on maps ``map_ids`` (N,)."""
        xy = np.asarray(xy, dtype=np.float64)
        h = self._hw[map_ids, 0]
        w = self._hw[map_ids, 1]
        col = np.clip(np.floor(xy[..., 0] * w), 0, w - 1).astype(np.int64)
        row = (h - 1) - np.clip(np.floor(xy[..., 1] * h), 0, h - 1).astype(np.int64)
        return self._offsets[map_ids] + row * w + col

    def friction_flat(self, flat: np.ndarray) -> np.ndarray:
        """Friction at flat indices from :meth:`flat_index`."""
        if self._friction is None:
            self._friction = np.concatenate([m.friction.reshape(-1) for m in self._maps])
        return self._friction[flat]

    def features_flat(self, flat: np.ndarray) -> np.ndarray:
        """Features (..., 3) at flat indices from :meth:`flat_index`."""
        if self._features is None:
            self._features = np.concatenate([m.features.reshape(-1, 3) for m in self._maps])
        return self._features[flat]

    def friction_at(self, xy: np.ndarray, map_ids: np.ndarray) -> np.ndarray:
        """Friction at ``xy`` (N, 2) on maps ``map_ids`` (N,) -> (N,)."""
        return self.friction_flat(self.flat_index(xy, map_ids))

    def feature_at(self, xy: np.ndarray, map_ids: np.ndarray) -> np.ndarray:
        """Features at ``xy`` (N, 2) on maps ``map_ids`` (N,) -> float32 (N, 3)."""
        return self.features_flat(self.flat_index(xy, map_ids))
