"""Stage 2 — culling and clipping.

Three steps, in the order the course lists them:

1. **Normalized frustum culling** — a primitive whose vertices all lie outside the *same*
   plane of the view volume ``−w ≤ x, y, z ≤ w`` cannot be visible and is dropped whole.
2. **Clipping** — what is left is cut against the six planes in homogeneous clip space
   (Sutherland–Hodgman). A new vertex where edge ``a→b`` crosses the plane ``d(x) = 0`` is
   ``a + t·(b − a)`` with ``t = d(a) / (d(a) − d(b))``, and *every* attribute is interpolated
   with the same ``t`` in clip space. This is why clipping happens before the perspective
   division: no vertex with ``w ≤ 0`` ever reaches the division.
3. **Back-face culling** — from the sign of the window-space area (after clipping, on the
   snapped coordinates the rasterizer uses): positive area is counter-clockwise in GL's
   y-up window space.

Attributes travel as one ``(..., A)`` float64 array per vertex whose first four columns are
the clip-space position; the clipper interpolates all columns alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray

#: ``d(x) >= 0`` inside; the first plane, ``w >= W_EPSILON``, is implied by the other six
#: except at the single point x = y = z = w = 0, and guarantees that division is safe.
W_EPSILON = 1e-12
PLANES: tuple[tuple[str, Array], ...] = (
    ("w", np.array([0.0, 0.0, 0.0, 1.0])),
    ("left", np.array([1.0, 0.0, 0.0, 1.0])),  # w + x >= 0
    ("right", np.array([-1.0, 0.0, 0.0, 1.0])),  # w - x >= 0
    ("bottom", np.array([0.0, 1.0, 0.0, 1.0])),
    ("top", np.array([0.0, -1.0, 0.0, 1.0])),
    ("near", np.array([0.0, 0.0, 1.0, 1.0])),  # w + z >= 0
    ("far", np.array([0.0, 0.0, -1.0, 1.0])),  # w - z >= 0
)


def plane_distances(clip: Array, plane: Array, offset: float = 0.0) -> Array:
    """Signed distance ``d = plane · (x, y, z, w) − offset``; inside where ``d ≥ 0``."""
    return clip[..., :4] @ plane - offset


def frustum_cull(clip: Array) -> Array:
    """Keep-mask for primitives (``clip`` is K×k×4): False where all k vertices are outside
    one and the same plane of ``−w ≤ x, y, z ≤ w``."""
    keep = np.ones(clip.shape[0], dtype=bool)
    for _, plane in PLANES[1:]:
        keep &= ~np.all(plane_distances(clip, plane) < 0.0, axis=1)
    return keep


@dataclass(frozen=True)
class Clipped:
    """Clipper output: fan-triangulated (or clipped line) primitives.

    ``vertices`` is P×k×A; ``source`` the index of the input primitive each came from (the
    draw order); ``generated`` P×k bool, True for vertices made by the clipper.
    """

    vertices: Array
    source: Array
    generated: Array


def _clip_polygons_against(poly: Array, count: Array, gen: Array, plane: Array,
                           offset: float) -> tuple[Array, Array, Array]:
    """One Sutherland–Hodgman pass over T polygons at once.

    ``poly`` is T×M×A with ``count`` valid vertices each. Edge ``i → i+1`` emits its start
    vertex when that is inside, and the crossing point when exactly one end is inside.
    """
    t_count, m, a = poly.shape
    rows = np.arange(t_count)
    d = plane_distances(poly, plane, offset)
    out = np.zeros((t_count, m + 1, a))
    out_gen = np.zeros((t_count, m + 1), dtype=bool)
    n_out = np.zeros(t_count, dtype=np.int64)
    for i in range(m):
        valid = i < count
        j = np.where(i + 1 < count, i + 1, 0)
        d0, d1 = d[:, i], d[rows, j]
        inside0, inside1 = d0 >= 0.0, d1 >= 0.0
        emit = valid & inside0
        out[rows[emit], n_out[emit]] = poly[emit, i]
        out_gen[rows[emit], n_out[emit]] = gen[emit, i]
        n_out += emit
        cross = valid & (inside0 != inside1)
        t = np.where(cross, d0 / np.where(cross, d0 - d1, 1.0), 0.0)
        new = poly[:, i] + t[:, None] * (poly[rows, j] - poly[:, i])
        out[rows[cross], n_out[cross]] = new[cross]
        out_gen[rows[cross], n_out[cross]] = True
        n_out += cross
    return out, n_out, out_gen


def clip_triangles(vertices: Array) -> Clipped:
    """Clip K triangles (K×3×A) against the view volume and fan-triangulate the result.

    Triangles wholly inside pass untouched; only those that cross a plane are cut. A
    triangle clipped against seven planes has at most 3 + 7 vertices.
    """
    crossing = np.zeros(len(vertices), dtype=bool)
    for name, p in PLANES:
        crossing |= np.any(plane_distances(vertices, p, W_EPSILON if name == "w" else 0.0)
                           < 0.0, axis=1)
    if not crossing.any():
        n = len(vertices)
        return Clipped(vertices, np.arange(n), np.zeros((n, 3), dtype=bool))
    inside = np.flatnonzero(~crossing)
    parts_v = [vertices[inside]]
    parts_src = [inside]
    parts_gen = [np.zeros((len(inside), 3), dtype=bool)]
    todo = np.flatnonzero(crossing)
    if len(todo):
        m = 3 + len(PLANES)
        poly = np.zeros((len(todo), m, vertices.shape[2]))
        poly[:, :3] = vertices[todo]
        gen = np.zeros((len(todo), m), dtype=bool)
        count = np.full(len(todo), 3, dtype=np.int64)
        for name, plane in PLANES:
            poly, count, gen = _clip_polygons_against(
                poly, count, gen, plane, W_EPSILON if name == "w" else 0.0)
            poly, gen = poly[:, :m], gen[:, :m]
        # fan: (v0, v_i, v_{i+1}) for i = 1 .. count-2
        for i in range(1, m - 1):
            has = count > i + 1
            sel = np.flatnonzero(has)
            idx = np.array([0, i, i + 1])
            parts_v.append(poly[sel][:, idx])
            parts_src.append(todo[sel])
            parts_gen.append(gen[sel][:, idx])
    verts = np.concatenate(parts_v) if parts_v else np.zeros((0, 3, vertices.shape[2]))
    src = np.concatenate(parts_src).astype(np.int64)
    gen_all = np.concatenate(parts_gen)
    order = np.argsort(src, kind="stable")  # draw order is primitive order
    return Clipped(verts[order], src[order], gen_all[order])


def clip_lines(vertices: Array) -> Clipped:
    """Clip K segments (K×2×A) against the view volume (Liang–Barsky: the parameter
    interval ``[t0, t1]`` shrinks at each plane an endpoint is outside of)."""
    a, b = vertices[:, 0], vertices[:, 1]
    t0 = np.zeros(len(vertices))
    t1 = np.ones(len(vertices))
    for name, plane in PLANES:
        off = W_EPSILON if name == "w" else 0.0
        da, db = plane_distances(a, plane, off), plane_distances(b, plane, off)
        denom = np.where(da != db, da - db, 1.0)
        t = da / denom
        entering = (da < 0) & (db >= 0)
        leaving = (da >= 0) & (db < 0)
        t0 = np.where(entering, np.maximum(t0, t), t0)
        t1 = np.where(leaving, np.minimum(t1, t), t1)
        t1 = np.where((da < 0) & (db < 0), -1.0, t1)
    keep = t0 <= t1
    sel = np.flatnonzero(keep)
    na = a[sel] + t0[sel, None] * (b[sel] - a[sel])
    nb = a[sel] + t1[sel, None] * (b[sel] - a[sel])
    gen = np.stack([t0[sel] > 0, t1[sel] < 1], axis=1)
    return Clipped(np.stack([na, nb], axis=1), sel.astype(np.int64), gen)


def clip_points(vertices: Array) -> Clipped:
    """A point is kept when its vertex is inside the view volume (GL: points are clipped
    by their centre; a wide point may still be drawn partly outside the viewport)."""
    v = vertices[:, 0]
    keep = np.ones(len(v), dtype=bool)
    for name, plane in PLANES:
        keep &= plane_distances(v, plane, W_EPSILON if name == "w" else 0.0) >= 0
    sel = np.flatnonzero(keep)
    return Clipped(vertices[sel], sel.astype(np.int64), np.zeros((len(sel), 1), dtype=bool))


def signed_area2(xy: Array) -> Array:
    """Twice the signed area of each triangle (K×3×2), ``(b − a) × (c − a)``: positive for
    counter-clockwise vertices in GL's y-up window space."""
    a, b, c = xy[:, 0], xy[:, 1], xy[:, 2]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def front_facing(area2: Array, front_face: str) -> Array:
    """GL's facing: with ``front_face = "ccw"`` a triangle is front-facing when its
    window-space area is positive; ``"cw"`` reverses that."""
    return area2 > 0 if front_face == "ccw" else area2 < 0


def backface_keep(area2: Array, cull: str, front_face: str) -> Array:
    """Keep-mask after back-face culling (``cull`` none | back | front | front_and_back)."""
    front = front_facing(area2, front_face)
    if cull == "none":
        return np.ones(len(area2), dtype=bool)
    if cull == "back":
        return front
    if cull == "front":
        return ~front
    return np.zeros(len(area2), dtype=bool)
