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
  rules (:data:`renderconf.model.precision.TIE_RULES`) are selectable.
- **Lines** follow the diamond-exit rule (OpenGL 4.6 §14.5.1), **points** the square rule
  (§14.4).

The loop over candidate pixels is vectorised: the candidates of many primitives are
examined at once, in chunks whose bounding boxes hold a bounded number of pixels
(:func:`candidate_pixels`), so memory stays bounded whatever the input. Triangles cut each
row of their box down to the span their edges allow before any pixel is formed
(:func:`row_spans`): along a row an edge function is affine in the column, so the inside
test is a bound on the column — the same exact integer test, solved once per row.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from renderconf.model.precision import TIE_RULES

Array = np.ndarray

#: Candidate pixels examined per chunk (bounds memory: about 150 bytes each). The result
#: does not depend on it; pieces this small keep a chunk's arrays in the processor's cache
#: (measured faster than 1 << 19 by about a fifth on the 1M-triangle benchmark).
CHUNK_PIXELS = 1 << 17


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


# --------------------------------------------------------------------------------------
# Candidate pixels
# --------------------------------------------------------------------------------------

def pixel_boxes(lo: Array, hi: Array, bits: int, width: int, height: int
                ) -> tuple[Array, Array, Array, Array]:
    """Pixel index ranges ``[i0, i1] × [j0, j1]`` whose centres lie in the boxes
    ``[lo, hi]`` (P×2, fixed units), clamped to the framebuffer: the centre
    ``(2i + 1)·2^b ≥ lo  ⇔  i ≥ (lo − 2^b) / 2^(b+1)``."""
    s, half = fixed_scale(bits), 1 << bits
    i0 = np.maximum(np.ceil((lo[:, 0] - half) / s), 0).astype(np.int64)
    i1 = np.minimum(np.floor((hi[:, 0] - half) / s), width - 1).astype(np.int64)
    j0 = np.maximum(np.ceil((lo[:, 1] - half) / s), 0).astype(np.int64)
    j1 = np.minimum(np.floor((hi[:, 1] - half) / s), height - 1).astype(np.int64)
    return i0, i1, j0, j1


def chunks(sizes: Array, limit: int) -> Iterator[tuple[int, int]]:
    """Consecutive index ranges whose sizes sum to at most ``limit`` (or one item)."""
    start, n = 0, len(sizes)
    csum = np.cumsum(sizes)
    while start < n:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + limit, side="right"))
        stop = max(stop, start + 1)
        yield start, stop
        start = stop


def run_offsets(sizes: Array) -> Array:
    """Each item's place in its run, for runs of ``sizes`` items one after another:
    ``0, 1, …, sizes[r] − 1`` for each run r, concatenated."""
    return np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)


def boxes_on_screen(lo: Array, hi: Array, bits: int, width: int, height: int,
                    ids: Array | None = None) -> tuple[Array, Array, Array, Array, Array]:
    """The primitives ``ids`` (all by default) whose pixel box (:func:`pixel_boxes` of
    ``[lo, hi]``) holds a pixel of the framebuffer, and the boxes ``i0, i1, j0, j1`` of all
    primitives."""
    i0, i1, j0, j1 = pixel_boxes(lo, hi, bits, width, height)
    sel = np.arange(len(lo)) if ids is None else ids
    return sel[(i1[sel] >= i0[sel]) & (j1[sel] >= j0[sel])], i0, i1, j0, j1


def _expand(ids: Array, i0: Array, j0: Array, w: Array, h: Array
            ) -> tuple[Array, Array, Array]:
    """All (primitive, i, j) of the given boxes, row-major inside each box: the boxes are
    expanded into their rows (box b's row r is ``j0_b + r``), the rows into their pixels
    (row pixel c is ``i0_b + c``), each by repetition — no division by the box width."""
    box = np.repeat(np.arange(len(ids)), h)  # each row's box
    row = run_offsets(h)
    width = w[box]
    col = run_offsets(width)
    return (np.repeat(ids[box], width), np.repeat(i0[box], width) + col,
            np.repeat(j0[box] + row, width))


def candidate_pixels(lo: Array, hi: Array, bits: int, width: int, height: int,
                     ids: Array | None = None) -> Iterator[tuple[Array, Array, Array]]:
    """``(prim, i, j)`` of every pixel whose centre lies in its primitive's box
    ``[lo, hi]`` (P×2 fixed units; only the primitives ``ids``, all by default), in
    primitive order and row-major inside a box, in pieces of about :data:`CHUNK_PIXELS`; a
    box too big for one piece is cut into bands of rows."""
    sel, i0, i1, j0, j1 = boxes_on_screen(lo, hi, bits, width, height, ids)
    w = i1[sel] - i0[sel] + 1
    h = j1[sel] - j0[sel] + 1
    for a, b in chunks(w * h, CHUNK_PIXELS):
        if b - a == 1 and w[a] * h[a] > CHUNK_PIXELS:
            rows = max(1, CHUNK_PIXELS // int(w[a]))
            for r in range(0, int(h[a]), rows):
                hh = min(rows, int(h[a]) - r)
                yield _expand(sel[a:b], i0[sel[a:b]], j0[sel[a:b]] + r, w[a:b],
                              np.array([hh]))
        else:
            yield _expand(sel[a:b], i0[sel[a:b]], j0[sel[a:b]], w[a:b], h[a:b])


# --------------------------------------------------------------------------------------
# Triangles
# --------------------------------------------------------------------------------------

#: Edge e of a triangle runs from vertex EDGES[e][0] to EDGES[e][1], opposite vertex e.
EDGES = ((1, 2), (2, 0), (0, 1))


def edge_function(ax: Array, ay: Array, bx: Array, by: Array, px: Array, py: Array) -> Array:
    """``E(p) = (b_x − a_x)(p_y − a_y) − (b_y − a_y)(p_x − a_x)``."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def edge_values(f: Array, cx: Array, cy: Array) -> list[Array]:
    """The three edge functions ``E₁₂, E₂₀, E₀₁`` of the triangles ``f`` (N×3×2) at the
    centres ``(cx, cy)`` (N each)."""
    return [edge_function(f[:, a, 0], f[:, a, 1], f[:, b, 0], f[:, b, 1], cx, cy)
            for a, b in EDGES]


#: One edge function as the affine form ``E(p) = d_x·p_y − d_y·p_x + c`` (P each).
EdgeForm = tuple[Array, Array, Array]


def edge_forms(fixed: Array) -> list[EdgeForm]:
    """The three edge functions of the triangles ``fixed`` (P×3×2 fixed units) in affine
    form: expanding :func:`edge_function`, ``E(p) = d_x·p_y − d_y·p_x + c`` with
    ``d = b − a`` and ``c = d_y·a_x − d_x·a_y``. The coordinates are integers, so this is
    the same exact value, with the constants worked out once per triangle rather than
    once per candidate pixel."""
    forms = []
    for a, b in EDGES:
        ax, ay = fixed[:, a, 0], fixed[:, a, 1]
        dx, dy = fixed[:, b, 0] - ax, fixed[:, b, 1] - ay
        forms.append((dx, dy, dy * ax - dx * ay))
    return forms


def centre_edge_forms(fixed: Array, bits: int) -> list[EdgeForm]:
    """The edge functions (:func:`edge_forms`) at pixel centres, as affine forms in the
    pixel indices: with the centre ``p = ((2i + 1)·2^b, (2j + 1)·2^b)``
    (:func:`pixel_centre_fixed`), ``E = d_x·2^(b+1)·j − d_y·2^(b+1)·i + c + (d_x − d_y)·2^b``
    — the same integer, without forming the centres of every candidate pixel."""
    return [(dx << (bits + 1), dy << (bits + 1), c + ((dx - dy) << bits))
            for dx, dy, c in edge_forms(fixed)]


def edge_values_of(forms: list[EdgeForm], prim: Array, cx: Array, cy: Array
                   ) -> list[Array]:
    """The three edge functions (:func:`edge_forms`) of the triangles ``prim`` (N) at the
    centres ``(cx, cy)`` (N each): ``d_x·c_y − d_y·c_x + c``, as :func:`edge_values`."""
    return [dx[prim] * cy - dy[prim] * cx + c[prim] for dx, dy, c in forms]


def tie_bias(fixed: Array, orient: Array, tie_rule: str) -> Array:
    """Per triangle and edge: 0 where a centre exactly on the edge is inside, else 1.

    Edge e runs from vertex e+1 to e+2 (mod 3), opposite vertex e. The inward normal of
    ``d = b − a`` is ``orient·(−d_y, d_x)``.
    """
    hx, vy = TIE_RULES[tie_rule]
    a = np.take(fixed, [1, 2, 0], axis=1)
    b = np.take(fixed, [2, 0, 1], axis=1)
    d = b - a
    nx = -d[..., 1] * orient[:, None]
    ny = d[..., 0] * orient[:, None]
    included = (hx * nx > 0) | ((nx == 0) & (vy * ny > 0))
    return np.where(included, 0, 1).astype(np.int64)


@dataclass
class TriangleFragments:
    """Fragments of a triangle list, in primitive order: ``prim``, ``x``, ``y`` (pixel,
    y up) and ``bary`` (F×3 screen-space λ at the centre)."""

    prim: Array
    x: Array
    y: Array
    bary: Array


@dataclass(frozen=True)
class TriangleSetup:
    """Per-triangle constants: snapped vertices, orientation, area and λ gradients."""

    fixed: Array  # P×3×2 int64
    orient: Array  # P, ±1
    area2: Array  # P, int64 (twice the signed area, fixed units²)
    dbary_dx: Array  # P×3: ∂λᵢ/∂x per pixel
    dbary_dy: Array  # P×3


def setup_triangles(fixed: Array, area2: Array, bits: int) -> TriangleSetup:
    """Orientation and barycentric gradients per pixel from the doubled area
    ``A₂ = E₀₁(v2)``: ``∂λᵢ/∂x = −(b_y − a_y)·S / A₂``, ``∂λᵢ/∂y = (b_x − a_x)·S / A₂`` for
    the edge a → b opposite vertex i, S the fixed units per pixel."""
    orient = np.where(area2 >= 0, 1, -1)
    a = np.take(fixed, [1, 2, 0], axis=1).astype(np.float64)
    b = np.take(fixed, [2, 0, 1], axis=1).astype(np.float64)
    s = fixed_scale(bits)
    safe = np.where(area2 == 0, 1, area2).astype(np.float64)[:, None]
    return TriangleSetup(fixed, orient, area2,
                         -(b[..., 1] - a[..., 1]) * s / safe,
                         (b[..., 0] - a[..., 0]) * s / safe)


def vertex_extremes(a: Array) -> tuple[Array, Array]:
    """The smallest and the largest value over each primitive's k vertices (``a`` is
    P×k×…): ``a.min(axis=1)`` and ``a.max(axis=1)``, taken vertex by vertex (NumPy reduces
    a short middle axis slowly; min and max are exact in any order)."""
    lo, hi = a[:, 0], a[:, 0]
    for k in range(1, a.shape[1]):
        lo, hi = np.minimum(lo, a[:, k]), np.maximum(hi, a[:, k])
    return lo, hi


def triangle_boxes(fixed: Array, margin: Array) -> tuple[Array, Array]:
    """The triangles' bounding boxes (fixed units), widened by ``⌈margin⌉`` (P)."""
    m = np.ceil(margin)[:, None].astype(np.int64)
    lo, hi = vertex_extremes(fixed)
    return lo - m, hi + m


#: One edge function along a row of pixel centres: ``E(i) = a − b·i`` (one per row).
RowForm = tuple[Array, Array]


def row_forms(forms: list[EdgeForm], prim: Array, j: Array) -> list[RowForm]:
    """The edge functions of :func:`centre_edge_forms` along the rows ``j`` of the
    triangles ``prim`` (R each): in a row the edge function is affine in the column,
    ``E(i) = D_x·j + C − D_y·i``, so ``a = D_x·j + C`` and ``b = D_y``."""
    return [(dx[prim] * j + c[prim], dy[prim]) for dx, dy, c in forms]


def row_spans(rows: list[RowForm], orient: Array, bias: Array, i0: Array, i1: Array
              ) -> tuple[Array, Array]:
    """The columns of each row whose centres the row's triangle covers, as one span
    ``[lo, hi]`` (empty when ``lo > hi``) within ``[i0, i1]`` (R each, as ``orient`` and
    the R×3 ``bias`` of the rows' triangles).

    With ``E(i) = a − b·i`` (:func:`row_forms`) the inside test ``orient·E − bias ≥ 0`` is
    ``s·i ≤ q``, ``s = orient·b`` and ``q = orient·a − bias``: an upper bound ``i ≤ ⌊q/s⌋``
    where ``s > 0``, a lower bound ``i ≥ ⌈q/s⌉`` where ``s < 0``, and all of the row or none
    where ``s = 0`` (an edge along the row). The three bounds meet in one span, as a
    triangle is convex; the divisions are integer floor divisions, so the span holds
    exactly the centres inside: strictly inside, or on an edge that the tie rule gives to
    the triangle (:func:`tie_bias`)."""
    lo, hi = i0, i1
    for e, (a, b) in enumerate(rows):
        s = orient * b
        q = orient * a - bias[:, e]
        safe = np.where(s == 0, 1, s)
        hi = np.where(s > 0, np.minimum(hi, q // safe), hi)  # ⌊q/s⌋
        lo = np.where(s < 0, np.maximum(lo, -((-q) // safe)), lo)  # ⌈q/s⌉
        hi = np.where((s == 0) & (q < 0), lo - 1, hi)
    return lo, hi


def triangle_rows(lo: Array, hi: Array, bits: int, width: int, height: int, ids: Array
                  ) -> tuple[Array, Array, Array, Array]:
    """``(prim, j, i0, i1)`` of every row of the triangles' boxes ``[lo, hi]`` (P×2 fixed
    units; the triangles ``ids``) that crosses the framebuffer, with the box's column range
    ``[i0, i1]`` (R each), in primitive order and bottom to top (:func:`pixel_boxes`)."""
    sel, i0, i1, j0, j1 = boxes_on_screen(lo, hi, bits, width, height, ids)
    h = j1[sel] - j0[sel] + 1
    prim = np.repeat(sel, h)
    return prim, run_offsets(h) + j0[prim], i0[prim], i1[prim]


def triangle_fragment_chunks(setup: TriangleSetup, width: int, height: int, bits: int,
                             tie_rule: str) -> Iterator[TriangleFragments]:
    """Cover pixel centres with triangles by edge functions (module docstring): each row
    of a triangle's bounding box is cut down to the span of centres inside
    (:func:`row_spans`), and at each centre of a span ``λᵢ = Eᵢ / A₂``. Zero-area
    triangles produce nothing.

    Fragments come in memory-bounded chunks of whole rows, in primitive order and, inside
    a triangle, row by row from the bottom and left to right in a row.
    """
    fixed, orient = setup.fixed, setup.orient
    bias = tie_bias(fixed, orient, tie_rule)
    lo, hi = triangle_boxes(fixed, np.ones(len(fixed)))
    forms = centre_edge_forms(fixed, bits)
    prim, j, i0, i1 = triangle_rows(lo, hi, bits, width, height,
                                    np.flatnonzero(setup.area2 != 0))
    for a, b in chunks(i1 - i0 + 1, CHUNK_PIXELS):
        p = prim[a:b]
        rows = row_forms(forms, p, j[a:b])
        first, last = row_spans(rows, orient[p], bias[p], i0[a:b], i1[a:b])
        n = np.maximum(last - first + 1, 0)
        px = run_offsets(n) + np.repeat(first, n)
        area = np.repeat(setup.area2[p].astype(np.float64), n)
        values = [np.repeat(ra, n) - np.repeat(rb, n) * px for ra, rb in rows]
        bary = np.stack([v / area for v in values], axis=1)
        yield TriangleFragments(np.repeat(p, n), px, np.repeat(j[a:b], n), bary)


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


def below(g: Array, nu: Array | int, nv: Array | int, x_major: Array) -> Array:
    """Whether ``g(C + e) < 0`` as ε → 0⁺, for the affine ``g(p) = n·p − c`` whose value at
    the centre C is ``g`` and whose normal is ``(n_u, n_v)`` in major/minor terms, with
    ``e = (ε, ε²)`` in window coordinates: ``g < 0``, or ``g = 0`` and ``n·e < 0``, i.e.
    ``n_x < 0``, or ``n_x = 0`` and ``n_y < 0``."""
    nu, nv = np.asarray(nu), np.asarray(nv)
    nx, ny = np.where(x_major, nu, nv), np.where(x_major, nv, nu)
    return (g < 0) | ((g == 0) & ((nx < 0) | ((nx == 0) & (ny < 0))))


def diamond_constraints(a: Array, b: Array, c: Array, h: int
                        ) -> Iterator[tuple[str, Array, Array | int, Array | int]]:
    """The ten inequalities of the diamond-exit rule at the centres ``c`` (N×2, major/minor
    fixed units) for the segments ``a → b`` (N×2 each), as ``(kind, g, n_u, n_v)``: the
    constraint holds where :func:`below` is true.

    The perturbed segment ``a − e → b − e`` meets the open diamond ``|p − c|₁ < h`` exactly
    when ``c + e`` lies inside the open hexagon ``segment ⊕ diamond``: four half-planes with
    the diamond's normals ``(±1, ±1)`` (``n·p < max(n·a, n·b) + h``, kind ``"reach"``) and
    two with the segment's (``±E(p) < h·max(|d_u|, |d_v|)``, kind ``"side"``). The end
    ``b − e`` lies in the diamond exactly when ``c + e`` lies in the open diamond around b
    (four half-planes, kind ``"end"``)."""
    for su in (1, -1):
        for sv in (1, -1):
            nc = su * c[:, 0] + sv * c[:, 1]
            reach = np.maximum(su * a[:, 0] + sv * a[:, 1], su * b[:, 0] + sv * b[:, 1])
            yield "reach", nc - reach - h, su, sv
            yield "end", nc - (su * b[:, 0] + sv * b[:, 1]) - h, su, sv
    d = b - a
    e = d[:, 0] * (c[:, 1] - a[:, 1]) - d[:, 1] * (c[:, 0] - a[:, 0])
    width = h * np.abs(d).max(axis=1)
    for s in (1, -1):
        yield "side", s * e - width, -s * d[:, 1], s * d[:, 0]


def diamond_exit(a: Array, b: Array, c: Array, x_major: Array, h: int) -> Array:
    """The diamond-exit rule: fragment where the perturbed segment meets the diamond
    (``"reach"`` and ``"side"`` constraints, :func:`diamond_constraints`) and its end does
    not lie in it (not all ``"end"`` constraints)."""
    hit = np.ones(len(c), dtype=bool)
    end = np.ones(len(c), dtype=bool)
    for kind, g, nu, nv in diamond_constraints(a, b, c, h):
        if kind == "end":
            end &= below(g, nu, nv, x_major)
        else:
            hit &= below(g, nu, nv, x_major)
    return hit & ~end


@dataclass
class LineFragments:
    """Fragments of a line list, in primitive order: ``prim``, ``x``, ``y`` (pixel, y up)
    and ``t`` (the parameter along the segment at the fragment)."""

    prim: Array
    x: Array
    y: Array
    t: Array


def line_columns(uv: Array, margin: Array | int, size_u: Array, bits: int
                 ) -> tuple[Array, Array]:
    """Major-axis pixel index range whose centres lie within ``margin`` (fixed units) of
    each segment's extent, clamped to the framebuffer."""
    s, half = fixed_scale(bits), 1 << bits
    lo = uv[:, :, 0].min(axis=1) - margin
    hi = uv[:, :, 0].max(axis=1) + margin
    return np.maximum(-((-(lo - half)) // s), 0), np.minimum((hi - half) // s, size_u - 1)


#: Minor-axis positions examined per major position, around the line (``floor(v) − 2`` to
#: ``floor(v) + 1``, v the line's minor coordinate there in pixels): the band
#: ``|minor − v| ≤ ½`` fits, with room to spare for the verifier's widened band.
BAND_ROWS = np.arange(-2, 2)


def band_candidates(uv: Array, ids: Array, u0: Array, n: Array, bits: int
                    ) -> tuple[Array, Array, Array]:
    """``(prim, u, v)`` of the pixels near the line of each segment ``ids`` at the ``n``
    major positions from ``u0``."""
    prim = np.repeat(ids, n)
    pu = u0[prim] + run_offsets(n)
    a, b = uv[prim, 0], uv[prim, 1]
    du = (b[:, 0] - a[:, 0]).astype(np.float64)
    slope = np.where(du != 0, (b[:, 1] - a[:, 1]) / np.where(du != 0, du, 1.0), 0.0)
    v_at = a[:, 1] + (pixel_centre_fixed(pu, bits) - a[:, 0]) * slope
    base = np.floor(v_at / fixed_scale(bits)).astype(np.int64)
    rows = len(BAND_ROWS)
    return (np.repeat(prim, rows), np.repeat(pu, rows),
            (base[:, None] + BAND_ROWS).ravel())


def line_candidates(uv: Array, margin: Array | int, x_major: Array, wi: int, width: int,
                    height: int, bits: int) -> Iterator[tuple[Array, Array, Array, Array]]:
    """``(prim, p, a, b)`` in memory-bounded pieces: the candidate pixels ``p`` (N×2,
    major/minor indices) of the segments ``uv`` (K×2×2 major/minor fixed units) whose
    centres lie within ``margin`` of a segment's extent along the major axis, near its
    line along the minor, and inside the framebuffer (counting a wide line's column), with
    each candidate's segment ends ``a``, ``b``. Zero-length segments have none."""
    size_u = np.where(x_major, width, height)
    size_v = np.where(x_major, height, width)
    u0, u1 = line_columns(uv, margin, size_u, bits)
    live = np.flatnonzero((u1 >= u0) & np.any(uv[:, 0] != uv[:, 1], axis=1))
    n = u1[live] - u0[live] + 1
    for g0, g1 in chunks(n * len(BAND_ROWS), CHUNK_PIXELS):
        prim, pu, pv = band_candidates(uv, live[g0:g1], u0, n[g0:g1], bits)
        inside = (pv >= -(wi - 1)) & (pv < size_v[prim])
        prim, p = prim[inside], np.stack([pu[inside], pv[inside]], axis=1)
        yield prim, p, uv[prim, 0], uv[prim, 1]


def replicate(prim: Array, pu: Array, pv: Array, x_major: Array, wi: int, width: int,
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


def offset_segments(fixed: Array, x_major: Array, wi: int, bits: int) -> Array:
    """K×2×2 (major, minor) endpoints of the segments a line of width ``wi`` rasterizes:
    moved by ``−(wi − 1)/2`` pixel along the minor axis."""
    uv = to_major_minor(fixed, x_major[:, None]).astype(np.int64)
    uv[..., 1] -= (wi - 1) * (1 << bits)
    return uv


def line_width_pixels(line_width: float) -> int:
    """The width a line is drawn with: rounded, at least 1 (OpenGL 4.6 §14.5.2.1)."""
    return max(1, round(line_width))


def rasterize_lines(fixed: Array, width: int, height: int, line_width: float, bits: int
                    ) -> LineFragments:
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

    Wide lines (§14.5.2.1, :func:`line_width_pixels`): the segment offset by
    ``−(w − 1)/2`` pixel along its minor axis is rasterized, and each of its fragments
    becomes a column (a row, for y-major segments) of ``w`` fragments, the lowest being the
    offset segment's.

    The fragment's parameter is the projection of its centre onto the segment,
    ``t = (p − p_a)·(p_b − p_a) / |p_b − p_a|²`` (for a wide line, of its column's lowest
    fragment onto the offset segment).
    """
    wi = line_width_pixels(line_width)
    x_major = line_x_major(fixed)
    uv = offset_segments(fixed, x_major, wi, bits)
    parts: list[tuple[Array, ...]] = []
    for prim, p, a, b in line_candidates(uv, fixed_scale(bits), x_major, wi, width, height,
                                         bits):
        c = pixel_centre_fixed(p, bits)
        k = np.flatnonzero(diamond_exit(a, b, c, x_major[prim], 1 << bits))
        d = (b[k] - a[k]).astype(np.float64)
        t = np.clip(((c[k] - a[k]) * d).sum(axis=1) / (d * d).sum(axis=1), 0.0, 1.0)
        parts.append(replicate(prim[k], p[k, 0], p[k, 1], x_major, wi, width, height, t))
    if not parts:
        e = np.zeros(0, dtype=np.int64)
        return LineFragments(e, e, e, np.zeros(0))
    return LineFragments(*(np.concatenate([q[i] for q in parts]) for i in range(4)))


# --------------------------------------------------------------------------------------
# Points
# --------------------------------------------------------------------------------------

@dataclass
class PointFragments:
    """Fragments of a point list, in primitive order: ``prim``, ``x``, ``y``."""

    prim: Array
    x: Array
    y: Array


def point_squares(xy: Array, size: float, bits: int) -> tuple[Array, float]:
    """The snapped centres (P×2 fixed units) and the half side (fixed units) of the points'
    squares."""
    return snap(xy, bits), size * fixed_scale(bits) / 2.0


def point_sides(fixed: Array, half: float, c: Array) -> tuple[Array, Array]:
    """Signed distances (fixed units) of the centres' coordinate ``c`` from a square's
    low and high side along one axis: both ≥ 0 inside (``fixed`` the squares' centres)."""
    return c - (fixed - half), (fixed + half) - c


def inside_sides(d_lo: Array, d_hi: Array, preference: int) -> Array:
    """Inside along one axis, with the tie rule's preference for that axis (+1: the low
    side is in and the high side out, ``low ≤ c < high``; −1 the other way round)."""
    return (d_lo >= 0) & (d_hi > 0) if preference > 0 else (d_lo > 0) & (d_hi >= 0)


def rasterize_points(xy: Array, size: float, width: int, height: int, bits: int,
                     tie_rule: str) -> PointFragments:
    """Points (OpenGL 4.6 §14.4): a fragment for every pixel whose centre lies inside the
    square of side ``size`` centred at the snapped point. Centres exactly on the square's
    sides follow the tie rule, as for triangles: with GL's rule the left and bottom sides are
    in, the right and top sides out (so ``left ≤ c_x < right``, ``bottom ≤ c_y < top``).
    """
    preference = TIE_RULES[tie_rule]
    fixed, half = point_squares(xy, size, bits)
    hits: list[tuple[Array, Array, Array]] = []
    for prim, px, py in candidate_pixels(fixed - half, fixed + half, bits, width, height):
        inside = np.ones(len(prim), dtype=bool)
        for axis, c in ((0, pixel_centre_fixed(px, bits)), (1, pixel_centre_fixed(py, bits))):
            inside &= inside_sides(*point_sides(fixed[prim, axis], half, c), preference[axis])
        hits.append((prim[inside], px[inside], py[inside]))
    if not hits:
        e = np.zeros(0, dtype=np.int64)
        return PointFragments(e, e, e)
    return PointFragments(*(np.concatenate([h[i] for h in hits]) for i in range(3)))


# --------------------------------------------------------------------------------------
# Attribute interpolation
# --------------------------------------------------------------------------------------

def interpolate_smooth(weights: Array, inv_w: Array, values: Array) -> Array:
    """Perspective-correct interpolation (OpenGL 4.6 eq. 14.9):

    ``f = Σ λᵢ·fᵢ/wᵢ / Σ λᵢ/wᵢ`` — attributes are affine in eye space, not on the screen;
    what is affine on the screen is ``f/w`` and ``1/w``.
    ``weights`` F×k (screen-space λ), ``inv_w`` F×k, ``values`` F×k×A; ``weights`` may
    carry leading axes (S×F×k: the fragments at S sample positions), and the result then
    does too (S×F×A).
    """
    q = weights * inv_w
    return weighted_sum(q / vertex_sum(q)[..., None], values)


def vertex_sum(q: Array) -> Array:
    """``Σₖ q[…, k]`` over the k vertices of …×k ``q`` (the last axis), added in vertex
    order: ``(q₀ + q₁) + q₂``."""
    out = q[..., 0].copy()
    for k in range(1, q.shape[-1]):
        out += q[..., k]
    return out


def interpolate_noperspective(weights: Array, values: Array) -> Array:
    """Screen-linear interpolation (GLSL ``noperspective``): ``f = Σ λᵢ·fᵢ``."""
    return weighted_sum(weights, values)


def weighted_sum(weights: Array, values: Array) -> Array:
    """``Σₖ weights[…, k]·values[:, k]`` for F×k weights and F×k×A values, added in
    vertex order. Weights with leading axes (S×F×k) give S×F×A: each leading index is
    one set of weights for the same values."""
    out = weights[..., 0, None] * values[:, 0]
    term = np.empty_like(out)  # one buffer for every vertex's term
    for k in range(1, weights.shape[-1]):
        out += np.multiply(weights[..., k, None], values[:, k], out=term)
    return out


def interpolate_flat(values: Array) -> Array:
    """Flat (GLSL ``flat``): every fragment takes the *provoking vertex*'s value — the
    last vertex of the primitive, as in GL (OpenGL 4.6 §13.6)."""
    return values[:, -1]


def line_weights(t: Array) -> Array:
    """Screen-space weights of a line's two ends at parameter t: ``(1 − t, t)``."""
    return np.stack([1.0 - t, t], axis=1)
