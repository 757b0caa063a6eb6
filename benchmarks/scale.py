"""Scale-out: submissions judged per minute against the pool a run is given (docs/scale.md).

A "submission" here is one copy of the example renderer (examples/renderers/build/minirast,
its ``minirast`` table of examples/renderers/renderer.toml) as a target of its own; a run
of ``--copies`` of them over the cases is what grading that many submissions asks of the
renderers, the reference and the judge (rendering, the sandbox, references once per case
and pool process, comparison, the saved arrays) — without the report pages and the
gradebook, which are grading's (benchmarks/grading.py). Each pool in ``--pools`` runs the
same work, one after another: ``jobs:N`` (N local processes; ``jobs:1`` is a plain run)
or ``local:N`` (a Dask LocalCluster of N workers). Prints, per pool, the wall time,
submissions per minute, and the speed-up over the first pool, with the machine's load
average beside it; the shares of the work (target, reference, compare) are summed over
the results.

    python benchmarks/scale.py [--copies 4] [--pools jobs:1,local:1,local:2] [--cases '*']
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

# this folder holds scripts named as packages are (pyrender.py, mitsuba.py): the targets'
# workers must import the packages, so the folder leaves the path they inherit
HERE = Path(__file__).parent.resolve()
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

from renderconf.model.library import find_entries  # noqa: E402  (after the path is set)
from renderconf.running import runner  # noqa: E402
from renderconf.running.renderers import parse_renderer  # noqa: E402

ROOT = HERE.parent
MINIRAST = ROOT / "examples" / "renderers" / "build" / "minirast"
RENDERER_TOML = ROOT / "examples" / "renderers" / "renderer.toml"
#: issue goal for grading on this 2-core machine (benchmarks/grading.py measures it whole)
GOAL_PER_MIN = 15.0


def submissions(copies: int) -> dict[str, dict[str, object]]:
    """``copies`` targets, each the example renderer: name → adapter options."""
    if not MINIRAST.is_file():
        raise SystemExit(f"{MINIRAST}: not built; run make -C examples/renderers first")
    table = tomllib.loads(RENDERER_TOML.read_text(encoding="utf-8"))["renderers"]["minirast"]
    options = parse_renderer(table, file=RENDERER_TOML, key="renderers.minirast",
                             base_dir=RENDERER_TOML.parent)
    return {f"minirast-{i + 1}": dict(options) for i in range(copies)}


def measure(pool: str, cases: list, targets: dict[str, dict[str, object]]
            ) -> tuple[float, dict[str, float], int]:
    """One run of ``targets`` over ``cases`` in ``pool``: wall seconds, the summed
    shares, and the number of results."""
    kind, _, n = pool.partition(":")
    jobs, cluster = (int(n), None) if kind == "jobs" else (1, pool)
    with tempfile.TemporaryDirectory(prefix="renderconf-scale-") as tmp:
        options = runner.RunOptions(targets=list(targets), out=Path(tmp) / "run",
                                    target_options=targets, jobs=jobs, cluster=cluster,
                                    diagnose=False, argv=["benchmark"])
        start = time.perf_counter()
        the_run = runner.run(cases, options)
        wall = time.perf_counter() - start
    parts = {k: sum(r.seconds.get(k, 0.0) for r in the_run.results)
             for k in ("target", "reference", "compare")}
    return wall, parts, len(the_run.results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=4, help="submissions (default 4)")
    ap.add_argument("--pools", default="jobs:1,local:1,local:2",
                    help="comma-separated jobs:N or local:N (default jobs:1,local:1,local:2)")
    ap.add_argument("--cases", default="*", help="a case pattern (default: all)")
    args = ap.parse_args()
    cases = [e.case for e in find_entries([args.cases])]
    targets = submissions(args.copies)
    print(f"{args.copies} submissions × {len(cases)} cases, {os.cpu_count()} CPUs")
    first = None
    for pool in args.pools.split(","):
        load = os.getloadavg()[0]
        wall, parts, n = measure(pool, cases, targets)
        rate = args.copies / wall * 60.0
        first = first or rate
        shares = ", ".join(f"{k} {v:.1f} s" for k, v in parts.items())
        print(f"{pool:>9}: {wall:6.1f} s, {rate:5.1f} submissions/min "
              f"(×{rate / first:.2f}; {n} results; {shares}; load {load:.1f})")
    print(f"goal (grading, whole): ≥ {GOAL_PER_MIN:g} submissions/min on 2 cores")


if __name__ == "__main__":
    main()
