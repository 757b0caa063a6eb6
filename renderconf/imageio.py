"""Writing and reading frames as image files.

Every function here speaks one array layout: H×W×4 float32, RGBA, **row 0 at the top**
(the layout of :class:`renderconf.frame.Frame`). The file format follows the extension:

``.npy``
    The array itself (NumPy format, float32, H×W×4, row 0 at the top). Exact.
``.pfm``
    Portable float map, colour (``PF``): RGB float32, little-endian (scale ``-1``), rows stored
    bottom-up as the format says; written with NumPy (Pillow's PFM is single-channel only).
    PFM has no alpha: writing drops it, reading gives alpha 1. Greyscale ``Pf`` files and
    big-endian files are read too (grey is copied to R, G and B).
``.exr``
    OpenEXR, scanline, one float32 ``RGBA`` channel set (ZIP compression), through the
    ``OpenEXR`` 3.x package (``pip install 'renderconf[exr]'``). Exact. Reading accepts
    R, G, B (and A) or Y channels of any pixel type.
``.png``
    8-bit RGBA through Pillow. The values must already be in the encoding the image is meant
    to be in (see ``encoding_done``); each is clamped to [0, 1] (NaN counts as 0) and
    quantised to ``floor(255·v + 0.5)``. Reading gives ``k / 255``. Greyscale, palette and
    RGB files are read as RGBA; 16-bit greyscale as ``k / 65535``.

Problems with a file (an unknown extension, a missing or unreadable file, a file that is not
what its extension says) raise :class:`renderconf.errors.ImageError`, whose message starts with
the path.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.errors import ImageError

FORMATS: tuple[str, ...] = ("npy", "pfm", "exr", "png")
"""The image formats, by extension (without the dot)."""

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s")


def image_format(path: str | Path) -> str:
    """The format of ``path`` from its extension (``"npy"``, ``"pfm"``, ``"exr"``, ``"png"``);
    raises :class:`ImageError` for any other extension."""
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in FORMATS:
        known = ", ".join(f".{f}" for f in FORMATS)
        shown = f"'.{ext}'" if ext else "no extension"
        raise ImageError(path, f"unknown image format ({shown}); expected one of {known}")
    return ext


def _as_rgba(image: Any) -> np.ndarray:
    """``image`` as a C-contiguous H×W×4 float32 array (an H×W×3 one gets alpha 1)."""
    arr = np.asarray(image, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"expected an H×W×4 (or H×W×3) array, got shape {arr.shape}")
    if arr.shape[2] == 3:
        arr = np.concatenate([arr, np.ones((*arr.shape[:2], 1), dtype=np.float32)], axis=2)
    return np.ascontiguousarray(arr)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The exact sRGB transfer function (IEC 61966-2-1), linear → encoded:
    ``12.92·v`` for ``v ≤ 0.0031308``, else ``1.055·v^(1/2.4) − 0.055``."""
    v = np.clip(np.nan_to_num(linear.astype(np.float64), nan=0.0), 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1.0 / 2.4) - 0.055)


def quantize8(values: np.ndarray) -> np.ndarray:
    """Encoded values → 8-bit: clamp to [0, 1] (NaN → 0), then ``floor(255·v + 0.5)``."""
    v = np.clip(np.nan_to_num(values.astype(np.float64), nan=0.0), 0.0, 1.0)
    return np.floor(255.0 * v + 0.5).astype(np.uint8)


# --- writing -----------------------------------------------------------------------------


def write_image(path: str | Path, image: Any, *, encoding_done: bool = True) -> Path:
    """Write an H×W×4 float32 RGBA image (row 0 at the top) to ``path``, in the format its
    extension names, creating the folder if needed; returns the path.

    ``encoding_done`` says the values are already in their output encoding (a
    :class:`~renderconf.frame.Frame` always is). With ``encoding_done=False`` the values are
    taken as linear light, and a PNG gets them sRGB-encoded (exact curve; alpha as it is)
    before quantisation. The float formats always store the values exactly as given.
    """
    path = Path(path)
    fmt = image_format(path)
    rgba = _as_rgba(image)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if fmt == "npy":
            with path.open("wb") as fh:
                np.save(fh, rgba, allow_pickle=False)
        elif fmt == "pfm":
            _write_pfm(path, rgba)
        elif fmt == "exr":
            _write_exr(path, rgba)
        else:
            _write_png(path, rgba, encoding_done=encoding_done)
    except OSError as exc:
        raise ImageError(path, f"cannot write the file ({exc.strerror or exc})") from None
    return path


def _write_pfm(path: Path, rgba: np.ndarray) -> None:
    height, width = rgba.shape[:2]
    header = f"PF\n{width} {height}\n-1.0\n".encode("ascii")
    rows_bottom_up = rgba[::-1, :, :3].astype("<f4")
    with path.open("wb") as fh:
        fh.write(header)
        fh.write(rows_bottom_up.tobytes())


def _openexr() -> Any:
    try:
        import OpenEXR
    except ImportError:
        raise ImportError("the OpenEXR package is not installed "
                          "(pip install 'renderconf[exr]')") from None
    return OpenEXR


def _write_exr(path: Path, rgba: np.ndarray) -> None:
    try:
        exr = _openexr()
    except ImportError as exc:
        raise ImageError(path, str(exc)) from None
    header = {"type": exr.scanlineimage, "compression": exr.ZIP_COMPRESSION}
    try:
        with exr.File(header, {"RGBA": rgba}) as out:
            out.write(str(path))
    except RuntimeError as exc:
        raise ImageError(path, f"cannot write the EXR file ({exc})") from None


def _write_png(path: Path, rgba: np.ndarray, *, encoding_done: bool) -> None:
    from PIL import Image

    values = rgba.astype(np.float64)
    if not encoding_done:
        values[..., :3] = srgb_encode(values[..., :3])
    Image.fromarray(quantize8(values)).save(path, format="PNG")


# --- reading -----------------------------------------------------------------------------


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file into an H×W×4 float32 RGBA array, row 0 at the top (PNG values
    divided by 255)."""
    path = Path(path)
    fmt = image_format(path)
    if not path.is_file():
        what = "no such file" if not path.exists() else "not a file"
        raise ImageError(path, f"cannot read the image ({what})")
    try:
        if fmt == "npy":
            return _read_npy(path)
        if fmt == "pfm":
            return _read_pfm(path)
        if fmt == "exr":
            return _read_exr(path)
        return _read_png(path)
    except OSError as exc:
        raise ImageError(path, f"cannot read the image ({exc.strerror or exc})") from None


def _read_npy(path: Path) -> np.ndarray:
    with path.open("rb") as fh:
        if fh.read(6) != b"\x93NUMPY":
            raise ImageError(path, "not a NumPy array file")
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise ImageError(path, f"not a NumPy array file ({exc})") from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiub":
        raise ImageError(path, "expected a numeric NumPy array")
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ImageError(path, f"expected an H×W×4 array, got shape {arr.shape}")
    return _as_rgba(arr)


def _read_pfm(path: Path) -> np.ndarray:
    data = path.read_bytes()
    match = _PFM_HEADER.match(data)
    if match is None:
        raise ImageError(path, "not a PFM file (expected a 'PF' or 'Pf' header)")
    kind, w, h, scale_text = match.groups()
    width, height = int(w), int(h)
    try:
        scale = float(scale_text)
    except ValueError:
        raise ImageError(path, f"bad PFM scale {scale_text!r}") from None
    if width < 1 or height < 1 or scale == 0:
        raise ImageError(path, "bad PFM header (expected width, height >= 1, scale != 0)")
    channels = 3 if kind == b"PF" else 1
    count = width * height * channels
    body = data[match.end():]
    if len(body) < 4 * count:
        raise ImageError(path, f"truncated PFM file (expected {4 * count} bytes of pixels, "
                               f"found {len(body)})")
    dtype = "<f4" if scale < 0 else ">f4"
    pixels = np.frombuffer(body, dtype=dtype, count=count).astype(np.float32)
    pixels = pixels.reshape(height, width, channels)[::-1]  # bottom-up → row 0 at the top
    if channels == 1:
        pixels = np.repeat(pixels, 3, axis=2)
    return _as_rgba(pixels)


def _read_exr(path: Path) -> np.ndarray:
    with path.open("rb") as fh:
        if fh.read(4) != _EXR_MAGIC:
            raise ImageError(path, "not an OpenEXR file")
    try:
        exr = _openexr()
    except ImportError as exc:
        raise ImageError(path, str(exc)) from None
    try:
        with exr.File(str(path), separate_channels=True) as f:
            channels = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
    except RuntimeError as exc:
        raise ImageError(path, f"cannot read the EXR file ({exc})") from None
    if all(c in channels for c in "RGB"):
        planes = [channels["R"], channels["G"], channels["B"]]
    elif "Y" in channels:
        planes = [channels["Y"]] * 3
    else:
        names = ", ".join(sorted(channels)) or "none"
        raise ImageError(path, f"expected R, G, B (or Y) channels, found {names}")
    planes.append(channels["A"] if "A" in channels else np.ones_like(planes[0]))
    return _as_rgba(np.stack([p.astype(np.float32) for p in planes], axis=2))


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.format != "PNG":
                raise ImageError(path, f"not a PNG file (it is {im.format})")
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                grey = np.asarray(im, dtype=np.float64) / 65535.0
                rgb = np.repeat(grey[..., None], 3, axis=2)
                return _as_rgba(rgb)
            rgba = np.asarray(im.convert("RGBA"), dtype=np.float32) / np.float32(255.0)
    except UnidentifiedImageError:
        raise ImageError(path, "not a PNG file (Pillow cannot identify it)") from None
    return _as_rgba(rgba)
