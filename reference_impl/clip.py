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


def plane_offset(name: str) -> float:
    """The offset plane ``name`` is tested with: :data:`W_EPSILON` for ``w``, else 0."""
    return W_EPSILON if name == "w" else 0.0


#: Each tuple of planes :data:`PLANES` has been, by its id: the tuple, and its planes as
#: the columns of one 4×N matrix with their offsets (N).
_MATRICES: dict[int, tuple[tuple[tuple[str, Array], ...], Array, Array]] = {}


def plane_matrix() -> tuple[Array, Array]:
    """The planes of :data:`PLANES`, as it is when called, as the columns of one 4×N
    matrix, and their offsets (:func:`plane_offset`, N); formed once per tuple."""
    planes = PLANES
    known = _MATRICES.get(id(planes))
    if known is None or known[0] is not planes:
        known = _MATRICES[id(planes)] = (planes, np.array([p for _, p in planes]).T,
                                         np.array([plane_offset(n) for n, _ in planes]))
    return known[1], known[2]


def outcodes(clip: Array) -> Array:
    """Each vertex's outcode (Cohen–Sutherland): bit i set when the vertex (``clip`` is
    …×4) is outside plane i of :data:`PLANES` (``dᵢ < 0``, :func:`plane_distances`); …,
    uint8.

    Culling and clipping decide on these bits alone — a primitive is culled when some bit
    is set at all its vertices (bitwise AND of their codes, the ``w`` plane aside), left
    alone when none is set at any (bitwise OR is 0) — so a draw works them out once per
    vertex and gathers them per primitive (``codes[indices]``). Each distance is
    ``w − offset`` or ``w ± c`` for one coordinate c (the coefficients are 0 and ±1), so it
    does not matter how the products are summed, nor how the array is laid out: all seven
    are worked out as one product with the planes' matrix."""
    matrix, offsets = plane_matrix()
    outside = clip[..., :4] @ matrix - offsets < 0.0  # …×7, plane i in column i
    return np.packbits(outside, axis=-1, bitorder="little")[..., 0]  # column i → bit i


#: The outcode bits of the six planes ``−w ≤ x, y, z ≤ w`` (all but ``w ≥ W_EPSILON``).
VOLUME_BITS = np.uint8(0b1111110)


def frustum_cull(clip: Array, codes: Array | None = None) -> Array:
    """Keep-mask for primitives (``clip`` is K×k×4): False where all k vertices are outside
    one and the same plane of ``−w ≤ x, y, z ≤ w``, i.e. where the bitwise AND of their
    outcodes (``codes``, K×k, :func:`outcodes`; worked out here when not given) has one
    of :data:`VOLUME_BITS` set."""
    c = outcodes(clip) if codes is None else codes
    return (np.bitwise_and.reduce(c, axis=1) & VOLUME_BITS) == 0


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
    """One Sutherland–Hodgman pass over T polygons at once, all edges together.

    ``poly`` is T×M×A with ``count`` valid vertices each; the result has room for one
    vertex more (T×(M+1)×A). Edge ``i → i+1`` emits its start vertex when that is inside,
    and the crossing point ``a + t·(b − a)``, ``t = d(a) / (d(a) − d(b))``, when exactly
    one end is inside; the emitted vertices follow in edge order, so edge i's go to the
    slots after those of the edges before it (a running count). A pass in which every
    valid vertex is inside emits each start vertex and no crossing: it gives the polygons
    back as they are (T×M×A, which holds them), and is skipped. Vertices past ``count``
    are never read.
    """
    t_count, m, a = poly.shape
    d = plane_distances(poly, plane, offset)
    edge = np.arange(m)
    valid = edge < count[:, None]  # T×M: the polygon's edges
    if not np.any((d < 0.0) & valid):
        return poly, count, gen
    rows = np.arange(t_count)[:, None]
    nxt = np.where(edge + 1 < count[:, None], edge + 1, 0)  # each edge's end vertex
    d0, d1 = d, d[rows, nxt]
    inside0, inside1 = d0 >= 0.0, d1 >= 0.0
    emit = valid & inside0
    cross = valid & (inside0 != inside1)
    t = np.where(cross, d0 / np.where(cross, d0 - d1, 1.0), 0.0)
    new = poly + t[..., None] * (poly[rows, nxt] - poly)
    emitted = emit.astype(np.int64) + cross
    slot = np.cumsum(emitted, axis=1) - emitted  # where each edge's first output goes
    out = np.zeros((t_count, m + 1, a))
    out_gen = np.zeros((t_count, m + 1), dtype=bool)
    r, c = np.nonzero(emit)
    out[r, slot[r, c]] = poly[r, c]
    out_gen[r, slot[r, c]] = gen[r, c]
    r, c = np.nonzero(cross)
    out[r, slot[r, c] + emit[r, c]] = new[r, c]
    out_gen[r, slot[r, c] + emit[r, c]] = True
    return out, emitted.sum(axis=1), out_gen


def clip_triangles(vertices: Array, codes: Array | None = None) -> Clipped:
    """Clip K triangles (K×3×A) against the view volume and fan-triangulate the result.

    Triangles wholly inside pass untouched; only those that cross a plane (some vertex
    outside one: the bitwise OR of the outcodes ``codes``, K×3 from :func:`outcodes`,
    worked out here when not given, is not 0) are cut. A triangle clipped against seven
    planes has at most 3 + 7 vertices.
    """
    c = outcodes(vertices[..., :4]) if codes is None else codes
    crossing = np.bitwise_or.reduce(c, axis=1) != 0
    if not crossing.any():
        n = len(vertices)
        return Clipped(vertices, np.arange(n), np.zeros((n, 3), dtype=bool))
    inside = np.flatnonzero(~crossing)
    todo = np.flatnonzero(crossing)
    poly, count, gen = _clip_polygons(vertices[todo], c[todo])
    fan_v, fan_row, fan_gen = _fan(poly, count, gen)
    verts = np.concatenate([vertices[inside], fan_v])
    src = np.concatenate([inside, todo[fan_row]]).astype(np.int64)
    gen_all = np.concatenate([np.zeros((len(inside), 3), dtype=bool), fan_gen])
    order = np.argsort(src, kind="stable")  # draw order is primitive order
    return Clipped(verts[order], src[order], gen_all[order])


def _clip_polygons(tris: Array, codes: Array) -> tuple[Array, Array, Array]:
    """Cut T triangles (T×3×A, their outcodes ``codes`` T×3) against the planes of
    :data:`PLANES` in turn: T×M×A polygons, M = 3 + 7, with their vertex counts (T) and
    which vertices the clipper made (T×M bool).

    Until a pass has cut something the polygons are the triangles themselves, and a pass
    is skipped exactly when no vertex is outside its plane — the outcode bit says so from
    the same distances (:func:`outcodes`: their signs do not depend on how the products
    are summed), so such a pass is known to be skipped without working them out again.
    """
    m = 3 + len(PLANES)
    poly = np.zeros((len(tris), m, tris.shape[2]))
    poly[:, :3] = tris
    gen = np.zeros((len(tris), m), dtype=bool)
    count = np.full(len(tris), 3, dtype=np.int64)
    outside = int(np.bitwise_or.reduce(codes, axis=None))  # planes some vertex is outside
    cut = False
    for i, (name, plane) in enumerate(PLANES):
        if not cut and not outside >> i & 1:
            continue  # the pass would give the triangles back as they are
        out, count, gen = _clip_polygons_against(poly, count, gen, plane, plane_offset(name))
        cut = cut or out is not poly
        poly, gen = out[:, :m], gen[:, :m]
    return poly, count, gen


def _fan(poly: Array, count: Array, gen: Array) -> tuple[Array, Array, Array]:
    """Fan-triangulate T polygons (T×M×A with ``count`` vertices each): triangles
    ``(v₀, vᵢ, vᵢ₊₁)`` for i = 1 … count − 2, in polygon order and then in order of i; the
    triangles (F×3×A), the polygon each came from (F) and their vertices' generated flags
    (F×3)."""
    i = np.arange(1, poly.shape[1] - 1)
    row, k = np.nonzero(count[:, None] > i + 1)  # row-major: by polygon, then by i
    corner = np.stack([np.zeros_like(k), k + 1, k + 2], axis=1)  # (0, i, i + 1), i = k + 1
    return poly[row[:, None], corner], row, gen[row[:, None], corner]


def clip_lines(vertices: Array) -> Clipped:
    """Clip K segments (K×2×A) against the view volume (Liang–Barsky: the parameter
    interval ``[t0, t1]`` shrinks at each plane an endpoint is outside of)."""
    a, b = vertices[:, 0], vertices[:, 1]
    t0 = np.zeros(len(vertices))
    t1 = np.ones(len(vertices))
    for name, plane in PLANES:
        off = plane_offset(name)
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


def clip_points(vertices: Array, codes: Array | None = None) -> Clipped:
    """A point is kept when its vertex is inside the view volume (GL: points are clipped
    by their centre; a wide point may still be drawn partly outside the viewport): its
    outcode (``codes`` K×1 from :func:`outcodes`, worked out here when not given) is 0."""
    c = outcodes(vertices[..., :4]) if codes is None else codes
    keep = c[:, 0] == 0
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
