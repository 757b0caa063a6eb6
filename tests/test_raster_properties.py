"""Property-based tests of the rasterizer's invariants: meshes with shared edges cover each
pixel exactly once, coverage does not depend on where a triangle's vertex list starts nor
(with culling off) on its winding, slivers stay in their bounding box, degenerate triangles
draw nothing."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from casebuild import ADD, WHITE, exact_coverage, exact_ndc, make_case, mesh, yup
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from oracle import expected_of, image_of

from renderconf.model.frame import MAY, MUST
from renderconf.model.precision import Precision

SIZE = 16
GRID = 256  # vertices on the 1/256 grid: snapping leaves them where they are
Tri = tuple[tuple[Fraction, Fraction], ...]


def counts(tris: list[Tri], size: int = SIZE) -> np.ndarray:
    """Fragments per window pixel (y up): additive blending of 1.0, no HDR clamp."""
    pos = [[exact_ndc(x, size), exact_ndc(y, size), 0.0, 1.0] for t in tris for x, y in t]
    c = make_case(mesh(pos, color=WHITE, blend=ADD), width=size, height=size,
                  shading={"hdr": "none"})
    return yup(image_of(c).color)[..., 0]


def q(v: float, grid: int = GRID) -> Fraction:
    return Fraction(round(v * grid), grid)


#: a coarse grid (half pixels: many pixel centres exactly on shared edges) or a fine one
grids = st.sampled_from([2, GRID])


def orient(t: Tri) -> Fraction:
    (ax, ay), (bx, by), (cx, cy) = t
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def check_each_pixel_once(tris: list[Tri]) -> None:
    got = counts(tris)
    union: set[tuple[int, int]] = set()
    for t in tris:
        union |= exact_coverage(t, SIZE, SIZE)
    assume(union)  # a mesh that covers no pixel centre at all says nothing
    assert got.max() == 1.0
    j, i = np.nonzero(got)
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == union
    assert got.sum() == len(union)


@settings(max_examples=25, deadline=None)
@given(cx=st.floats(5, 11), cy=st.floats(5, 11), start=st.floats(0, 2 * math.pi),
       weights=st.lists(st.floats(1.0, 1.8), min_size=3, max_size=9),
       radii=st.lists(st.floats(2.0, 4.9), min_size=9, max_size=9), grid=grids)
def test_fan_covers_each_pixel_once(cx: float, cy: float, start: float, weights: list[float],
                                    radii: list[float], grid: int) -> None:
    # a proper fan: the angular gaps are 2π·w_k/Σw, each below π (with n ≥ 3 and w in
    # [1, 1.8] the largest is at most 2π·1.8/3.8 ≈ 0.95π), so every triangle is CCW
    gaps = 2 * math.pi * np.asarray(weights) / sum(weights)
    angles = (start + np.concatenate([[0.0], np.cumsum(gaps[:-1])])).tolist()
    centre = (q(cx, grid), q(cy, grid))
    rim = [(q(cx + r * math.cos(a), grid), q(cy + r * math.sin(a), grid))
           for a, r in zip(angles, radii, strict=False)]
    tris = [(centre, rim[k], rim[(k + 1) % len(rim)]) for k in range(len(rim))]
    assume(all(orient(t) > 0 for t in tris))  # rounding to the grid kept every one CCW
    check_each_pixel_once(tris)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 4), jitter=st.lists(st.floats(-0.24, 0.24), min_size=50, max_size=50),
       flip=st.booleans())
def test_jittered_grid_covers_each_pixel_once(n: int, jitter: list[float], flip: bool) -> None:
    cell = (SIZE - 2) / n
    pts = {}
    k = 0
    for b in range(n + 1):
        for a in range(n + 1):
            x, y = 1 + a * cell, 1 + b * cell
            if 0 < a < n:
                x += jitter[k % 50] * cell
            if 0 < b < n:
                y += jitter[(k + 25) % 50] * cell
            k += 1
            pts[a, b] = (q(x), q(y))
    tris: list[Tri] = []
    for b in range(n):
        for a in range(n):
            p00, p10, p11, p01 = pts[a, b], pts[a + 1, b], pts[a + 1, b + 1], pts[a, b + 1]
            if flip:  # the other diagonal
                tris += [(p00, p10, p01), (p10, p11, p01)]
            else:
                tris += [(p00, p10, p11), (p00, p11, p01)]
    check_each_pixel_once(tris)


@settings(max_examples=30, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(0, SIZE), st.floats(0, SIZE)), min_size=4, max_size=4),
       diagonal=st.booleans(), grid=grids)
def test_convex_quad_covers_each_pixel_once(pts: list[tuple[float, float]],
                                            diagonal: bool, grid: int) -> None:
    p = [(q(x, grid), q(y, grid)) for x, y in pts]
    mx = sum(x for x, _ in p) / 4
    my = sum(y for _, y in p) / 4
    p.sort(key=lambda v: math.atan2(v[1] - my, v[0] - mx))
    turns = [(p[(k + 1) % 4][0] - p[k][0]) * (p[(k + 2) % 4][1] - p[k][1])
             - (p[(k + 1) % 4][1] - p[k][1]) * (p[(k + 2) % 4][0] - p[k][0]) for k in range(4)]
    assume(all(t > 0 for t in turns))  # strictly convex, CCW
    a, b, c, d = p if not diagonal else p[1:] + p[:1]
    check_each_pixel_once([(a, b, c), (a, c, d)])


def frame_of(tri: list[tuple[float, float]], target: Precision | None = None):
    pos = [[2 * x / SIZE - 1, 2 * y / SIZE - 1, 0.0, 1.0] for x, y in tri]
    c = make_case(mesh(pos, color=WHITE), width=SIZE, height=SIZE)
    return expected_of(c, target=target, tolerances=False)


window_point = st.tuples(st.floats(0, SIZE), st.floats(0, SIZE))


@settings(max_examples=40, deadline=None)
@given(tri=st.lists(window_point, min_size=3, max_size=3))
def test_coverage_invariant_under_vertex_rotation(tri: list[tuple[float, float]]) -> None:
    for target in (None, Precision(subpixel_bits=None, tie_rule=None)):
        base = frame_of(tri, target)
        for rotated in (tri[1:] + tri[:1], tri[2:] + tri[:2]):
            f = frame_of(rotated, target)
            np.testing.assert_array_equal(f.color, base.color)
            np.testing.assert_array_equal(f.coverage, base.coverage)


@settings(max_examples=40, deadline=None)
@given(tri=st.lists(window_point, min_size=3, max_size=3))
def test_coverage_invariant_under_winding_reversal(tri: list[tuple[float, float]]) -> None:
    base = frame_of(tri)
    rev = frame_of([tri[0], tri[2], tri[1]])
    np.testing.assert_array_equal(rev.color, base.color)


@settings(max_examples=40, deadline=None)
@given(tri=st.lists(window_point, min_size=3, max_size=3))
def test_coverage_classes_invariant_under_winding_reversal(tri: list[tuple[float, float]]
                                                           ) -> None:
    """Whether a pixel *may* differ on a target is a property of the triangle, not of the
    order its vertices are listed in (culling off)."""
    base = frame_of(tri)
    rev = frame_of([tri[0], tri[2], tri[1]])
    np.testing.assert_array_equal(rev.coverage, base.coverage)


@settings(max_examples=60, deadline=None)
@given(a=window_point, b=window_point, t=st.floats(-0.5, 1.5),
       offset=st.floats(-1e-2, 1e-2))
def test_slivers_stay_in_their_bounding_box(a: tuple[float, float], b: tuple[float, float],
                                           t: float, offset: float) -> None:
    d = np.subtract(b, a)
    n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-12)
    c = np.add(a, t * d) + offset * n
    tri = [a, b, (float(c[0]), float(c[1]))]
    xs, ys = [p[0] for p in tri], [p[1] for p in tri]
    for target in (None, Precision(subpixel_bits=None, tie_rule=None)):
        f = frame_of(tri, target)
        cov = yup(f.coverage)
        drawn = yup(f.color)[..., 0] > 0
        j, i = np.mgrid[0:SIZE, 0:SIZE]
        # snapping moves a vertex by at most half a 2^-8 step
        slack = 2.0**-9
        inside = ((i + 0.5 >= min(xs) - slack) & (i + 0.5 <= max(xs) + slack)
                  & (j + 0.5 >= min(ys) - slack) & (j + 0.5 <= max(ys) + slack))
        assert not np.any(drawn & ~inside)
        assert not np.any((cov == MUST) & ~inside)
        near = ((i + 0.5 >= min(xs) - 1) & (i + 0.5 <= max(xs) + 1)
                & (j + 0.5 >= min(ys) - 1) & (j + 0.5 <= max(ys) + 1))
        assert not np.any((cov == MAY) & ~near)


grid_coord = st.integers(0, SIZE * 128).map(lambda k: k / 128)


@settings(max_examples=40, deadline=None)
@given(a=st.tuples(grid_coord, grid_coord), b=st.tuples(grid_coord, grid_coord),
       kind=st.sampled_from(["midpoint", "repeat_a", "repeat_b", "all_same", "beyond"]))
def test_degenerate_triangles_draw_nothing(a: tuple[float, float], b: tuple[float, float],
                                           kind: str) -> None:
    # coordinates on the 1/128 grid: the midpoint (1/256 grid) and the point a + 2(b − a)
    # are exactly collinear after snapping too
    mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    beyond = (2 * b[0] - a[0], 2 * b[1] - a[1])
    tri = {"midpoint": [a, mid, b], "repeat_a": [a, a, b], "repeat_b": [a, b, b],
           "all_same": [a, a, a], "beyond": [a, b, beyond]}[kind]
    f = frame_of(tri)
    assert not np.any(f.color[..., :3])
    assert not np.any(f.coverage == MUST)
