"""The test suite's wall time beside its goal: numbers to read, not a test.

Runs the suite as ``make test`` does (``pytest -n 2 --dist loadgroup``, here without ruff)
in a process of its own and prints its wall time beside the goal (≤ 8 min at ``-n 2`` on a
loaded machine), the machine's load average before and after, how many tests passed,
failed and were skipped, and the slowest tests (``--durations``). Load the machine first
to measure the goal's condition (e.g. ``stress --cpu 2`` or two ``yes > /dev/null``).

    python benchmarks/suite.py [--workers 2] [--slowest 15] [-- PYTEST ARGS]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GOAL_S = 8 * 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="pytest -n (default 2)")
    ap.add_argument("--slowest", type=int, default=15, help="tests listed by duration")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args()
    # the console script, as make test runs it: ``python -m pytest`` would put the checkout
    # on sys.path, where its egg-info (which lists every source file, tests/ too) is found
    # before the installed metadata, and the box then hides the test programs it runs
    command = [str(Path(sys.executable).with_name("pytest")), "-n", str(args.workers),
               "--dist", "loadgroup",
               "-q", "-rfE", "-p", "no:cacheprovider", f"--durations={args.slowest}",
               *args.pytest_args]
    before = os.getloadavg()
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = os.getloadavg()
    lines = done.stdout.splitlines()
    summary = next((line for line in reversed(lines) if re.search(r"\d+ (passed|failed)",
                                                                  line)), "no summary")
    slow = [line for line in lines if re.match(r"^\d+\.\d+s (call|setup|teardown) ", line)]
    print(f"test suite, pytest -n {args.workers} --dist loadgroup, on {os.cpu_count()} "
          f"cores, load average {before[0]:.2f} before and {after[0]:.2f} after")
    print(f"  wall          {wall:7.1f} s")
    print(f"  goal          {GOAL_S:7.1f} s  {'met' if wall <= GOAL_S else 'NOT met'} at this "
          f"load (the goal is for a loaded machine: both cores busy besides the suite)")
    print(f"  result        {summary.strip('= ')} (exit {done.returncode})")
    for line in (line for line in lines if line.startswith(("FAILED ", "ERROR "))):
        print(f"  {line}")
    for line in slow:
        print(f"    {line}")


if __name__ == "__main__":
    main()
