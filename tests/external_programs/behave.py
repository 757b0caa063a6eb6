"""A program that follows the job protocol (docs/external.md), or misbehaves on purpose.

    behave.py MODE job.json [ARG]

``clear`` writes the job's clear colour in the format it asks for: the right answer for a
case in which nothing is drawn. Every other mode does one thing wrong (or tries to), and
the tests check the verdict it gets.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import sys
import time
import zlib
from pathlib import Path


def clear_pixels(job: dict) -> tuple[int, int, list[float]]:
    out = job["output"]
    return out["width"], out["height"], list(out["clear_color"])


def srgb(v: float) -> float:
    v = min(max(v, 0.0), 1.0)
    return 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055


def encode(job: dict, rgba: list[float]) -> list[float]:
    out = job["output"]
    rgb = rgba[:3]
    if out["encoding"] == "srgb":
        rgb = [srgb(v) for v in rgb]
    elif out["encoding"] == "gamma":
        rgb = [min(max(v, 0.0), 1.0) ** (1 / out["gamma"]) for v in rgb]
    return [*rgb, rgba[3]]


def write_pfm(path: Path, width: int, height: int, rgb: list[float]) -> None:
    """PFM: 'PF', width height, scale -1 (little-endian), rows bottom-up."""
    row = struct.pack("<3f", *rgb) * width
    path.write_bytes(f"PF\n{width} {height}\n-1.0\n".encode() + row * height)


def write_png(path: Path, width: int, height: int, rgba: list[float]) -> None:
    """An 8-bit RGBA PNG with zlib and struct only: round(255 v), rows top-down."""
    px = bytes(round(min(max(v, 0.0), 1.0) * 255) for v in rgba)
    raw = (b"\x00" + px * width) * height

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def write_clear(job: dict, width_delta: int = 0, value: float | None = None) -> None:
    width, height, rgba = clear_pixels(job)
    rgba = encode(job, rgba)
    if value is not None:
        rgba = [value, value, value, 1.0]
    path = Path(job["output"]["path"])
    if job["output"]["file_format"] == "png":
        write_png(path, width + width_delta, height, rgba)
    else:
        write_pfm(path, width + width_delta, height, rgba[:3])


def main() -> int:
    mode, job_path = sys.argv[1], sys.argv[2]
    arg = sys.argv[3] if len(sys.argv) > 3 else ""
    job = json.loads(Path(job_path).read_text())
    if mode == "clear":
        write_clear(job)
    elif mode == "hang":
        time.sleep(3600)
    elif mode == "crash":
        print("minirender: assertion failed: edge function overflow", file=sys.stderr)
        return 3
    elif mode == "segfault":
        print("about to dereference NULL", file=sys.stderr, flush=True)
        os.kill(os.getpid(), signal.SIGSEGV)
    elif mode == "wrong-size":
        write_clear(job, width_delta=1)
    elif mode == "garbage":
        Path(job["output"]["path"]).write_bytes(os.urandom(4096))
    elif mode == "nothing":
        print("rendered (not really)")
    elif mode == "nan":
        write_clear(job, value=float("nan"))
    elif mode == "negative":
        write_clear(job, value=-0.5)
    elif mode == "hog":
        chunks = []
        while True:  # allocate without bound, touching every page
            chunks.append(bytearray(64 << 20))
    elif mode == "spin":
        while True:  # burn CPU time without bound
            pass
    elif mode == "bigfile":
        with Path("big.bin").open("wb") as fh:  # write past the output-size limit
            for _ in range(1 << 12):
                fh.write(b"\0" * (1 << 20))
    elif mode == "not-supported":
        print("not-supported: this renderer has no spotlights", file=sys.stderr)
        return 77
    elif mode == "network":
        # ARG is host:port of a server the test listens on; connecting must fail
        host, port = arg.rsplit(":", 1)
        try:
            socket.create_connection((host, int(port)), timeout=2).close()
        except OSError as exc:
            print(f"no network: {exc}", file=sys.stderr)
            write_clear(job)
            return 0
        print("connected to the network", file=sys.stderr)
        return 5
    elif mode == "escape":
        # ARG is a path outside the working directory; writing it must fail
        try:
            Path(arg).write_text("escaped")
        except OSError as exc:
            print(f"cannot write outside: {exc}", file=sys.stderr)
        write_clear(job)
    elif mode == "peek":
        # ARG is a file the program must not be able to read
        if Path(arg).exists():
            print(f"saw {arg}: {Path(arg).read_text()[:40]!r}", file=sys.stderr)
            return 6
        write_clear(job)
    elif mode == "env":
        # the environment is scrubbed: nothing of the caller's but what it passes
        leaked = sorted(k for k in os.environ if k.startswith("RENDERCONF_SECRET"))
        if leaked:
            print(f"saw {leaked}", file=sys.stderr)
            return 7
        write_clear(job)
    elif mode == "straggler":
        # leave a child behind that would write the output later; exit at once
        if os.fork() == 0:
            time.sleep(3)
            write_clear(job)
            os._exit(0)
        return 0
    else:
        print(f"unknown mode {mode}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
