"""Coverage classes: which pixels a target of a declared precision must, may or must not
cover (docs/precision.md).

The reference rasterizes with its own precision (GL's: 8 subpixel bits, ``left-bottom``).
A target that declares another — other subpixel bits, floating point, an unknown tie rule
— or that rounds a vertex near a rounding midpoint, or one the clipper made, the other way,
may cover a pixel close to a primitive's boundary differently. Such a pixel is ``may``
(:data:`renderconf.model.frame.MAY`); a pixel the reference wrote to is ``must``, any other
``must-not``. The doubt is worked out from the primitives the reference rasterized
(:class:`renderconf.reference_impl.pipeline.Primitives`) with the reference's own stage
functions (:mod:`renderconf.reference_impl.raster`): the same candidate pixels and edge
functions, with a bound on how far each decision may move.
"""

from __future__ import annotations

import numpy as np

from renderconf.model.frame import MAY, MUST, MUST_NOT
from renderconf.model.precision import Precision
from renderconf.reference_impl import clip, raster
from renderconf.reference_impl.pipeline import Primitives, Rendering
from renderconf.reference_impl.raster import EDGES, fixed_scale, pixel_centre_fixed

Array = np.ndarray

#: How close (in pixels) a vertex may lie to a rounding midpoint of the subpixel grid before
#: its snapped position counts as uncertain (a target computing in float32 may round it the
#: other way).
SNAP_EPSILON_PX = 2.0**-12


def coverage_classes(rendering: Rendering, reference: Precision, target: Precision
                     ) -> Array:
    """H×W uint8, row 0 at the top: ``may`` where a target of precision ``target`` could
    cover a pixel differently from the reference (rasterizing with ``reference``), else
    ``must`` where the reference wrote to it and ``must-not`` elsewhere."""
    h, w = rendering.written.shape
    unsure = np.zeros(h * w, dtype=bool)
    for prims in rendering.primitives:
        x, y = doubtful_pixels(prims, reference, target, w, h)
        unsure[y * w + x] = True
    unsure = unsure.reshape(h, w)[::-1]
    return np.where(unsure, MAY, np.where(rendering.written, MUST, MUST_NOT)).astype(np.uint8)


def doubtful_pixels(prims: Primitives, reference: Precision, target: Precision, width: int,
                    height: int) -> tuple[Array, Array]:
    """``(x, y)`` (window space, y up; repeats allowed) of the pixels whose coverage by one
    draw a target of precision ``target`` could decide differently."""
    bits = reference.subpixel_bits
    assert bits is not None and reference.tie_rule is not None
    if prims.kind == "triangles":
        return triangle_doubt(prims, reference, target, width, height)
    unc = vertex_uncertainty(prims.window, prims.generated, bits, target)
    if prims.kind == "lines":
        return line_doubt(prims.fixed, unc, width, height, prims.line_width, bits)
    return point_doubt(prims.window[:, 0], unc[:, 0], prims.point_size, width, height, bits,
                       reference.tie_rule != target.tie_rule)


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

def _edge_hash(e: Array) -> Array:
    """A 64-bit FNV-style hash of the rows of ``e`` (N×4 int64 edge end points)."""
    h = np.zeros(len(e), dtype=np.uint64)
    with np.errstate(over="ignore"):
        for c in range(4):
            h = (h ^ e[:, c].astype(np.uint64)) * np.uint64(0x100000001B3)
    return h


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
    h_q = _edge_hash(reverse)
    h_all = _edge_hash(ends)
    order = _asked_for(h_all, h_q)
    if len(order) == 0:  # no edge has a hash asked for: none is shared
        return out
    order = order[np.argsort(h_all[order], kind="stable")]
    h_sorted = h_all[order]
    pos = np.minimum(search_sorted(h_sorted, h_q), len(h_sorted) - 1)
    cand = order[pos]  # the first edge (in list order) with the hash asked for
    found = (h_sorted[pos] == h_q) & np.all(ends[cand] == reverse, axis=1)
    out.ravel()[np.flatnonzero(look)] = found
    return out


#: Keys beyond which :func:`search_sorted` searches its queries in sorted order: 2^16 keys
#: of 8 bytes, 512 KiB, about what a core's cache holds.
CACHED_KEYS = 1 << 16


def search_sorted(keys: Array, queries: Array) -> Array:
    """``np.searchsorted(keys, queries)`` (``keys`` sorted): for each query the first index
    ``i`` with ``keys[i] ≥ query``. Where the keys outgrow the cache (:data:`CACHED_KEYS`)
    the queries are searched in increasing order, so that each search starts near where
    the last one ended (NumPy takes the previous answer as a hint) instead of missing the
    cache at every step of a fresh binary search; the answers come back in the queries'
    order either way."""
    if len(keys) <= CACHED_KEYS:
        return np.searchsorted(keys, queries)
    order = np.argsort(queries)
    out = np.empty(len(queries), dtype=np.intp)
    out[order] = np.searchsorted(keys, queries[order])
    return out


def _asked_for(h_all: Array, h_q: Array) -> Array:
    """The indices, in order, of the edges whose hash ``h_all`` is among the hashes asked
    for ``h_q`` (all of them when most are asked for): no other edge can match, and the
    first edge with a given hash stays the first."""
    if len(h_q) * 4 >= len(h_all):
        return np.arange(len(h_all))
    asked = np.sort(h_q)
    at = np.minimum(search_sorted(asked, h_all), len(asked) - 1)
    return np.flatnonzero(asked[at] == h_all)


def edge_bound(ra: Array, rb: Array, pa: Array, pb: Array, u: Array) -> Array:
    """How far an edge function ``E(p)`` of the edge a → b can change when a and b move by
    at most ``r_a``, ``r_b`` (L∞): ``(r_a + r_b)·|p − a|₁ + r_a·|b − a|₁ + 2r_a(r_a + r_b)``,
    and the same from b; the smaller of the two, so that it does not depend on the edge's
    direction. ``pa``, ``pb``: ``|p − a|₁``, ``|p − b|₁``; ``u``: ``|b − a|₁``."""
    return np.minimum((ra + rb) * pa + ra * u + 2 * ra * (ra + rb),
                      (ra + rb) * pb + rb * u + 2 * rb * (ra + rb))


def _bound_over_box(fixed: Array, r: Array, margin: Array) -> Array:
    """Per triangle and edge, the largest :func:`edge_bound` any candidate centre of the
    triangle's widened bounding box can have: ``|p − a|₁`` is at most the box's L1
    diameter. Centres farther than this from an edge are decided."""
    if len(fixed) == 0:
        return np.zeros((0, 3))
    lo, hi = raster.vertex_extremes(fixed)
    diameter = (hi - lo).sum(axis=1) + 4 * np.ceil(margin)
    out = np.empty((len(fixed), 3))
    for e, (a, b) in enumerate(EDGES):
        ra, rb = r[:, a], r[:, b]
        u = np.abs(fixed[:, b] - fixed[:, a]).sum(axis=1)
        out[:, e] = (ra + rb) * diameter + np.maximum(ra, rb) * u \
            + 2 * np.maximum(ra, rb) * (ra + rb)
    return out


def _uncertain(f: Array, values: list[Array], o: Array, bias: Array, r: Array,
               shared: Array, cx: Array, cy: Array, same_ties: bool) -> Array:
    """Which candidate centres a target could classify differently from us, other than
    across an inner mesh edge: those that no edge surely decides (a centre within
    :func:`edge_bound` of an edge is undecided by it, and so is one exactly on an edge when
    the target's tie rule is not ours) and that lie undecided near an edge not shared."""
    open_doubt = np.zeros(len(o), dtype=bool)
    sure_out = np.zeros(len(o), dtype=bool)
    sure_in = np.ones(len(o), dtype=bool)
    for e, (a, b) in enumerate(EDGES):
        ax, ay, bx, by = f[:, a, 0], f[:, a, 1], f[:, b, 0], f[:, b, 1]
        E = values[e]
        bound = edge_bound(r[:, a], r[:, b], np.abs(cx - ax) + np.abs(cy - ay),
                           np.abs(cx - bx) + np.abs(cy - by), np.abs(bx - ax) + np.abs(by - ay))
        val = o * E - bias[:, e]
        decided = (np.abs(E) > bound) | ((bound == 0) & same_ties)
        sure_out |= decided & (val < 0)
        sure_in &= decided & (val >= 0)
        open_doubt |= ~decided & ~shared[:, e]
    return ~sure_out & ~sure_in & open_doubt


def triangle_doubt(prims: Primitives, reference: Precision, target: Precision, width: int,
                   height: int) -> tuple[Array, Array]:
    """The doubtful pixels of a triangle list. ``uncertainty`` (P×3, fixed units) bounds
    how far the target's snapped vertices may lie from ours (:func:`vertex_uncertainty`);
    a candidate centre of a triangle's bounding box, widened by twice that and a unit, is
    doubtful when :func:`_uncertain` says so. Only the triangles whose coverage could
    differ at all (uncertain vertices, or another tie rule) are examined, and inner mesh
    edges (:func:`shared_edges`) only where the target could disagree on them."""
    bits, tie_rule = reference.subpixel_bits, reference.tie_rule
    assert bits is not None and tie_rule is not None
    fixed = prims.fixed
    unc = vertex_uncertainty(prims.window, prims.generated, bits, target)
    orient = np.where(clip.signed_area2(fixed) >= 0, 1, -1)
    same_ties = target.tie_rule == tie_rule
    ambiguous = (unc[:, [1, 2, 0]] + unc[:, [2, 0, 1]]) > 0
    if not same_ties:
        ambiguous[:] = True
    shared = shared_edges(fixed, orient, ambiguous)
    widest = raster.vertex_extremes(unc)[1] if len(unc) else np.zeros(0)
    # the triangles examined, and what the examination needs of each (indexed like them)
    doubtful = np.flatnonzero((widest > 0) | (not same_ties))
    sub, margin = fixed[doubtful], widest[doubtful] * 2 + 1
    bias = raster.tie_bias(sub, orient[doubtful], tie_rule)
    reach = _bound_over_box(sub, unc[doubtful], margin)
    lo, hi = raster.triangle_boxes(sub, margin)
    xs, ys = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    forms = raster.edge_forms(sub)
    for q, px, py in raster.candidate_pixels(lo, hi, bits, width, height):
        prim = doubtful[q]
        cx, cy = pixel_centre_fixed(px, bits), pixel_centre_fixed(py, bits)
        values = raster.edge_values_of(forms, q, cx, cy)
        near = np.zeros(len(prim), dtype=bool)
        for e in range(3):
            near |= np.abs(values[e]) <= reach[q, e]
        d = np.flatnonzero(near)
        p = prim[d]
        doubt = _uncertain(fixed[p], [v[d] for v in values], orient[p], bias[q[d]], unc[p],
                           shared[p], cx[d], cy[d], same_ties)
        xs.append(px[d[doubt]])
        ys.append(py[d[doubt]])
    return np.concatenate(xs), np.concatenate(ys)


# --------------------------------------------------------------------------------------
# Lines
# --------------------------------------------------------------------------------------

def _segment_bound(a: Array, b: Array, r: Array, c: Array) -> Array:
    """How far ``E(c) = d_u(c_v − a_v) − d_v(c_u − a_u)`` (d = b − a) can change when a and
    b move by at most ``r[:, 0]``, ``r[:, 1]`` (L∞): :func:`edge_bound`."""
    return edge_bound(r[:, 0], r[:, 1], np.abs(c - a).sum(axis=1), np.abs(c - b).sum(axis=1),
                      np.abs(b - a).sum(axis=1))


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


def _diamond_doubt(a: Array, b: Array, r: Array, c: Array, x_major: Array, h: int
                   ) -> tuple[Array, Array]:
    """The diamond-exit rule (:func:`raster.diamond_constraints`) with its doubt:
    ``(fragment, doubtful)``. A constraint is decided when its value ``g`` exceeds how far
    the target's endpoints (up to ``r``, N×2, L∞, from ours) can move it: ``2·max(r_a, r_b)``
    for the hexagon's diamond sides, ``2·r_b`` for the end's diamond, and for the segment's
    sides :func:`_segment_bound` plus ``h·(r_a + r_b)`` plus, on a sloped segment, the
    corner slack (:func:`_corner_slack`). The outcome is sure when the decided constraints
    alone settle it."""
    n = len(c)
    ra, rb = r[:, 0], r[:, 1]
    bounds = {"reach": 2 * np.maximum(ra, rb), "end": 2 * rb,
              "side": _segment_bound(a, b, r, c) + h * (ra + rb) + _corner_slack(b - a)}
    hit, hit_sure, hit_never = np.ones(n, bool), np.ones(n, bool), np.zeros(n, bool)
    end, end_sure, end_never = np.ones(n, bool), np.ones(n, bool), np.zeros(n, bool)
    for kind, g, nu, nv in raster.diamond_constraints(a, b, c, h):
        below = raster.below(g, nu, nv, x_major)
        bound = bounds[kind]
        decided = (np.abs(g) > bound) | (bound == 0)
        yes, no = decided & below, decided & ~below
        if kind == "end":
            end, end_sure, end_never = end & below, end_sure & yes, end_never | no
        else:
            hit, hit_sure, hit_never = hit & below, hit_sure & yes, hit_never | no
    sure = (hit_sure & end_never) | hit_never | end_sure
    return hit & ~end, ~sure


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
        frag = raster.diamond_exit(a[prim], b[prim], c, x_major[g0 + prim], h).reshape(k, -1)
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


def _line_pass(fixed: Array, r: Array, x_major: Array, wi: int, width: int, height: int,
               bits: int) -> dict[str, tuple[Array, Array]]:
    """The rule and its doubt for every segment, drawn as ``x_major`` says: ``(x, y)`` of
    the doubtful pixels (``"doubt"``), of those among them that are not fragments
    (``"may"``), of the fragments (``"fragment"``) and of the end latitude (``"ends"``,
    :func:`_end_latitude`), all after wide-line replication. The candidates reach the
    endpoints' uncertainty further than the rasterizer's."""
    uv = raster.offset_segments(fixed, x_major, wi, bits)
    margin = fixed_scale(bits) + np.ceil(r.max(axis=1)).astype(np.int64)
    parts: dict[str, list[tuple[Array, ...]]] = {"doubt": [], "may": [], "fragment": []}
    for prim, p, a, b in raster.line_candidates(uv, margin, x_major, wi, width, height,
                                                bits):
        c = pixel_centre_fixed(p, bits)
        frag, doubt = _diamond_doubt(a, b, r[prim], c, x_major[prim], 1 << bits)
        for key, sel in (("doubt", doubt), ("may", doubt & ~frag), ("fragment", frag)):
            parts[key].append(raster.replicate(prim[sel], p[sel, 0], p[sel, 1], x_major, wi,
                                               width, height)[1:])
    ep, eu, ev = _end_latitude(uv, r, x_major, bits)
    parts["ends"] = [raster.replicate(ep, eu, ev, x_major, wi, width, height)[1:]]
    e = np.zeros(0, dtype=np.int64)
    return {k: (np.concatenate([q[0] for q in v]) if v else e,
                np.concatenate([q[1] for q in v]) if v else e) for k, v in parts.items()}


def line_doubt(fixed: Array, uncertainty: Array, width: int, height: int, line_width: float,
               bits: int) -> tuple[Array, Array]:
    """The doubtful pixels of a line list (K×2×2 snapped endpoints, ``uncertainty`` K×2
    fixed units, L∞, :func:`vertex_uncertainty`): a pixel whose outcome under the
    diamond-exit rule (:func:`raster.rasterize_lines`) could change, and the pixels at
    either end of a segment, where the specification lets implementations differ
    (:func:`_end_latitude`). A segment whose slope is within that uncertainty of ±1 may be
    drawn as the other kind: the other kind's doubtful non-fragments and ends (and, for a
    wide line, all of its fragments) are doubtful too. Along the length the rule decides."""
    wi = raster.line_width_pixels(line_width)
    x_major = raster.line_x_major(fixed)
    r = np.asarray(uncertainty, dtype=np.float64).reshape(len(fixed), 2)
    main = _line_pass(fixed, r, x_major, wi, width, height, bits)
    got = [main["doubt"], main["ends"]]
    d = np.abs(fixed[:, 1] - fixed[:, 0]) if len(fixed) else np.zeros((0, 2), np.int64)
    amb = np.flatnonzero((np.abs(d[:, 0] - d[:, 1]) <= 2 * r.sum(axis=1)) & (r.sum(axis=1) > 0))
    if len(amb):
        other = _line_pass(fixed[amb], r[amb], ~x_major[amb], wi, width, height, bits)
        got += [other["may"], other["ends"]] + ([other["fragment"]] if wi > 1 else [])
    return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])


# --------------------------------------------------------------------------------------
# Points
# --------------------------------------------------------------------------------------

def point_doubt(xy: Array, uncertainty: Array, size: float, width: int, height: int,
                bits: int, other_ties: bool) -> tuple[Array, Array]:
    """The doubtful pixels of a point list (:func:`raster.rasterize_points`): centres within
    a point's vertex uncertainty (P, fixed units) of a side of its square, and, when the
    target's tie rule is not ours (``other_ties``), centres exactly on a side."""
    fixed, half = raster.point_squares(xy, size, bits)
    r_all = uncertainty[:, None]
    xs, ys = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    for prim, px, py in raster.candidate_pixels(fixed - half - r_all, fixed + half + r_all,
                                                bits, width, height):
        r = uncertainty[prim]
        doubt = np.zeros(len(prim), dtype=bool)
        for axis, c in ((0, pixel_centre_fixed(px, bits)), (1, pixel_centre_fixed(py, bits))):
            d_lo, d_hi = raster.point_sides(fixed[prim, axis], half, c)
            near = (np.abs(d_lo) <= r) | (np.abs(d_hi) <= r)
            doubt |= near & ((r > 0) | other_ties)
        xs.append(px[doubt])
        ys.append(py[doubt])
    return np.concatenate(xs), np.concatenate(ys)
