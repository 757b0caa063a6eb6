"""Benchmark: per-case time of the Mitsuba 3 exact target at 256×256.

Every library case the ``mitsuba`` target supports is rendered at 256×256 (the case with its
output resized; cameras whose aspect follows the output follow it) in this process: once cold
(Dr.Jit compiles its kernels then) and then ``--repeat`` times warm; the best warm time is
compared with the budget (50 ms with the LLVM variant) and printed with PASS or MISS.

    .venv/bin/python benchmarks/mitsuba.py [--size 256] [--repeat 5] [--budget-ms 50]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

# This file is named mitsuba.py: keep its folder off the path, or `import mitsuba` finds it.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

from renderconf.adapters import NotSupported  # noqa: E402
from renderconf.adapters.mitsuba import MitsubaExact  # noqa: E402
from renderconf.model.case import Case  # noqa: E402
from renderconf.model.library import load_library  # noqa: E402


def resized(case: Case, size: int) -> Case:
    return case.model_copy(update={"output": case.output.model_copy(
        update={"width": size, "height": size})})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--budget-ms", type=float, default=50.0)
    ap.add_argument("--variant", default=None, help="force scalar_rgb or llvm_ad_rgb")
    args = ap.parse_args(argv)
    adapter = MitsubaExact(variant=args.variant)
    ok, why = adapter.available()
    if not ok:
        print(f"mitsuba unavailable: {why}")
        return 1
    info = adapter.info()
    print(f"Mitsuba {info['mitsuba']}, Dr.Jit {info['drjit']}, variant {info['variant']}, "
          f"libLLVM {info['libllvm']}; {args.size}×{args.size}, best of {args.repeat} warm")
    print(f"{'case':48s} {'cold ms':>9s} {'warm ms':>9s}  verdict")
    misses = 0
    warm_times = []
    for case in load_library():
        if adapter.capabilities.why_not(case):
            continue
        big = resized(case, args.size)
        try:
            t0 = time.perf_counter()
            adapter.render(big)
            cold = time.perf_counter() - t0
        except NotSupported:
            continue
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            adapter.render(big)
            best = min(best, time.perf_counter() - t0)
        warm_times.append(best)
        verdict = "PASS" if best * 1e3 < args.budget_ms else "MISS"
        misses += verdict == "MISS"
        print(f"{case.id:48s} {cold * 1e3:9.1f} {best * 1e3:9.1f}  {verdict}")
    if warm_times:
        print(f"{len(warm_times)} cases, {misses} over {args.budget_ms:g} ms; warm median "
              f"{sorted(warm_times)[len(warm_times) // 2] * 1e3:.1f} ms, max "
              f"{max(warm_times) * 1e3:.1f} ms")
    adapter.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
