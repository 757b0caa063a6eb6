"""A full run: every library case on every target available here, as `renderconf run` does.

As the command does by default, the run diagnoses its failing results (``--no-diagnose``
leaves that out) and writes the HTML report (``--no-report``). Prints the wall time beside
the goal (docs/design.md §8.1: ≤ 30 s for all cases × all targets with ``--jobs 2`` on 2
cores), and where the time went, summed over the results (``Result.seconds``, whichever
process made them): the targets' own rendering and the judging. A result's ``compare`` is
the time it took to get its expected frames and judge against them, so the reference's
renders are inside the judging of the first result of each case and precision that asked
for them; its ``reference`` is the time that render took, the same number on every result
judged against it, so it is shown once per case and precision and is not added again.
Diagnosis (naming the mistakes the failing frames match: judging them again against
mistaken references) is shown on its own and counted as judging. What is left of the wall
time (starting targets, saving, the journal, results.json, the report) is the overhead,
whose goal is ≤ 20 % of the run. The machine's load average is printed beside it, and the
CPU time of the run's processes (the parts above are wall times, which include waiting for
a core on a busy machine) with how many times each target's worker was started (a target
started in both pool processes shows 2).

    python benchmarks/full_run.py [--jobs 2] [--targets a,b] [--cases 'shade.*']
                                  [--no-diagnose] [--no-report] [--warm]
"""

from __future__ import annotations

import argparse
import collections
import os
import resource
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

# this folder holds scripts named as packages are (pyrender.py, mitsuba.py): the targets'
# workers must import the packages, so the folder leaves the path they inherit
HERE = Path(__file__).parent.resolve()
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

from renderconf import adapters, reports  # noqa: E402  (after the path is set)
from renderconf.model.library import find_entries  # noqa: E402
from renderconf.running import runner  # noqa: E402

#: what `renderconf run` runs when no target is named: every built-in target but the opt-in
#: ones (the Blender targets, seconds a case); --targets names others
TARGETS = ",".join(adapters.default_targets())
GOAL_S = 30.0
GOAL_OVERHEAD = 0.20


def _cpu_s() -> float:
    """CPU seconds of this process and of the processes it has waited for (a run's pool
    processes, which wait for their targets' workers: theirs are in it too)."""
    own, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                      resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--targets", default=TARGETS, help=f"comma-separated (default {TARGETS})")
    ap.add_argument("--cases", default="*", help="a case pattern (default: all)")
    ap.add_argument("--report", action=argparse.BooleanOptionalAction, default=True,
                    help="write the HTML report, as the command does (default: on)")
    ap.add_argument("--diagnose", action=argparse.BooleanOptionalAction, default=True,
                    help="diagnose the failing results, as the command does (default: on)")
    ap.add_argument("--warm", action="store_true",
                    help="judge against an on-disk reference store (run --reference-cache) "
                         "filled by an untimed run first: a second run of the same cases")
    args = ap.parse_args()
    cases = [e.case for e in find_entries([args.cases])]
    with tempfile.TemporaryDirectory(prefix="renderconf-full-") as tmp:
        out = Path(tmp) / "run"
        store = Path(tmp) / "store" if args.warm else None
        options = runner.RunOptions(targets=args.targets.split(","), out=out, jobs=args.jobs,
                                    only_available=True, diagnose=args.diagnose, argv=["benchmark"],
                                    reference_store=store)
        if args.warm:
            runner.run(cases, replace(options, out=Path(tmp) / "prime"))
        load = os.getloadavg()[0]
        cpu0 = _cpu_s()
        start = time.perf_counter()
        the_run = runner.run(cases, options)
        run_s = time.perf_counter() - start
        cpu_s = _cpu_s() - cpu0
        starts = collections.Counter(log.name.rsplit("-", 3)[0]
                                     for log in (out / "logs").glob("*.log"))
        report_s = 0.0
        if args.report:
            t0 = time.perf_counter()
            reports.write_all(out, jobs=args.jobs)  # as `renderconf run --jobs` writes it
            report_s = time.perf_counter() - t0
    parts = {k: sum(r.seconds.get(k, 0.0) for r in the_run.results)
             for k in ("target", "compare")}
    # one render per case and precision: the results judged against it carry its time
    renders = {(r.case_id, r.seconds["reference"]) for r in the_run.results
               if "reference" in r.seconds}
    reference = sum(seconds for _, seconds in renders)
    targets = sorted({r.target for r in the_run.results})
    wall = run_s + report_s
    # the parts are summed over jobs running side by side: their share of the wall time
    # is their sum divided by the jobs
    busy = sum(parts.values()) / max(args.jobs, 1)
    diagnosis = the_run.meta.get("diagnosis") or {}
    diagnosis_s = float(diagnosis.get("seconds", 0.0))
    overhead = max(0.0, wall - busy - diagnosis_s) / wall if wall else 0.0
    print(f"{len(cases)} cases × {len(targets)} targets ({', '.join(targets)}), "
          f"--jobs {args.jobs}, load average {load:.2f} at the start"
          + (", references from a warm on-disk store" if args.warm else ""))
    print(f"  run           {run_s:7.1f} s" + (f"  + report {report_s:.1f} s" if args.report
                                                else ""))
    if args.diagnose:
        diagnosed = sum(1 for r in the_run.results if r.diagnosis)
        print(f"  {'':13} {diagnosis_s:7.1f} s of it diagnosis ({diagnosed} results named a "
              f"mistake, {diagnosis.get('findings', 0)} findings)")
    print(f"  goal          {GOAL_S:7.1f} s  {'met' if wall <= GOAL_S else 'NOT met'}")
    for k, v in parts.items():
        print(f"  {k:13} {v:7.1f} s summed over results")
    print(f"  {'':13} {reference:7.1f} s of it the reference's renders "
          f"({len(renders)}, one per case and precision: strict and weak together)")
    print(f"  overhead      {overhead:7.0%}  (goal ≤ {GOAL_OVERHEAD:.0%}: "
          f"{'met' if overhead <= GOAL_OVERHEAD else 'NOT met'})")
    print(f"  CPU           {cpu_s:7.1f} s  of the run's processes that were waited for (the "
          f"report's not counted): {cpu_s / (run_s * os.cpu_count()):.0%} of the "
          f"{os.cpu_count()} cores' time")
    print(f"  target starts {sum(starts.values()):7d}    "
          + ", ".join(f"{t} {n}" for t, n in sorted(starts.items())))
    for name, why in the_run.meta.get("unavailable_targets", {}).items():
        print(f"  not available here: {name} ({why})")


if __name__ == "__main__":
    main()
