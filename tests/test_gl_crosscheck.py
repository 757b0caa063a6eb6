"""The reference against real OpenGL: Mesa llvmpipe, and softpipe as a second rasterizer.

Seeded random scenes that are not library cases are drawn by the reference and by Mesa
(through the raw moderngl renderer in ``glharness.py``), and compared pixel by pixel:

- coverage (per-pixel fragment counts with additive blending of 1.0) must be equal at every
  pixel whose reference coverage class is not ``may``; how many pixels are ``may``, and how
  many of those differ, is printed (``pytest -s``);
- values (smooth, noperspective, flat colours) must agree within 1e-5 at ``must`` pixels.

Both sides get the same numbers: the scenes are built in float32 and the reference case is
given the float32 values (with a perspective camera GL gets P·V·x rounded to float32).
llvmpipe declares what the reference assumes by default (8 subpixel bits, left/bottom edges
in); softpipe rasterizes in unsnapped floating point with its own tie rule (right/bottom
edges in, measured), so it is checked with ``Precision(subpixel_bits=None, tie_rule=None)``
and, on scenes whose vertices are on the 1/256 grid already, with ``Precision(8, None)``.

When EGL is missing the tests skip with the reason, except in CI (``CI`` set), where
``test_gl_context_available_in_ci`` fails instead.
"""

from __future__ import annotations

import os
from typing import Any

import glharness as glh
import numpy as np
import pytest
from oracle import expected_of, image_of

from renderconf.model.case import Case, parse_case
from renderconf.model.frame import MAY, MUST, ReferenceFrame
from renderconf.model.precision import Precision
from renderconf.model.scene import resolve

pytestmark = pytest.mark.gl

Array = np.ndarray
W = H = 64
SUBPIXEL = 256.0  # 8 subpixel bits


# --------------------------------------------------------------------------------------
# Fixtures and helpers
# --------------------------------------------------------------------------------------

def test_gl_context_available_in_ci() -> None:
    """In CI, EGL and Mesa are installed (``make test`` apt-installs them): no silent skip."""
    try:
        name = glh.renderer()
    except glh.GLUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but no OpenGL context could be created: {exc}")
        pytest.skip(f"OpenGL unavailable: {exc}")
    assert name


@pytest.fixture(scope="module")
def gl() -> str:
    try:
        return glh.renderer()
    except glh.GLUnavailable as exc:
        pytest.skip(f"OpenGL unavailable: {exc}")


@pytest.fixture(scope="module")
def llvmpipe(gl: str) -> str:
    if "llvmpipe" not in gl:
        pytest.skip(f"the default EGL driver is {gl!r}, not llvmpipe")
    return gl


def f32(a: Any) -> Array:
    """Round to float32 and back: the values both sides see."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def win_to_clip(xy: Array, w: Array | float = 1.0, z: Array | float = 0.0) -> Array:
    """Window coordinates (y up) → clip (x, y, z, w) for the full 64×64 viewport."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    w = np.broadcast_to(np.asarray(w, dtype=np.float64), (n,))
    z = np.broadcast_to(np.asarray(z, dtype=np.float64), (n,))
    ndc = np.stack([xy[:, 0] / (W / 2) - 1, xy[:, 1] / (H / 2) - 1], axis=1)
    return f32(np.concatenate([ndc * w[:, None], (z * w)[:, None], w[:, None]], axis=1))


def mesh(positions: Array, colors: Array | None = None, primitive: str = "triangles",
         **state: Any) -> dict[str, Any]:
    positions = f32(positions).reshape(-1, 4)
    colors = np.ones((len(positions), 4)) if colors is None else f32(colors).reshape(-1, 4)
    out: dict[str, Any] = {"primitive": primitive, "positions": positions.tolist(),
                           "colors": colors.tolist()}
    if state:
        out["state"] = state
    return out


def make_case(meshes: list[dict[str, Any]], *, additive: bool = True,
              camera: dict[str, Any] | None = None, interpolation: str = "smooth",
              width: int = W, height: int = H) -> Case:
    data: dict[str, Any] = {
        "case": {"id": "crosscheck.gl.scene", "title": "GL cross-check scene",
                 "stage": "rasterization", "why": "Random scene compared with Mesa.",
                 "checks": ["coverage", "color"]},
        "output": {"width": width, "height": height, "clear_color": [0.0, 0.0, 0.0, 0.0]},
        "camera": camera or {"type": "clip"},
        "mesh": meshes,
        "shading": {"hdr": "none", "interpolation": interpolation},
    }
    if additive:
        data["state"] = {"blend": {"enabled": True, "equation": "add", "src": "one",
                                   "dst": "one"}}
    return parse_case(data)


def gl_scene(case: Case, *, program_point_size: bool = False) -> glh.GLScene:
    """The same scene for GL: clip positions P·V·M·x (float32), colours, interpolation,
    point size, line width, additive blending or none."""
    scene = resolve(case)
    interpolation = case.shading.interpolation
    draws = []
    for d in scene.draws:
        clip = d.positions @ (scene.projection @ scene.view @ d.model).T
        idx = d.indices.ravel()
        draws.append(glh.GLDraw(positions=clip[idx].astype(np.float32),
                                colors=d.colors[idx].astype(np.float32),
                                primitive=d.primitive, interpolation=interpolation,
                                point_size=d.state.point_size,
                                program_point_size=program_point_size,
                                line_width=d.state.line_width))
    additive = case.mesh[0].state.blend.enabled
    return glh.GLScene(case.output.width, case.output.height, draws, additive=additive)


def compare_counts(label: str, ref: ReferenceFrame, image: Array) -> dict[str, int]:
    """Per-pixel counts (red channel) of the reference and a GL image; prints a summary and
    returns the numbers. Pixels: ``may`` total, differing outside and inside ``may``."""
    assert ref.coverage is not None
    # counts of 1.0 each; GL's perspective-correct 1.0 may come out as 1 - 2^-24
    a, b = np.rint(ref.color[..., 0]), np.rint(image[..., 0])
    may = ref.coverage == MAY
    diff = a != b
    stats = {"pixels": int(a.size), "may": int(may.sum()), "covered": int((a > 0).sum()),
             "fragments_ref": int(a.sum()), "fragments_gl": int(b.sum()),
             "diff_outside_may": int((diff & ~may).sum()), "diff_in_may": int((diff & may).sum())}
    print(f"\n[{label}] " + ", ".join(f"{k}={v}" for k, v in stats.items()))
    if stats["diff_outside_may"]:
        ys, xs = np.nonzero(diff & ~may)
        where = [(int(x), int(H - 1 - y), float(a[y, x]), float(b[y, x]))
                 for y, x in zip(ys[:10], xs[:10], strict=True)]
        print(f"[{label}] first differing pixels (x, y-up, reference, GL): {where}")
    return stats


# --------------------------------------------------------------------------------------
# Random scenes
# --------------------------------------------------------------------------------------

def random_triangles(rng: np.random.Generator, n: int = 400, grid_only: bool = False
                     ) -> Array:
    """``n`` triangles (n×3×2 window coordinates) of mixed kinds: arbitrary floats, on
    pixel centres, on grid points, large ones crossing the viewport (guard band), slivers,
    tiny ones; both windings (the order of the three vertices is random)."""
    tris: list[Array] = []
    kinds = rng.integers(0, 6, n)
    for kind in kinds:
        if kind == 0:  # arbitrary positions, some outside the viewport
            t = rng.uniform(-8, W + 8, (3, 2))
        elif kind == 1:  # vertices on pixel centres
            t = rng.integers(-2, W + 2, (3, 2)) + 0.5
        elif kind == 2:  # vertices on exact subpixel grid points
            t = rng.integers(-4 * SUBPIXEL, (W + 4) * SUBPIXEL, (3, 2)) / SUBPIXEL
        elif kind == 3:  # large, crossing the viewport boundary
            t = rng.uniform(-3 * W, 4 * W, (3, 2))
        elif kind == 4:  # slivers: nearly collinear
            a, b = rng.uniform(-4, W + 4, (2, 2))
            s = rng.uniform(0, 1)
            t = np.stack([a, b, a + s * (b - a) + rng.normal(0, 0.3, 2)])
        else:  # small: a few pixels or less
            c = rng.uniform(0, W, 2)
            t = c + rng.uniform(-2, 2, (3, 2))
        if grid_only:
            t = np.round(t * SUBPIXEL) / SUBPIXEL
        tris.append(t)
    return np.asarray(tris)


def triangle_case(tris: Array, ws: Array | None = None) -> Case:
    pos = win_to_clip(tris.reshape(-1, 2), 1.0 if ws is None else ws.ravel())
    return make_case([mesh(pos)])


# --------------------------------------------------------------------------------------
# Triangle coverage
# --------------------------------------------------------------------------------------

def test_triangle_coverage_llvmpipe(llvmpipe: str) -> None:
    rng = np.random.default_rng(20240601)
    case = triangle_case(random_triangles(rng, 400))
    ref = expected_of(case)
    image = glh.render(gl_scene(case))
    s = compare_counts(f"triangles vs {llvmpipe}", ref, image)
    assert s["diff_outside_may"] == 0


def test_triangle_coverage_varying_w_llvmpipe(llvmpipe: str) -> None:
    """The same kinds of triangles with w ≠ 1 (division by w in float32 on the GL side)."""
    rng = np.random.default_rng(7)
    tris = random_triangles(rng, 300)
    ws = rng.choice([0.25, 0.5, 0.75, 1.5, 2.0, 3.0], size=tris.shape[:2])
    case = triangle_case(tris, ws)
    ref = expected_of(case)
    s = compare_counts("triangles, w != 1, vs llvmpipe", ref, glh.render(gl_scene(case)))
    assert s["diff_outside_may"] == 0


@pytest.fixture(scope="module")
def softpipe_results(gl: str) -> tuple[list[Case], list[Array], str]:
    """Scenes drawn in one softpipe subprocess: arbitrary triangles, grid-only triangles,
    triangles crossing the near plane."""
    rng = np.random.default_rng(99)
    cases = [triangle_case(random_triangles(rng, 400)),
             triangle_case(random_triangles(rng, 400, grid_only=True)),
             near_plane_case(rng)]
    try:
        images, name = glh.render_in_subprocess([gl_scene(c) for c in cases], "softpipe")
    except glh.GLUnavailable as exc:
        pytest.skip(f"softpipe unavailable: {exc}")
    return cases, images, name


def test_softpipe_is_softpipe(softpipe_results: tuple[list[Case], list[Array], str]) -> None:
    assert "softpipe" in softpipe_results[2]


def test_triangle_coverage_softpipe(softpipe_results: tuple[list[Case], list[Array], str]
                                    ) -> None:
    """softpipe does not snap to a subpixel grid: the reference's classes for an unsnapped
    target with an unknown tie rule."""
    cases, images, name = softpipe_results
    ref = expected_of(cases[0], target=Precision(subpixel_bits=None, tie_rule=None))
    s = compare_counts(f"triangles vs {name} (unsnapped target)", ref, images[0])
    assert s["diff_outside_may"] == 0


def test_triangle_coverage_softpipe_grid_vertices(
        softpipe_results: tuple[list[Case], list[Array], str]) -> None:
    """Vertices already on the 1/256 grid: snapping changes nothing, so every pixel but
    the exact ties (softpipe's tie rule is its own) must match the 8-bit classes."""
    cases, images, name = softpipe_results
    ref = expected_of(cases[1], target=Precision(subpixel_bits=8, tie_rule=None))
    s = compare_counts(f"grid triangles vs {name} (ties may)", ref, images[1])
    assert s["diff_outside_may"] == 0
    for rule in ("left-bottom", "right-bottom"):
        r = expected_of(cases[1], reference=Precision(tie_rule=rule), tolerances=False)
        n = int((r.color[..., 0] != images[1][..., 0]).sum())
        print(f"[softpipe tie rule] reference with tie rule {rule}: {n} pixels differ")


# --------------------------------------------------------------------------------------
# Near-plane clipping
# --------------------------------------------------------------------------------------

def near_plane_case(rng: np.random.Generator, n: int = 120) -> Case:
    """Triangles around a perspective camera at the origin looking down −z: vertices in
    front, between the eye and the near plane, and behind the eye."""
    tris = []
    for _ in range(n):
        z = rng.uniform(-8.0, 2.0, 3)
        z[rng.integers(0, 3)] = rng.uniform(-8.0, -0.6)  # at least one in front
        spread = np.maximum(np.abs(z), 0.5) * 0.8
        xy = rng.uniform(-1, 1, (3, 2)) * spread[:, None]
        tris.append(np.concatenate([xy, z[:, None], np.ones((3, 1))], axis=1))
    pos = f32(np.asarray(tris).reshape(-1, 4))
    camera = {"type": "perspective", "fovy_deg": 60.0, "near": 0.5, "far": 20.0,
              "eye": [0.0, 0.0, 0.0], "target": [0.0, 0.0, -1.0], "up": [0.0, 1.0, 0.0]}
    return make_case([mesh(pos)], camera=camera)


def test_near_plane_clipping_llvmpipe(llvmpipe: str) -> None:
    case = near_plane_case(np.random.default_rng(5))
    scene = resolve(case)
    d = scene.draws[0]
    clip = d.positions @ (scene.projection @ scene.view).T
    assert (clip[:, 3] <= 0).any() and ((clip[:, 3] + clip[:, 2]) < 0).any()
    ref = expected_of(case)
    s = compare_counts("near-plane clipping vs llvmpipe", ref, glh.render(gl_scene(case)))
    assert s["covered"] > 500
    assert s["diff_outside_may"] == 0


def test_near_plane_clipping_matrices_camera(llvmpipe: str) -> None:
    """The same through ``type = "matrices"`` with an off-centre frustum (glFrustum)."""
    l, r, b, t, n, f = -0.3, 0.5, -0.25, 0.4, 0.5, 30.0
    proj = [[2 * n / (r - l), 0, (r + l) / (r - l), 0],
            [0, 2 * n / (t - b), (t + b) / (t - b), 0],
            [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0, 0, -1, 0]]
    base = near_plane_case(np.random.default_rng(11))
    data = base.model_dump(mode="json", by_alias=True, exclude_none=True)
    data["camera"] = {"type": "matrices", "projection": proj}
    case = parse_case(data)
    ref = expected_of(case)
    s = compare_counts("near-plane clipping (matrices) vs llvmpipe", ref,
                       glh.render(gl_scene(case)))
    assert s["diff_outside_may"] == 0


def test_near_plane_clipping_softpipe(softpipe_results: tuple[list[Case], list[Array], str]
                                      ) -> None:
    cases, images, name = softpipe_results
    ref = expected_of(cases[2], target=Precision(subpixel_bits=None, tie_rule=None))
    s = compare_counts(f"near-plane clipping vs {name} (unsnapped target)", ref, images[2])
    assert s["diff_outside_may"] == 0


# --------------------------------------------------------------------------------------
# Attribute interpolation
# --------------------------------------------------------------------------------------

def interpolation_triangles(rng: np.random.Generator, on_grid: bool
                            ) -> tuple[Array, Array, Array]:
    """Sixteen non-overlapping tilted triangles, one per 16×16 tile (vertices near three
    of its corners), w from 1/4 to 8 and different at the three vertices, random colours;
    window vertices on the 1/256 grid when ``on_grid`` (then snapping moves nothing, and
    both sides interpolate from the same positions)."""
    tris, ws = [], []
    for i in range(W // 16):
        for j in range(H // 16):
            o = np.array([i * 16, j * 16])
            t = o + np.array([rng.uniform(0.2, 3, 2),
                              [rng.uniform(13, 15.8), rng.uniform(0.2, 3)],
                              [rng.uniform(0.2, 15.8), rng.uniform(13, 15.8)]])
            if rng.integers(0, 2):
                t = t[::-1]  # both windings
            if on_grid:
                t = np.round(t * SUBPIXEL) / SUBPIXEL
            tris.append(t)
            ws.append(rng.choice([0.25, 0.5, 1.0, 2.0, 4.0, 8.0], 3, replace=False))
    colors = rng.uniform(0, 1, (len(tris), 3, 4))
    return np.asarray(tris), np.asarray(ws), colors


@pytest.mark.parametrize("mode", ["smooth", "noperspective"])
def test_interpolation_llvmpipe(llvmpipe: str, mode: str) -> None:
    rng = np.random.default_rng(3 if mode == "smooth" else 4)
    tris, ws, colors = interpolation_triangles(rng, on_grid=True)
    case = make_case([mesh(win_to_clip(tris.reshape(-1, 2), ws.ravel()), colors)],
                     additive=False, interpolation=mode)
    ref = expected_of(case)
    image = glh.render(gl_scene(case))
    assert ref.coverage is not None
    must = ref.coverage == MUST
    err = np.abs(ref.color - image)[must]
    print(f"\n[{mode} vs llvmpipe] must pixels={int(must.sum())}, "
          f"max |difference|={err.max():.3g}")
    assert must.sum() > 500
    assert err.max() <= 1e-5
    # perspective-correct and screen-linear really differ on these triangles
    other = "noperspective" if mode == "smooth" else "smooth"
    alt = expected_of(case.model_copy(update={"shading": case.shading.model_copy(
        update={"interpolation": other})}), tolerances=False)
    assert np.abs(alt.color - ref.color)[must].max() > 0.05


@pytest.mark.parametrize("mode", ["smooth", "noperspective"])
def test_interpolation_off_grid_within_tolerance(llvmpipe: str, mode: str) -> None:
    """Arbitrary vertices: llvmpipe interpolates from its own (unsnapped) positions; its
    values must lie in the reference's tolerance intervals wherever they are checked."""
    rng = np.random.default_rng(13)
    tris, ws, colors = interpolation_triangles(rng, on_grid=False)
    case = make_case([mesh(win_to_clip(tris.reshape(-1, 2), ws.ravel()), colors)],
                     additive=False, interpolation=mode)
    ref = expected_of(case)
    image = glh.render(gl_scene(case))
    assert ref.value_mask is not None and ref.lo is not None and ref.hi is not None
    mask = ref.value_mask & (ref.coverage == MUST)
    outside = ((image < ref.lo) | (image > ref.hi)).any(axis=-1) & mask
    err = np.abs(ref.color - image)[mask]
    print(f"\n[{mode} off-grid vs llvmpipe] checked={int(mask.sum())}, "
          f"max |difference|={err.max():.3g}, outside [lo, hi]={int(outside.sum())}")
    assert outside.sum() == 0


def test_flat_provoking_vertex_llvmpipe(llvmpipe: str) -> None:
    rng = np.random.default_rng(8)
    tris, ws, colors = interpolation_triangles(rng, on_grid=False)
    case = make_case([mesh(win_to_clip(tris.reshape(-1, 2), ws.ravel()), colors)],
                     additive=False, interpolation="flat")
    ref = expected_of(case)
    image = glh.render(gl_scene(case))
    assert ref.coverage is not None
    must = ref.coverage == MUST
    assert must.sum() > 500
    assert np.array_equal(ref.color[must], image[must])
    last = {tuple(np.float32(c)) for c in colors[:, 2]}
    assert {tuple(v) for v in image[must]} <= last  # only provoking (last) colours


# --------------------------------------------------------------------------------------
# Lines and points
# --------------------------------------------------------------------------------------

def random_lines(rng: np.random.Generator, kind: str, n: int = 40) -> Array:
    """n×2×2 window endpoints: horizontal, vertical, diagonal (±45°) or random; a third
    of the endpoints on pixel centres, a third on grid points, the rest arbitrary."""
    out = []
    for k in range(n):
        a = rng.uniform(-2, W + 2, 2)
        length = rng.uniform(0.3, 40)
        if kind == "horizontal":
            b = a + np.array([length * rng.choice([-1, 1]), 0])
        elif kind == "vertical":
            b = a + np.array([0, length * rng.choice([-1, 1])])
        elif kind == "diagonal":
            b = a + length * np.array([rng.choice([-1, 1]), rng.choice([-1, 1])])
        else:
            b = rng.uniform(-2, W + 2, 2)
        seg = np.stack([a, b])
        if k % 3 == 0:
            seg = np.floor(seg) + 0.5
            if kind in ("horizontal", "vertical"):
                seg[:, 1 if kind == "horizontal" else 0] = seg[0, 1 if kind == "horizontal"
                                                               else 0]
        elif k % 3 == 1:
            seg = np.round(seg * SUBPIXEL) / SUBPIXEL
        out.append(seg)
    return np.asarray(out)


def line_report(ref: ReferenceFrame, image: Array, label: str) -> dict[str, int]:
    s = compare_counts(label, ref, image)
    a, b = np.rint(ref.color[..., 0]), np.rint(image[..., 0])
    may = ref.coverage == MAY
    print(f"[{label}] in may: reference-only fragments={int(((a > b) & may).sum())}, "
          f"llvmpipe-only={int(((b > a) & may).sum())}")
    return s


@pytest.mark.parametrize("kind", ["horizontal", "vertical", "diagonal", "random"])
def test_lines_llvmpipe(llvmpipe: str, kind: str) -> None:
    rng = np.random.default_rng({"horizontal": 1, "vertical": 2, "diagonal": 3,
                                 "random": 4}[kind])
    segs = random_lines(rng, kind)
    case = make_case([mesh(win_to_clip(segs.reshape(-1, 2)), primitive="lines")])
    ref = expected_of(case)
    s = line_report(ref, glh.render(gl_scene(case)), f"lines {kind} vs llvmpipe")
    assert s["covered"] > 100
    assert s["diff_outside_may"] == 0


def l1_to_segment(c: Array, a: Array, b: Array) -> Array:
    """Exact L1 distance from points ``c`` (N×2) to the segment a–b: the distance is convex
    and piecewise linear in the parameter, so its minimum is at an end or where the x or
    the y difference vanishes."""
    d = b - a
    ts = [np.zeros(len(c)), np.ones(len(c))]
    for k in range(2):
        if d[k] != 0:
            ts.append(np.clip((c[:, k] - a[k]) / d[k], 0, 1))
    return np.min([np.abs(a + t[:, None] * d - c).sum(axis=1) for t in ts], axis=0)


def diamond_exit(segs: Array) -> Array:
    """OpenGL 4.6 §14.5.1 read literally, per segment a → b: pixel f gets a fragment when
    the segment meets its open diamond ``|x − x_f| + |y − y_f| < ½`` and b is not inside
    it. Returns H×W counts, row 0 at the top. Only for segments that stay clear of every
    diamond's boundary, where the rule needs no perturbation."""
    img = np.zeros((H, W))
    ys, xs = np.mgrid[0:H, 0:W]
    centres = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    for a, b in segs:
        hit = (l1_to_segment(centres, a, b) < 0.5) & (np.abs(centres - b).sum(axis=1) >= 0.5)
        img += hit.reshape(H, W)
    return img[::-1]


def clean_lines(rng: np.random.Generator, kind: str, n: int, margin: float = 1 / 32
                ) -> Array:
    """Lines whose endpoints and bodies stay ``margin`` away from every diamond boundary
    (and endpoints that far from every pixel centre): diamond exit is unambiguous."""
    ys, xs = np.mgrid[-2:H + 2, -2:W + 2]
    centres = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    out = []
    while len(out) < n:
        for seg in f32(random_lines(rng, kind, 4 * n)):
            ends = [np.abs(centres - e).sum(axis=1) for e in seg]
            body = l1_to_segment(centres, seg[0], seg[1])
            if all((np.abs(e - 0.5) >= margin).all() and (e >= margin).all() for e in ends) \
                    and (np.abs(body - 0.5) >= margin).all():
                out.append(seg)
    return np.asarray(out[:n])


@pytest.mark.parametrize("kind", ["horizontal", "vertical", "diagonal", "random"])
def test_lines_unambiguous_llvmpipe(llvmpipe: str, kind: str) -> None:
    """Where diamond exit is unambiguous (no endpoint or segment near a diamond boundary)
    llvmpipe draws exactly the rule's fragments, in both directions; so must the reference,
    at every pixel, ``may`` ones included."""
    rng = np.random.default_rng({"horizontal": 41, "vertical": 42, "diagonal": 43,
                                 "random": 44}[kind])
    segs = clean_lines(rng, kind, 20)
    failures = []
    for direction, s in (("forward", segs), ("reversed", segs[:, ::-1])):
        case = make_case([mesh(win_to_clip(s.reshape(-1, 2)), primitive="lines")])
        ref = np.rint(image_of(case).color[..., 0])
        image = np.rint(glh.render(gl_scene(case))[..., 0])
        rule = diamond_exit(s)
        n_ref, n_gl = int((ref != rule).sum()), int((image != rule).sum())
        print(f"\n[lines {kind} {direction}, unambiguous] pixels differing from diamond "
              f"exit: reference {n_ref}, llvmpipe {n_gl}")
        assert n_gl == 0, "llvmpipe no longer follows diamond exit here"
        if n_ref:
            ys, xs = np.nonzero(ref != rule)
            where = [(int(x), H - 1 - int(y)) for y, x in zip(ys[:4], xs[:4], strict=True)]
            failures.append(f"{direction}: {n_ref} pixels, e.g. (x, y-up) {where}")
    assert not failures, "; ".join(failures)


def test_line_width_in_core_profile(llvmpipe: str) -> None:
    """What ``glLineWidth(3)`` does in this core context, for the record: llvmpipe's core
    profile (not forward-compatible) keeps widths > 1."""
    got = glh.line_width_applied(3.0)
    print(f"\n[line width] glLineWidth(3.0) → GL_LINE_WIDTH = {got}")
    assert got in (1.0, 3.0)


def random_points(rng: np.random.Generator, n: int, ties: bool) -> Array:
    """n window positions. ``ties``: on pixel centres and on pixel boundaries (x or y an
    integer), where a point's square has pixel centres exactly on its sides; otherwise on
    arbitrary grid points at least 1/64 pixel away from those."""
    if ties:
        xy = np.floor(rng.uniform(0, W, (n, 2))) + 0.5
        k = rng.integers(0, 3, n)
        xy[k == 1, 0] -= 0.5  # x on a pixel boundary
        xy[k == 2, 1] -= 0.5  # y on a pixel boundary
        return xy
    xy = np.round(rng.uniform(-1, W + 1, (n, 2)) * SUBPIXEL) / SUBPIXEL
    frac = xy - np.floor(xy)
    bad = (np.abs(frac - 0.5) < 1 / 64) | (frac < 1 / 64) | (frac > 1 - 1 / 64)
    return xy[~bad.any(axis=1)]


def points_case(rng: np.random.Generator, ties: bool) -> Case:
    meshes = [mesh(win_to_clip(random_points(rng, 60 if size == 1 else 12, ties)),
                   primitive="points", point_size=float(size))
              for size in (1, 2, 3, 4, 5)]
    return make_case(meshes)


@pytest.mark.parametrize("program_point_size", [False, True])
def test_points_llvmpipe(llvmpipe: str, program_point_size: bool) -> None:
    """Points of size 1 to 5 (``glPointSize`` or ``gl_PointSize``) away from ties."""
    case = points_case(np.random.default_rng(21 + program_point_size), ties=False)
    ref = expected_of(case)
    image = glh.render(gl_scene(case, program_point_size=program_point_size))
    how = "gl_PointSize" if program_point_size else "glPointSize"
    s = compare_counts(f"points 1-5 ({how}) vs llvmpipe", ref, image)
    assert s["covered"] > 200
    assert s["diff_outside_may"] == 0


def test_points_on_ties_llvmpipe(llvmpipe: str) -> None:
    """Points whose square has pixel centres exactly on its sides (odd sizes at a pixel
    boundary, even sizes at a pixel centre). GL 4.6 §14.4 leaves those centres to the
    implementation (llvmpipe applies its triangle tie rule: left/bottom sides in), so the
    pixels on *both* sides must be ``may``."""
    case = points_case(np.random.default_rng(31), ties=True)
    ref = expected_of(case)
    s = compare_counts("points 1-5 on ties vs llvmpipe", ref, glh.render(gl_scene(case)))
    assert s["covered"] > 200
    assert s["diff_outside_may"] == 0


# --------------------------------------------------------------------------------------
# Two-sided lighting, unnormalised normals, XYZ colours: the reference vs Mesa's
# fixed-function lighting (the gl-fixed-function target in its worker process)
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fixed_function() -> Any:
    from renderconf.running import runner

    proc = runner.TargetProcess("gl-fixed-function", timeout_s=120)
    if not proc.ensure():
        proc.close()
        pytest.skip(f"gl-fixed-function unavailable: {proc.why}")
    yield proc, runner.ReferenceCache()
    proc.close()


def lit_tiles_case(rng: np.random.Generator, two_sided: bool, normalize: bool) -> Case:
    """Sixteen tilted triangles, one per tile of a 4×4 grid over an orthographic view,
    random windings (so both sides are seen), random per-vertex normals of lengths 0.3 to
    1.8, a front and a distinct back material with highlights, a point light with
    attenuation and a directional one, GL 2.1 lighting per vertex, HDR none."""
    positions, normals, indices = [], [], []
    for i in range(4):
        for j in range(4):
            o = np.array([-1.0 + 0.5 * i, -1.0 + 0.5 * j])
            tri = o + rng.uniform(0.03, 0.47, (3, 2))
            z = rng.uniform(-0.4, 0.4, (3, 1))
            positions += np.concatenate([tri, z], axis=1).tolist()
            d = rng.normal(size=(3, 3))
            d *= (rng.uniform(0.3, 1.8, 3) / np.linalg.norm(d, axis=1))[:, None]
            normals += d.tolist()
            k = len(indices) * 3
            indices.append([k, k + 1, k + 2] if rng.integers(0, 2) else [k, k + 2, k + 1])
    mesh: dict[str, Any] = {"positions": f32(positions).tolist(),
                            "normals": f32(normals).tolist(), "indices": indices,
                            "material": "front"}
    materials = {"front": {"ambient": [0.2, 0.1, 0.1], "diffuse": [0.7, 0.5, 0.3],
                           "specular": [0.6, 0.6, 0.6], "shininess": 12.0},
                 "back": {"ambient": [0.05, 0.2, 0.1], "diffuse": [0.2, 0.4, 0.8, 0.7],
                          "specular": [0.3, 0.5, 0.2], "shininess": 30.0,
                          "emission": [0.02, 0.0, 0.05]}}
    if two_sided:
        mesh["back_material"] = "back"
    return parse_case({
        "case": {"id": "crosscheck.gl.lit_tiles", "title": "two-sided lit tiles",
                 "stage": "shading", "why": "Random lit scene compared with Mesa.",
                 "checks": ["color"]},
        "output": {"width": W, "height": H, "clear_color": [0.0, 0.0, 0.0, 0.0]},
        "camera": {"type": "orthographic", "left": -1.0, "right": 1.0, "bottom": -1.0,
                   "top": 1.0, "near": 1.0, "far": 5.0, "eye": [0.3, -0.2, 3.0]},
        "shading": {"model": "gl-fixed-function", "frequency": "per-vertex", "hdr": "none",
                    "two_sided": two_sided, "normalize": normalize},
        "materials": materials,
        "light": [{"type": "point", "position": [0.5, 0.8, 1.5], "attenuation": [1.0, 0.2, 0.1],
                   "diffuse": [0.9, 0.9, 0.8], "specular": [0.8, 0.8, 0.8]},
                  {"type": "directional", "direction": [-0.3, 0.2, 0.9],
                   "diffuse": [0.4, 0.5, 0.6], "specular": [0.3, 0.3, 0.3]}],
        "mesh": [mesh]})


@pytest.mark.parametrize("two_sided,normalize", [(True, True), (True, False), (False, False)])
def test_lighting_sides_and_normal_lengths_mesa(fixed_function: Any, two_sided: bool,
                                                normalize: bool) -> None:
    """Mesa's GL_LIGHT_MODEL_TWO_SIDE, GL_BACK material and GL_NORMALIZE against the
    reference on random tiles: a strict pass, every checked pixel in its interval."""
    from renderconf.running import runner

    proc, references = fixed_function
    case = lit_tiles_case(np.random.default_rng(61 + 2 * two_sided + normalize), two_sided,
                          normalize)
    result = runner.evaluate(case, proc, references)
    print(f"\n[lit tiles, two_sided={two_sided}, normalize={normalize}] {result.verdict}: "
          f"{result.reason}")
    assert result.verdict == "pass", result.reason + "\n" + "\n".join(result.failures)


def test_xyz_vertex_colours_mesa(fixed_function: Any) -> None:
    """Random CIE XYZ vertex colours, smoothly interpolated: Mesa (colours converted with
    colour-science before upload) against the reference's own conversion."""
    from renderconf.running import runner

    proc, references = fixed_function
    rng = np.random.default_rng(71)
    tris, ws, _ = interpolation_triangles(rng, on_grid=True)
    colors = np.concatenate([rng.uniform(0.0, 1.0, (len(tris) * 3, 3)),
                             rng.uniform(0.2, 1.0, (len(tris) * 3, 1))], axis=1)
    m = mesh(win_to_clip(tris.reshape(-1, 2), ws.ravel()), colors)
    m["color_space"] = "cie-xyz"
    case = make_case([m], additive=False)
    result = runner.evaluate(case, proc, references)
    assert result.verdict == "pass", result.reason + "\n" + "\n".join(result.failures)
