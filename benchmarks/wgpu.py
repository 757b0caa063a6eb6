"""Start time and per-case render times of the ``wgpu`` target (WebGPU on lavapipe).

The target starts in its own worker process, as in a run: the time to a ready device
(import, adapter, device) is reported first. Every case is then rendered once to warm the
caches (shader modules, pipelines, textures), then ``--repeat`` more times; the median of
those is reported per case, with the helpers and the layout of benchmarks/gl_targets.py.

    python benchmarks/wgpu.py [--size 128] [--repeat 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

# this file is named wgpu.py: its folder must not shadow the wgpu package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from renderconf.model.library import find_entries  # noqa: E402
from renderconf.running import runner  # noqa: E402

_spec = importlib.util.spec_from_file_location("gl_targets", _HERE / "gl_targets.py")
assert _spec is not None and _spec.loader is not None
gl_targets = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gl_targets)
scaled = gl_targets.scaled


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128, help="render every case at N×N (0: as is)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cases = [scaled(e.case, args.size or None) for e in find_entries(["*"])]
    t0 = time.perf_counter()
    proc = runner.TargetProcess("wgpu")
    if not proc.ensure():
        print(f"wgpu: not available ({proc.why})")
        return
    print(f"wgpu: ready in {time.perf_counter() - t0:.2f} s — {proc.info.get('device', '')}, "
          f"{proc.info.get('driver', '')}, wgpu {proc.info.get('wgpu', '')}")
    gl_targets.case_times(proc, cases, args.repeat)
    proc.close()


if __name__ == "__main__":
    main()
