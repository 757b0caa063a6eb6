"""Terse builders of case dicts for the reference-pipeline tests.

Everything here is plain data: a case is built as the dict a TOML file would parse to and
validated by :func:`renderconf.model.case.parse_case`, so the tests go through the same loader
as the library. Window coordinates follow GL: origin bottom-left, y up, pixel (i, j) covers
``[i, i+1] × [j, j+1]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from fractions import Fraction
from typing import Any

import numpy as np

from renderconf.model.case import Case, parse_case

Vec = Sequence[float]
WHITE = (1.0, 1.0, 1.0, 1.0)
BLACK = (0.0, 0.0, 0.0, 1.0)
#: additive blending of the source onto the destination: ``dst += src``
ADD: dict[str, Any] = {"enabled": True, "equation": "add", "src": "one", "dst": "one"}


def ndc(x: float, y: float, width: int, height: int) -> tuple[float, float]:
    """Window → NDC for the whole-output viewport: the inverse of ``(x_ndc + 1)·W/2``."""
    return 2.0 * x / width - 1.0, 2.0 * y / height - 1.0


def win_positions(points: Iterable[Vec], width: int, height: int, z: float = 0.0
                  ) -> list[list[float]]:
    """Clip-space positions (w = 1) of window-space points ``(x, y)`` or ``(x, y, z_ndc)``."""
    out = []
    for p in points:
        x, y = ndc(float(p[0]), float(p[1]), width, height)
        out.append([x, y, float(p[2]) if len(p) > 2 else z, 1.0])
    return out


def mesh(positions: Iterable[Vec], colors: Iterable[Vec] | None = None,
         indices: Iterable[Sequence[int]] | None = None, primitive: str = "triangles",
         color: Vec | None = None, **state: Any) -> dict[str, Any]:
    """One ``[[mesh]]`` table. ``color`` paints every vertex alike; keyword arguments go to
    the mesh's ``[mesh.state]``."""
    pos = [list(map(float, p)) for p in positions]
    m: dict[str, Any] = {"primitive": primitive, "positions": pos}
    if color is not None:
        m["colors"] = [list(color) for _ in pos]
    elif colors is not None:
        m["colors"] = [list(c) for c in colors]
    if indices is not None:
        m["indices"] = [list(map(int, t)) for t in indices]
    if state:
        m["state"] = state
    return m


def win_mesh(points: Iterable[Vec], width: int, height: int, *, z: float = 0.0,
             **kw: Any) -> dict[str, Any]:
    """A mesh whose vertices are given in window coordinates (clip camera, w = 1)."""
    return mesh(win_positions(points, width, height, z), **kw)


def make_case(*meshes: dict[str, Any], width: int = 8, height: int = 8,
              camera: dict[str, Any] | None = None, shading: dict[str, Any] | None = None,
              state: dict[str, Any] | None = None, output: dict[str, Any] | None = None,
              tolerance: dict[str, Any] | None = None, lights: list[dict[str, Any]] | None = None,
              materials: dict[str, Any] | None = None, stage: str = "rasterization",
              checks: Sequence[str] = ("coverage",)) -> Case:
    """A whole validated case around the given meshes."""
    data: dict[str, Any] = {
        "case": {"id": "test.generated", "title": "test", "stage": stage,
                 "why": "built by a test", "checks": list(checks)},
        "output": {"width": width, "height": height, **(output or {})},
        "camera": camera or {"type": "clip"},
        "mesh": list(meshes),
    }
    for key, value in (("shading", shading), ("state", state), ("tolerance", tolerance),
                       ("light", lights), ("materials", materials)):
        if value is not None:
            data[key] = value
    return parse_case(data)


def yup(a: np.ndarray) -> np.ndarray:
    """A frame array (row 0 at the top) re-indexed as ``a[j, i]`` with j counted from the
    bottom, as in GL window space."""
    return a[::-1]


def lit(frame_color: np.ndarray, channel: int = 0) -> set[tuple[int, int]]:
    """The window-space pixels (i, j) whose colour channel is non-zero."""
    j, i = np.nonzero(yup(frame_color)[..., channel] != 0)
    return {(int(a), int(b)) for a, b in zip(i, j, strict=True)}


# --------------------------------------------------------------------------------------
# An exact coverage oracle, written independently of reference_impl.raster
# --------------------------------------------------------------------------------------

#: A perturbation far below every distance that occurs in the small images the oracle is
#: used on (coordinates are multiples of 2^-9 pixel, images at most 64 pixels wide): a point
#: exactly on an edge is moved off it, a point off every edge stays on its side.
_EPS = Fraction(1, 2**30)


def snap_exact(v: Fraction, bits: int) -> Fraction:
    """Nearest point of the ``2^-bits`` grid, ties to even (Python's ``round``)."""
    scale = 2**bits
    return Fraction(round(v * scale), scale)


def _orient(a: tuple[Fraction, Fraction], b: tuple[Fraction, Fraction],
            p: tuple[Fraction, Fraction]) -> Fraction:
    return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])


def exact_coverage(tri: Sequence[tuple[Fraction, Fraction]], width: int, height: int,
                   bits: int = 8, tie_rule: str = "left-bottom") -> set[tuple[int, int]]:
    """The pixels (i, j) a triangle given in window coordinates covers, by brute force.

    Each coordinate is snapped to the ``2^-bits`` grid. The tie rule is taken literally
    from its name: with "left" edges in, a pixel centre on an edge belongs to the triangle
    when the triangle lies to the right of that edge (on its +x side), so the sample is
    moved right by ε and tested *strictly*; "right" moves it left. For horizontal edges
    only the second-order move decides: "bottom" edges in moves the sample up by ε², "top"
    moves it down. A point strictly inside has all three orientations of the same sign.
    """
    assert width <= 64 and height <= 64 and bits <= 8
    v = [(snap_exact(Fraction(x), bits), snap_exact(Fraction(y), bits)) for x, y in tri]
    dx = _EPS if tie_rule.startswith("left") else -_EPS
    dy = _EPS * _EPS if tie_rule.endswith("bottom") else -_EPS * _EPS
    if _orient(v[0], v[1], v[2]) == 0:
        return set()
    out = set()
    # only the pixels whose centres lie in the bounding box can be covered
    i0, i1 = max(0, math.floor(min(p[0] for p in v))), min(width, math.ceil(max(p[0] for p in v)))
    j0, j1 = max(0, math.floor(min(p[1] for p in v))), min(height, math.ceil(max(p[1] for p in v)))
    for j in range(j0, j1):
        for i in range(i0, i1):
            p = (Fraction(2 * i + 1, 2) + dx, Fraction(2 * j + 1, 2) + dy)
            s = [_orient(v[0], v[1], p), _orient(v[1], v[2], p), _orient(v[2], v[0], p)]
            if all(e > 0 for e in s) or all(e < 0 for e in s):
                out.add((i, j))
    return out


def exact_ndc(v: Fraction, size: int) -> float:
    """``2v/size − 1`` as a float, asserting that it is exact (so that the pipeline's
    viewport transform gives back exactly ``v``)."""
    x = 2 * v / size - 1
    f = float(x)
    assert Fraction(f) == x, f"{v} is not exactly representable in NDC"
    return f
