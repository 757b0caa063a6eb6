"""Benchmark of the perceptual metrics: numbers to read, not a test (nothing is asserted).

SSIM, CIEDE2000 ΔE and FLIP on a 512×512 sRGB pair (a smooth gradient with a few shapes,
the second image shifted, noisy and tinted), each on its own and together as
:func:`renderconf.judge.compare.perceptual` runs them (decoding and display conversion included,
its cache of recent results bypassed).
Times are the best and the median of ``--repeat`` runs after one warm-up: FLIP runs on
every core (OpenMP) and slows down by up to 3× when other processes compete for them, so
the best run is the cost of the metrics and the median shows the machine's load. Imports
are timed apart (colour-science's import is slow and happens once per process).

Target (issue 3): SSIM + ΔE + FLIP under 0.4 s together (judged on the best run of
:func:`~renderconf.judge.compare.perceptual`). PASS/MISS is printed, for information.
``--breakdown`` splits ΔE into its colour-science steps.

    python benchmarks/compare.py
    python benchmarks/compare.py --size 1024 --repeat 5 --breakdown
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

TARGET_S = 0.4


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, float]:
    """(best, median) seconds of ``repeat`` calls after a warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def fmt(t: tuple[float, float]) -> str:
    return f"{t[0]:.3f} s (median {t[1]:.3f})"


def make_pair(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Two sRGB-encoded H×W×3 images in [0, 1] that differ the way renderers do."""
    y, x = np.mgrid[0:size, 0:size] / size
    a = np.stack([x, y, 0.5 + 0.5 * np.sin(6 * x * y)], axis=-1)
    disc = (x - 0.5) ** 2 + (y - 0.45) ** 2 < 0.06
    a[disc] = (0.9, 0.3, 0.1)
    rng = np.random.default_rng(7)
    b = np.roll(a, 1, axis=1) * (1.0, 0.98, 1.02) + 0.01 * rng.standard_normal(a.shape)
    return np.clip(a, 0, 1), np.clip(b, 0, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--breakdown", action="store_true", help="ΔE step by step")
    args = ap.parse_args()

    t0 = time.perf_counter()
    from renderconf.judge import compare as C
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    colour = C.transfer.colour_science()
    t_colour = time.perf_counter() - t0
    t0 = time.perf_counter()
    import flip_evaluator  # noqa: F401
    from skimage.metrics import structural_similarity  # noqa: F401
    t_others = time.perf_counter() - t0

    a, b = make_pair(args.size)
    a_lin, b_lin = C.to_linear(a, "srgb"), C.to_linear(b, "srgb")
    n = args.repeat
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{args.size}×{args.size} RGB pair, best of {n} runs after a warm-up "
          f"({os.cpu_count()} CPUs, load average {load})")
    print(f"  imports: renderconf.judge.compare {t_import:.3f} s, colour-science {t_colour:.3f} s, "
          f"scikit-image + flip-evaluator {t_others:.3f} s (once per process)")
    t_ssim = timed(lambda: C.ssim(a, b), n)
    t_de = timed(lambda: C.deltae(a_lin, b_lin), n)
    t_flip = timed(lambda: C.flip(a, b), n)
    total = t_ssim[0] + t_de[0] + t_flip[0]
    t_all = timed(lambda: C._perceptual(a, b, "srgb"), n)  # uncached
    m, _ = C.perceptual(a, b, "srgb")
    print(f"  SSIM      {fmt(t_ssim)}   mean {m['ssim']['mean']:.4f}")
    print(f"  ΔE2000    {fmt(t_de)}   mean {m['deltae']['mean']:.3f}, "
          f"p95 {m['deltae']['p95']:.3f}, max {m['deltae']['max']:.3f}")
    print(f"  FLIP      {fmt(t_flip)}   mean {m['flip']['mean']:.4f}, "
          f"p99 {m['flip']['p99']:.4f}")
    print(f"  sum       {total:.3f} s (of the best runs)")
    ok = t_all[0] < TARGET_S
    print(f"  together  {fmt(t_all)}   perceptual(): decoding and display conversion "
          f"included; target < {TARGET_S} s: {'PASS' if ok else 'MISS'}")

    if args.breakdown:
        cs = colour.RGB_COLOURSPACES["sRGB"]
        both = np.stack([a_lin, b_lin])
        xyz = colour.RGB_to_XYZ(both, cs, apply_cctf_decoding=False)
        lab = colour.XYZ_to_Lab(xyz, cs.whitepoint)
        steps = {
            "RGB_to_XYZ (both images)": lambda: colour.RGB_to_XYZ(both, cs,
                                                                  apply_cctf_decoding=False),
            "XYZ_to_Lab (both images)": lambda: colour.XYZ_to_Lab(xyz, cs.whitepoint),
            "delta_E CIE 2000": lambda: colour.delta_E(lab[0], lab[1], method="CIE 2000"),
            "percentile + max": lambda: (np.percentile(lab[0, ..., 0], 95), lab.max()),
        }
        print("  ΔE2000 step by step:")
        for name, fn in steps.items():
            print(f"    {name:<26} {fmt(timed(fn, n))}")


if __name__ == "__main__":
    main()
