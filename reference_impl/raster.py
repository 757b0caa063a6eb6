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


def shared_edges(fixed: Array, orient: Array) -> Array:
    """Per triangle and edge: True when the same edge, traversed the other way round after
    making both triangles counter-clockwise, belongs to another triangle of the list — an
    inner edge of a mesh, whose pixels one of the two neighbours is sure to cover."""
    n = len(fixed)
    if n == 0:
        return np.zeros((0, 3), dtype=bool)
    a = fixed[:, [1, 2, 0]]
    b = fixed[:, [2, 0, 1]]
    ccw_a = np.where(orient[:, None, None] > 0, a, b)
    ccw_b = np.where(orient[:, None, None] > 0, b, a)

    def key(p: Array, q: Array) -> Array:
        return np.stack([p[..., 0], p[..., 1], q[..., 0], q[..., 1]], axis=-1).reshape(-1, 4)

    fwd = key(ccw_a, ccw_b)
    rev = key(ccw_b, ccw_a)
    both = np.concatenate([fwd, rev])
    _, inverse = np.unique(both, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    present = np.zeros(inverse.max() + 1, dtype=bool)
    present[inverse[: len(fwd)]] = True
    return present[inverse[len(fwd):]].reshape(n, 3)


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


def rasterize_triangles(setup: TriangleSetup, uncertainty: Array, shared: Array,
                        width: int, height: int, bits: int, tie_rule: str,
                        target: Precision) -> TriangleFragments:
    """Cover pixel centres with triangles by edge functions (module docstring).

    ``uncertainty`` (P×3, fixed units) bounds how far the target's snapped vertices may
    lie from ours (:func:`vertex_uncertainty`). Under a perturbation of ``a`` and ``b`` by
    at most ``r_a``, ``r_b`` (L∞) an edge function changes by at most
    ``(r_a + r_b)(|p_x − a_x| + |p_y − a_y|) + r_a(|b_x − a_x| + |b_y − a_y|) + 2r_a(r_a + r_b)``;
    a centre within that bound of an edge is ``may`` (so is one exactly on an edge when the
    target's tie rule is not ours). Zero-area triangles produce nothing.
    """
    fixed, orient = setup.fixed, setup.orient
    live = np.flatnonzero(setup.area2 != 0)
    bias = tie_bias(fixed, orient, tie_rule)
    same_ties = target.tie_rule == tie_rule
    margin = uncertainty.max(axis=1) * 2 + 1 if len(uncertainty) else np.zeros(0)
    i0, i1, j0, j1 = _bboxes(fixed, margin, bits, width, height)
    live = live[(i1[live] >= i0[live]) & (j1[live] >= j0[live])]
    out: dict[str, list[Array]] = {k: [] for k in ("prim", "x", "y", "bary", "unc", "mx", "my")}
    ea = [1, 2, 0]
    eb = [2, 0, 1]
    for ids, bi0, bj0, bw, bh in _pieces(live, i0, i1, j0, j1):
        prim, px, py = _expand(ids, bi0, bj0, bw, bh)
        cx = pixel_centre_fixed(px, bits)
        cy = pixel_centre_fixed(py, bits)
        f = fixed[prim]
        o = orient[prim]
        values, undecided_open = [], np.zeros(len(prim), dtype=bool)
        sure_out = np.zeros(len(prim), dtype=bool)
        sure_in = np.ones(len(prim), dtype=bool)
        for e in range(3):
            ax, ay = f[:, ea[e], 0], f[:, ea[e], 1]
            bx, by = f[:, eb[e], 0], f[:, eb[e], 1]
            E = edge_function(ax, ay, bx, by, cx, cy)
            values.append(E)
            ra = uncertainty[prim, ea[e]]
            rb = uncertainty[prim, eb[e]]
            bound = ((ra + rb) * (np.abs(cx - ax) + np.abs(cy - ay))
                     + ra * (np.abs(bx - ax) + np.abs(by - ay)) + 2 * ra * (ra + rb))
            val = o * E - bias[prim, e]
            decided = (np.abs(E) > bound) | ((bound == 0) & same_ties)
            sure_out |= decided & (val < 0)
            sure_in &= decided & (val >= 0)
            undecided_open |= ~decided & ~shared[prim, e]
        inside = np.ones(len(prim), dtype=bool)
        for e in range(3):
            inside &= orient[prim] * values[e] - bias[prim, e] >= 0
        may = ~sure_out & ~sure_in
        uncertain = may & undecided_open
        k = np.flatnonzero(inside)
        area = setup.area2[prim[k]].astype(np.float64)
        bary = np.stack([values[e][k] / area for e in range(3)], axis=1)
        out["prim"].append(prim[k])
        out["x"].append(px[k])
        out["y"].append(py[k])
        out["bary"].append(bary)
        out["unc"].append(uncertain[k])
        m = np.flatnonzero(uncertain & ~inside)
        out["mx"].append(px[m])
        out["my"].append(py[m])

    def cat(key: str, shape: tuple[int, ...] = (0,), dtype: type = np.int64) -> Array:
        return np.concatenate(out[key]) if out[key] else np.zeros(shape, dtype=dtype)

    return TriangleFragments(cat("prim"), cat("x"), cat("y"), cat("bary", (0, 3), np.float64),
                             cat("unc", (0,), bool), cat("mx"), cat("my"))


# --------------------------------------------------------------------------------------
# Lines: the diamond-exit rule
# --------------------------------------------------------------------------------------

#: The GL specification perturbs line endpoints by −(ε, ε²) to settle endpoints and
#: segments that touch a diamond's boundary exactly. Snapped coordinates are multiples of
#: 2^-8 pixel, so a perturbation far below that settles every such case the same way.
_LINE_EPS = (2.0**-20, 2.0**-40)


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
    """Diamond exit (OpenGL 4.6 §14.5.1): segment ``a → b`` produces a fragment for pixel
    f when the perturbed segment meets the open diamond ``|x − x_f| + |y − y_f| < ½``, unless
    its perturbed end ``b`` lies inside that diamond (so that joined segments share no
    fragment). The fragment's parameter is the projection of the centre onto the segment,
    ``t = (p − a)·(b − a) / |b − a|²``.

    Wide lines (non-antialiased, §14.5.2.1) repeat each fragment ``round(width)`` times
    across the minor axis. Pixels whose centre lies within ``½ ± m`` of the segment (L1),
    or within ``½ + m`` of an endpoint, are ``may`` (``m`` = ``uncertainty_px`` + 1/64):
    the specification lets implementations differ there.
    """
    a, b = xy[:, 0] - np.array(_LINE_EPS), xy[:, 1] - np.array(_LINE_EPS)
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


def rasterize_points(xy: Array, size: float, width: int, height: int,
                     uncertainty_px: float) -> PointFragments:
    """Non-antialiased points (OpenGL 4.6 §14.4): with ``s = max(1, round(size))``, an odd
    size covers the s×s pixels centred on ``(⌊x⌋, ⌊y⌋)``, an even size those centred on the
    pixel corner nearest ``(x, y)``. Where the point lies within ``m`` of the boundary that
    decides its pixels, they are ``may``."""
    s = max(1, round(size))
    shift = 0.0 if s % 2 else 0.5
    base = np.floor(xy + shift).astype(np.int64) - s // 2
    frac = (xy + shift) - np.floor(xy + shift)
    m = uncertainty_px + 2.0**-12
    unsure = np.any((frac < m) | (frac > 1 - m), axis=1)
    off = np.arange(s)
    ox, oy = np.meshgrid(off, off, indexing="xy")
    prim = np.repeat(np.arange(len(xy)), s * s)
    x = (base[:, 0:1] + ox.ravel()[None]).ravel()
    y = (base[:, 1:2] + oy.ravel()[None]).ravel()
    ok = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    return PointFragments(prim[ok], x[ok], y[ok], np.repeat(unsure, s * s)[ok])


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
    q = q / q.sum(axis=1, keepdims=True)
    return np.einsum("fk,fka->fa", q, values)


def interpolate_noperspective(weights: Array, values: Array) -> Array:
    """Screen-linear interpolation (GLSL ``noperspective``): ``f = Σ λᵢ·fᵢ``."""
    return np.einsum("fk,fka->fa", weights, values)


def interpolate_flat(values: Array) -> Array:
    """Flat (GLSL ``flat``): every fragment takes the *provoking vertex*'s value — the
    last vertex of the primitive, as in GL (OpenGL 4.6 §13.6)."""
    return values[:, -1]


def line_weights(t: Array) -> Array:
    """Screen-space weights of a line's two ends at parameter t: ``(1 − t, t)``."""
    return np.stack([1.0 - t, t], axis=1)
