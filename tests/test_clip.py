"""Stage 2, culling and clipping: frustum culling, Sutherland–Hodgman against
``−w ≤ x, y, z ≤ w`` with attributes interpolated in clip space, a near-plane crossing
against its analytic visible region, and back-face culling by winding."""

from __future__ import annotations

import numpy as np
import pytest
from casebuild import WHITE, lit, make_case, mesh, win_mesh, yup
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import expected_of, image_of

from renderconf.reference_impl import clip


def tri(*vs: tuple[float, float, float, float]) -> np.ndarray:
    return np.array([vs], dtype=np.float64)


# --------------------------------------------------------------------------------------
# Frustum culling
# --------------------------------------------------------------------------------------

def test_frustum_cull_drops_wholly_outside_one_plane() -> None:
    beyond_right = tri((2, 0, 0, 1), (3, 1, 0, 1), (5, -1, 0, 1))  # x > w for all
    behind_near = tri((0, 0, -2, 1), (1, 0, -3, 1), (0, 1, -5, 1))  # z < -w for all
    beyond_far = tri((0, 0, 2, 1), (0.5, 0, 3, 1), (0, 0.5, 1.5, 1))  # z > w for all
    below = tri((0, -2, 0, 1), (1, -2, 0, 1), (0, -1.5, 0, 1))  # y < -w for all
    for t in (beyond_right, behind_near, beyond_far, below):
        assert not clip.frustum_cull(t)[0]


def test_frustum_cull_keeps_triangles_outside_different_planes() -> None:
    # one vertex beyond the left plane, one beyond the right, one beyond the top: no single
    # plane has all three outside, and the triangle does cross the view volume
    spanning = tri((-3, -0.5, 0, 1), (3, -0.5, 0, 1), (0, 3, 0, 1))
    # beyond left / beyond bottom / beyond the right and top: still kept (conservative)
    corner = tri((-2, 0.5, 0, 1), (0.5, -2, 0, 1), (2, 2, 0, 1))
    inside = tri((0, 0, 0, 1), (0.5, 0, 0, 1), (0, 0.5, 0, 1))
    for t in (spanning, corner, inside):
        assert clip.frustum_cull(t)[0]
    c = make_case(mesh(spanning[0].tolist(), color=WHITE), width=8, height=8)
    # the triangle covers the NDC origin, i.e. the centre pixels (3..4, 3..4) of 8×8
    assert {(3, 3), (4, 3), (3, 4), (4, 4)} <= lit(image_of(c).color)


# --------------------------------------------------------------------------------------
# Sutherland–Hodgman
# --------------------------------------------------------------------------------------

coord = st.floats(-3.0, 3.0, allow_nan=False)
w_coord = st.floats(-2.0, 2.0, allow_nan=False)
vertex = st.tuples(coord, coord, coord, w_coord)
triangles = st.lists(st.tuples(vertex, vertex, vertex), min_size=1, max_size=4)


@settings(max_examples=150, deadline=None)
@given(tris=triangles, seed=st.integers(0, 2**32 - 1))
def test_clipped_vertices_inside_and_attributes_linear(tris: list, seed: int) -> None:
    """Every output vertex satisfies −w ≤ x, y, z ≤ w with w > 0; attributes that are a
    linear function of the clip position (a = L·x_clip) stay so at new vertices, which
    holds exactly when they are interpolated linearly in clip space."""
    clip_pos = np.array(tris, dtype=np.float64)
    lin = np.random.default_rng(seed).uniform(-1, 1, (4, 3))
    verts = np.concatenate([clip_pos, clip_pos @ lin], axis=2)
    out = clip.clip_triangles(verts)
    v = out.vertices
    x, y, z, w = (v[..., k] for k in range(4))
    tol = 1e-9 * (1.0 + np.abs(v[..., :4]).max(initial=0.0))
    assert np.all(w > 0)
    for c in (x, y, z):
        assert np.all(c >= -w - tol) and np.all(c <= w + tol)
    np.testing.assert_allclose(v[..., 4:], v[..., :4] @ lin, atol=1e-9)
    # a triangle wholly inside passes untouched
    inside = np.all(np.abs(clip_pos[..., :3]) <= clip_pos[..., 3:4], axis=(1, 2)) \
        & np.all(clip_pos[..., 3] > 0, axis=1)
    for k in np.flatnonzero(inside):
        mine = v[out.source == k]
        assert len(mine) == 1
        np.testing.assert_array_equal(mine[0], verts[k])


def test_clip_new_vertices_by_hand_right_plane() -> None:
    # v0 = (0,0,0,1) a=0 inside, v1 = (3,0,0,1) a=9 beyond x = w, v2 = (0,0.5,0,1) a=3.
    # Edge v0→v1: d = w − x goes 1 → −2, t = 1/3: (1, 0, 0, 1), a = 3.
    # Edge v1→v2: d goes −2 → 1, t = 2/3: (3 − 2, 0 + ⅔·0.5, 0, 1) = (1, ⅓, 0, 1),
    # a = 9 + ⅔·(3 − 9) = 5.
    verts = np.array([[[0, 0, 0, 1, 0], [3, 0, 0, 1, 9], [0, 0.5, 0, 1, 3]]], dtype=float)
    out = clip.clip_triangles(verts)
    got = {tuple(np.round(p, 12)) for p in out.vertices.reshape(-1, 5)}
    assert got == {(0, 0, 0, 1, 0), (1, 0, 0, 1, 3), (1, round(1 / 3, 12), 0, 1, 5),
                   (0, 0.5, 0, 1, 3)}
    assert len(out.vertices) == 2  # the quad (v0, P01, P12, v2) as a fan of two
    generated = {tuple(np.round(p, 12)) for p in out.vertices[out.generated]}
    assert generated == {(1, 0, 0, 1, 3), (1, round(1 / 3, 12), 0, 1, 5)}


def test_clip_near_plane_interpolates_in_clip_space_not_ndc() -> None:
    # v0 = (0,0,0,2) a=0 (d = z + w = 2), v1 = (0,0,-4,0) a=6 (d = −4): t = 2/6 = 1/3,
    # the new vertex is (0, 0, −4/3, 4/3) with a = 2 — in clip space. (Interpolating
    # after a division would be impossible here: v1 has w = 0.)
    verts = np.array([[[0, 0, 0, 2, 0], [0, 0, -4, 0, 6], [1, 0, 0, 2, 0]]], dtype=float)
    out = clip.clip_triangles(verts)
    pts = out.vertices.reshape(-1, 5)
    new = pts[out.generated.reshape(-1)]
    assert len(new)
    for p in new:
        np.testing.assert_allclose(p[2] + p[3], 0.0, atol=1e-12)  # on the near plane
    np.testing.assert_allclose(
        min(new, key=lambda p: p[0]), [0, 0, -4 / 3, 4 / 3, 2], atol=1e-12)


# --------------------------------------------------------------------------------------
# Near-plane crossing, analytic
# --------------------------------------------------------------------------------------

def _inside_convex(poly: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Signed distance (pixels) of points to a CCW convex polygon: > 0 inside."""
    d = np.full(px.shape, np.inf)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        n = np.array([-e[1], e[0]]) / np.hypot(*e)
        d = np.minimum(d, (px - a[0]) * n[0] + (py - a[1]) * n[1])
    return d


def test_near_plane_crossing_renders_exactly_the_visible_part() -> None:
    """A floor triangle in y = −0.9 with vertices (∓1.5, −0.9, −3) in front of the eye and
    (0, −0.9, 2) behind it; gluPerspective(90°, 1, near 1), eye at the origin looking −z.

    On the floor the triangle's half-width at z is 1.5·(2 − z)/5; the near plane z = −1
    cuts it at half-width 0.9. The visible part is the trapezoid (x, z) = (∓1.5, −3),
    (±0.9, −1), which projects (x/d, −0.9/d with d = −z) to NDC (∓0.5, −0.3) and
    (±0.9, −0.9), i.e. window (×32 + 32 on 64×64): (16, 22.4), (48, 22.4), (60.8, 3.2),
    (3.2, 3.2). Its area is (32 + 57.6)/2 · 19.2 = 860.16 pixels.
    """
    size = 64
    cam = {"type": "perspective", "fovy_deg": 90.0, "near": 1.0, "far": 100.0}
    floor = mesh([[-1.5, -0.9, -3.0], [1.5, -0.9, -3.0], [0.0, -0.9, 2.0]], color=WHITE)
    f = expected_of(make_case(floor, width=size, height=size, camera=cam, stage="clipping"),
               tolerances=False)
    covered = yup(f.color)[..., 0] > 0
    poly = np.array([[3.2, 3.2], [60.8, 3.2], [48.0, 22.4], [16.0, 22.4]])
    area = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1))
                     - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))
    assert area == pytest.approx(860.16)
    j, i = np.mgrid[0:size, 0:size]
    # pixels the boundary passes through: some corner of the pixel square on each side
    corners = [_inside_convex(poly, i + dx, j + dy) > 0 for dx in (0, 1) for dy in (0, 1)]
    boundary = np.any(corners, axis=0) & ~np.all(corners, axis=0)
    assert abs(int(covered.sum()) - area) <= int(boundary.sum())
    # and pixel by pixel: centres clearly inside are drawn, those clearly outside are not
    d = _inside_convex(poly, i + 0.5, j + 0.5)
    assert np.all(covered[d > 1e-3])
    assert not np.any(covered[d < -1e-3])


def test_triangle_wholly_behind_the_camera_draws_nothing() -> None:
    cam = {"type": "perspective", "fovy_deg": 90.0, "near": 0.1, "far": 100.0}
    # behind the eye (z > 0), where a missing clip would divide by w < 0 and flip it
    # into view
    behind = mesh([[-3.0, -3.0, 2.0], [3.0, -3.0, 2.0], [0.0, 3.0, 2.0]], color=WHITE)
    f = expected_of(make_case(behind, width=8, height=8, camera=cam, stage="clipping"))
    assert not np.any(f.color[..., :3])
    assert f.coverage is not None and not np.any(f.coverage)


@settings(max_examples=60, deadline=None)
@given(tris=triangles)
def test_pipeline_never_divides_by_non_positive_w(tris: list) -> None:
    """``perspective_divide`` raises on w ≤ 0; the pipeline must clip first, whatever the
    input."""
    pos = [list(v) for t in tris for v in t]
    f = expected_of(make_case(mesh(pos, color=WHITE), width=8, height=8, stage="clipping"))
    assert np.all(np.isfinite(f.color)) and np.all(np.isfinite(f.lo))


# --------------------------------------------------------------------------------------
# Back-face culling
# --------------------------------------------------------------------------------------

W = H = 16
CCW = [(1, 2), (7, 2), (4, 10)]  # counter-clockwise in GL's y-up window space, red
CW = [(9, 2), (12, 10), (15, 2)]  # clockwise, green


@pytest.mark.parametrize(("cull", "front_face", "ccw_drawn", "cw_drawn"), [
    ("none", "ccw", True, True),
    ("none", "cw", True, True),
    ("back", "ccw", True, False),  # front = CCW, back (CW) culled
    ("back", "cw", False, True),  # front = CW
    ("front", "ccw", False, True),
    ("front", "cw", True, False),
    ("front_and_back", "ccw", False, False),
    ("front_and_back", "cw", False, False),
])
def test_backface_culling_by_winding(cull: str, front_face: str, ccw_drawn: bool,
                                     cw_drawn: bool) -> None:
    c = make_case(win_mesh(CCW, W, H, color=(1, 0, 0, 1)), win_mesh(CW, W, H, color=(0, 1, 0, 1)),
                  width=W, height=H, state={"cull": cull, "front_face": front_face},
                  stage="culling")
    img = image_of(c).color
    assert bool(lit(img, 0)) == ccw_drawn
    assert bool(lit(img, 1)) == cw_drawn
    assert not (lit(img, 0) and max(i for i, _ in lit(img, 0)) > 8)  # each stays in its half


# --------------------------------------------------------------------------------------
# Attributes of clipped triangles, through the whole pipeline
# --------------------------------------------------------------------------------------

# v1 lies beyond the right plane (x_ndc = 1.5) with w = 2; the colours are the unit RGB
CLIPPED_TRI = [[-0.5, -0.5, 0.0, 1.0], [3.0, -0.5, 0.0, 2.0], [-0.5, 0.8, 0.0, 1.0]]
RGB = [(1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)]


def _screen_barycentrics(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel indices inside the *unclipped* triangle's window projection and their
    screen-space barycentric coordinates there (solved in float64, independently)."""
    win = np.array([[(x / w + 1) * size / 2, (y / w + 1) * size / 2]
                    for x, y, _, w in CLIPPED_TRI])
    j, i = np.mgrid[0:size, 0:size]
    p = np.stack([i.ravel() + 0.5, j.ravel() + 0.5], axis=1)
    m = np.array([win[1] - win[0], win[2] - win[0]]).T
    lam12 = np.linalg.solve(m, (p - win[0]).T).T
    lam = np.concatenate([1 - lam12.sum(axis=1, keepdims=True), lam12], axis=1)
    inside = np.all(lam > 1e-3, axis=1)
    return i.ravel()[inside], j.ravel()[inside], lam[inside]


@pytest.mark.parametrize("interpolation", ["smooth", "noperspective"])
def test_clipped_triangle_attributes_match_the_unclipped_triangle(interpolation: str) -> None:
    """Clipping must not change what a pixel gets: the colour equals the interpolation over
    the original triangle — screen-linear (``Σ λᵢ cᵢ``) for noperspective, and
    ``Σ (λᵢ/wᵢ) cᵢ / Σ λᵢ/wᵢ`` for smooth. (On the clipped edge v0 → v1 the new vertex is
    at clip t = 0.6, but at screen parameter 0.75: noperspective needs the latter, GL 4.6
    §13.7.1.)"""
    size = 16
    c = make_case(mesh(CLIPPED_TRI, colors=RGB), width=size, height=size, stage="clipping",
                  shading={"interpolation": interpolation})
    img = yup(image_of(c).color)
    i, j, lam = _screen_barycentrics(size)
    keep = (i < size) & (j < size)
    i, j, lam = i[keep], j[keep], lam[keep]
    assert len(i) > 20
    if interpolation == "smooth":
        q = lam / np.array([w for *_, w in CLIPPED_TRI])
        lam = q / q.sum(axis=1, keepdims=True)
    expected = lam  # the colours are the unit vectors: RGB = the weights
    np.testing.assert_allclose(img[j, i, :3], expected, atol=2e-3)


# --------------------------------------------------------------------------------------
# The clipper against a one-polygon-at-a-time Sutherland–Hodgman
# --------------------------------------------------------------------------------------

def _sutherland_hodgman(v: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The textbook loop for one triangle (3×A): for each plane of ``clip.PLANES`` in turn,
    walk the edges a → b, keep a when ``d(a) ≥ 0`` and add ``a + t·(b − a)``,
    ``t = d(a) / (d(a) − d(b))``, where the edge crosses; then the fan (v₀, vᵢ, vᵢ₊₁).
    Returns the fan's triangles, each with its generated flags."""
    poly = [(row, False) for row in v]
    for name, plane in clip.PLANES:
        off = clip.plane_offset(name)
        out = []
        for j, (a, a_gen) in enumerate(poly):
            b = poly[(j + 1) % len(poly)][0]
            da, db = float(a[:4] @ plane) - off, float(b[:4] @ plane) - off
            if da >= 0:
                out.append((a, a_gen))
            if (da >= 0) != (db >= 0):
                out.append((a + da / (da - db) * (b - a), True))
        poly = out
    return [(np.stack([poly[0][0], poly[i][0], poly[i + 1][0]]),
             np.array([poly[0][1], poly[i][1], poly[i + 1][1]]))
            for i in range(1, len(poly) - 1)]


@settings(max_examples=150, deadline=None)
@given(tris=triangles, seed=st.integers(0, 2**32 - 1))
def test_clip_triangles_equals_the_one_polygon_loop(tris: list, seed: int) -> None:
    """Every pass, run polygon by polygon, gives the same triangles, sources and flags as
    the batched clipper, which skips the passes no vertex is outside of."""
    v = np.array(tris, dtype=np.float64)
    attrs = np.random.default_rng(seed).uniform(-1, 1, (len(v), 3, 3))
    prims = np.concatenate([v, attrs], axis=2)
    out = clip.clip_triangles(prims)
    expected = [(k, t, g) for k in range(len(prims)) for t, g in _sutherland_hodgman(prims[k])]
    assert out.source.tolist() == [k for k, _, _ in expected]
    for got_v, got_g, (_, t, g) in zip(out.vertices, out.generated, expected, strict=True):
        np.testing.assert_array_equal(got_v, t)
        assert got_g.tolist() == g.tolist()


def test_a_pass_no_vertex_is_outside_works_out_no_distances(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """A triangle that crosses only the near plane (its outcodes say so) is cut by the near
    pass; the five passes before it are known from the outcodes to change nothing, so only
    the near and far passes work out distances (the far one: the near pass made vertices)."""
    crossing_near = tri((0, 0, -2, 1), (0.5, 0, 0.5, 1), (0, 0.5, 0.5, 1))
    codes = clip.outcodes(crossing_near)
    calls: list[int] = []
    plane_distances = clip.plane_distances

    def counted(c: np.ndarray, plane: np.ndarray, offset: float = 0.0) -> np.ndarray:
        calls.append(1)
        return plane_distances(c, plane, offset)

    monkeypatch.setattr(clip, "plane_distances", counted)
    out = clip.clip_triangles(crossing_near, codes)
    assert len(calls) == 2
    assert out.generated.any() and (out.vertices[..., 2] >= -out.vertices[..., 3] - 1e-15).all()


def test_outcodes_are_the_signs_of_each_planes_distance() -> None:
    """Bit i of a vertex's outcode is ``dᵢ < 0`` for plane i alone (``w ≥ ε`` first, then
    left, right, bottom, top, near, far), on the planes themselves (d = 0 is inside), at
    signed zeros, infinities and NaN."""
    rng = np.random.default_rng(7)
    v = rng.uniform(-2, 2, (400, 4))
    v[:40, 0] = -v[:40, 3]  # on the left plane
    v[40:60, 2] = v[40:60, 3]  # on the far plane
    v[60:70] = -0.0
    v[70:75, 1] = np.inf
    v[75:80, 3] = np.nan
    v[80:85, 3] = clip.W_EPSILON
    with np.errstate(invalid="ignore"):  # ∞·0 is NaN in both
        codes = clip.outcodes(v)
        d = [clip.plane_distances(v, p, clip.plane_offset(n)) for n, p in clip.PLANES]
    assert codes.dtype == np.uint8 and codes.shape == (400,)
    for i, (name, _) in enumerate(clip.PLANES):
        outside = d[i] < 0.0
        assert ((codes >> i) & 1).astype(bool).tolist() == outside.tolist(), name
    assert (codes[:40] & 0b10 == 0).all() and (codes[60:70] == 1).all()
