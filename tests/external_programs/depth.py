"""A program that speaks job protocol 2 (docs/external.md §7) for a case in which nothing is
drawn, so the right colour is the clear colour and the right depth buffer is the clear
depth everywhere: correct by construction, independently of the reference.

    depth.py MODE job.json

``right`` writes both right; ``shifted`` writes the depth 0.1 too far; ``out-of-range``
writes depth 1.5; ``no-depth`` writes the colour only; ``version-1`` writes the colour and
exits 3 unless the job is a version-1 job without ``output.depth``. The colour is written
by behave.py's ``write_clear`` (PFM or PNG, as the job asks).
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

from behave import write_clear

#: mode → what it adds to the clear depth (None: no depth file)
OFFSETS = {"right": 0.0, "shifted": 0.1, "out-of-range": None, "no-depth": None,
           "version-1": None}


def write_depth_pfm(path: Path, width: int, height: int, z: float) -> None:
    """A one-channel PFM: 'Pf', width height, scale -1 (little-endian), rows bottom-up."""
    row = struct.pack("<f", z) * width
    path.write_bytes(f"Pf\n{width} {height}\n-1.0\n".encode() + row * height)


def main() -> int:
    mode, job_path = sys.argv[1], sys.argv[2]
    job = json.loads(Path(job_path).read_text())
    out = job["output"]
    write_clear(job)
    if mode == "version-1":
        if job["version"] != 1 or "depth" in out:
            print(f"expected a version-1 job, got version {job['version']}", file=sys.stderr)
            return 3
        return 0
    if mode not in OFFSETS:
        print(f"unknown mode {mode}", file=sys.stderr)
        return 2
    depth = out["depth"]
    if depth["file_format"] != "pfm":
        print("not-supported: depth in EXR files", file=sys.stderr)
        return 77
    z = 1.5 if mode == "out-of-range" else out["clear_depth"] + (OFFSETS[mode] or 0.0)
    if mode != "no-depth":
        write_depth_pfm(Path(depth["path"]), out["width"], out["height"], z)
    return 0


if __name__ == "__main__":
    sys.exit(main())
