"""Benchmark of the reference pipeline: numbers to read, not a test (nothing is asserted).

(a) The case library: every ``cases/*/*.toml``, its expected frame with tolerances (the
    default: five sample positions and more) and the image alone, and the totals.
(b) A scale series: N random small triangles (``random_triangles``, size 0.02, seed 1,
    unlit, clip camera) at 512×512, each size in a fresh subprocess so that its peak RSS is
    its own: time, peak traced memory (tracemalloc sees NumPy's buffers), peak RSS, the
    fragments the rasterizer produced, and the time per (triangle + fragment) — constant
    when the cost grows linearly with both.

Goals (this 2-core machine), printed beside each measurement: on every library case the
reference at most 3× the moderngl target (Mesa llvmpipe), both its expected frame with
tolerances and its image alone (the worst case and the median are shown); 1M triangles with
tolerances in at most 15 s and 2 GB of peak RSS.

    python benchmarks/reference.py                      # library + 1k, 10k, 100k, 1M
    python benchmarks/reference.py --no-library --sizes 1000,100000
    python benchmarks/reference.py --no-tolerances      # the scale series without them
    python benchmarks/reference.py --profile            # cProfile of the largest size
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SIZES = (1_000, 10_000, 100_000, 1_000_000)
RATIO_GOAL = 3.0
SCALE_TARGET_N = 1_000_000
SCALE_TARGET_S = 15.0
SCALE_TARGET_BYTES = 2 * 1024**3
SIZE_PX = 512


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


# --------------------------------------------------------------------------------------
# (a) the library
# --------------------------------------------------------------------------------------

def best_of(fn: Callable[[], object], repeats: int) -> float:
    """The fastest of ``repeats`` timed calls (the least disturbed by other processes)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def render_case(case: Any, tolerances: bool) -> object:
    """The expected frame with the case's tolerance intervals and GL's coverage classes
    (what judging a target needs), or the reference's image alone."""
    from renderconf.expectation import expected_frame
    from renderconf.model.precision import GL
    from renderconf.reference_impl.pipeline import render

    if tolerances:
        return expected_frame(case, GL, case.tolerance.profile)
    return render(case, GL)


def llvmpipe_times(cases: list[Any], repeats: int) -> dict[str, float]:
    """Case id → the moderngl target's (Mesa llvmpipe here) render time, the fastest of
    ``repeats`` after one warm-up render, as its worker process measures it (the
    :class:`renderconf.running.runner.Outcome`'s seconds: the adapter's render alone)."""
    from renderconf.running import runner

    proc = runner.TargetProcess("moderngl")
    if not proc.ensure():
        print(f"  moderngl is not available here ({proc.why}): no ratios")
        return {}
    times: dict[str, float] = {}
    try:
        for case in cases:
            if proc.render(case).status != "ok":
                continue
            runs = [proc.render(case) for _ in range(repeats)]
            if all(r.status == "ok" for r in runs):
                times[case.id] = min(r.seconds for r in runs)
    finally:
        proc.close()
    return times


def ratio_line(name: str, ratios: list[float]) -> str:
    """The worst and the median per-case ratio against the goal."""
    worst = max(ratios)
    return (f"  {name:<28} worst {worst:5.2f}x, median {statistics.median(ratios):5.2f}x"
            f"   goal <= {RATIO_GOAL:g}x on every case: "
            f"{'met' if worst <= RATIO_GOAL else 'NOT met'}")


def bench_library(repeats: int = 3) -> None:
    """Render every library case with tolerances (the expected frame of the case's own
    profile, what judging a target needs) and without (the image, what the ``reference``
    target renders), best of ``repeats`` each, beside the moderngl target's time."""
    from renderconf.model.case import load_case

    files = sorted((ROOT / "cases").glob("*/*.toml"))
    if not files:
        print("no case files under cases/*/*.toml")
        return
    cases = [load_case(f) for f in files]
    gl = llvmpipe_times(cases, repeats)
    render_case(cases[0], tolerances=False)  # warm imports and caches
    rows: list[tuple[str, float, float, float | None]] = []
    for case in cases:
        rows.append((case.id, best_of(lambda c=case: render_case(c, True), repeats),
                     best_of(lambda c=case: render_case(c, False), repeats), gl.get(case.id)))
    width = max(len(r[0]) for r in rows)
    print(f"\n(a) library: {len(rows)} cases, best of {repeats} runs each; ratios to the "
          f"moderngl target (llvmpipe)\n")
    print(f"  {'case':<{width}}  {'tolerances':>10}  {'image':>8}  {'llvmpipe':>8}  "
          f"{'ratio tol.':>10}  {'ratio img':>9}")
    for cid, with_t, without_t, t_gl in sorted(rows, key=lambda r: -r[1] / (r[3] or 1e9)):
        ratios = (f"{with_t / t_gl:9.2f}x  {without_t / t_gl:8.2f}x" if t_gl else "")
        t_gl_ms = f"{t_gl * 1e3:6.1f}ms" if t_gl else f"{'-':>8}"
        print(f"  {cid:<{width}}  {with_t * 1e3:8.1f}ms  {without_t * 1e3:6.1f}ms  "
              f"{t_gl_ms}  {ratios}")
    print(f"\n  total with tolerances    {sum(r[1] for r in rows):7.2f} s")
    print(f"  total without tolerances {sum(r[2] for r in rows):7.2f} s")
    timed = [r for r in rows if r[3]]
    if timed:
        print(f"  llvmpipe total           {sum(r[3] or 0 for r in timed):7.2f} s "
              f"({len(timed)} cases it renders)\n")
        print(ratio_line("expected frame / llvmpipe", [r[1] / (r[3] or 1) for r in timed]))
        print(ratio_line("image / llvmpipe", [r[2] / (r[3] or 1) for r in timed]))


# --------------------------------------------------------------------------------------
# (b) the scale series
# --------------------------------------------------------------------------------------

def scale_case(count: int) -> Any:
    from renderconf.model.case import parse_case

    return parse_case({
        "case": {"id": f"bench.random_triangles.n{count}",
                 "title": f"{count} random small triangles", "stage": "rasterization",
                 "why": "Scale benchmark of the reference pipeline.", "checks": ["coverage"]},
        "output": {"width": SIZE_PX, "height": SIZE_PX},
        "camera": {"type": "clip"},
        "mesh": [{"generator": {"type": "random_triangles", "count": count, "size": 0.02,
                                "seed": 1}}],
    })


def worker(count: int, tolerances: bool, profile: bool) -> dict[str, Any]:
    """One size, in this (fresh) process: time, memory and the fragment count."""
    from renderconf.reference_impl import pipeline

    fragments = 0
    write = pipeline.write_fragments

    def counting_write(fb: Any, pixel: Any, *args: Any, **kwargs: Any) -> Any:
        nonlocal fragments
        fragments += len(pixel)
        return write(fb, pixel, *args, **kwargs)

    pipeline.write_fragments = counting_write  # observe only: count what reaches the writes
    case = scale_case(count)
    profiler = cProfile.Profile() if profile else None
    tracemalloc.start()
    t0 = time.perf_counter()
    if profiler is not None:
        profiler.enable()
    render_case(case, tolerances)
    if profiler is not None:
        profiler.disable()
    seconds = time.perf_counter() - t0
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    out: dict[str, Any] = {"count": count, "seconds": seconds, "traced_peak": traced_peak,
                           "rss_peak": rss_kib * 1024, "fragments": fragments}
    if profiler is not None:
        buf = io.StringIO()
        stats = pstats.Stats(profiler, stream=buf)
        stats.sort_stats("tottime").print_stats(18)
        stats.sort_stats("cumulative").print_stats(18)
        out["profile"] = buf.getvalue()
    return out


def run_worker(count: int, tolerances: bool, profile: bool) -> dict[str, Any]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(count),
           "--tolerances" if tolerances else "--no-tolerances"]
    if profile:
        cmd.append("--profile")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"worker for {count} triangles failed (exit {proc.returncode}):\n"
                         f"{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def mib(n: float) -> str:
    return f"{n / 1024**2:8.0f} MiB"


def bench_scale(sizes: list[int], tolerances: bool, profile: bool) -> None:
    print(f"\n(b) scale series: random_triangles size 0.02 at {SIZE_PX}×{SIZE_PX}, unlit, "
          f"tolerances {'on' if tolerances else 'off'}, one fresh process per size\n")
    print(f"  {'triangles':>10}  {'time':>8}  {'traced peak':>12}  {'RSS peak':>12}  "
          f"{'fragments':>11}  {'ns/(tri+frag)':>13}  {'marginal':>8}")
    results: list[dict[str, Any]] = []
    for n in sorted(sizes):
        r = run_worker(n, tolerances, profile and n == max(sizes))
        work = r["count"] + r["fragments"]
        per = r["seconds"] / work * 1e9
        marginal = ""
        if results:
            prev = results[-1]
            slope = (r["seconds"] - prev["seconds"]) / max(1, work - prev["work"])
            marginal = f"{slope * 1e9:8.1f}"
        r["work"] = work
        results.append(r)
        print(f"  {n:>10,}  {r['seconds']:7.2f}s  {mib(r['traced_peak']):>12}  "
              f"{mib(r['rss_peak']):>12}  {r['fragments']:>11,}  {per:13.1f}  {marginal:>8}",
              flush=True)
    print("\n  ns/(tri+frag): time / (triangles + fragments); marginal: the same between this "
          "size and the previous one\n  (constant when the cost is linear in both; the "
          "small sizes carry a fixed start-up cost)")
    for r in results:
        if r["count"] == SCALE_TARGET_N:
            print(f"\n  {SCALE_TARGET_N:,} triangles: time {r['seconds']:.2f} s, goal <= "
                  f"{SCALE_TARGET_S:g} s: {verdict(r['seconds'] <= SCALE_TARGET_S)}; "
                  f"RSS peak {r['rss_peak'] / 1024**3:.2f} GiB, goal <= 2 GiB: "
                  f"{verdict(r['rss_peak'] <= SCALE_TARGET_BYTES)}")
    for r in results:
        if "profile" in r:
            print(f"\n  profile of {r['count']:,} triangles (cProfile; it slows the run):\n")
            print(r["profile"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default=",".join(str(s) for s in DEFAULT_SIZES),
                   help="comma-separated triangle counts (default: %(default)s)")
    p.add_argument("--no-library", action="store_true", help="skip the library timings")
    p.add_argument("--tolerances", action=argparse.BooleanOptionalAction, default=True,
                   help="evaluate tolerance intervals in the scale series (default: on)")
    p.add_argument("--profile", action="store_true",
                   help="cProfile the largest size and print where the time goes")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.tolerances, args.profile)))
        return 0
    sizes = [int(s.replace("_", "")) for s in args.sizes.split(",") if s.strip()]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"renderconf reference benchmark — Python {sys.version.split()[0]}, "
          f"{os.cpu_count()} CPUs, load average {load}")
    if not args.no_library:
        bench_library()
    if sizes:
        bench_scale(sizes, args.tolerances, args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
