"""Per-case render times of the two direct OpenGL targets over the case library.

Each target renders in its own worker process (as in a run); every case is rendered once
to warm the caches (context, compiled programs, framebuffers), then ``--repeat`` more times;
the median of those is reported, beside the case's size and whether it is under the 10 ms
budget at 128×128 (cases are scaled to it with ``--size``). The verdicts are informational.

    python benchmarks/gl_targets.py [--targets moderngl,gl-fixed-function] [--size 128]
"""

from __future__ import annotations

import argparse
import statistics

from renderconf.model.case import Case
from renderconf.model.library import find_entries
from renderconf.running import runner


def scaled(case: Case, size: int | None) -> Case:
    if size is None:
        return case
    out = case.output.model_copy(update={"width": size, "height": size})
    meshes = [m.model_copy(update={"state": m.state.model_copy(update={"viewport": None})})
              for m in case.mesh]
    return case.model_copy(update={"output": out, "mesh": meshes})


def case_times(proc: runner.TargetProcess, cases: list[Case], repeat: int,
               verdicts: runner.ReferenceCache | None = None) -> list[float]:
    """Each case rendered once to warm the caches, then ``repeat`` times: a line per case
    with its median (ms), and the verdict where ``verdicts`` (a reference cache) is given;
    the medians of the cases that rendered."""
    times: list[float] = []
    for case in cases:
        verdict = runner.evaluate(case, proc, verdicts).verdict if verdicts is not None else ""
        first = proc.render(case)
        if first.status != "ok":
            print(f"  {case.id:48} {first.status}")
            continue
        t = statistics.median(proc.render(case).seconds for _ in range(repeat)) * 1000
        times.append(t)
        w, h = case.output.width, case.output.height
        print(f"  {case.id:48} {w:4}×{h:<4} {t:7.2f} ms {'ok ' if t < 10 else 'SLOW'} "
              f"{verdict}")
    if times:
        print(f"  {len(times)} cases: median {statistics.median(times):.2f} ms, "
              f"max {max(times):.2f} ms, {sum(t >= 10 for t in times)} over 10 ms")
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", default="moderngl,gl-fixed-function")
    ap.add_argument("--size", type=int, default=128, help="render every case at N×N (0: as is)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cases = [scaled(e.case, args.size or None) for e in find_entries(["*"])]
    for name in args.targets.split(","):
        proc = runner.TargetProcess(name)
        if not proc.ensure():
            print(f"{name}: not available ({proc.why})")
            continue
        print(f"\n{name}: {proc.info.get('GL_RENDERER', '')} — {proc.info.get('GL_VERSION', '')}")
        case_times(proc, cases, args.repeat,
                   runner.ReferenceCache() if args.size == 0 else None)
        proc.close()


if __name__ == "__main__":
    main()
