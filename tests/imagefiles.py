"""Image files built byte by byte for the readers' tests: PNGs written with zlib and struct
only (no image library, so they check the readers independently), decompression bombs, and
files cut short."""

from __future__ import annotations

import struct
import zlib

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_chunk(kind: bytes, payload: bytes) -> bytes:
    """One PNG chunk: length, type, payload, CRC over type and payload."""
    crc = zlib.crc32(kind + payload)
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", crc)


def png_ihdr(width: int, height: int, depth: int, colour_type: int) -> bytes:
    """An IHDR chunk: deflate compression, adaptive filtering, no interlace."""
    return png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, colour_type,
                                          0, 0, 0))


def png_from_samples(samples: np.ndarray, colour_type: int) -> bytes:
    """A PNG of ``samples`` (H×W×channels, uint8 or uint16), every row with filter 0 and
    16-bit samples big-endian, as the PNG specification says."""
    height, width = samples.shape[:2]
    depth = 16 if samples.dtype == np.uint16 else 8
    stored = samples.astype(">u2" if depth == 16 else "u1").reshape(height, -1)
    raw = b"".join(b"\0" + row.tobytes() for row in stored)
    return (PNG_SIGNATURE + png_ihdr(width, height, depth, colour_type)
            + png_chunk(b"IDAT", zlib.compress(raw, 9)) + png_chunk(b"IEND", b""))


def png_bomb(width: int, height: int) -> bytes:
    """A valid 8-bit RGB PNG of ``width``×``height`` black pixels: a few hundred KB that
    inflate to ``height·(1 + 3·width)`` bytes (432 MB for 12000×12000). Compressed row by
    row, so building it never holds the inflated image."""
    packer = zlib.compressobj(9)
    row = bytes(1 + 3 * width)
    parts = [packer.compress(row) for _ in range(height)]
    parts.append(packer.flush())
    return (PNG_SIGNATURE + png_ihdr(width, height, 8, 2)
            + png_chunk(b"IDAT", b"".join(parts)) + png_chunk(b"IEND", b""))


def png_with_excess_data(width: int, height: int, excess: int) -> bytes:
    """A 16-bit RGB PNG whose image data inflate to ``excess`` bytes more than its
    ``width``×``height`` header allows."""
    raw_size = height * (1 + 6 * width)
    packer = zlib.compressobj(9)
    parts = [packer.compress(bytes(raw_size))]
    step = bytes(1 << 20)
    for _ in range(excess >> 20):
        parts.append(packer.compress(step))
    parts.append(packer.flush())
    return (PNG_SIGNATURE + png_ihdr(width, height, 16, 2)
            + png_chunk(b"IDAT", b"".join(parts)) + png_chunk(b"IEND", b""))


def with_chunk_after_ihdr(png: bytes, chunk: bytes) -> bytes:
    """``png`` with ``chunk`` inserted right after its IHDR chunk (which ends at byte 33)."""
    return png[:33] + chunk + png[33:]
