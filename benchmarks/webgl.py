"""The ``webgl`` target's per-case overhead: the browser's start and the warm time per case.

The target runs in its own worker process (as in a run). The start is the time until the
worker reports the target available (Chromium launched, the page loaded, WebGL 2 probed);
then every library case is rendered once to warm the caches (compiled programs,
framebuffers) and ``--repeat`` more times, and the median of those is printed with the
case's size. ``--size N`` renders every case at N×N (0: as the case gives it).

    python benchmarks/webgl.py [--size 0] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from renderconf.model.library import find_entries
from renderconf.running import runner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gl_targets import case_times, scaled  # the GL benchmark's scaling and timing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=0, help="render every case at N×N (0: as is)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cases = [scaled(e.case, args.size or None) for e in find_entries(["*"])]
    t0 = time.perf_counter()
    proc = runner.TargetProcess("webgl", timeout_s=300)
    if not proc.ensure():
        print(f"webgl: not available ({proc.why})")
        return
    start = time.perf_counter() - t0
    print(f"webgl: Chromium {proc.info.get('chromium')} — {proc.info.get('UNMASKED_RENDERER')}")
    print(f"  start (worker, Chromium, page, WebGL 2 probe): {start:.2f} s")
    case_times(proc, cases, args.repeat)
    proc.close()


if __name__ == "__main__":
    main()
