"""Images for the HTML report: NPY arrays of a run → 8-bit PNG ``data:`` URIs.

Every picture on a report page comes from here: the reference and target frames (encoded
values clipped to [0, 1], then 8-bit), the difference (scaled so that its maximum is white),
the ΔE, SSIM and FLIP maps through one colour ramp (bright = different), and the coverage
classes and error classes as flat colours. All arrays have row 0 at the top, like
:class:`renderconf.model.frame.Frame`.
"""

from __future__ import annotations

import base64
import hashlib
import io
import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.imageio import quantize8

#: A perceptually ordered dark → bright ramp (sampled from matplotlib's "magma").
RAMP_STOPS: tuple[tuple[float, tuple[int, int, int]], ...] = (
    (0.0, (0, 0, 4)),
    (0.125, (28, 16, 68)),
    (0.25, (79, 18, 123)),
    (0.375, (129, 37, 129)),
    (0.5, (181, 54, 122)),
    (0.625, (229, 80, 100)),
    (0.75, (251, 135, 97)),
    (0.875, (254, 194, 135)),
    (1.0, (252, 253, 191)),
)

#: Coverage classes (renderconf.model.frame: 0 must-not, 1 may, 2 must) → colour and label.
COVERAGE_CLASSES: tuple[tuple[int, str, str], ...] = (
    (2, "must", "#f2f2f2"),
    (1, "may", "#e69f00"),
    (0, "must-not", "#2b3a55"),
)

#: Coverage errors (0 ok, 1 missed must, 2 extra must-not, 3 may filled, 4 may empty).
ERROR_CLASSES: tuple[tuple[int, str, str], ...] = (
    (1, "missed (must, not drawn)", "#ff4d2e"),
    (2, "extra (must-not, drawn)", "#38b6ff"),
    (3, "may, filled", "#7a8f5a"),
    (4, "may, empty", "#8a6d8f"),
    (0, "as expected", "#1b1b1b"),
)

#: Value errors: outside the tolerance interval, inside it, not checked.
VALUE_CLASSES: tuple[tuple[int, str, str], ...] = (
    (2, "outside the interval", "#ff4d2e"),
    (1, "inside the interval", "#3a3a3a"),
    (0, "not checked", "#101010"),
)


#: How many of the latest PNGs :func:`png_data_uri` keeps, by their pixels: a case page
#: shows each target's reference, coverage classes and (for a target that draws what
#: another does) frame and maps, which are the same pictures for every target judged at
#: the same precision.
PNG_CACHE_SIZE = 64
_png_cache: OrderedDict[tuple[Any, ...], str] = OrderedDict()
_png_lock = threading.Lock()


def png_data_uri(rgb8: np.ndarray) -> str:
    """An H×W×3 or H×W×4 uint8 array as a ``data:image/png;base64,…`` URI; the same
    pixels (shape, type and bytes, by their BLAKE2b digest) give the URI made before."""
    from PIL import Image

    a = np.ascontiguousarray(rgb8)
    key = (a.shape, a.dtype.str, hashlib.blake2b(a.data, digest_size=16).digest())
    with _png_lock:
        uri = _png_cache.get(key)
        if uri is not None:
            _png_cache.move_to_end(key)
            return uri
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", optimize=False)
    uri = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
    with _png_lock:
        _png_cache[key] = uri
        while len(_png_cache) > PNG_CACHE_SIZE:
            _png_cache.popitem(last=False)
    return uri


def frame_rgb8(image: np.ndarray) -> np.ndarray:
    """The colour of an H×W×4 (or ×3) frame as opaque 8-bit RGB: encoded values clipped to
    [0, 1] (NaN → 0), ``floor(255·v + 0.5)``. Alpha is not shown."""
    return quantize8(np.asarray(image)[..., :3])


def ramp(values: np.ndarray) -> np.ndarray:
    """Values in [0, 1] (clipped; NaN → 1, as bad as it gets) → H×W×3 uint8 through
    :data:`RAMP_STOPS`."""
    v = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64), nan=1.0), 0.0, 1.0)
    xs = np.array([s[0] for s in RAMP_STOPS])
    cols = np.array([s[1] for s in RAMP_STOPS], dtype=np.float64)
    out = np.stack([np.interp(v, xs, cols[:, c]) for c in range(3)], axis=-1)
    return np.floor(out + 0.5).astype(np.uint8)


def ramp_css() -> str:
    """The ramp as a CSS ``linear-gradient`` (for legends)."""
    stops = ", ".join(f"rgb({r},{g},{b}) {x * 100:g}%" for x, (r, g, b) in RAMP_STOPS)
    return f"linear-gradient(to right, {stops})"


def classes_rgb8(labels: np.ndarray, classes: tuple[tuple[int, str, str], ...]) -> np.ndarray:
    """An H×W array of class numbers → H×W×3 uint8 with each class's colour (unknown
    numbers show as mid grey)."""
    labels = np.asarray(labels)
    out = np.full((*labels.shape, 3), 128, dtype=np.uint8)
    for number, _, colour in classes:
        out[labels == number] = _hex(colour)
    return out


def _hex(colour: str) -> tuple[int, int, int]:
    c = colour.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


@dataclass
class Scaled:
    """A difference image scaled for display, and what the scale was."""

    rgb8: np.ndarray
    scale: float  # displayed = |difference| · scale (clipped to 1)
    maximum: float  # the largest |difference| over the channels shown


def difference(diff: np.ndarray) -> Scaled:
    """|diff| (H×W×3, or more channels: the first three) scaled so that its largest finite
    value maps to white. Non-finite differences show as white."""
    d = np.abs(np.asarray(diff, dtype=np.float64))
    if d.ndim == 2:
        d = np.repeat(d[..., None], 3, axis=2)
    d = d[..., :3]
    finite = np.isfinite(d)
    maximum = float(d[finite].max()) if finite.any() else 0.0
    scale = 1.0 / maximum if maximum > 0 else 1.0
    shown = np.where(finite, d * scale, 1.0)
    return Scaled(quantize8(shown), scale, maximum)


#: The largest side of an index thumbnail, in image pixels.
THUMB = 64


def _blocks(image: np.ndarray, size: int) -> np.ndarray:
    """``image`` (H×W or H×W×C) cut into k×k blocks, k = ceil(max(H, W) / size), the edges
    repeated to fill the last ones: shape (H/k, k, W/k, k, C)."""
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    h, w = a.shape[:2]
    k = max(1, -(-max(h, w) // size))
    a = np.pad(a, ((0, -h % k), (0, -w % k), (0, 0)), mode="edge")
    return a.reshape(a.shape[0] // k, k, a.shape[1] // k, k, a.shape[2])


def shrink_mean(image: np.ndarray, size: int = THUMB) -> np.ndarray:
    """``image`` at most ``size`` pixels on a side, each pixel the mean of its block (a box
    filter; NaN counts as 0); images already that small come back as they are (float64)."""
    return np.nan_to_num(_blocks(image, size), nan=0.0).mean(axis=(1, 3))


def shrink_max(image: np.ndarray, size: int = THUMB) -> np.ndarray:
    """Like :func:`shrink_mean` but each pixel the largest of its block, so that one
    differing pixel stays visible in a difference thumbnail."""
    b = _blocks(image, size)
    return np.where(np.isfinite(b), b, np.inf).max(axis=(1, 3))


def packed(array: np.ndarray, kind: str) -> str:
    """An array for the page's script, compactly: its bytes (little-endian float32 for
    ``kind`` "f32", uint8 for "u8"), byte-shuffled (all first bytes, then all second bytes,
    …, which makes float images compress well), zlib-compressed (RFC 1950, what the
    browser's ``DecompressionStream("deflate")`` reads; level 1: zlib's default, 6, is
    five times slower on a run's frames for 10 % fewer bytes) and base64-encoded."""
    dtype = "<f4" if kind == "f32" else np.uint8
    raw = np.ascontiguousarray(array, dtype=dtype).reshape(-1).view(np.uint8)
    size = np.dtype(dtype).itemsize
    shuffled = raw.reshape(-1, size).T.tobytes()
    return base64.b64encode(zlib.compress(shuffled, 1)).decode("ascii")


def unpacked(text: str, kind: str) -> np.ndarray:
    """The flat array of :func:`packed` (its inverse, for tests and tools)."""
    dtype = np.dtype("<f4" if kind == "f32" else np.uint8)
    raw = np.frombuffer(zlib.decompress(base64.b64decode(text)), np.uint8)
    return raw.reshape(dtype.itemsize, -1).T.copy().view(dtype).reshape(-1)
