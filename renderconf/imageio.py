"""Writing and reading frames as image files.

Every function here speaks one array layout: H×W×4 float32, RGBA, **row 0 at the top**
(the layout of :class:`renderconf.model.frame.Frame`). The file format follows the extension:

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
    quantised to ``floor(255·v + 0.5)``. Reading gives ``k / 255`` for 8-bit files and
    ``k / 65535`` for 16-bit ones (through pypng: Pillow cuts 16-bit colour to 8 bits).
    Greyscale, palette and RGB files are read as RGBA (grey copied to R, G and B; alpha 1
    where the file has none).

Problems with a file (an unknown extension, a missing or unreadable file, a file that is not
what its extension says, a truncated or corrupt one) raise
:class:`renderconf.errors.ImageError`, whose message starts with the path.

Depth buffers an untrusted program wrote are read by :func:`read_untrusted_depth`: a
one-channel PFM (``Pf``) or the ``Z`` channel of an OpenEXR file, as an H×W float32 array,
row 0 at the top.

Reading never trusts a file's header to be small: :func:`parse_header` reads the size and
channels a file declares without decoding anything, and the image is decoded only once they
are accepted, by a memory budget in :func:`read_image` (files a user names) or by the exact
size a job asked for in :func:`read_untrusted` (files an untrusted program wrote, opened
without following links). A PNG's image data must inflate to exactly the size its header
gives, checked in small steps before any decoder sees it, and its compressed ancillary
chunks (text, ICC profiles) are never inflated at all.
"""

from __future__ import annotations

import errno
import io
import math
import os
import re
import stat
import struct
import tempfile
import zlib
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.errors import ImageError

FORMATS: tuple[str, ...] = ("npy", "pfm", "exr", "png")
"""The image formats, by extension (without the dot)."""

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d{1,9})\s+(\d{1,9})\s+([-+0-9.eE]+)\s")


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


def write_image(path: str | Path, image: Any, *, encoding_done: bool = True,
                depth: Any = None) -> Path:
    """Write an H×W×4 float32 RGBA image (row 0 at the top) to ``path``, in the format its
    extension names, creating the folder if needed; returns the path.

    ``encoding_done`` says the values are already in their output encoding (a
    :class:`~renderconf.model.frame.Frame` always is). With ``encoding_done=False`` the values are
    taken as linear light, and a PNG gets them sRGB-encoded (exact curve; alpha as it is)
    before quantisation. The float formats always store the values exactly as given. An
    EXR file also gets ``depth`` (H×W window depth, row 0 at the top), if given, as its
    ``Z`` channel; the other formats have no place for it.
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
            _write_exr(path, rgba, _as_depth(depth, rgba) if depth is not None else None)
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


def _as_depth(depth: Any, rgba: np.ndarray) -> np.ndarray:
    """``depth`` as a C-contiguous H×W float32 array of the image's size."""
    z = np.ascontiguousarray(np.asarray(depth, dtype=np.float32))
    if z.shape != rgba.shape[:2]:
        raise ValueError(f"expected an H×W depth array of shape {rgba.shape[:2]}, "
                         f"got {z.shape}")
    return z


def write_depth(path: str | Path, depth: Any) -> Path:
    """Write window depth (H×W, row 0 at the top, as the images) to ``path`` as a float32
    NumPy array, creating the folder if needed; returns the path."""
    path = Path(path)
    z = np.ascontiguousarray(np.asarray(depth, dtype=np.float32))
    if z.ndim != 2:
        raise ValueError(f"expected an H×W depth array, got shape {z.shape}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            np.save(fh, z, allow_pickle=False)
    except OSError as exc:
        raise ImageError(path, f"cannot write the file ({exc.strerror or exc})") from None
    return path


def _write_exr(path: Path, rgba: np.ndarray, depth: np.ndarray | None = None) -> None:
    try:
        exr = _openexr()
    except ImportError as exc:
        raise ImageError(path, str(exc)) from None
    header = {"type": exr.scanlineimage, "compression": exr.ZIP_COMPRESSION}
    channels: dict[str, np.ndarray] = {"RGBA": rgba}
    if depth is not None:
        channels["Z"] = depth
    try:
        with exr.File(header, channels) as out:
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
#
# Reading is two steps, in this order, for every format: ``parse_header`` reads what the
# file says about itself (size, channels, layout) from its first bytes and allocates nothing
# in proportion to the image; only then ``_decode`` checks the body against that header and
# decodes it. The callers check the header in between (against a budget, or against the
# size a job asked for), so a file that declares a huge image costs nothing.

MAX_DECODED_BYTES: int = 1 << 30
"""The most memory :func:`read_image` lets one decoded image take (1 GiB: an 8192×8192
float32 RGBA image); a file whose header asks for more is refused before decoding."""

MAX_FILE_BYTES: int = 4 << 30
"""The largest file :func:`read_image` reads (4 GiB)."""

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}
_PNG_SAMPLES = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # samples per pixel as stored
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour channels they stand for
_PNG_KEPT = (b"IHDR", b"PLTE", b"tRNS", b"IDAT", b"IEND")
# Adam7 passes: first column, first row, column step, row step
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
          (0, 1, 1, 2))
_INFLATE_STEP = 1 << 20  # bytes inflated at a time while checking a PNG
_READ_STEP = 1 << 20  # bytes read at a time past a file's size at open

_EXR_TILED, _EXR_DEEP, _EXR_MULTIPART = 0x200, 0x800, 0x1000
# scan lines per chunk, by compression (OpenEXR's compression numbers)
_EXR_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256, 10: 256,
              11: 32, 12: 256, 13: 1}
_EXR_PIXEL_BYTES = {0: 4, 1: 2, 2: 4}  # UINT, HALF, FLOAT


class ImageMissing(ImageError):
    """The file to read does not exist (an :class:`ImageError`, told apart for callers that
    report a missing output differently from a bad one)."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image file says about itself, read from its header before any pixel is
    decoded: its size, its colour channels (1 grey, 2 grey and alpha, 3 RGB, 4 RGBA; a
    palette PNG counts 3) and the memory decoding it would take."""

    file_format: str
    width: int
    height: int
    channels: int
    decoded_bytes: int
    layout: Any = field(default=None, repr=False, compare=False)
    """What the decoder of this format needs (offsets, sample types), private."""


@dataclass(frozen=True)
class _PngLayout:
    depth: int
    colour_type: int
    interlaced: bool


@dataclass(frozen=True)
class _RawLayout:
    """A float map or an array: samples of ``dtype`` in ``shape`` (C or Fortran order),
    stored uncompressed from ``offset``."""

    offset: int
    dtype: np.dtype
    shape: tuple[int, ...]
    fortran: bool = False


@dataclass(frozen=True)
class _ExrLayout:
    table: int  # where the chunk offset table starts
    chunks: int
    tiled: bool


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file (one a user names) into an H×W×4 float32 RGBA array, row 0 at the
    top (PNG values divided by 255, or by 65535 for 16-bit files).

    Links are followed. A file that is not a regular file, is over :data:`MAX_FILE_BYTES`,
    declares an image over :data:`MAX_DECODED_BYTES`, is truncated or corrupt raises
    :class:`ImageError` before anything large is allocated.
    """
    path = Path(path)
    fmt = image_format(path)
    data = _read_file(path, follow=True, max_bytes=MAX_FILE_BYTES)
    header = parse_header(data, fmt, path)
    if header.decoded_bytes > MAX_DECODED_BYTES:
        raise ImageError(path, f"too large: {header.width}×{header.height} would take "
                               f"{header.decoded_bytes >> 20} MiB decoded, over the limit of "
                               f"{MAX_DECODED_BYTES >> 20} MiB")
    return _decode(data, header, path)


def read_untrusted(path: str | Path, *, width: int, height: int, max_bytes: int,
                   file_format: str, channels: Collection[int] = (3, 4)) -> np.ndarray:
    """Read a file that an untrusted program wrote, as an H×W×4 float32 RGBA array.

    The file is opened once, without following a link (``O_NOFOLLOW``; only the last
    component is checked, so the folder must be the caller's own), and without blocking
    (``O_NONBLOCK``, so a FIFO cannot hang the reader). The open descriptor must be a
    regular file with one link and at most ``max_bytes``; its bytes are read from that
    descriptor only. The header must then say ``width``×``height`` and one of ``channels``
    before anything is decoded, so a decompression bomb costs its file size and no more.
    Every refusal is an :class:`ImageError` (:class:`ImageMissing` when there is no file).
    """
    if file_format not in FORMATS:
        raise ValueError(f"unknown image format {file_format!r}; expected one of {FORMATS}")
    path = Path(path)
    data, header = _untrusted_header(path, width, height, max_bytes, file_format)
    if header.channels not in channels:
        allowed = " or ".join(str(c) for c in sorted(channels))
        plural = "channel" if header.channels == 1 else "channels"
        raise ImageError(path, f"has {header.channels} {plural}, expected {allowed}")
    return _decode(data, header, path)


def _untrusted_header(path: Path, width: int, height: int, max_bytes: int,
                      file_format: str) -> tuple[bytes, ImageHeader]:
    """The bytes of an untrusted file (:func:`read_untrusted`) and its header, which must
    say ``width``×``height``."""
    data = _read_file(path, follow=False, max_bytes=max_bytes)
    header = parse_header(data, file_format, path)
    if (header.width, header.height) != (width, height):
        raise ImageError(path, f"wrong size: expected {width}×{height} (width×height), "
                               f"got {header.width}×{header.height}")
    return data, header


DEPTH_FORMATS: tuple[str, ...] = ("pfm", "exr-z")
"""The formats of a depth file: a one-channel PFM (``Pf``), or the ``Z`` channel of an
OpenEXR file."""


def read_untrusted_depth(path: str | Path, *, width: int, height: int, max_bytes: int,
                         file_format: str) -> np.ndarray:
    """Read a depth buffer that an untrusted program wrote, as an H×W float32 array, row
    0 at the top, opened and checked as :func:`read_untrusted` does. ``pfm``: a greyscale
    PFM (``Pf``), rows stored bottom-up as the format says; ``exr-z``: the ``Z`` channel
    (any pixel type) of an OpenEXR file. Values are returned as stored: the caller checks
    their range."""
    if file_format not in DEPTH_FORMATS:
        raise ValueError(f"unknown depth format {file_format!r}; expected one of "
                         f"{DEPTH_FORMATS}")
    path = Path(path)
    image_fmt = "exr" if file_format == "exr-z" else "pfm"
    data, header = _untrusted_header(path, width, height, max_bytes, image_fmt)
    if image_fmt == "pfm":
        if header.channels != 1:
            raise ImageError(path, f"has {header.channels} channels, expected a one-channel "
                                   "depth PFM ('Pf')")
        return _decode_pfm(data, header, path)[..., 0]
    planes = _exr_channels(data, header, path)
    if "Z" not in planes:
        names = ", ".join(sorted(planes)) or "none"
        raise ImageError(path, f"expected a Z (depth) channel, found {names}")
    return np.ascontiguousarray(planes["Z"], dtype=np.float32)


def parse_header(data: bytes, file_format: str, path: str | Path) -> ImageHeader:
    """The header of an image file held in ``data``, in ``file_format``; raises
    :class:`ImageError` (naming ``path``) when the bytes are not such a file. Reads the
    header only: nothing is decompressed or allocated in proportion to the image."""
    parse = {"png": _png_header, "pfm": _pfm_header, "npy": _npy_header,
             "exr": _exr_header}[file_format]
    return parse(data, path)


def _decode(data: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    """Check the body of ``data`` against ``header``, then decode it (H×W×4 float32)."""
    decode = {"png": _decode_png, "pfm": _decode_pfm, "npy": _decode_npy,
              "exr": _decode_exr}[header.file_format]
    image = decode(data, header, path)
    if image.shape[:2] != (header.height, header.width):  # the decoder disagrees with us
        raise ImageError(path, f"decoded to {image.shape[1]}×{image.shape[0]}, but its "
                               f"header says {header.width}×{header.height}")
    return image


# --- reading: the file -------------------------------------------------------------------


def _read_file(path: Path, *, follow: bool, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, read from one open descriptor."""
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY
    if not follow:
        flags |= os.O_NOFOLLOW
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ImageMissing(path, "cannot read the image (no such file)") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow:
            raise ImageError(path, "is a link (outputs are read without following links)"
                             ) from None
        raise ImageError(path, f"cannot read the image ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ImageError(path, f"not a regular file (a {_file_kind(info.st_mode)})")
        if not follow and info.st_nlink != 1:
            raise ImageError(path, f"has {info.st_nlink} hard links, expected a file of its "
                                   "own")
        if info.st_size > max_bytes:
            raise ImageError(path, f"is {info.st_size} bytes, over the limit of {max_bytes}")
        return _read_fd(fd, info.st_size, max_bytes, path)
    except OSError as exc:
        raise ImageError(path, f"cannot read the image ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _read_fd(fd: int, size: int, max_bytes: int, path: Path) -> bytes:
    """Everything ``fd`` holds, at most ``max_bytes`` (a file that grows past it is refused)."""
    parts: list[bytes] = []
    total = 0
    want = size + 1  # one more, to see the end
    while True:
        part = os.read(fd, min(want, max_bytes + 1 - total, 1 << 30))
        if not part:
            break
        parts.append(part)
        total += len(part)
        if total > max_bytes:
            raise ImageError(path, f"grew past the limit of {max_bytes} bytes while read")
        want = _READ_STEP
    return parts[0] if len(parts) == 1 else b"".join(parts)


def _file_kind(mode: int) -> str:
    kinds = ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "FIFO"), (stat.S_ISSOCK, "socket"),
             (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
             (stat.S_ISLNK, "link"))
    return next((name for test, name in kinds if test(mode)), "special file")


# --- reading: PNG ------------------------------------------------------------------------


def _png_header(data: bytes, path: str | Path) -> ImageHeader:
    """Signature and IHDR (the first chunk, 13 bytes, with its CRC)."""
    if not data.startswith(_PNG_SIGNATURE):
        raise ImageError(path, "not a PNG file")
    if len(data) < 33:
        raise ImageError(path, "truncated PNG file (it ends inside its IHDR chunk)")
    length, kind = struct.unpack_from(">I4s", data, 8)
    if (length, kind) != (13, b"IHDR"):
        raise ImageError(path, "not a PNG file (its first chunk is not a 13-byte IHDR)")
    if zlib.crc32(data[12:29]) != int.from_bytes(data[29:33], "big"):
        raise ImageError(path, "corrupt PNG file (bad CRC in its IHDR chunk)")
    width, height, depth, colour, compression, filtering, interlace = struct.unpack_from(
        ">IIBBBBB", data, 16)
    if not (1 <= width < 1 << 31 and 1 <= height < 1 << 31):
        raise ImageError(path, f"corrupt PNG file (size {width}×{height})")
    if depth not in _PNG_DEPTHS.get(colour, ()):
        raise ImageError(path, f"corrupt PNG file (bit depth {depth} with colour type "
                               f"{colour})")
    if compression != 0 or filtering != 0 or interlace not in (0, 1):
        raise ImageError(path, "corrupt PNG file (unknown compression, filter or interlace "
                               "method)")
    return ImageHeader("png", width, height, _PNG_CHANNELS[colour], width * height * 16,
                       _PngLayout(depth, colour, bool(interlace)))


def _png_chunks(data: bytes, path: str | Path) -> tuple[list[memoryview], list[memoryview]]:
    """Walk the chunks to IEND: the chunks a decoder needs (whole, CRC checked) and the
    IDAT payloads. Other ancillary chunks (text, ICC profiles: compressed data of their own)
    are dropped unread."""
    view = memoryview(data)
    kept: list[memoryview] = []
    idat: list[memoryview] = []
    pos = len(_PNG_SIGNATURE)
    while True:
        if pos + 12 > len(data):
            raise ImageError(path, "truncated PNG file (it ends before its IEND chunk)")
        length, kind = struct.unpack_from(">I4s", data, pos)
        name = kind.decode("ascii") if kind.isalpha() and kind.isascii() else repr(kind)
        end = pos + 12 + length
        if length >= 1 << 31 or end > len(data):
            raise ImageError(path, f"truncated PNG file (its {name} chunk runs past the end)")
        if kind in _PNG_KEPT:
            if zlib.crc32(view[pos + 4:end - 4]) != int.from_bytes(view[end - 4:end], "big"):
                raise ImageError(path, f"corrupt PNG file (bad CRC in its {name} chunk)")
            kept.append(view[pos:end])
            if kind == b"IDAT":
                idat.append(view[pos + 8:end - 4])
        elif not kind[0] & 0x20:
            raise ImageError(path, f"unsupported PNG file (unknown critical chunk {name})")
        pos = end
        if kind == b"IEND":
            return kept, idat


def _png_raw_size(width: int, height: int, layout: _PngLayout) -> int:
    """The bytes of filtered scan lines that a PNG of this header inflates to, exactly."""
    bits = _PNG_SAMPLES[layout.colour_type] * layout.depth

    def lines(w: int, h: int) -> int:
        return h * (1 + (w * bits + 7) // 8) if w > 0 and h > 0 else 0

    if not layout.interlaced:
        return lines(width, height)
    return sum(lines(max(0, (width - x0 + dx - 1) // dx), max(0, (height - y0 + dy - 1) // dy))
               for x0, y0, dx, dy in _ADAM7)


def _check_inflated_size(idat: list[memoryview], expected: int, path: str | Path) -> None:
    """Inflate the image data in steps, keeping nothing, and require exactly ``expected``
    bytes: a stream that inflates past its header's size is refused as soon as it does, so a
    decompression bomb costs one step of memory."""
    inflater = zlib.decompressobj()
    total = 0
    try:
        for payload in idat:
            pending: bytes | memoryview = payload
            while True:
                step = min(_INFLATE_STEP, expected + 1 - total)
                total += len(out := inflater.decompress(pending, step))
                if total > expected:
                    raise ImageError(path, f"corrupt PNG file (its image data inflate past "
                                           f"the {expected} bytes its header gives: a "
                                           "decompression bomb?)")
                pending = inflater.unconsumed_tail
                if inflater.eof or (not pending and len(out) < step):
                    break
            if inflater.eof:
                break
    except zlib.error as exc:
        raise ImageError(path, f"corrupt PNG file (its image data: {exc})") from None
    if total < expected:
        raise ImageError(path, f"truncated PNG file (its image data end after {total} of "
                               f"{expected} bytes)")


def _decode_png(data: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    layout: _PngLayout = header.layout
    kept, idat = _png_chunks(data, path)
    if not idat:
        raise ImageError(path, "corrupt PNG file (no IDAT chunk)")
    if layout.colour_type == 3 and not any(bytes(c[4:8]) == b"PLTE" for c in kept):
        raise ImageError(path, "corrupt PNG file (a palette image without a PLTE chunk)")
    _check_inflated_size(idat, _png_raw_size(header.width, header.height, layout), path)
    minimal = b"".join([_PNG_SIGNATURE, *kept])
    if layout.depth == 16:
        return _decode_png16(minimal, header, path)
    return _decode_png8(minimal, path)


def _decode_png8(minimal: bytes, path: str | Path) -> np.ndarray:
    """8 bits or fewer per sample, through Pillow (which expands palettes and low depths)."""
    from PIL import Image

    try:
        with Image.open(io.BytesIO(minimal), formats=["PNG"]) as im:
            rgba = np.asarray(im.convert("RGBA"), dtype=np.float32) / np.float32(255.0)
    except (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError) as exc:
        raise ImageError(path, f"corrupt PNG file ({exc})") from None
    return _as_rgba(rgba)


def _decode_png16(minimal: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    """16 bits per sample, through pypng (Pillow cuts 16-bit colour to 8 bits): k / 65535."""
    import png

    try:
        width, height, rows, info = png.Reader(bytes=minimal).asDirect()
        planes = int(info["planes"])
        samples = np.empty((height, width * planes), dtype=np.uint16)
        count = 0
        for row in rows:
            samples[count] = row
            count += 1
    except (png.Error, ValueError, IndexError, zlib.error) as exc:
        raise ImageError(path, f"corrupt PNG file ({exc})") from None
    if count != height:
        raise ImageError(path, f"truncated PNG file ({count} of {height} rows)")
    values = samples.reshape(height, width, planes).astype(np.float64) / 65535.0
    if planes <= 2:  # grey (and alpha): grey to R, G and B
        grey = np.repeat(values[..., :1], 3, axis=2)
        values = np.concatenate([grey, values[..., 1:]], axis=2)
    return _as_rgba(values)


# --- reading: PFM ------------------------------------------------------------------------


def _pfm_header(data: bytes, path: str | Path) -> ImageHeader:
    match = _PFM_HEADER.match(data)
    if match is None:
        raise ImageError(path, "not a PFM file (expected a 'PF' or 'Pf' header)")
    kind, w, h, scale_text = match.groups()
    width, height = int(w), int(h)
    try:
        scale = float(scale_text)
    except ValueError:
        raise ImageError(path, f"bad PFM scale {scale_text.decode('ascii')!r}") from None
    if width < 1 or height < 1 or scale == 0 or not math.isfinite(scale):
        raise ImageError(path, "bad PFM header (expected width, height >= 1, a finite scale "
                               "!= 0)")
    channels = 3 if kind == b"PF" else 1
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    return ImageHeader("pfm", width, height, channels, width * height * 16,
                       _RawLayout(match.end(), dtype, (height, width, channels)))


def _decode_pfm(data: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    layout: _RawLayout = header.layout
    pixels = _samples(data, layout, path, "PFM file")
    pixels = pixels.astype(np.float32)[::-1]  # bottom-up → row 0 at the top
    if header.channels == 1:
        pixels = np.repeat(pixels, 3, axis=2)
    return _as_rgba(pixels)


def _samples(data: bytes, layout: _RawLayout, path: str | Path, what: str) -> np.ndarray:
    """The samples ``layout`` describes, viewed in place (no copy); refuses a short file."""
    count = math.prod(layout.shape)
    need = count * layout.dtype.itemsize
    found = max(0, len(data) - layout.offset)
    if found < need:
        raise ImageError(path, f"truncated {what} (expected {need} bytes of pixels, found "
                               f"{found})")
    flat = np.frombuffer(data, dtype=layout.dtype, count=count, offset=layout.offset)
    return flat.reshape(layout.shape, order="F" if layout.fortran else "C")


# --- reading: NPY ------------------------------------------------------------------------


def _npy_header(data: bytes, path: str | Path) -> ImageHeader:
    """NumPy's own header reader, with its limit on the header's length (no pickles)."""
    from numpy.lib import format as npy

    if not data.startswith(b"\x93NUMPY"):
        raise ImageError(path, "not a NumPy array file")
    stream = io.BytesIO(data)
    try:
        version = npy.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = npy.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = npy.read_array_header_2_0(stream)
        else:
            raise ImageError(path, f"unsupported NumPy file version {version[0]}.{version[1]}")
    except (ValueError, EOFError, SyntaxError, TypeError, RecursionError) as exc:
        raise ImageError(path, f"not a NumPy array file ({exc})") from None
    if dtype.hasobject or dtype.kind not in "fiub" or dtype.itemsize == 0:
        raise ImageError(path, "expected a numeric NumPy array")
    if len(shape) != 3 or min(shape) < 1:
        raise ImageError(path, f"expected an H×W×4 array, got shape {tuple(shape)}")
    height, width, channels = shape
    per_pixel = max(16, channels * dtype.itemsize)
    return ImageHeader("npy", width, height, channels, width * height * per_pixel,
                       _RawLayout(stream.tell(), dtype, tuple(shape), bool(fortran)))


def _decode_npy(data: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    if header.channels not in (3, 4):
        raise ImageError(path, f"expected an H×W×4 array, got shape {header.layout.shape}")
    return _as_rgba(_samples(data, header.layout, path, "NumPy array file"))


# --- reading: OpenEXR --------------------------------------------------------------------


def _exr_header(data: bytes, path: str | Path) -> ImageHeader:
    """Magic, version flags and the attributes (``channels``, ``dataWindow``,
    ``compression``, ``tiles``) of a single-part OpenEXR file."""
    if not data.startswith(_EXR_MAGIC):
        raise ImageError(path, "not an OpenEXR file")
    if len(data) < 8:
        raise ImageError(path, "truncated OpenEXR file (it ends inside its version field)")
    version = int.from_bytes(data[4:8], "little")
    if version & 0xFF != 2:
        raise ImageError(path, f"unsupported OpenEXR file version {version & 0xFF}")
    if version & (_EXR_DEEP | _EXR_MULTIPART):
        raise ImageError(path, "unsupported OpenEXR file (deep or multi-part; expected one "
                               "flat image)")
    attrs, end = _exr_attributes(data, path)
    for name in ("channels", "dataWindow", "compression") + (
            ("tiles",) if version & _EXR_TILED else ()):
        if name not in attrs:
            raise ImageError(path, f"corrupt OpenEXR file (no {name!r} attribute)")
    chans = _exr_channel_list(attrs["channels"], path)
    box = attrs["dataWindow"]
    if len(box) != 16:
        raise ImageError(path, "corrupt OpenEXR file (bad 'dataWindow')")
    x0, y0, x1, y1 = struct.unpack("<4i", box)
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width < 1 or height < 1:
        raise ImageError(path, f"corrupt OpenEXR file (dataWindow {width}×{height})")
    compression = attrs["compression"][0] if attrs["compression"] else -1
    if compression not in _EXR_LINES:
        raise ImageError(path, f"unsupported OpenEXR compression {compression}")
    tiled = bool(version & _EXR_TILED)
    chunks = (_exr_tile_count(attrs["tiles"], width, height, path) if tiled
              else -(-height // _EXR_LINES[compression]))
    per_pixel = max(16, sum(_EXR_PIXEL_BYTES[t] for t in chans.values()))
    return ImageHeader("exr", width, height, len(chans), width * height * per_pixel,
                       _ExrLayout(end, chunks, tiled))


def _exr_attributes(data: bytes, path: str | Path) -> tuple[dict[str, bytes], int]:
    """The header's attributes (name → value bytes) and the offset just past the header."""
    attrs: dict[str, bytes] = {}
    pos = 8
    short = "truncated OpenEXR file (it ends inside its header)"
    while True:
        if pos >= len(data):
            raise ImageError(path, short)
        if data[pos] == 0:
            return attrs, pos + 1
        name_end = data.find(b"\0", pos, pos + 256)
        type_end = data.find(b"\0", name_end + 1, name_end + 257) if name_end >= 0 else -1
        if type_end < 0 or type_end + 5 > len(data):
            raise ImageError(path, short if len(data) - pos < 514 else
                             "corrupt OpenEXR file (an attribute name over 255 bytes)")
        size = int.from_bytes(data[type_end + 1:type_end + 5], "little", signed=True)
        start = type_end + 5
        if size < 0 or start + size > len(data):
            raise ImageError(path, short)
        name = data[pos:name_end].decode("latin-1")
        if name in attrs:  # OpenEXR would merge what this check reads as one
            raise ImageError(path, f"corrupt OpenEXR file (the attribute {name!r} twice)")
        attrs[name] = data[start:start + size]
        pos = start + size


def _exr_channel_list(value: bytes, path: str | Path) -> dict[str, int]:
    """A ``chlist``: channel name → pixel type; only full-resolution channels."""
    chans: dict[str, int] = {}
    pos = 0
    while pos < len(value) and value[pos] != 0:
        end = value.find(b"\0", pos)
        if end < 0 or end + 17 > len(value):
            raise ImageError(path, "corrupt OpenEXR file (bad 'channels')")
        kind, _linear, xs, ys = struct.unpack_from("<iB3xii", value, end + 1)
        name = value[pos:end].decode("latin-1")
        if kind not in _EXR_PIXEL_BYTES:
            raise ImageError(path, f"corrupt OpenEXR file (channel {name!r}: pixel type "
                                   f"{kind})")
        if (xs, ys) != (1, 1):
            raise ImageError(path, f"unsupported OpenEXR file (channel {name!r} is "
                                   f"subsampled {xs}×{ys})")
        chans[name] = kind
        pos = end + 17
    return chans


def _exr_tile_count(tiles: bytes, width: int, height: int, path: str | Path) -> int:
    """The number of tiles (chunks) a ``tiledesc`` gives, over all its levels."""
    if len(tiles) != 9:
        raise ImageError(path, "corrupt OpenEXR file (bad 'tiles')")
    tx, ty, mode = struct.unpack("<IIB", tiles)
    level_mode, round_up = mode & 0x0F, bool(mode >> 4)
    if tx < 1 or ty < 1 or level_mode > 2:
        raise ImageError(path, "corrupt OpenEXR file (bad 'tiles')")

    def levels(n: int) -> int:
        floor_log = n.bit_length() - 1
        return floor_log + 1 + (1 if round_up and n & (n - 1) else 0)

    def size(n: int, level: int) -> int:
        return max(1, -(-n >> level) if round_up else n >> level)

    def count(lx: int, ly: int) -> int:
        return -(-size(width, lx) // tx) * -(-size(height, ly) // ty)

    if level_mode == 0:
        return count(0, 0)
    if level_mode == 1:
        return sum(count(lv, lv) for lv in range(levels(max(width, height))))
    return sum(count(lx, ly) for lx in range(levels(width)) for ly in range(levels(height)))


def _check_exr_chunks(data: bytes, layout: _ExrLayout, path: str | Path) -> None:
    """Every chunk the offset table lists lies inside the file, leader and data: a cut file
    is refused here, plainly, before OpenEXR reads it."""
    table_end = layout.table + 8 * layout.chunks
    if table_end > len(data):
        raise ImageError(path, "truncated OpenEXR file (it ends inside its offset table)")
    offsets = np.frombuffer(data, dtype="<u8", count=layout.chunks,
                            offset=layout.table).astype(np.int64)
    leader = 20 if layout.tiled else 8  # tile x, y, level x, y; or the scan line; then size
    if (offsets == 0).any():
        raise ImageError(path, "incomplete OpenEXR file (its offset table lists missing "
                               "chunks)")
    if (offsets < table_end).any():
        raise ImageError(path, "corrupt OpenEXR file (a chunk offset inside its header)")
    if (offsets > len(data) - leader).any():
        raise ImageError(path, "truncated OpenEXR file (a chunk lies past its end)")
    raw = np.frombuffer(data, dtype=np.uint8)
    at = offsets + (leader - 4)
    sizes = (raw[at].astype(np.int64) | raw[at + 1].astype(np.int64) << 8
             | raw[at + 2].astype(np.int64) << 16 | raw[at + 3].astype(np.int64) << 24)
    sizes = np.where(sizes >= 1 << 31, sizes - (1 << 32), sizes)
    if (sizes < 0).any() or (offsets + leader + sizes > len(data)).any():
        raise ImageError(path, "truncated OpenEXR file (a chunk's data run past its end)")


def _exr_channels(data: bytes, header: ImageHeader, path: str | Path
                  ) -> dict[str, np.ndarray]:
    """Every channel of an OpenEXR file (name → H×W plane), its chunks checked first."""
    _check_exr_chunks(data, header.layout, path)
    try:
        exr = _openexr()
    except ImportError as exc:
        raise ImageError(path, str(exc)) from None
    try:
        return _exr_planes(exr, data)
    except (RuntimeError, ValueError, TypeError, OSError) as exc:
        raise ImageError(path, f"cannot read the EXR file ({exc})") from None


def _decode_exr(data: bytes, header: ImageHeader, path: str | Path) -> np.ndarray:
    channels = _exr_channels(data, header, path)
    if all(c in channels for c in "RGB"):
        planes = [channels["R"], channels["G"], channels["B"]]
    elif "Y" in channels:
        planes = [channels["Y"]] * 3
    else:
        names = ", ".join(sorted(channels)) or "none"
        raise ImageError(path, f"expected R, G, B (or Y) channels, found {names}")
    planes.append(channels["A"] if "A" in channels else np.ones_like(planes[0]))
    return _as_rgba(np.stack([p.astype(np.float32) for p in planes], axis=2))


def _exr_planes(exr: Any, data: bytes) -> dict[str, np.ndarray]:
    """Decode with OpenEXR from memory; an OpenEXR package that reads only from a path gets
    a copy in a fresh private (0700) temporary folder, removed right after."""
    try:
        return _exr_read(exr, io.BytesIO(data))
    except TypeError:  # no stream input in this OpenEXR package
        pass
    with tempfile.TemporaryDirectory(prefix="renderconf-exr-") as folder:
        copy = Path(folder) / "image.exr"
        fd = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        return _exr_read(exr, str(copy))


def _exr_read(exr: Any, source: Any) -> dict[str, np.ndarray]:
    with exr.File(source, separate_channels=True) as f:
        return {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
