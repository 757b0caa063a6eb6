"""Lines against the diamond-exit rule of OpenGL 4.6 §14.5.1, computed here independently.

The oracle below reads the specification literally, pixel by pixel, in exact rational
arithmetic: the endpoints are moved by ``−(ε, ε²)``, whatever the segment's slope, with a
concrete, tiny ε; a pixel gets a fragment when the moved segment comes closer than
½ (L1) to its centre and the moved end ``p_b`` does not. The reference works instead in
integers, with the perturbation as a limit, on the half-planes of the segment's Minkowski
sum with the diamond; the two must agree at every pixel.

Classes: ``may`` only at the ends of a segment (its first and last fragment along the major
axis, and the position just beyond each) and, on a sloped segment, at centres within half a
subpixel step of the band's boundary (where a parallelogram with snapped corners, as
llvmpipe draws, may go either way); ``must``/``must-not`` everywhere else along its length.
Mesa's llvmpipe, through the moderngl target, must stay within them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from fractions import Fraction

import numpy as np
import pytest
from casebuild import ADD, WHITE, lit, make_case, win_mesh, yup
from oracle import expected_of, image_of

from renderconf.model.case import Case
from renderconf.model.frame import MAY, MUST, MUST_NOT

Point = tuple[Fraction, Fraction]
Segment = tuple[Point, Point]
Pixel = tuple[int, int]

#: Window size: a power of two, so that every 1/256-grid window coordinate is exact in NDC.
SIZE = 32
#: Far below every distance between grid quantities (coordinates are multiples of 2^-8
#: pixel, frames 32 pixels wide): the ε of the specification.
EPS = Fraction(1, 2**40)
HALF = Fraction(1, 2)


# --------------------------------------------------------------------------------------
# The oracle
# --------------------------------------------------------------------------------------

def x_major(a: Point, b: Point) -> bool:
    """Slope in the closed interval [−1, 1]."""
    return abs(b[1] - a[1]) <= abs(b[0] - a[0])


def l1_distance(c: Point, a: Point, b: Point) -> Fraction:
    """``min over t ∈ [0, 1] of |a + t(b − a) − c|₁``, exactly: the function is convex and
    piecewise linear in t, with its kinks where the x or the y difference is zero."""
    d = (b[0] - a[0], b[1] - a[1])
    ts = {Fraction(0), Fraction(1)}
    for k in range(2):
        if d[k] != 0:
            ts.add(min(Fraction(1), max(Fraction(0), (c[k] - a[k]) / d[k])))
    return min(abs(a[0] + t * d[0] - c[0]) + abs(a[1] + t * d[1] - c[1]) for t in ts)


def diamond_exit(seg: Segment, width: int = SIZE, height: int = SIZE,
                 eps: Fraction = EPS, lo: int = 0) -> set[Pixel]:
    """The fragments of ``seg`` by GL 4.6 §14.5.1, read literally (pixel indices from
    ``lo`` up to the size)."""
    a, b = seg
    pa = (a[0] - eps, a[1] - eps * eps)
    pb = (b[0] - eps, b[1] - eps * eps)
    out = set()
    i0, i1 = max(lo, math.floor(min(a[0], b[0])) - 2), min(width, math.ceil(max(a[0], b[0])) + 2)
    j0, j1 = max(lo, math.floor(min(a[1], b[1])) - 2), min(height, math.ceil(max(a[1], b[1])) + 2)
    for j in range(j0, j1):
        for i in range(i0, i1):
            c = (i + HALF, j + HALF)
            if l1_distance(c, pa, pb) < HALF and abs(pb[0] - c[0]) + abs(pb[1] - c[1]) >= HALF:
                out.add((i, j))
    return out


def end_zone(seg: Segment) -> set[Pixel]:
    """Where the specification's latitude lies: the first and last fragment along the major
    axis and the position just beyond each, on the segment's line (the centres there within
    ½ of it along the minor axis, both where the line passes through a diamond corner)."""
    frags = diamond_exit(seg)
    a, b = seg
    if not frags or a == b:
        return set()
    u, v = (0, 1) if x_major(a, b) else (1, 0)
    first = min(p[u] for p in frags)
    last = max(p[u] for p in frags)
    slope = (b[v] - a[v]) / (b[u] - a[u])
    out = set()
    for k in (first - 1, first, last, last + 1):
        at = a[v] + (k + HALF - a[u]) * slope
        for m in range(math.floor(at - 1), math.floor(at) + 2):
            if abs(m + HALF - at) <= HALF:
                out.add((k, m) if u == 0 else (m, k))
    return out


def near_band_edge(seg: Segment) -> set[Pixel]:
    """For a sloped segment, the centres within 1/512 pixel (half a subpixel step), along
    the minor axis, of the boundary of the band ``|minor − line(major)| < ½``."""
    a, b = seg
    if a[0] == b[0] or a[1] == b[1]:
        return set()
    u, v = (0, 1) if x_major(a, b) else (1, 0)
    slope = (b[v] - a[v]) / (b[u] - a[u])
    out = set()
    for j in range(SIZE):
        for i in range(SIZE):
            c = (i + HALF, j + HALF)
            off = abs(c[v] - (a[v] + (c[u] - a[u]) * slope))
            if abs(off - HALF) <= Fraction(1, 512):
                out.add((i, j))
    return out


# --------------------------------------------------------------------------------------
# Random segments
# --------------------------------------------------------------------------------------

def grid(v: float) -> Fraction:
    """The nearest point of the 1/256 grid."""
    return Fraction(round(v * 256), 256)


def random_point(rng: np.random.Generator, kind: str) -> Point:
    """A window point in [1, SIZE − 1]²: on a pixel centre, on a pixel edge (x or y an
    integer, or both: a pixel corner), on a diamond corner (a centre moved by ½ along one
    axis), or anywhere on the grid."""
    i, j = (int(v) for v in rng.integers(1, SIZE - 1, 2))
    if kind == "centre":
        return i + HALF, j + HALF
    if kind == "edge":
        return [(Fraction(i), grid(rng.uniform(j, j + 1))),
                (grid(rng.uniform(i, i + 1)), Fraction(j)),
                (Fraction(i), Fraction(j))][int(rng.integers(3))]
    if kind == "corner":
        return ((i + HALF + HALF * int(rng.choice([-1, 1])), j + HALF) if rng.integers(2)
                else (i + HALF, j + HALF + HALF * int(rng.choice([-1, 1]))))
    return grid(rng.uniform(1, SIZE - 1)), grid(rng.uniform(1, SIZE - 1))


def random_segment(rng: np.random.Generator) -> Segment:
    """Endpoints of random kinds; the second one often placed along an axis or a diagonal
    from the first, at a whole or sub-pixel distance."""
    kinds = ("centre", "edge", "corner", "any")
    a = random_point(rng, kinds[int(rng.integers(4))])
    shape = int(rng.integers(6))
    if shape < 3:  # horizontal, vertical, diagonal
        length = (grid(rng.uniform(0.05, 1.0)) if rng.integers(3) == 0
                  else Fraction(int(rng.integers(1, 12))) + [0, HALF, grid(rng.uniform(0, 1))]
                  [int(rng.integers(3))])
        sx, sy = (int(v) for v in rng.choice([-1, 1], 2))
        step = [(sx, 0), (0, sy), (sx, sy)][shape]
        b = (a[0] + step[0] * length, a[1] + step[1] * length)
        b = (min(max(b[0], Fraction(1)), Fraction(SIZE - 1)),
             min(max(b[1], Fraction(1)), Fraction(SIZE - 1)))
    elif shape == 3:  # sub-pixel
        b = (a[0] + grid(rng.uniform(-0.9, 0.9)), a[1] + grid(rng.uniform(-0.9, 0.9)))
    else:
        b = random_point(rng, kinds[int(rng.integers(4))])
    return a, b


def scene_case(segs: list[Segment], width: int = SIZE, height: int = SIZE) -> Case:
    """Every segment in one draw, white, added up (``dst += src``): a pixel's red is the
    number of fragments it got."""
    pts = [(float(p[0]), float(p[1])) for seg in segs for p in seg]
    return make_case(win_mesh(pts, width, height, primitive="lines", color=WHITE, blend=ADD),
                     width=width, height=height)


def counts(segs: list[Segment]) -> np.ndarray:
    """Fragments per pixel by the oracle, ``[j, i]`` with j counted from the bottom."""
    out = np.zeros((SIZE, SIZE), dtype=np.int64)
    for seg in segs:
        for i, j in diamond_exit(seg):
            out[j, i] += 1
    return out


def scenes(seed: int, n_scenes: int, per_scene: int) -> Iterator[list[Segment]]:
    rng = np.random.default_rng(seed)
    for _ in range(n_scenes):
        segs = [random_segment(rng) for _ in range(per_scene)]
        yield segs
        yield [(b, a) for a, b in segs]  # the same segments the other way round


# --------------------------------------------------------------------------------------
# The oracle itself
# --------------------------------------------------------------------------------------

def test_oracle_on_hand_derived_segments() -> None:
    """A few segments worked out by hand from the rule's text."""
    f = Fraction
    # on a row of centres from centre to centre: the start's diamond is left, the end's
    # never is: 2..5
    assert diamond_exit(((f(5, 2), f(7, 2)), (f(13, 2), f(7, 2)))) == {(i, 3) for i in range(2, 6)}
    # on the edge y = 2 between rows 1 and 2: moved down by ε², row 1, both ways
    assert diamond_exit(((f(1), f(2)), (f(5), f(2)))) == {(i, 1) for i in range(1, 5)}
    assert diamond_exit(((f(5), f(2)), (f(1), f(2)))) == {(i, 1) for i in range(1, 5)}
    # x = 2.0 is the corner shared by the diamonds of pixels 1 and 2; moved left by ε the
    # start lies in pixel 1's diamond (drawn), the end x = 6.0 − ε in pixel 5's (not drawn)
    assert diamond_exit(((f(2), f(7, 2)), (f(6), f(7, 2)))) == {(i, 3) for i in range(1, 5)}
    assert diamond_exit(((f(6), f(7, 2)), (f(2), f(7, 2)))) == {(i, 3) for i in range(2, 6)}
    # vertical from (3.5, 2.0), the corner shared by the diamonds of rows 1 and 2: moved
    # left by ε it lies in neither; rows 2..5, in both directions
    assert diamond_exit(((f(7, 2), f(2)), (f(7, 2), f(6)))) == {(3, j) for j in range(2, 6)}
    assert diamond_exit(((f(7, 2), f(6)), (f(7, 2), f(2)))) == {(3, j) for j in range(2, 6)}
    # steep, rising through the midpoint (24, 11.5) of a vertical pixel edge: moved left by
    # ε, the line covers the left pixel there (23, 11)
    assert (23, 11) in diamond_exit(((f(47, 2), f(21, 2)), (f(61, 2), f(49, 2))))
    # a segment inside one diamond produces nothing
    assert diamond_exit(((f(41, 10), f(4)), (f(43, 10), f(4)))) == set()


def test_oracle_does_not_depend_on_epsilon() -> None:
    """"ε is chosen so small that … the same fragments [come out] when δ is substituted for
    ε for any 0 < δ ≤ ε": a far smaller δ gives the same fragments on tie-rich segments."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        seg = random_segment(rng)
        assert diamond_exit(seg) == diamond_exit(seg, eps=EPS / 2**20), seg


# --------------------------------------------------------------------------------------
# The reference against the oracle
# --------------------------------------------------------------------------------------

def test_pixel_edge_line_draws_row_1_both_ways() -> None:
    """8×4 frame, (1, 2) → (5, 2) on the edge between rows 1 and 2: row 1, as the rule,
    Mesa and both GL targets; drawn right to left, the same. Row 2 is must-not along the
    length, so a line one row off fails."""
    for a, b in (((1.0, 2.0), (5.0, 2.0)), ((5.0, 2.0), (1.0, 2.0))):
        f = expected_of(make_case(win_mesh([a, b], 8, 4, primitive="lines", color=WHITE),
                             width=8, height=4))
        assert lit(f.color) == {(i, 1) for i in range(1, 5)}
        cov = yup(f.coverage)
        assert all(cov[1, i] == MUST for i in (2, 3))
        assert all(cov[2, i] == MUST_NOT for i in (2, 3))
        assert all(cov[0, i] == MUST_NOT for i in range(8))


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_random_lines_match_the_rule(seed: int) -> None:
    """Random segments on centres, edges, diamond corners and anywhere, both directions:
    the reference draws exactly the rule's fragments at every pixel; every pixel outside
    ``may`` is ``must`` where the rule draws and ``must-not`` elsewhere; ``may`` lies only at
    the ends of segments and next to the band's boundary on sloped ones."""
    checked_body = 0
    for segs in scenes(seed, n_scenes=2, per_scene=24):
        f = expected_of(scene_case(segs))
        got = np.rint(yup(f.color)[..., 0]).astype(np.int64)
        want = counts(segs)
        bad = np.argwhere(got != want)
        assert not len(bad), (f"{len(bad)} pixels differ from the rule, e.g. (i, j) "
                              f"{[(int(i), int(j)) for j, i in bad[:5]]}")
        cov = yup(f.coverage)
        sure = cov != MAY
        assert np.array_equal(cov[sure] == MUST, want[sure] > 0)
        assert np.all(cov[sure & (want == 0)] == MUST_NOT)
        zone = set().union(*(end_zone(s) for s in segs))
        near = {(i, j) for s in segs if not diamond_exit(s) for i in range(SIZE)
                for j in range(SIZE)
                if l1_distance((i + HALF, j + HALF), *s) <= 2}
        edge = set().union(*(near_band_edge(s) for s in segs))
        may = {(int(i), int(j)) for j, i in np.argwhere(cov == MAY)}
        assert may <= zone | near | edge, sorted(may - zone - near - edge)[:8]
        # along the length (away from every end) the classes decide
        body = {(i, j) for i, j in zip(*np.nonzero(want.T), strict=True)} - zone - near - edge
        checked_body += len(body)
        assert all(cov[j, i] == MUST for i, j in body)
    assert checked_body > 250


def wide(seg: Segment, w: int) -> set[Pixel]:
    """GL's wide non-antialiased line (§14.5.2.1): the segment moved by −(w − 1)/2 along its
    minor axis is rasterized, and each fragment becomes a column (x-major) or a row
    (y-major) of w fragments, the lowest being the moved segment's."""
    a, b = seg
    v = 1 if x_major(a, b) else 0
    shift = Fraction(w - 1, 2)
    moved = tuple((p[0] - shift * (v == 0), p[1] - shift * (v == 1)) for p in seg)
    out = set()
    for i, j in diamond_exit(moved, SIZE, SIZE, lo=-w):  # type: ignore[arg-type]
        for k in range(w):
            p = (i, j + k) if v == 1 else (i + k, j)
            if 0 <= p[0] < SIZE and 0 <= p[1] < SIZE:
                out.add(p)
    return out


@pytest.mark.parametrize("w", [2, 3])
def test_wide_lines_replicate_along_the_minor_axis(w: int) -> None:
    """Wide lines, both directions: the reference draws exactly GL's replicated fragments."""
    rng = np.random.default_rng(40 + w)
    segs = [random_segment(rng) for _ in range(12)]
    for s in (segs, [(b, a) for a, b in segs]):
        pts = [(float(p[0]), float(p[1])) for seg in s for p in seg]
        case = make_case(win_mesh(pts, SIZE, SIZE, primitive="lines", color=WHITE, blend=ADD,
                                  line_width=float(w)), width=SIZE, height=SIZE)
        got = np.rint(yup(image_of(case).color)[..., 0]).astype(np.int64)
        want = np.zeros_like(got)
        for seg in s:
            for i, j in wide(seg, w):
                want[j, i] += 1
        assert np.array_equal(got, want), np.argwhere(got != want)[:5]


def one_row_off(segs: list[Segment]) -> list[Segment]:
    """The segments moved by one pixel along their minor axis (up, or right)."""
    out = []
    for a, b in segs:
        dx, dy = (0, 1) if x_major(a, b) else (1, 0)
        out.append(((a[0] + dx, a[1] + dy), (b[0] + dx, b[1] + dy)))
    return out


@pytest.mark.parametrize("seed", [21, 22])
def test_a_line_one_row_off_breaks_the_classes(seed: int) -> None:
    """Every segment with fragments beyond its ends, drawn one row (column) off: some of
    its pixels land on ``must-not`` or leave a ``must`` empty."""
    rng = np.random.default_rng(seed)
    tried = 0
    for _ in range(30):
        seg = random_segment(rng)
        body = diamond_exit(seg) - end_zone(seg) - near_band_edge(seg)
        if not body:
            continue
        tried += 1
        cov = yup(expected_of(scene_case([seg])).coverage)
        off = diamond_exit(one_row_off([seg])[0])
        moved_onto_must_not = any(cov[j, i] == MUST_NOT for i, j in off
                                  if 0 <= i < SIZE and 0 <= j < SIZE)
        must_left_empty = any(cov[j, i] == MUST and (i, j) not in off for i, j in body)
        assert moved_onto_must_not and must_left_empty, seg
    assert tried >= 10


# --------------------------------------------------------------------------------------
# Mesa (llvmpipe) through the moderngl target
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def moderngl_target() -> Iterator[object]:
    from gltargets import start
    yield from start("moderngl")


@pytest.mark.gl
@pytest.mark.parametrize("seed", [31, 32, 33])
def test_moderngl_within_the_classes(moderngl_target: object, seed: int) -> None:
    """Random tie-rich line scenes, both directions, on llvmpipe: every ``must`` pixel drawn
    (once per segment there), nothing on ``must-not``; how many ``may`` pixels llvmpipe
    draws differently is printed."""
    for segs in scenes(seed, n_scenes=1, per_scene=32):
        case = scene_case(segs)
        ref = expected_of(case)
        outcome = moderngl_target.render(case)  # type: ignore[attr-defined]
        assert outcome.status == "ok", outcome.message
        got = np.rint(outcome.frame.color[..., 0]).astype(np.int64)
        want = np.rint(ref.color[..., 0]).astype(np.int64)
        sure = ref.coverage != MAY
        differ = sure & (got != want)
        print(f"\n[lines seed {seed}] must {int((ref.coverage == MUST).sum())}, may "
              f"{int((~sure).sum())} (of which llvmpipe differs at "
              f"{int((~sure & (got != want)).sum())}), differing outside may "
              f"{int(differ.sum())}")
        where = [(int(i), SIZE - 1 - int(j)) for j, i in np.argwhere(differ)[:6]]
        assert not differ.any(), f"llvmpipe differs outside may at (i, j) {where}"
