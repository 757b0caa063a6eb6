"""Stage 3, rasterization and interpolation: edge functions and tie rules, an exact
brute-force oracle (``casebuild.exact_coverage``: Fraction arithmetic, a per-pixel loop, the
tie rule read from its name) against the rendered image, lines by the diamond-exit rule,
points, and perspective-correct / screen-linear / flat interpolation against analytic
values. The coverage classes a target is judged by are tested in ``test_expectation.py``."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from casebuild import (
    ADD,
    WHITE,
    exact_coverage,
    exact_ndc,
    lit,
    make_case,
    mesh,
    win_mesh,
    yup,
)
from hypothesis import example, given, settings
from hypothesis import strategies as st
from oracle import expected_of, image_of

from renderconf.model.frame import MUST, MUST_NOT
from renderconf.model.precision import TIE_RULES, Precision
from renderconf.reference_impl import raster

# --------------------------------------------------------------------------------------
# Unit checks
# --------------------------------------------------------------------------------------


def test_edge_function_sign_and_value() -> None:
    # a → b along +x; p one unit above: E = (1)(1) − (0)(0) = 1 > 0 (p left of a → b)
    assert raster.edge_function(0, 0, 1, 0, 0, 1) == 1
    assert raster.edge_function(0, 0, 1, 0, 0, -1) == -1
    assert raster.edge_function(0, 0, 1, 0, 5, 0) == 0  # on the line
    # twice the signed area of (a, b, p): (0,0), (4,0), (0,3) → 12
    assert raster.edge_function(0, 0, 4, 0, 0, 3) == 12


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.integers(-(1 << 30), 1 << 30)] * 6), min_size=1,
                max_size=8),
       st.lists(st.tuples(st.integers(0, 7), st.integers(-(1 << 30), 1 << 30),
                          st.integers(-(1 << 30), 1 << 30)), min_size=1, max_size=20))
def test_edge_forms_give_the_edge_functions(tris: list[tuple[int, ...]],
                                            at: list[tuple[int, int, int]]) -> None:
    # E(p) = (b_x − a_x)(p_y − a_y) − (b_y − a_y)(p_x − a_x), taken from its definition
    # with Python integers, for each edge a → b of EDGES: the affine form is that value
    fixed = np.array(tris, dtype=np.int64).reshape(-1, 3, 2)
    prim = np.array([i % len(fixed) for i, _, _ in at])
    cx, cy = np.array([x for _, x, _ in at]), np.array([y for _, _, y in at])
    got = raster.edge_values_of(raster.edge_forms(fixed), prim, cx, cy)
    for e, (a, b) in enumerate(raster.EDGES):
        for n, (t, x, y) in enumerate(zip(prim.tolist(), cx.tolist(), cy.tolist(),
                                          strict=True)):
            (ax, ay), (bx, by) = fixed[t, a].tolist(), fixed[t, b].tolist()
            assert got[e][n] == (bx - ax) * (y - ay) - (by - ay) * (x - ax)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*[st.integers(-(1 << 20), 1 << 20)] * 6), min_size=1,
                max_size=4),
       st.lists(st.tuples(st.integers(0, 3), st.integers(-600, 600), st.integers(-600, 600)),
                min_size=1, max_size=12),
       st.integers(0, 8))
def test_centre_edge_forms_take_pixel_indices(tris: list[tuple[int, ...]],
                                              at: list[tuple[int, int, int]],
                                              bits: int) -> None:
    # pixel (i, j) has its centre at ((2i + 1)·2^b, (2j + 1)·2^b) fixed units
    fixed = np.array(tris, dtype=np.int64).reshape(-1, 3, 2)
    prim = np.array([t % len(fixed) for t, _, _ in at])
    i, j = np.array([x for _, x, _ in at]), np.array([y for _, _, y in at])
    got = raster.edge_values_of(raster.centre_edge_forms(fixed, bits), prim, i, j)
    for e, (a, b) in enumerate(raster.EDGES):
        for n, (t, x, y) in enumerate(zip(prim.tolist(), i.tolist(), j.tolist(),
                                          strict=True)):
            (ax, ay), (bx, by) = fixed[t, a].tolist(), fixed[t, b].tolist()
            cx, cy = (2 * x + 1) << bits, (2 * y + 1) << bits
            assert got[e][n] == (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(*[st.integers(-40, 300)] * 6), min_size=1, max_size=6),
       st.sampled_from(sorted(TIE_RULES)), st.integers(0, 3))
# edges along a row and a column of centres (odd coordinates at 0 bits), both windings:
# the tie rule alone decides those centres
@example([(1, 1, 21, 1, 1, 15)], "left-bottom", 0)
@example([(1, 15, 21, 15, 1, 1)], "right-top", 0)
@example([(1, 1, 1, 15, 21, 1)], "left-top", 0)
def test_row_spans_hold_exactly_the_centres_inside(tris: list[tuple[int, ...]], rule: str,
                                                   bits: int) -> None:
    # vertices on a coarse fixed grid, so that many pixel centres lie exactly on edges and
    # many edges run along rows or columns: every fragment the spans give, in order, is
    # the one the per-pixel test over the triangle's whole box gives (orient·E − bias
    # ≥ 0 on the edge functions from their definition, the tie rule's bias), with λ = E / A₂
    fixed = (np.array(tris, dtype=np.int64) << bits).reshape(-1, 3, 2)
    area2 = raster.edge_function(*(fixed[:, k, c] for k in (0, 1) for c in (0, 1)),
                                 fixed[:, 2, 0], fixed[:, 2, 1])
    setup = raster.setup_triangles(fixed, area2, bits)
    size = 24
    got = [(int(t), int(x), int(y), *map(float, bary)) for f in
           raster.triangle_fragment_chunks(setup, size, size, bits, rule)
           for t, x, y, bary in zip(f.prim, f.x, f.y, f.bary, strict=True)]
    bias = raster.tie_bias(fixed, setup.orient, rule)
    want = []
    for t in np.flatnonzero(area2 != 0).tolist():
        for y in range(size):
            for x in range(size):
                cx, cy = (2 * x + 1) << bits, (2 * y + 1) << bits
                values = [int(raster.edge_function(*fixed[t, a], *fixed[t, b], cx, cy))
                          for a, b in raster.EDGES]
                if all(int(setup.orient[t]) * v - int(bias[t, e]) >= 0
                       for e, v in enumerate(values)):
                    want.append((t, x, y, *(v / int(area2[t]) for v in values)))
    assert got == want


def test_expand_lists_each_box_row_major() -> None:
    # boxes (primitive, i0, j0, w, h): every pixel of each box, box after box, rows
    # bottom to top and each row left to right
    boxes = [(7, 2, 5, 3, 2), (9, 0, 0, 1, 1), (4, 10, 1, 2, 3)]
    want = [(p, i0 + i, j0 + j) for p, i0, j0, w, h in boxes
            for j in range(h) for i in range(w)]
    ids, i0, j0, w, h = (np.array(c) for c in zip(*boxes, strict=True))
    got = raster._expand(ids, i0, j0, w, h)
    assert list(zip(*(g.tolist() for g in got), strict=True)) == want


@pytest.mark.parametrize(("rule", "expected"), [
    # edges: 0 = v1→v2 (the hypotenuse, a right/top edge), 1 = v2→v0 (x = 0, a left
    # edge), 2 = v0→v1 (y = 0, a bottom edge); 0 means "a centre on it is in"
    ("left-bottom", [1, 0, 0]),
    ("left-top", [1, 0, 1]),
    ("right-bottom", [0, 1, 0]),
    ("right-top", [0, 1, 1]),
])
def test_tie_bias_per_edge(rule: str, expected: list[int]) -> None:
    ccw = np.array([[[0, 0], [4, 0], [0, 4]]])
    np.testing.assert_array_equal(raster.tie_bias(ccw, np.array([1]), rule)[0], expected)
    # the same triangle listed clockwise (v1 ↔ v2): the edges are the same lines, so the
    # decisions follow the lines: edge 0 = v1→v2 is now the hypotenuse reversed, edge 1 the
    # bottom edge and edge 2 the left edge
    cw = np.array([[[0, 0], [0, 4], [4, 0]]])
    got = raster.tie_bias(cw, np.array([-1]), rule)[0]
    np.testing.assert_array_equal(got, [expected[0], expected[2], expected[1]])


def test_snap_rounds_to_nearest_even() -> None:
    # x·256 = 0.5 → 0, 1.5 → 2, 2.5 → 2 (ties to even); fixed units are twice the grid
    xs = np.array([0.5, 1.5, 2.5, 3.4]) / 256
    np.testing.assert_array_equal(raster.snap(xs, 8), [0, 4, 4, 6])
    assert raster.pixel_centre_fixed(np.array([0, 3]), 8).tolist() == [256, 7 * 256]
    # bits = 0: the grid is whole pixels; 2.5 → 2, 3.5 → 4
    np.testing.assert_array_equal(raster.snap(np.array([2.5, 3.5]), 0), [4, 8])


# --------------------------------------------------------------------------------------
# The brute-force oracle
# --------------------------------------------------------------------------------------

SIZE = 8
# window coordinates on coarse grids (many centres exactly on edges, many exact snapping
# ties for 0 and 4 subpixel bits) and on a fine one
coarse = st.integers(0, 4 * SIZE).map(lambda k: Fraction(k, 4))
medium = st.integers(0, 64 * SIZE).map(lambda k: Fraction(k, 64))
fine = st.integers(0, 1024 * SIZE).map(lambda k: Fraction(k, 1024))
coordinate = st.one_of(coarse, medium, fine)
point = st.tuples(coordinate, coordinate)
triangle = st.tuples(point, point, point)


def render_triangles(tris: list[tuple], bits: int, rule: str, size: int = SIZE
                     ) -> np.ndarray:
    """Counts per window pixel (y up) of the fragments of ``tris``, additive 1 each."""
    positions = [[exact_ndc(x, size), exact_ndc(y, size), 0.0, 1.0] for t in tris for x, y in t]
    c = make_case(mesh(positions, color=WHITE, blend=ADD), width=size, height=size,
                  shading={"hdr": "none"})
    f = expected_of(c, Precision(subpixel_bits=bits, tie_rule=rule), tolerances=False)
    return yup(f.color)[..., 0]


@pytest.mark.parametrize("bits", [0, 4, 8])
@pytest.mark.parametrize("rule", sorted(TIE_RULES))
@settings(max_examples=30, deadline=None)
@given(t=triangle)
def test_coverage_matches_exact_oracle(t: tuple, bits: int, rule: str) -> None:
    got = render_triangles([t], bits, rule)
    j, i = np.nonzero(got)
    assert {(int(a), int(b)) for a, b in zip(i, j, strict=True)} == \
        exact_coverage(t, SIZE, SIZE, bits, rule)
    assert got.max(initial=0) <= 1


@pytest.mark.parametrize(("rule", "expected_count"), [("left-bottom", 15), ("right-top", 10)])
def test_vertices_on_pixel_centres(rule: str, expected_count: int) -> None:
    # (1.5, 1.5), (6.5, 1.5), (1.5, 6.5): the bottom edge runs through the centres of row 1,
    # the left edge through column 1, the hypotenuse x + y = 8 through centres with
    # i + j = 7. left-bottom: i, j ≥ 1 and i + j ≤ 6 → 5+4+3+2+1 = 15 pixels.
    # right-top: bottom and left out, hypotenuse (a right edge) in: i, j ≥ 2, i + j ≤ 7 →
    # 4+3+2+1 = 10.
    t = ((Fraction(3, 2), Fraction(3, 2)), (Fraction(13, 2), Fraction(3, 2)),
         (Fraction(3, 2), Fraction(13, 2)))
    got = render_triangles([t], 8, rule)
    if rule == "left-bottom":
        expected = {(i, j) for i in range(1, 6) for j in range(1, 6) if i + j <= 6}
    else:
        expected = {(i, j) for i in range(2, 7) for j in range(2, 7) if i + j <= 7}
    assert len(expected) == expected_count
    j, i = np.nonzero(got)
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == expected


@pytest.mark.parametrize("t", [
    [(1, 1), (5, 5), (3, 3)],  # collinear
    [(1, 1), (1, 1), (6, 2)],  # two equal vertices
    [(2, 2), (2, 2), (2, 2)],
    [(0.5, 0.5), (7.5, 0.5), (4.5, 0.5)],  # along a row of centres
])
def test_zero_area_triangles_draw_nothing(t: list[tuple[float, float]]) -> None:
    f = expected_of(make_case(win_mesh(t, 8, 8, color=WHITE), width=8, height=8))
    assert not np.any(f.color[..., :3])
    assert f.coverage is not None and not np.any(f.coverage == MUST)


# --------------------------------------------------------------------------------------
# Lines and points
# --------------------------------------------------------------------------------------

def render_prims(points: list[tuple[float, float]], primitive: str, size: int = 16,
                 **state: object):
    c = make_case(win_mesh(points, size, size, primitive=primitive, color=WHITE, **state),
                  width=size, height=size)
    return expected_of(c, tolerances=False)


@pytest.mark.parametrize(("a", "b", "expected"), [
    # diamond exit (GL 4.6 §14.5.1): a pixel is drawn when the segment, both end points
    # moved by −(ε, ε²), meets its diamond |x − xc| + |y − yc| < ½ and its moved end point
    # does not lie in it.
    # Horizontal at the row centre y = 3.5 from x = 2.0 to x = 6.0: the start lies on the
    # shared corner of the diamonds of pixels 1 and 2, and moved left by ε inside pixel 1's;
    # the end, moved likewise, inside pixel 5's. Pixels 1..4 of row 3 (Mesa's llvmpipe draws
    # 2..5: the first and last pixel are the implementation's latitude).
    ((2.0, 3.5), (6.0, 3.5), {(i, 3) for i in range(1, 5)}),
    # the same from centre to centre, 2.5 → 6.5: the start's diamond is left (drawn), the
    # end's is not: 2..5
    ((2.5, 3.5), (6.5, 3.5), {(i, 3) for i in range(2, 6)}),
    # vertical at the column centre x = 3.5, y = 2.0 → 6.0: moved left by ε, the start
    # and the end leave every diamond: rows 2..5
    ((3.5, 2.0), (3.5, 6.0), {(3, j) for j in range(2, 6)}),
    # 45° from (2.5, 2.5) to (6.5, 6.5) through the centres: (2,2)..(5,5)
    ((2.5, 2.5), (6.5, 6.5), {(k, k) for k in range(2, 6)}),
    # 45° through the pixel corners (2, 2) → (6, 6): the segment crosses the diamonds of
    # (2,2)..(5,5) through their centres and only touches the others at corners
    ((2.0, 2.0), (6.0, 6.0), {(k, k) for k in range(2, 6)}),
])
def test_lines_diamond_exit(a: tuple[float, float], b: tuple[float, float],
                            expected: set[tuple[int, int]]) -> None:
    f = render_prims([a, b], "lines")
    assert lit(f.color) == expected
    cov = yup(f.coverage)
    # between the first and the last pixel (along x: these lines are x-major or vertical)
    # the run is certain, and nothing far off the line is drawn
    axis = 0 if a[0] != b[0] else 1
    first, last = min(p[axis] for p in expected), max(p[axis] for p in expected)
    inner = {p for p in expected if first < p[axis] < last}
    assert inner and all(cov[j, i] == MUST for i, j in inner)
    assert cov[12, 12] == MUST_NOT


@pytest.mark.parametrize(("size", "at", "expected"), [
    (1.0, (4.3, 4.7), {(4, 4)}),
    (1.0, (8.5, 4.5), {(8, 4)}),
    # odd size s: the s×s pixels centred on (⌊x⌋, ⌊y⌋)
    (3.0, (8.5, 8.5), {(i, j) for i in range(7, 10) for j in range(7, 10)}),
    (3.0, (8.2, 8.9), {(i, j) for i in range(7, 10) for j in range(7, 10)}),
])
def test_points(size: float, at: tuple[float, float], expected: set[tuple[int, int]]) -> None:
    f = render_prims([at], "points", point_size=size)
    assert lit(f.color) == expected
    assert len(expected) == round(size) ** 2


# --------------------------------------------------------------------------------------
# Interpolation
# --------------------------------------------------------------------------------------

# A quad tilted away from the camera: the plane z = −2 − y through (±1, −1, −1) and
# (±1, 1, −3). gluPerspective(90°, 1) with the eye at the origin looking −z.
QUAD = [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, -3.0], [-1.0, 1.0, -3.0]]


def affine_colour(p: np.ndarray) -> np.ndarray:
    """The colour as an affine function of the object-space position (so that the two
    triangles of the quad interpolate one and the same function)."""
    x, y = p[..., 0], p[..., 1]
    return np.stack([(x + 1) / 2, (y + 1) / 2, (x + y + 2) / 4], axis=-1)


def quad_case(size: int, interpolation: str):
    cols = [[*affine_colour(np.array(v)).tolist(), 1.0] for v in QUAD]
    cam = {"type": "perspective", "fovy_deg": 90.0, "near": 0.5, "far": 10.0}
    return make_case(mesh(QUAD, colors=cols, indices=[[0, 1, 2], [0, 2, 3]]),
                     width=size, height=size, camera=cam, output={"clear_color": [0, 0, 0, 0]},
                     shading={"interpolation": interpolation}, stage="interpolation")


def test_perspective_correct_matches_ray_plane_intersection() -> None:
    size = 24
    f = expected_of(quad_case(size, "smooth"), tolerances=False)
    img = yup(f.color)
    j, i = np.nonzero(img[..., 3] > 0)
    assert len(i) > 100
    # the pixel-centre ray s·(x_n, y_n, −1) (tan 45° = 1) meets z = −2 − y where
    # −s = −2 − s·y_n, i.e. s = 2 / (1 − y_n)
    xn = (i + 0.5) / size * 2 - 1
    yn = (j + 0.5) / size * 2 - 1
    s = 2.0 / (1.0 - yn)
    hit = np.stack([xn * s, yn * s, -s], axis=-1)
    expected = affine_colour(hit)
    np.testing.assert_allclose(img[j, i, :3], expected, atol=2e-3)
    # the test tells the two apart: screen-linear interpolation differs by much more
    affine = screen_linear(i, j, size)
    assert np.abs(affine - expected).max() > 0.05


def screen_linear(i: np.ndarray, j: np.ndarray, size: int) -> np.ndarray:
    """Colour interpolated linearly in window space over whichever of the two triangles
    holds the pixel centre."""
    win = []
    for x, y, z in QUAD:
        win.append(((x / -z + 1) * size / 2, (y / -z + 1) * size / 2))
    win_a = np.array(win)
    cols = affine_colour(np.array(QUAD))
    p = np.stack([i + 0.5, j + 0.5], axis=-1)
    out = np.full((len(i), 3), np.nan)
    for tri in ([0, 1, 2], [0, 2, 3]):
        a, b, c = win_a[tri]
        m = np.array([b - a, c - a]).T
        lam = np.linalg.solve(m, (p - a).T).T  # p = a + λ1(b − a) + λ2(c − a)
        l0 = 1 - lam.sum(axis=1)
        inside = (lam >= -1e-9).all(axis=1) & (l0 >= -1e-9)
        val = l0[:, None] * cols[tri[0]] + lam[:, :1] * cols[tri[1]] + lam[:, 1:] * cols[tri[2]]
        out[inside] = val[inside]
    return out


def test_noperspective_is_screen_linear() -> None:
    size = 24
    img = yup(image_of(quad_case(size, "noperspective")).color)
    j, i = np.nonzero(img[..., 3] > 0)
    expected = screen_linear(i, j, size)
    ok = ~np.isnan(expected[:, 0])
    assert ok.sum() > 0.95 * len(i)
    np.testing.assert_allclose(img[j, i, :3][ok], expected[ok], atol=2e-3)


def test_flat_uses_the_last_vertex() -> None:
    # a quad split as (0, 1, 2) and (0, 2, 3): flat colours are those of vertices 2 and 3
    size = 8
    pts = [(1, 1), (7, 1), (7, 7), (1, 7)]
    cols = [(1, 0, 0, 1), (0, 1, 0, 1), (0, 0, 1, 1), (1, 1, 0, 1)]
    c = make_case(win_mesh(pts, size, size, colors=cols, indices=[[0, 1, 2], [0, 2, 3]]),
                  width=size, height=size, shading={"interpolation": "flat"})
    img = yup(image_of(c).color)
    frac = [(Fraction(x), Fraction(y)) for x, y in pts]
    first = exact_coverage([frac[0], frac[1], frac[2]], size, size)
    second = exact_coverage([frac[0], frac[2], frac[3]], size, size)
    assert first and second
    for i, j in first:
        np.testing.assert_array_equal(img[j, i], cols[2])
    for i, j in second:
        np.testing.assert_array_equal(img[j, i], cols[3])
