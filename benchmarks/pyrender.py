"""Benchmark of the pyrender target: numbers to read, not a test (nothing is asserted).

Per-case overhead of the adapter beyond pyrender's own draw time, for 128×128 cases, with
one GL context and renderer for the whole run (as in a real run):

- ``total``     — ``adapter.render(case)``, the case in and the Frame out;
- ``pyrender``  — inside ``OffscreenRenderer.render``: pyrender's own work (uploading the
  primitives, the forward pass, the readback, which this target replaces by a float one);
- ``overhead``  — ``total − pyrender``: resolving the case, checking what pyrender can
  express, building the pyrender scene, the uniforms, the frame.

Target (issue 4): overhead under 20 ms for a 128×128 case. PASS/MISS is printed.

    python benchmarks/pyrender.py                 # unlit quad, Phong sphere, PBR sphere
    python benchmarks/pyrender.py --repeat 200
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

# this file is named pyrender.py: its folder must not shadow the pyrender package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from renderconf.model.case import Case, parse_case  # noqa: E402

TARGET_MS = 20.0


def quad_case() -> Case:
    return parse_case({
        "case": {"id": "bench.pyrender.quad", "title": "unlit quad", "stage": "shading",
                 "why": "benchmark", "checks": ["color"]},
        "output": {"width": 128, "height": 128},
        "mesh": [{"positions": [[-0.9, -0.9, 0, 1], [0.9, -0.9, 0, 1], [0.9, 0.9, 0, 1],
                                [-0.9, 0.9, 0, 1]],
                  "colors": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]],
                  "indices": [[0, 1, 2], [0, 2, 3]]}],
    })


def sphere_case() -> Case:
    return parse_case({
        "case": {"id": "bench.pyrender.sphere", "title": "Phong sphere", "stage": "shading",
                 "why": "benchmark", "checks": ["color"]},
        "output": {"width": 128, "height": 128},
        "camera": {"type": "orthographic", "left": -1.2, "right": 1.2, "bottom": -1.2,
                   "top": 1.2, "near": 0.1, "far": 10.0, "eye": [0, 0, 3]},
        "materials": {"plastic": {"diffuse": [0.7, 0.2, 0.2], "specular": [0.5, 0.5, 0.5],
                                  "shininess": 32.0}},
        "light": [{"type": "directional", "direction": [-1, -1, -1]}],
        "shading": {"model": "phong"},
        "state": {"depth": {"test": True}},
        "mesh": [{"generator": {"type": "uv_sphere", "rings": 32, "segments": 64},
                  "material": "plastic"}],
    })


def measure(adapter: Any, case: Case, repeat: int) -> dict[str, float]:
    for _ in range(3):  # warm: programs compiled, framebuffers made
        adapter.render(case)
    total, inner = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        frame = adapter.render(case)
        total.append(time.perf_counter() - t0)
        inner.append(float(frame.meta["seconds_draw"]))
    over = [t - i for t, i in zip(total, inner, strict=True)]
    return {"total": statistics.median(total) * 1e3, "pyrender": statistics.median(inner) * 1e3,
            "overhead": statistics.median(over) * 1e3,
            "overhead_p90": sorted(over)[int(0.9 * (len(over) - 1))] * 1e3}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args(argv)
    from renderconf.adapters.pyrender_target import PyrenderAdapter, PyrenderPBRAdapter

    rows = [("pyrender", PyrenderAdapter, quad_case()),
            ("pyrender", PyrenderAdapter, sphere_case()),
            ("pyrender-pbr", PyrenderPBRAdapter, sphere_case())]
    adapters: dict[str, Any] = {}
    for name, cls, _ in rows:
        if name not in adapters:
            adapters[name] = cls()
            ok, why = adapters[name].available()
            if not ok:
                print(f"{name}: unavailable: {why}")
                return 1
    first = next(iter(adapters.values()))
    info = first.info()
    print(f"{info['GL_RENDERER']} | {info['GL_VERSION']} | pyrender {info['pyrender']} | "
          f"{info['platform']} | {args.repeat} renders each, medians")
    print(f"{'target':14s} {'case':26s} {'total ms':>9s} {'pyrender ms':>12s} "
          f"{'overhead ms':>12s} {'p90':>7s}")
    worst = 0.0
    for name, _, case in rows:
        m = measure(adapters[name], case, args.repeat)
        worst = max(worst, m["overhead"])
        verdict = "PASS" if m["overhead"] < TARGET_MS else "MISS"
        print(f"{name:14s} {case.id:26s} {m['total']:9.2f} {m['pyrender']:12.2f} "
              f"{m['overhead']:12.2f} {m['overhead_p90']:7.2f}  {verdict} (< {TARGET_MS:g} ms)")
    for adapter in adapters.values():
        adapter.close()
    print(f"overhead, worst median: {worst:.2f} ms: "
          f"{'PASS' if worst < TARGET_MS else 'MISS'} (target < {TARGET_MS:g} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
