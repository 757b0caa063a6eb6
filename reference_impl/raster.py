"""Stage 3 — rasterization and attribute interpolation.

Which pixels does a primitive cover, and what are its attributes there?

Conventions (OpenGL's):

- **Window space** has its origin at the bottom-left corner, y up. Pixel ``(i, j)`` is the
  square ``[i, i+1] × [j, j+1]``; it is *sampled at its centre* ``(i + ½, j + ½)``.
- **Fixed point.** Window coordinates are snapped to a grid of ``2^-b`` pixel
  (``b = subpixel_bits``, 8 by default, as Mesa's llvmpipe and the Khronos reference
  rasterizer use), to the *nearest* grid point (ties to even). To keep pixel centres on the
  grid even for ``b = 0``, the code works in units of ``2^-(b+1)`` pixel: a snapped
  coordinate is ``X = 2·rint(x·2^b)`` and the centre of pixel i is ``(2i + 1)·2^b``. All
  coverage decisions are then exact integer arithmetic.
- **Edge functions.** For the directed edge ``a → b`` and a point ``p``,
  ``E(p) = (b_x − a_x)(p_y − a_y) − (b_y − a_y)(p_x − a_x)``: twice the signed area of the
  triangle (a, b, p). For a counter-clockwise triangle (v0, v1, v2) a point is inside when
  ``E₁₂(p) > 0``, ``E₂₀(p) > 0`` and ``E₀₁(p) > 0``; clockwise triangles are tested with the
  signs flipped. The barycentric coordinates are ``λᵢ = Eᵢ(p) / E₀₁(v2)``.
- **Tie rule.** A pixel centre exactly on an edge (``E = 0``) belongs to the triangle when the
  edge's inward normal ``n`` points right (``n_x > 0``: a *left* edge) or, for a horizontal
  edge, up (``n_y > 0``: a *bottom* edge). Hence GL's rule "left and bottom edges in, right
  and top out" in y-up window space — the "top-left rule" in y-down image terms — and every
  pixel on an edge shared by two triangles is drawn exactly once. The other consistent
  rules (``left-top``, ``right-bottom``, ``right-top``) are selectable.
- **Lines** follow the diamond-exit rule (OpenGL 4.6 §14.5.1), **points** the square rule
  (§14.4).

Everything is vectorised over candidate pixels; primitives are processed in chunks whose
bounding boxes hold a bounded number of pixels, so memory stays bounded whatever the input.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

Array = np.ndarray

TIE_RULES: dict[str, tuple[int, int]] = {
    # name: (horizontal preference: +1 left edges in / -1 right edges in,
    #        vertical preference: +1 bottom edges in / -1 top edges in), y-up window space
    "left-bottom": (1, 1),
    "left-top": (1, -1),
    "right-bottom": (-1, 1),
    "right-top": (-1, -1),
}
DEFAULT_TIE_RULE = "left-bottom"
DEFAULT_SUBPIXEL_BITS = 8

#: How close (in pixels) a vertex may lie to a rounding midpoint of the subpixel grid before
#: its snapped position counts as uncertain (a target computing in float32 may round it the
#: other way).
SNAP_EPSILON_PX = 2.0**-12

#: Candidate pixels examined per chunk (bounds memory: about 150 bytes each).
CHUNK_PIXELS = 1 << 19


@dataclass(frozen=True)
class Precision:
    """What a target declares about its rasterizer, for the coverage classes.

    ``subpixel_bits`` None means unsnapped floating point (a ray tracer); ``tie_rule``
    None means unknown (every centre exactly on an edge is then ``may``).
    """

    subpixel_bits: int | None = DEFAULT_SUBPIXEL_BITS
    tie_rule: str | None = DEFAULT_TIE_RULE


# --------------------------------------------------------------------------------------
# Snapping
# --------------------------------------------------------------------------------------

def fixed_scale(bits: int) -> int:
    """Fixed-point units per pixel: ``2^(b+1)`` (the extra bit keeps centres on the grid)."""
    return 1 << (bits + 1)


def snap(xy: Array, bits: int) -> Array:
    """Snap window coordinates to the ``2^-b`` grid, to nearest: ``X = 2·rint(x·2^b)``."""
    return 2 * np.rint(np.asarray(xy) * (1 << bits)).astype(np.int64)


def pixel_centre_fixed(i: Array, bits: int) -> Array:
    """The fixed-point coordinate of pixel centre i + ½: ``(2i + 1)·2^b``."""
    return (2 * np.asarray(i, dtype=np.int64) + 1) << bits


def vertex_uncertainty(xy: Array, generated: Array, bits: int, target: Precision) -> Array:
    """How far (fixed-point units, L∞) a target's snapped vertex may lie from ours.

    - a target that snaps like us (same ``subpixel_bits``) lands on the same grid point,
      unless the vertex is within :data:`SNAP_EPSILON_PX` of a rounding midpoint, or was
      made by the clipper (its position is computed, and rounding may differ): one step;
    - a target with other subpixel bits: half its step plus half ours;
    - an unsnapped (floating-point) target: half our step, as we snapped and it did not.
    """
    unit = fixed_scale(bits)  # fixed units per pixel
    if target.subpixel_bits is None:
        return np.full(xy.shape[:-1], 1.0 + unit * SNAP_EPSILON_PX)
    if target.subpixel_bits != bits:
        half = 0.5 * 2.0 ** -target.subpixel_bits + 0.5 * 2.0**-bits
        return np.full(xy.shape[:-1], unit * (half + SNAP_EPSILON_PX))
    scaled = np.asarray(xy) * (1 << bits)
    frac = scaled - np.floor(scaled)
    near_mid = np.any(np.abs(frac - 0.5) < SNAP_EPSILON_PX * (1 << bits), axis=-1)
    step = 2.0  # one grid step in fixed units
    return np.where(near_mid | generated, step, 0.0)


# --------------------------------------------------------------------------------------
# Triangles
# --------------------------------------------------------------------------------------

def edge_function(ax: Array, ay: Array, bx: Array, by: Array, px: Array, py: Array) -> Array:
    """``E(p) = (b_x − a_x)(p_y − a_y) − (b_y − a_y)(p_x − a_x)``."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def tie_bias(fixed: Array, orient: Array, tie_rule: str) -> Array:
    """Per triangle and edge: 0 where a centre exactly on the edge is inside, else 1.

    Edge e runs from vertex e+1 to e+2 (mod 3), opposite vertex e. The inward normal of
    ``d = b − a`` is ``orient·(−d_y, d_x)``.
    """
    hx, vy = TIE_RULES[tie_rule]
    a = fixed[:, [1, 2, 0]]
    b = fixed[:, [2, 0, 1]]
    d = b - a
    nx = -d[..., 1] * orient[:, None]
    ny = d[..., 0] * orient[:, None]
    included = (hx * nx > 0) | ((nx == 0) & (vy * ny > 0))
    return np.where(included, 0, 1).astype(np.int64)


def shared_edges(fixed: Array, orient: Array, wanted: Array | None = None) -> Array:
    """Per triangle and edge: True when the same edge, traversed the other way round after
    making both triangles counter-clockwise, belongs to another triangle of the list — an
    inner edge of a mesh, whose pixels one of the two neighbours is sure to cover.

    Only the edges marked in ``wanted`` (P×3) are looked up; the others come back False.
    Edges are found by a 64-bit hash of their end points and confirmed by comparing the end
    points; a hash collision can only make an edge look unshared (its pixels then count as
    ``may``), never the reverse.
    """
    n = len(fixed)
    out = np.zeros((n, 3), dtype=bool)
    look = np.ones(3 * n, dtype=bool) if wanted is None else wanted.ravel()
    if n == 0 or not look.any():
        return out
    a = fixed[:, [1, 2, 0]]
    b = fixed[:, [2, 0, 1]]
    ccw = orient[:, None, None] > 0
    ends = np.concatenate([np.where(ccw, a, b), np.where(ccw, b, a)], axis=2).reshape(-1, 4)
    reverse = ends[look][:, [2, 3, 0, 1]]

    def edge_hash(e: Array) -> Array:
        h = np.zeros(len(e), dtype=np.uint64)
        with np.errstate(over="ignore"):
            for c in range(4):
                h = (h ^ e[:, c].astype(np.uint64)) * np.uint64(0x100000001B3)
        return h

    h_all = edge_hash(ends)
    order = np.argsort(h_all, kind="stable")
    h_sorted = h_all[order]
    h_q = edge_hash(reverse)
    pos = np.minimum(np.searchsorted(h_sorted, h_q), len(h_sorted) - 1)
    cand = order[pos]
    found = (h_sorted[pos] == h_q) & np.all(ends[cand] == reverse, axis=1)
    out.ravel()[np.flatnonzero(look)] = found
    return out


@dataclass
class TriangleFragments:
    """Fragments of a triangle list, in primitive order.

    ``prim``, ``x``, ``y`` (pixel, y up), ``bary`` (F×3 screen-space λ at the centre),
    ``uncertain`` (the pixel's coverage could differ on the target for reasons other than a
    mesh-inner edge); and the pixels (``may_x``, ``may_y``) the target may cover although
    the reference does not.
    """

    prim: Array
    x: Array
    y: Array
    bary: Array
    uncertain: Array
    may_x: Array
    may_y: Array


@dataclass(frozen=True)
class TriangleSetup:
    """Per-triangle constants: snapped vertices, orientation, area and λ gradients."""

    fixed: Array  # P×3×2 int64
    orient: Array  # P, ±1
    area2: Array  # P, int64 (twice the signed area, fixed units²)
    dbary_dx: Array  # P×3: ∂λᵢ/∂x per pixel
    dbary_dy: Array  # P×3


def setup_triangles(fixed: Array, bits: int) -> TriangleSetup:
    """Orientation, doubled area ``E₀₁(v2)`` and barycentric gradients per pixel:
    ``∂λᵢ/∂x = −(b_y − a_y)·S / A₂``, ``∂λᵢ/∂y = (b_x − a_x)·S / A₂`` for the edge a → b
    opposite vertex i, S the fixed units per pixel."""
    v0, v1, v2 = fixed[:, 0], fixed[:, 1], fixed[:, 2]
    area2 = edge_function(v0[:, 0], v0[:, 1], v1[:, 0], v1[:, 1], v2[:, 0], v2[:, 1])
    orient = np.where(area2 >= 0, 1, -1)
    a = fixed[:, [1, 2, 0]].astype(np.float64)
    b = fixed[:, [2, 0, 1]].astype(np.float64)
    s = fixed_scale(bits)
    safe = np.where(area2 == 0, 1, area2).astype(np.float64)[:, None]
    return TriangleSetup(fixed, orient, area2,
                         -(b[..., 1] - a[..., 1]) * s / safe,
                         (b[..., 0] - a[..., 0]) * s / safe)


def _bboxes(fixed: Array, margin: Array, bits: int, width: int, height: int
            ) -> tuple[Array, Array, Array, Array]:
    """Pixel index ranges [i0, i1] × [j0, j1] whose centres lie in the (margin-widened)
    bounding box, clamped to the framebuffer."""
    s, half = fixed_scale(bits), 1 << bits
    lo = fixed.min(axis=1) - np.ceil(margin)[:, None].astype(np.int64)
    hi = fixed.max(axis=1) + np.ceil(margin)[:, None].astype(np.int64)
    # centre (2i+1)·2^b ≥ lo  ⇔  i ≥ (lo − 2^b) / 2^(b+1)
    i0 = -((-(lo[:, 0] - half)) // s)
    j0 = -((-(lo[:, 1] - half)) // s)
    i1 = (hi[:, 0] - half) // s
    j1 = (hi[:, 1] - half) // s
    return (np.maximum(i0, 0), np.minimum(i1, width - 1),
            np.maximum(j0, 0), np.minimum(j1, height - 1))


def _chunks(sizes: Array, limit: int) -> Iterator[tuple[int, int]]:
    """Consecutive index ranges whose sizes sum to at most ``limit`` (or one item)."""
    start, n = 0, len(sizes)
    csum = np.cumsum(sizes)
    while start < n:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + limit, side="right"))
        stop = max(stop, start + 1)
        yield start, stop
        start = stop


def _expand(ids: Array, i0: Array, j0: Array, w: Array, h: Array
            ) -> tuple[Array, Array, Array]:
    """All (primitive, i, j) of the given boxes, row-major inside each box."""
    count = w * h
    total = int(count.sum())
    rep = np.repeat(np.arange(len(ids)), count)
    offsets = np.cumsum(count) - count
    k = np.arange(total) - offsets[rep]
    ww = w[rep]
    return ids[rep], i0[rep] + k % ww, j0[rep] + k // ww


def _pieces(sel: Array, i0: Array, i1: Array, j0: Array, j1: Array
            ) -> Iterator[tuple[Array, Array, Array, Array, Array]]:
    """Boxes of the selected primitives in memory-bounded pieces; a box too big for one
    piece is cut into bands of rows."""
    w = i1[sel] - i0[sel] + 1
    h = j1[sel] - j0[sel] + 1
    for a, b in _chunks(w * h, CHUNK_PIXELS):
        if b - a == 1 and w[a] * h[a] > CHUNK_PIXELS:
            rows = max(1, CHUNK_PIXELS // int(w[a]))
            for r in range(0, int(h[a]), rows):
                hh = min(rows, int(h[a]) - r)
                yield (sel[a:b], i0[sel[a:b]], j0[sel[a:b]] + r, w[a:b], np.array([hh]))
        else:
            yield sel[a:b], i0[sel[a:b]], j0[sel[a:b]], w[a:b], h[a:b]


def triangle_fragment_chunks(setup: TriangleSetup, uncertainty: Array, shared: Array,
                             width: int, height: int, bits: int, tie_rule: str,
                             target: Precision) -> Iterator[TriangleFragments]:
    """Cover pixel centres with triangles by edge functions (module docstring).

    ``uncertainty`` (P×3, fixed units) bounds how far the target's snapped vertices may
    lie from ours (:func:`vertex_uncertainty`). Under a perturbation of ``a`` and ``b`` by
    at most ``r_a``, ``r_b`` (L∞) an edge function changes by at most
    ``(r_a + r_b)(|p_x − a_x| + |p_y − a_y|) + r_a(|b_x − a_x| + |b_y − a_y|) + 2r_a(r_a + r_b)``
    (and the same with a and b exchanged; the smaller of the two is used);
    a centre within that bound of an edge is ``may`` (so is one exactly on an edge when the
    target's tie rule is not ours). Zero-area triangles produce nothing.

    Fragments come in memory-bounded chunks, in primitive order.
    """
    fixed, orient = setup.fixed, setup.orient
    live = np.flatnonzero(setup.area2 != 0)
    bias = tie_bias(fixed, orient, tie_rule)
    same_ties = target.tie_rule == tie_rule
    # triangles whose coverage on the target could differ from ours at all
    doubtful = ~same_ties | (uncertainty.max(axis=1) > 0) if len(uncertainty) else \
        np.zeros(0, dtype=bool)
    margin = uncertainty.max(axis=1) * 2 + 1 if len(uncertainty) else np.zeros(0)
    i0, i1, j0, j1 = _bboxes(fixed, margin, bits, width, height)
    live = live[(i1[live] >= i0[live]) & (j1[live] >= j0[live])]
    reach = _bound_over_box(fixed, uncertainty, margin)
    for ids, bi0, bj0, bw, bh in _pieces(live, i0, i1, j0, j1):
        prim, px, py = _expand(ids, bi0, bj0, bw, bh)
        cx = pixel_centre_fixed(px, bits)
        cy = pixel_centre_fixed(py, bits)
        f = fixed[prim]
        values = [edge_function(f[:, a, 0], f[:, a, 1], f[:, b, 0], f[:, b, 1], cx, cy)
                  for a, b in _EDGES]
        o = orient[prim]
        inside = np.ones(len(prim), dtype=bool)
        for e in range(3):
            inside &= o * values[e] - bias[prim, e] >= 0
        uncertain = np.zeros(len(prim), dtype=bool)
        near = np.zeros(len(prim), dtype=bool)
        for e in range(3):
            near |= np.abs(values[e]) <= reach[prim, e]
        d = np.flatnonzero(near & doubtful[prim])
        if len(d):
            uncertain[d] = _uncertain(f[d], [v[d] for v in values], o[d], bias[prim[d]],
                                      uncertainty[prim[d]], shared[prim[d]], cx[d], cy[d],
                                      same_ties)
        k = np.flatnonzero(inside)
        area = setup.area2[prim[k]].astype(np.float64)
        bary = np.stack([values[e][k] / area for e in range(3)], axis=1)
        m = np.flatnonzero(uncertain & ~inside)
        yield TriangleFragments(prim[k], px[k], py[k], bary, uncertain[k], px[m], py[m])


#: Edge e of a triangle runs from vertex _EDGES[e][0] to _EDGES[e][1], opposite vertex e.
_EDGES = ((1, 2), (2, 0), (0, 1))


def _bound_over_box(fixed: Array, r: Array, margin: Array) -> Array:
    """Per triangle and edge, the largest perturbation bound (see :func:`_uncertain`) any
    candidate centre of the triangle's widened bounding box can have: ``|p − a|₁`` is at
    most the box's L1 diameter. Centres farther than this from an edge are decided."""
    if len(fixed) == 0:
        return np.zeros((0, 3))
    diameter = (fixed.max(axis=1) - fixed.min(axis=1)).sum(axis=1) + 4 * np.ceil(margin)
    out = np.empty((len(fixed), 3))
    for e, (a, b) in enumerate(_EDGES):
        ra, rb = r[:, a], r[:, b]
        u = np.abs(fixed[:, b] - fixed[:, a]).sum(axis=1)
        out[:, e] = (ra + rb) * diameter + np.maximum(ra, rb) * u \
            + 2 * np.maximum(ra, rb) * (ra + rb)
    return out


def _uncertain(f: Array, values: list[Array], o: Array, bias: Array, r: Array,
               shared: Array, cx: Array, cy: Array, same_ties: bool) -> Array:
    """Which candidate centres a target could classify differently from us, other than
    across an inner mesh edge (see :func:`triangle_fragment_chunks` for the bound)."""
    open_doubt = np.zeros(len(o), dtype=bool)
    sure_out = np.zeros(len(o), dtype=bool)
    sure_in = np.ones(len(o), dtype=bool)
    for e, (a, b) in enumerate(_EDGES):
        ax, ay, bx, by = f[:, a, 0], f[:, a, 1], f[:, b, 0], f[:, b, 1]
        E = values[e]
        ra, rb = r[:, a], r[:, b]
        u = np.abs(bx - ax) + np.abs(by - ay)
        bound = np.minimum(  # the bound from either end, so it does not depend on direction
            (ra + rb) * (np.abs(cx - ax) + np.abs(cy - ay)) + ra * u + 2 * ra * (ra + rb),
            (ra + rb) * (np.abs(cx - bx) + np.abs(cy - by)) + rb * u + 2 * rb * (ra + rb))
        val = o * E - bias[:, e]
        decided = (np.abs(E) > bound) | ((bound == 0) & same_ties)
        sure_out |= decided & (val < 0)
        sure_in &= decided & (val >= 0)
        open_doubt |= ~decided & ~shared[:, e]
    return ~sure_out & ~sure_in & open_doubt


def rasterize_triangles(setup: TriangleSetup, uncertainty: Array, shared: Array,
                        width: int, height: int, bits: int, tie_rule: str,
                        target: Precision) -> TriangleFragments:
    """All fragments of :func:`triangle_fragment_chunks` at once (for small inputs)."""
    chunks = list(triangle_fragment_chunks(setup, uncertainty, shared, width, height, bits,
                                           tie_rule, target))
    if not chunks:
        empty = np.zeros(0, dtype=np.int64)
        return TriangleFragments(empty, empty, empty, np.zeros((0, 3)), np.zeros(0, bool),
                                 empty, empty)
    return TriangleFragments(*(np.concatenate([getattr(c, f) for c in chunks])
                               for f in ("prim", "x", "y", "bary", "uncertain", "may_x",
                                         "may_y")))


# --------------------------------------------------------------------------------------
# Lines: the diamond-exit rule
# --------------------------------------------------------------------------------------

#: The infinitesimal (ε, ε²) of the diamond-exit rule; snapped coordinates are multiples of
#: 2^-8 pixel, so a perturbation far below that acts as an infinitesimal one.
_LINE_EPS = (2.0**-20, 2.0**-40)


def perturbed_endpoints(xy: Array) -> tuple[Array, Array]:
    """The endpoints of each segment (K×2×2) moved by the diamond-exit rule's
    infinitesimal: ``s·(ε, ε²)`` for an x-major segment, ``s·(ε², ε)`` for a y-major one,
    with ``s`` the sign of the segment's travel along its major axis.

    The specification writes the perturbation for x-major segments as a fixed −(ε, ε²) and
    leaves the y-major case "self-evident"; taking it along the direction of travel is
    what Mesa's rasterizers do (a segment from x = 2.0 to 6.0 on a row of centres draws
    pixels 2..5 in either direction), and it only decides endpoints and segments that touch
    a diamond's boundary exactly.
    """
    d = xy[:, 1] - xy[:, 0]
    x_major = np.abs(d[:, 0]) >= np.abs(d[:, 1])
    sign = np.where(np.where(x_major, d[:, 0], d[:, 1]) < 0, -1.0, 1.0)
    big, small = _LINE_EPS
    eps = np.where(x_major[:, None], [big, small], [small, big]) * sign[:, None]
    return xy[:, 0] + eps, xy[:, 1] + eps


def _l1_distance_to_segment(cx: Array, cy: Array, ax: Array, ay: Array, bx: Array, by: Array
                            ) -> Array:
    """``min over t∈[0,1] of |a_x + t·d_x − c_x| + |a_y + t·d_y − c_y|``. The function is
    convex and piecewise linear in t, so its minimum is at t = 0, t = 1, or where one of
    the two terms is zero."""
    dx, dy = bx - ax, by - ay
    ts = [np.zeros_like(ax), np.ones_like(ax)]
    with np.errstate(divide="ignore", invalid="ignore"):
        ts.append(np.clip(np.where(dx != 0, (cx - ax) / np.where(dx != 0, dx, 1), 0), 0, 1))
        ts.append(np.clip(np.where(dy != 0, (cy - ay) / np.where(dy != 0, dy, 1), 0), 0, 1))
    return np.min([np.abs(ax + t * dx - cx) + np.abs(ay + t * dy - cy) for t in ts], axis=0)


@dataclass
class LineFragments:
    prim: Array
    x: Array
    y: Array
    t: Array  # screen-space parameter along the segment at the fragment
    uncertain: Array
    may_x: Array
    may_y: Array


def rasterize_lines(xy: Array, width: int, height: int, line_width: float,
                    uncertainty_px: float) -> LineFragments:
    """Diamond exit (OpenGL 4.6 §14.5.1).

    Segment ``a → b`` produces a fragment for pixel f when the perturbed segment
    (:data:`_LINE_EPS`) meets the open diamond ``|x − x_f| + |y − y_f| < ½``, unless its
    perturbed end ``b`` lies inside that diamond (so joined segments share no fragment).
    The fragment's parameter is the projection of the centre onto the segment,
    ``t = (p − a)·(b − a) / |b − a|²``. A segment is x-major when ``|Δx| ≥ |Δy|``.

    Wide lines (non-antialiased, §14.5.2.1) repeat each fragment ``round(width)`` times
    across the minor axis. Pixels whose centre lies within ``½ ± m`` of the segment (L1),
    or within ``½ + m`` of an endpoint, are ``may`` (``m`` = ``uncertainty_px`` + 1/64):
    the specification lets implementations differ there.
    """
    a, b = perturbed_endpoints(xy)
    wi = max(1, round(line_width))
    margin = uncertainty_px + 2.0**-6
    lo = np.floor(np.minimum(a, b) - 1 - wi / 2).astype(np.int64)
    hi = np.ceil(np.maximum(a, b) + 1 + wi / 2).astype(np.int64)
    i0, i1 = np.maximum(lo[:, 0], 0), np.minimum(hi[:, 0], width - 1)
    j0, j1 = np.maximum(lo[:, 1], 0), np.minimum(hi[:, 1], height - 1)
    live = np.flatnonzero((i1 >= i0) & (j1 >= j0) & np.any(a != b, axis=1))
    parts: dict[str, list[Array]] = {k: [] for k in ("p", "x", "y", "t", "u", "mx", "my")}
    for ids, bi0, bj0, bw, bh in _pieces(live, i0, i1, j0, j1):
        prim, px, py = _expand(ids, bi0, bj0, bw, bh)
        cx, cy = px + 0.5, py + 0.5
        ax, ay, bx, by = a[prim, 0], a[prim, 1], b[prim, 0], b[prim, 1]
        dist = _l1_distance_to_segment(cx, cy, ax, ay, bx, by)
        end_in = np.abs(bx - cx) + np.abs(by - cy) < 0.5
        hit = (dist < 0.5) & ~end_in
        near_end = np.minimum(np.abs(ax - cx) + np.abs(ay - cy),
                              np.abs(bx - cx) + np.abs(by - cy)) < 0.5 + margin
        uncertain = (np.abs(dist - 0.5) <= margin) | near_end
        k = np.flatnonzero(hit)
        dx, dy = bx[k] - ax[k], by[k] - ay[k]
        t = np.clip(((cx[k] - ax[k]) * dx + (cy[k] - ay[k]) * dy) / (dx * dx + dy * dy), 0, 1)
        fx, fy, fu, fp, ft = px[k], py[k], uncertain[k], prim[k], t
        if wi > 1:
            x_major = np.abs(dx) >= np.abs(dy)
            offs = np.arange(wi) - (wi - 1) // 2
            fx = (fx[:, None] + np.where(x_major[:, None], 0, offs[None])).ravel()
            fy = (fy[:, None] + np.where(x_major[:, None], offs[None], 0)).ravel()
            fp, ft = np.repeat(fp, wi), np.repeat(ft, wi)
            fu = np.ones(len(fx), dtype=bool)  # wide-line ends vary between implementations
            ok = (fx >= 0) & (fx < width) & (fy >= 0) & (fy < height)
            fx, fy, fp, ft, fu = fx[ok], fy[ok], fp[ok], ft[ok], fu[ok]
        parts["p"].append(fp)
        parts["x"].append(fx)
        parts["y"].append(fy)
        parts["t"].append(ft)
        parts["u"].append(fu)
        m = np.flatnonzero(uncertain & ~hit)
        parts["mx"].append(px[m])
        parts["my"].append(py[m])

    def cat(key: str, dtype: type = np.int64) -> Array:
        return np.concatenate(parts[key]) if parts[key] else np.zeros(0, dtype=dtype)

    return LineFragments(cat("p"), cat("x"), cat("y"), cat("t", np.float64), cat("u", bool),
                         cat("mx"), cat("my"))


# --------------------------------------------------------------------------------------
# Points
# --------------------------------------------------------------------------------------

@dataclass
class PointFragments:
    prim: Array
    x: Array
    y: Array
    uncertain: Array
    may_x: Array
    may_y: Array


def rasterize_points(xy: Array, size: float, width: int, height: int, bits: int,
                     tie_rule: str, target: Precision) -> PointFragments:
    """Points (OpenGL 4.6 §14.4): a fragment for every pixel whose centre lies inside the
    square of side ``size`` centred at the snapped point. Centres exactly on the square's
    sides follow the tie rule, as for triangles: with GL's rule the left and bottom sides are
    in, the right and top sides out (so ``left ≤ c_x < right``, ``bottom ≤ c_y < top``).

    A centre on a side is ``may`` when the target's tie rule is not ours, and so is one
    within the vertex uncertainty of a side (:func:`vertex_uncertainty`).
    """
    hx, vy = TIE_RULES[tie_rule]
    fixed = snap(xy, bits)
    unit = fixed_scale(bits)
    half = size * unit / 2.0
    unc = vertex_uncertainty(xy[:, None], np.zeros((len(xy), 1), dtype=bool), bits, target)[:, 0]
    lo = fixed - half - unc[:, None]
    hi = fixed + half + unc[:, None]
    centre0 = 1 << bits
    i0 = np.maximum(np.ceil((lo[:, 0] - centre0) / unit), 0).astype(np.int64)
    i1 = np.minimum(np.floor((hi[:, 0] - centre0) / unit), width - 1).astype(np.int64)
    j0 = np.maximum(np.ceil((lo[:, 1] - centre0) / unit), 0).astype(np.int64)
    j1 = np.minimum(np.floor((hi[:, 1] - centre0) / unit), height - 1).astype(np.int64)
    live = np.flatnonzero((i1 >= i0) & (j1 >= j0))
    hits: list[tuple[Array, Array, Array, Array]] = []
    maybes: list[tuple[Array, Array]] = []
    for ids, bi0, bj0, bw, bh in _pieces(live, i0, i1, j0, j1):
        prim, px, py = _expand(ids, bi0, bj0, bw, bh)
        inside = np.ones(len(prim), dtype=bool)
        doubt = np.zeros(len(prim), dtype=bool)
        r = unc[prim]
        for axis, c, pref in ((0, pixel_centre_fixed(px, bits), hx),
                              (1, pixel_centre_fixed(py, bits), vy)):
            d_lo = c - (fixed[prim, axis] - half)  # ≥ 0 inside the low side
            d_hi = (fixed[prim, axis] + half) - c  # ≥ 0 inside the high side
            inside &= (d_lo >= 0) & (d_hi > 0) if pref > 0 else (d_lo > 0) & (d_hi >= 0)
            near = (np.abs(d_lo) <= r) | (np.abs(d_hi) <= r)
            doubt |= near & ((r > 0) | (target.tie_rule != tie_rule))
        hits.append((prim[inside], px[inside], py[inside], doubt[inside]))
        maybes.append((px[~inside & doubt], py[~inside & doubt]))
    e = np.zeros(0, dtype=np.int64)

    def cat(rows: list[tuple[Array, ...]], i: int, empty: Array) -> Array:
        return np.concatenate([row[i] for row in rows]) if rows else empty

    return PointFragments(cat(hits, 0, e), cat(hits, 1, e), cat(hits, 2, e),
                          cat(hits, 3, np.zeros(0, bool)), cat(maybes, 0, e), cat(maybes, 1, e))


# --------------------------------------------------------------------------------------
# Attribute interpolation
# --------------------------------------------------------------------------------------

def interpolate_smooth(weights: Array, inv_w: Array, values: Array) -> Array:
    """Perspective-correct interpolation (OpenGL 4.6 eq. 14.9):

    ``f = Σ λᵢ·fᵢ/wᵢ / Σ λᵢ/wᵢ`` — attributes are affine in eye space, not on the screen;
    what is affine on the screen is ``f/w`` and ``1/w``.
    ``weights`` F×k (screen-space λ), ``inv_w`` F×k, ``values`` F×k×A.
    """
    q = weights * inv_w
    return weighted_sum(q / q.sum(axis=1, keepdims=True), values)


def interpolate_noperspective(weights: Array, values: Array) -> Array:
    """Screen-linear interpolation (GLSL ``noperspective``): ``f = Σ λᵢ·fᵢ``."""
    return weighted_sum(weights, values)


def weighted_sum(weights: Array, values: Array) -> Array:
    """``Σₖ weights[:, k]·values[:, k]`` for F×k weights and F×k×A values."""
    out = weights[:, 0, None] * values[:, 0]
    for k in range(1, weights.shape[1]):
        out += weights[:, k, None] * values[:, k]
    return out


def interpolate_flat(values: Array) -> Array:
    """Flat (GLSL ``flat``): every fragment takes the *provoking vertex*'s value — the
    last vertex of the primitive, as in GL (OpenGL 4.6 §13.6)."""
    return values[:, -1]


def line_weights(t: Array) -> Array:
    """Screen-space weights of a line's two ends at parameter t: ``(1 − t, t)``."""
    return np.stack([1.0 - t, t], axis=1)
