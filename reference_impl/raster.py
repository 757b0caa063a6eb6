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

def line_x_major(fixed: Array) -> Array:
    """Per segment (K×2×2): x-major when its slope lies in [−1, 1] (``|Δy| ≤ |Δx|``)."""
    d = fixed[:, 1] - fixed[:, 0]
    return np.abs(d[:, 1]) <= np.abs(d[:, 0])


def to_major_minor(xy: Array, x_major: Array) -> Array:
    """(x, y) → (u, v) = (major, minor): unchanged where ``x_major``, swapped elsewhere. The
    same map takes (u, v) back to (x, y). ``x_major`` broadcasts against ``xy[..., 0]``."""
    return np.where(np.asarray(x_major)[..., None], xy, xy[..., ::-1])


def _below(g: Array, nx: Array | int, ny: Array | int) -> Array:
    """Whether ``g(C + e) < 0`` as ε → 0⁺, for the affine ``g(p) = n·p − c`` whose value at
    the centre C is ``g``, with ``e = (ε, ε²)`` in window coordinates: ``g < 0``, or
    ``g = 0`` and ``n·e < 0``, i.e. ``n_x < 0``, or ``n_x = 0`` and ``n_y < 0``."""
    nx, ny = np.asarray(nx), np.asarray(ny)
    return (g < 0) | ((g == 0) & ((nx < 0) | ((nx == 0) & (ny < 0))))


def _sides(g: Array, nu: Array | int, nv: Array | int, x_major: Array, bound: Array
           ) -> tuple[Array, Array, Array]:
    """``(below, surely below, surely not below)`` of one constraint (:func:`_below`) whose
    normal is ``(n_u, n_v)`` in major/minor terms, when the target's endpoints may move so
    far that ``g`` changes by up to ``bound``."""
    nu, nv = np.asarray(nu), np.asarray(nv)
    below = _below(g, np.where(x_major, nu, nv), np.where(x_major, nv, nu))
    decided = (np.abs(g) > bound) | (bound == 0)
    return below, decided & below, decided & ~below


def _segment_bound(a: Array, b: Array, r: Array, c: Array) -> Array:
    """How far ``E(c) = d_u(c_v − a_v) − d_v(c_u − a_u)`` (d = b − a) can change when a and
    b move by at most ``r[:, 0]``, ``r[:, 1]`` (L∞): the bound of a triangle's edge function
    (:func:`triangle_fragment_chunks`), taken from either end."""
    ra, rb = r[:, 0], r[:, 1]
    u = np.abs(b - a).sum(axis=1)
    return np.minimum((ra + rb) * np.abs(c - a).sum(axis=1) + ra * u + 2 * ra * (ra + rb),
                      (ra + rb) * np.abs(c - b).sum(axis=1) + rb * u + 2 * rb * (ra + rb))


def _corner_slack(d: Array) -> Array:
    """How far (as a change of ``E``) a conformant parallelogram's long sides may pass from
    the band's: one fixed unit (half a subpixel step) along the minor axis, ``|d_u|``, for a
    sloped segment; none for a horizontal or vertical one.

    GL lets implementations draw lines by other algorithms (OpenGL 4.6 §14.5.1, rules 1–4).
    The usual one draws the band ``|minor − line(major)| < ½`` as a parallelogram whose
    corners are moved along the line to where the diamond test says the line starts and
    ends, and snapped to the subpixel grid (llvmpipe does): on a sloped line a corner then
    lies up to half a subpixel step off it, and a centre that close to the band's boundary
    may go either way. On horizontal and vertical lines the corners stay on the line."""
    sloped = (d[:, 0] != 0) & (d[:, 1] != 0)
    return np.where(sloped, np.abs(d[:, 0]), 0)


def _diamond_exit(a: Array, b: Array, r: Array, c: Array, x_major: Array, h: int
                  ) -> tuple[Array, Array]:
    """The diamond-exit rule at N candidate centres ``c`` (N×2, major/minor fixed units,
    ``x_major`` saying which is which) for the segments ``a → b`` (N×2 each):
    ``(fragment, doubtful)``.

    The perturbed segment ``a − e → b − e`` meets the open diamond ``|p − c|₁ < h`` exactly
    when ``c + e`` lies inside the open hexagon ``segment ⊕ diamond``: four half-planes with
    the diamond's normals ``(±1, ±1)`` (``n·p < max(n·a, n·b) + h``) and two with the
    segment's (``±E(p) < h·max(|d_u|, |d_v|)``). The end ``b − e`` lies in the diamond
    exactly when ``c + e`` lies in the open diamond around b. Each of the ten
    inequalities is decided exactly by :func:`_below`. ``doubtful``: the outcome could
    change when the target's endpoints lie up to ``r`` (N×2, L∞) from ours, or, on a
    sloped segment, when its band's sides pass up to half a subpixel step off
    (:func:`_corner_slack`).
    """
    n = len(c)
    d = b - a
    ra, rb = r[:, 0], r[:, 1]
    hit, hit_sure, hit_never = np.ones(n, bool), np.ones(n, bool), np.zeros(n, bool)
    end, end_sure, end_never = np.ones(n, bool), np.ones(n, bool), np.zeros(n, bool)
    for su in (1, -1):
        for sv in (1, -1):
            nc = su * c[:, 0] + sv * c[:, 1]
            reach = np.maximum(su * a[:, 0] + sv * a[:, 1], su * b[:, 0] + sv * b[:, 1])
            below, yes, no = _sides(nc - reach - h, su, sv, x_major, 2 * np.maximum(ra, rb))
            hit, hit_sure, hit_never = hit & below, hit_sure & yes, hit_never | no
            below, yes, no = _sides(nc - (su * b[:, 0] + sv * b[:, 1]) - h, su, sv, x_major,
                                   2 * rb)
            end, end_sure, end_never = end & below, end_sure & yes, end_never | no
    e = d[:, 0] * (c[:, 1] - a[:, 1]) - d[:, 1] * (c[:, 0] - a[:, 0])
    width = h * np.abs(d).max(axis=1)
    bound = _segment_bound(a, b, r, c) + h * (ra + rb) + _corner_slack(d)
    for s in (1, -1):
        below, yes, no = _sides(s * e - width, -s * d[:, 1], s * d[:, 0], x_major, bound)
        hit, hit_sure, hit_never = hit & below, hit_sure & yes, hit_never | no
    fragment = hit & ~end
    sure = (hit_sure & end_never) | hit_never | end_sure
    return fragment, ~sure


def _in_band(a: Array, b: Array, r: Array, c: Array, h: int) -> Array:
    """Centres within the closed band of half-width ½ pixel, measured along the minor axis,
    around the segment's infinite line (``|E(c)| ≤ h·|d_u|``; both rows where the line
    passes through a diamond corner), widened by the endpoints' uncertainty and the corner
    slack (:func:`_corner_slack`); for a segment of zero length, the centres whose closed
    diamond holds the point."""
    d = b - a
    e = d[:, 0] * (c[:, 1] - a[:, 1]) - d[:, 1] * (c[:, 0] - a[:, 0])
    ra, rb = r[:, 0], r[:, 1]
    length = np.abs(d).max(axis=1)
    band = np.abs(e) <= h * length + _segment_bound(a, b, r, c) + h * (ra + rb) \
        + _corner_slack(d)
    point = np.abs(c - a).sum(axis=1) <= h + 2 * np.maximum(ra, rb)
    return np.where(length == 0, point, band)


#: Segments whose end latitude is worked out at once (about 30 candidates each).
_END_GROUP = 1 << 14


def _end_latitude(uv: Array, r: Array, x_major: Array, bits: int
                  ) -> tuple[Array, Array, Array]:
    """Where a target may differ from the rule at a segment's ends: ``(prim, u, v)`` pixel
    indices in major/minor terms, before wide-line replication.

    The first and last fragment of a segment along its major axis may be left out, and one
    more fragment may precede the first or follow the last (OpenGL 4.6 §14.5.1 lets other
    algorithms differ by one fragment in number and one unit in position; llvmpipe draws a
    parallelogram with the triangle fill rule and differs exactly there, taking either row
    where the line passes through a diamond corner). These are the
    pixels of the major-axis positions ``first − 1, first, last, last + 1`` inside the band
    (:func:`_in_band`). The rule's first fragment lies within a pixel of the segment's
    smaller major coordinate, its last within a pixel of the larger, so the rule is evaluated
    at five positions around each end, three minor positions each. A segment that produces
    no fragment at all may produce one: band pixels within a pixel of its extent.
    """
    s, h = fixed_scale(bits), 1 << bits
    out: list[tuple[Array, Array, Array]] = []
    steps = np.arange(-2, 3)
    for g0 in range(0, len(uv), _END_GROUP):
        a, b = uv[g0:g0 + _END_GROUP, 0], uv[g0:g0 + _END_GROUP, 1]
        k = len(a)
        cols = np.concatenate([(a[:, 0] // s)[:, None] + steps, (b[:, 0] // s)[:, None] + steps],
                              axis=1)  # K×10
        cu = pixel_centre_fixed(cols, bits)
        du = (b[:, 0] - a[:, 0]).astype(np.float64)
        slope = np.where(du != 0, (b[:, 1] - a[:, 1]) / np.where(du != 0, du, 1), 0.0)
        v_at = a[:, 1, None] + slope[:, None] * (cu - a[:, 0, None])
        rows = np.floor(v_at / s).astype(np.int64)[..., None] + np.arange(-1, 2)  # K×10×3
        pu = np.broadcast_to(cols[..., None], rows.shape).reshape(k, -1)
        pv = rows.reshape(k, -1)
        prim = np.repeat(np.arange(k), pu.shape[1])
        c = np.stack([pixel_centre_fixed(pu.ravel(), bits), pixel_centre_fixed(pv.ravel(), bits)],
                     axis=1)
        frag, _ = _diamond_exit(a[prim], b[prim], r[g0 + prim], c, x_major[g0 + prim], h)
        frag = frag.reshape(k, -1)
        big = np.iinfo(np.int64).max
        first = np.where(frag, pu, big).min(axis=1, initial=big)
        last = np.where(frag, pu, -big).max(axis=1, initial=-big)
        have = (first <= last)[:, None]
        at_end = (((pu == first[:, None]) | (pu == first[:, None] - 1))
                  | ((pu == last[:, None]) | (pu == last[:, None] + 1)))
        lo = np.minimum(a[:, 0], b[:, 0])[:, None]
        hi = np.maximum(a[:, 0], b[:, 0])[:, None]
        cuu = pixel_centre_fixed(pu, bits)
        near = np.abs(cuu - np.clip(cuu, lo, hi)) <= s
        where = np.where(have, at_end, near).ravel()
        where &= _in_band(a[prim], b[prim], r[g0 + prim], c, h)
        out.append((g0 + prim[where], pu.ravel()[where], pv.ravel()[where]))
    if not out:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    return tuple(np.concatenate([o[i] for o in out]) for i in range(3))  # type: ignore


@dataclass
class LineFragments:
    """Fragments of a line list, in primitive order: ``prim``, ``x``, ``y`` (pixel, y up),
    ``t`` (the parameter along the segment at the fragment), ``uncertain`` (the target's
    endpoints could change this fragment); and the pixels (``may_x``, ``may_y``) where a
    target may differ from the reference: the segments' ends, and the pixels its endpoints'
    uncertainty could add."""

    prim: Array
    x: Array
    y: Array
    t: Array
    uncertain: Array
    may_x: Array
    may_y: Array


def _line_columns(uv: Array, r: Array, size_u: Array, bits: int) -> tuple[Array, Array]:
    """Major-axis pixel index range whose centres lie within a pixel (plus the endpoints'
    uncertainty) of each segment's extent, clamped to the framebuffer."""
    s, half = fixed_scale(bits), 1 << bits
    margin = s + np.ceil(r.max(axis=1)).astype(np.int64)
    lo = uv[:, :, 0].min(axis=1) - margin
    hi = uv[:, :, 0].max(axis=1) + margin
    return np.maximum(-((-(lo - half)) // s), 0), np.minimum((hi - half) // s, size_u - 1)


#: Minor-axis positions examined per major position, around the line (``floor(v) − 2`` to
#: ``floor(v) + 1``, v the line's minor coordinate there in pixels): the band
#: ``|minor − v| ≤ ½`` widened by the endpoints' uncertainty (far below a pixel) fits.
_BAND_ROWS = np.arange(-2, 2)


def _band_candidates(uv: Array, ids: Array, u0: Array, n: Array, bits: int
                     ) -> tuple[Array, Array, Array]:
    """``(prim, u, v)`` of the pixels near the line of each segment ``ids`` at the ``n``
    major positions from ``u0``."""
    prim = np.repeat(ids, n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    pu = u0[prim] + k
    a, b = uv[prim, 0], uv[prim, 1]
    du = (b[:, 0] - a[:, 0]).astype(np.float64)
    slope = np.where(du != 0, (b[:, 1] - a[:, 1]) / np.where(du != 0, du, 1.0), 0.0)
    v_at = a[:, 1] + (pixel_centre_fixed(pu, bits) - a[:, 0]) * slope
    base = np.floor(v_at / fixed_scale(bits)).astype(np.int64)
    rows = len(_BAND_ROWS)
    return (np.repeat(prim, rows), np.repeat(pu, rows),
            (base[:, None] + _BAND_ROWS).ravel())


def _replicate(prim: Array, pu: Array, pv: Array, x_major: Array, wi: int, width: int,
               height: int, *extra: Array) -> tuple[Array, ...]:
    """A wide line's column of ``wi`` fragments above each (major/minor) pixel, in (x, y),
    inside the framebuffer: ``(prim, x, y, *extra)``."""
    if wi > 1:
        k = np.arange(wi)
        pv = (pv[:, None] + k).ravel()
        pu, prim = np.repeat(pu, wi), np.repeat(prim, wi)
        extra = tuple(np.repeat(x, wi) for x in extra)
    xy = to_major_minor(np.stack([pu, pv], axis=1), x_major[prim])
    ok = (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
    return (prim[ok], xy[ok, 0], xy[ok, 1], *(x[ok] for x in extra))


def _offset_segments(fixed: Array, x_major: Array, wi: int, bits: int) -> Array:
    """K×2×2 (major, minor) endpoints of the segments a line of width ``wi`` rasterizes:
    moved by ``−(wi − 1)/2`` pixel along the minor axis."""
    uv = to_major_minor(fixed, x_major[:, None]).astype(np.int64)
    uv[..., 1] -= (wi - 1) * (1 << bits)
    return uv


def _line_pass(fixed: Array, r: Array, x_major: Array, wi: int, width: int, height: int,
               bits: int) -> tuple[dict[str, Array], tuple[Array, Array, Array]]:
    """The rule's fragments of every segment, drawn as ``x_major`` says: a dict of ``prim``,
    ``x``, ``y``, ``t``, ``uncertain``, ``may_x``, ``may_y`` (the doubtful pixels that are
    not fragments); and the end latitude ``(prim, x, y)``."""
    h = 1 << bits
    uv = _offset_segments(fixed, x_major, wi, bits)
    size_u = np.where(x_major, width, height)
    size_v = np.where(x_major, height, width)
    u0, u1 = _line_columns(uv, r, size_u, bits)
    live = np.flatnonzero((u1 >= u0) & np.any(uv[:, 0] != uv[:, 1], axis=1))
    n = u1[live] - u0[live] + 1
    keys = ("prim", "x", "y", "t", "uncertain", "may_x", "may_y")
    parts: dict[str, list[Array]] = {k: [] for k in keys}
    for g0, g1 in _chunks(n * len(_BAND_ROWS), CHUNK_PIXELS):
        prim, pu, pv = _band_candidates(uv, live[g0:g1], u0, n[g0:g1], bits)
        inside = (pv >= -(wi - 1)) & (pv < size_v[prim])
        prim, p = prim[inside], np.stack([pu[inside], pv[inside]], axis=1)
        c = pixel_centre_fixed(p, bits)
        a, b = uv[prim, 0], uv[prim, 1]
        frag, doubt = _diamond_exit(a, b, r[prim], c, x_major[prim], h)
        k = np.flatnonzero(frag)
        d = (b[k] - a[k]).astype(np.float64)
        t = np.clip(((c[k] - a[k]) * d).sum(axis=1) / (d * d).sum(axis=1), 0.0, 1.0)
        got = _replicate(prim[k], p[k, 0], p[k, 1], x_major, wi, width, height, t, doubt[k])
        m = np.flatnonzero(doubt & ~frag)
        got += _replicate(prim[m], p[m, 0], p[m, 1], x_major, wi, width, height)[1:]
        for key, v in zip(keys, got, strict=True):
            parts[key].append(v)
    empty = {"t": np.zeros(0), "uncertain": np.zeros(0, dtype=bool)}
    out = {k: np.concatenate(v) if v else empty.get(k, np.zeros(0, dtype=np.int64))
           for k, v in parts.items()}
    ep, eu, ev = _end_latitude(uv, r, x_major, bits)
    return out, _replicate(ep, eu, ev, x_major, wi, width, height)  # type: ignore[return-value]


def rasterize_lines(fixed: Array, uncertainty: Array, width: int, height: int,
                    line_width: float, bits: int) -> LineFragments:
    """Lines by the diamond-exit rule (OpenGL 4.6 §14.5.1), exactly.

    Conventions: window coordinates, y up; pixel f has its centre at ``(i + ½, j + ½)`` and
    the open diamond ``R_f = {p : |x − x_f| + |y − y_f| < ½}``. The endpoints ``fixed``
    (K×2×2) are the snapped fixed-point coordinates (:func:`snap`), so every decision is
    integer arithmetic. A segment is x-major when its slope lies in [−1, 1], else y-major.

    The rule: segment ``p_a → p_b`` produces fragment f when the segment from ``p_a − e``
    to ``p_b − e`` meets ``R_f`` and ``p_b − e`` does not lie in ``R_f``, with the
    infinitesimal ``e = (ε, ε²)``, as the specification gives it, for every segment. The
    perturbation is the same whichever way a segment runs; only the half-open end depends
    on the direction, as the rule says, so that joined segments share no fragment. Moving
    the segment by ``−e`` is moving the sample by ``+e``, which is GL's triangle tie rule
    (left and bottom edges in): along its length a line covers exactly the centres of the
    parallelogram ``|minor − line(major)| < ½`` under the triangle fill rule, as llvmpipe
    draws lines. A segment on a pixel edge (y = 2 from x = 1 to x = 5) is moved down by ε²
    and draws row 1, in either direction.

    Wide lines (§14.5.2.1; the width rounded, at least 1): the segment offset by
    ``−(w − 1)/2`` pixel along its minor axis is rasterized, and each of its fragments
    becomes a column (a row, for y-major segments) of ``w`` fragments, the lowest being the
    offset segment's.

    Coverage classes: ``uncertainty`` (K×2, fixed units, L∞, :func:`vertex_uncertainty`)
    bounds how far the target's snapped endpoints may lie from ours; a pixel whose outcome
    could then change is ``may``, and so are the pixels at either end of a segment, where
    the specification lets implementations differ (:func:`_end_latitude`). A segment whose
    slope is within that uncertainty of ±1 may be drawn as the other kind: the other kind's
    ends (and, for a wide line, all of its pixels) are ``may`` too. Along the length the
    rule decides: ``must`` or ``must-not``.

    The fragment's parameter is the projection of its centre onto the segment,
    ``t = (p − p_a)·(p_b − p_a) / |p_b − p_a|²`` (for a wide line, of its column's lowest
    fragment onto the offset segment).
    """
    wi = max(1, round(line_width))
    x_major = line_x_major(fixed)
    r = np.asarray(uncertainty, dtype=np.float64).reshape(len(fixed), 2)
    out, (_, ex, ey) = _line_pass(fixed, r, x_major, wi, width, height, bits)
    may_x, may_y = [out["may_x"], ex], [out["may_y"], ey]
    d = np.abs(fixed[:, 1] - fixed[:, 0]) if len(fixed) else np.zeros((0, 2), np.int64)
    amb = np.flatnonzero((np.abs(d[:, 0] - d[:, 1]) <= 2 * r.sum(axis=1)) & (r.sum(axis=1) > 0))
    if len(amb):
        other, (_, ox, oy) = _line_pass(fixed[amb], r[amb], ~x_major[amb], wi, width, height,
                                        bits)
        may_x += [other["may_x"], ox]
        may_y += [other["may_y"], oy]
        if wi > 1:
            may_x.append(other["x"])
            may_y.append(other["y"])
    return LineFragments(out["prim"], out["x"], out["y"], out["t"], out["uncertain"],
                         np.concatenate(may_x), np.concatenate(may_y))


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
