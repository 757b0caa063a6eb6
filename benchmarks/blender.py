"""Worker start time and per-case seconds of the Blender targets over the cases they claim.

For each target: the time from nothing to a worker that answers (the Blender environment's
Python importing bpy), the first render (EEVEE compiles its shaders there), then every
claimed case rendered ``--repeat`` times in the one worker: the median seconds a case, the
part of it Blender took (building the scene, rendering, writing the films) and the rest
(the suite's conversion and output stage). Cases Blender refuses are counted, not timed.

    python benchmarks/blender.py [--targets blender-cycles,blender-eevee] [--repeat 1]
                                 [--cases 'shade.*']
"""

from __future__ import annotations

import argparse
import statistics
import time

from renderconf import adapters
from renderconf.model.library import find_entries


def _timed_cases(target: adapters.Adapter, cases: list, repeat: int) -> list[tuple[str, float,
                                                                                    float]]:
    """(case id, median seconds, median Blender seconds) for each case the target renders."""
    rows = []
    for case in cases:
        if target.capabilities.why_not(case) is not None:
            continue
        runs = []
        try:
            for _ in range(repeat):
                t0 = time.perf_counter()
                frame = target.render(case)
                runs.append((time.perf_counter() - t0, float(frame.meta["blender_seconds"])))
        except adapters.NotSupported:
            continue
        rows.append((case.id, statistics.median(r[0] for r in runs),
                     statistics.median(r[1] for r in runs)))
    return rows


def bench(name: str, cases: list, repeat: int) -> None:
    """Print the start, first-render and per-case times of one target."""
    t0 = time.perf_counter()
    target = adapters.create(name)
    ok, why = target.available()
    start = time.perf_counter() - t0
    if not ok:
        print(f"{name}: not available ({why})")
        return
    print(f"\n{name}: {why}\n  worker start: {start:.2f} s")
    try:
        rows = _timed_cases(target, cases, repeat)
    finally:
        target.close()
    if not rows:
        print("  no case rendered")
        return
    print(f"  first render: {rows[0][1]:.2f} s ({rows[0][0]})")
    for case_id, seconds, blender_s in rows:
        print(f"  {case_id:48} {seconds:7.2f} s  (Blender {blender_s:6.2f} s)")
    later = [r[1] for r in rows[1:]] or [rows[0][1]]
    print(f"  {len(rows)} cases: median {statistics.median(later):.2f} s a case after the "
          f"first, max {max(later):.2f} s, total {sum(r[1] for r in rows):.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", default="blender-cycles,blender-eevee")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cases", default="*", help="case id pattern (as `renderconf run`)")
    args = ap.parse_args()
    cases = [e.case for e in find_entries([args.cases])]
    for name in args.targets.split(","):
        bench(name, cases, args.repeat)


if __name__ == "__main__":
    main()
