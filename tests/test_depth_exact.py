"""Window depth against an exact rational implementation of the GL spec, and depth ties.

The exact model (written here, independently of the reference): clip-space triangle
vertices, Sutherland–Hodgman clipping against the six planes by the exact intersection
(OpenGL 4.6 §13.7), perspective division, the viewport and depth-range mapping (§13.8.1),
and z interpolated linearly in window space with the barycentric coordinates of the pixel
centre (§14.6.1). All in :class:`fractions.Fraction`, so it has no rounding at all.

The reference must be within 2⁻²⁰ of it at every pixel it classes ``must``; two triangles
at one constant depth must tie exactly (``less`` keeps the first, float32 and unorm24
buffers alike); and Mesa's llvmpipe, a correct renderer, must pass the tie and near-clipped
cases with no warning.
"""

from __future__ import annotations

from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from casebuild import make_case, mesh
from oracle import expected_of

from renderconf.model.case import Case, CaseError, load_case
from renderconf.model.frame import MUST
from renderconf.running import runner

Vert = tuple[Fraction, Fraction, Fraction, Fraction]
W = H = 32
ROOT = Path(__file__).resolve().parents[1]
TIE_CASE = ROOT / "cases" / "visibility" / "depth_constant_tie.toml"
NEAR_CASE = ROOT / "cases" / "clipping" / "near_clipped_depth.toml"

#: inside where ``a·x + b·y + c·z + d·w ≥ 0``: −w ≤ x, y, z ≤ w
PLANES = ((1, 0, 0, 1), (-1, 0, 0, 1), (0, 1, 0, 1), (0, -1, 0, 1), (0, 0, 1, 1), (0, 0, -1, 1))


def exact_clip(poly: list[Vert]) -> list[Vert]:
    """The polygon cut by every plane of the view volume; a new vertex where edge p → q
    crosses ``d = 0`` is ``p + t·(q − p)``, ``t = d(p) / (d(p) − d(q))``."""
    for plane in PLANES:
        out: list[Vert] = []
        for i, p in enumerate(poly):
            q = poly[(i + 1) % len(poly)]
            dp = sum(a * b for a, b in zip(plane, p, strict=True))
            dq = sum(a * b for a, b in zip(plane, q, strict=True))
            if dp >= 0:
                out.append(p)
            if (dp >= 0) != (dq >= 0):
                t = dp / (dp - dq)
                out.append(tuple(a + t * (b - a) for a, b in zip(p, q, strict=True)))
        poly = out
        if not poly:
            break
    return poly


def exact_window(v: Vert, near: Fraction = Fraction(0), far: Fraction = Fraction(1)
                 ) -> tuple[Fraction, Fraction, Fraction]:
    """Perspective division and the viewport (whole output) and depth-range mapping."""
    x, y, z, w = v
    return ((x / w + 1) * W / 2, (y / w + 1) * H / 2, z / w * (far - near) / 2 + (far + near) / 2)


def exact_depth(clip_vertices: list[list[float]]) -> dict[tuple[int, int], Fraction]:
    """Exact window depth at the centre of every pixel the clipped triangle contains
    (edges included), from the barycentric coordinates of the fan triangle holding it."""
    poly = exact_clip([tuple(Fraction(c) for c in v) for v in clip_vertices])
    win = [exact_window(v) for v in poly]
    fans = [(win[0], win[i], win[i + 1]) for i in range(1, len(win) - 1)]
    out: dict[tuple[int, int], Fraction] = {}
    for a, b, c in fans:
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if area == 0:
            continue
        xs = [v[0] for v in (a, b, c)]
        ys = [v[1] for v in (a, b, c)]
        for i in range(max(0, int(min(xs)) - 1), min(W, int(max(xs)) + 2)):
            for j in range(max(0, int(min(ys)) - 1), min(H, int(max(ys)) + 2)):
                px, py = Fraction(2 * i + 1, 2), Fraction(2 * j + 1, 2)
                lam = [((q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])) / area
                       for p, q in ((b, c), (c, a), (a, b))]
                if all(v >= 0 for v in lam):
                    out[(i, j)] = lam[0] * a[2] + lam[1] * b[2] + lam[2] * c[2]
    return out


def random_triangle(rng: np.random.Generator, clipped: bool) -> list[list[float]]:
    """Clip-space vertices with float coordinates: inside the view volume, or with one or
    two vertices beyond the near plane (some behind the eye, w < 0)."""
    while True:
        verts = []
        behind = set(rng.choice(3, size=int(rng.integers(1, 3)), replace=False)) if clipped \
            else set()
        for k in range(3):
            w = rng.uniform(0.3, 2.0)
            x, y = rng.uniform(-1.1, 1.1, size=2) * w
            if k in behind:
                w = rng.uniform(-1.0, 1.0)
                z = -abs(w) - rng.uniform(0.2, 2.0)
            else:
                z = rng.uniform(-0.95, 0.95) * w
            verts.append([float(x), float(y), float(z), float(w)])
        m = np.array(verts)[:, [0, 1, 3]]
        if abs(np.linalg.det(m)) > 1e-3:  # not seen edge-on from the eye
            return verts


def depth_case(verts: list[list[float]]) -> Case:
    return make_case(mesh(verts, color=(1.0, 1.0, 1.0, 1.0)), width=W, height=H,
                     state={"depth": {"test": True, "func": "always"}},
                     checks=("coverage", "depth"))


@pytest.mark.parametrize("clipped", [False, True], ids=["unclipped", "near-clipped"])
def test_depth_matches_exact_rational_model(clipped: bool) -> None:
    rng = np.random.default_rng(20240611 + clipped)
    checked = worst = 0.0
    for _ in range(12):
        verts = random_triangle(rng, clipped)
        exact = exact_depth(verts)
        ref = expected_of(depth_case(verts))
        rows, cols = np.nonzero(ref.coverage == MUST)
        for r, i in zip(rows, cols, strict=True):
            j = H - 1 - r  # frames are top-down, window space is y up
            assert (i, j) in exact or _near_exact_edge(exact, i, j), (verts, i, j)
            if (i, j) not in exact:
                continue
            err = abs(Fraction(float(ref.depth[r, i])) - exact[(i, j)])
            worst = max(worst, float(err))
            checked += 1
    assert checked > 300
    assert worst <= 2.0**-20, worst


def _near_exact_edge(exact: dict[tuple[int, int], Fraction], i: int, j: int) -> bool:
    """A ``must`` pixel outside the exact triangle: only next to its edge (the reference
    covers on snapped positions)."""
    return any((i + di, j + dj) in exact for di in (-1, 0, 1) for dj in (-1, 0, 1))


RED_TRIANGLE = [[-0.9, -0.8, 0.25, 1.0], [0.7, -0.9, 0.25, 1.0], [-0.6, 0.9, 0.25, 1.0]]
#: z/w = 0.25 too, with w = 2: the same depth reached by other arithmetic
GREEN_TRIANGLE = [[-1.6, -1.2, 0.5, 2.0], [1.8, -1.4, 0.5, 2.0], [1.6, 1.7, 0.5, 2.0]]


def tie_case(depth_format: str, green: bool = True) -> Case:
    """Red, then green over it, both at z_ndc = 0.25 (window depth 0.625), ``less``."""
    meshes = [mesh(RED_TRIANGLE, color=(1.0, 0.0, 0.0, 1.0))]
    if green:
        meshes.append(mesh(GREEN_TRIANGLE, color=(0.0, 1.0, 0.0, 1.0)))
    return make_case(*meshes, width=W, height=H, output={"depth_format": depth_format},
                     state={"depth": {"test": True, "func": "less"}},
                     checks=("coverage", "color", "depth"))


@pytest.mark.parametrize("depth_format", ["float32", "unorm24", "unorm16"])
def test_constant_depth_tie_keeps_the_first(depth_format: str) -> None:
    ref = expected_of(tie_case(depth_format))
    red_px = expected_of(tie_case(depth_format, green=False)).coverage == MUST
    assert red_px.sum() > 200
    # wherever the red triangle is, it stays: no green pixel inside it
    assert np.all(ref.color[red_px] == [1.0, 0.0, 0.0, 1.0]), \
        int((ref.color[red_px][:, 1] != 0).sum())
    assert np.any(ref.color[..., 1] == 1.0)  # the green triangle is drawn around it
    # the tie is exact in the buffer: every red pixel holds the format's value of 0.625
    top = {"float32": None, "unorm24": (1 << 24) - 1, "unorm16": (1 << 16) - 1}[depth_format]
    want = 0.625 if top is None else round(0.625 * top) / top
    assert np.all(ref.depth[red_px] == np.float32(want))
    # and the colour intervals hold red only: a renderer breaking the tie must fail
    assert np.all(ref.hi[red_px][:, 1] < 0.5)


def test_depth_format_key_is_validated(tmp_path: Path) -> None:
    text = TIE_CASE.read_text()
    assert 'depth_format = "float32"' in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace('depth_format = "float32"', 'depth_format = "unorm32"'))
    with pytest.raises(CaseError) as info:
        load_case(path)
    message = str(info.value)
    assert "bad.toml" in message and "depth_format" in message and "unorm24" in message


def test_library_tie_case_first_stays() -> None:
    """The library's tie case: inside the first triangle the frame is the first
    triangle's colour, as if the second had not been drawn."""
    case = load_case(TIE_CASE)
    ref = expected_of(case)
    alone = expected_of(case.model_copy(update={"mesh": case.mesh[:1]}))
    inside = alone.coverage == MUST
    assert inside.sum() > 100
    assert np.array_equal(ref.color[inside], alone.color[inside])


@pytest.fixture(scope="module")
def moderngl() -> Iterator[runner.TargetProcess]:
    from gltargets import start

    yield from start("moderngl")


@pytest.mark.gl
@pytest.mark.parametrize("depth_format", ["float32", "unorm24", "unorm16"])
@pytest.mark.parametrize("path", [TIE_CASE, NEAR_CASE], ids=lambda p: p.stem)
def test_llvmpipe_passes_depth_cases(moderngl: runner.TargetProcess, path: Path,
                                     depth_format: str) -> None:
    """In each depth format: the target's buffer is the case's (GL's sized formats; no
    packed 16-bit one, so that is not supported, with the reason)."""
    case = load_case(path)
    case = case.model_copy(update={"output": case.output.model_copy(
        update={"depth_format": depth_format})})
    result = runner.evaluate(case, moderngl, runner.ReferenceCache())
    if depth_format == "unorm16":
        assert result.verdict == "not-supported" and "float32 or 24-bit" in result.reason
        return
    assert result.verdict == "pass", (result.verdict, result.reason, result.failures)


def test_render_writes_depth(tmp_path: Path) -> None:
    """``render --format depth.npy`` and EXR's Z channel hold the frame's window depth,
    row 0 at the top: the red triangle's 0.625 where the reference draws it."""
    from click.testing import CliRunner

    from renderconf.cli import cli

    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["render", str(TIE_CASE), "-o", str(out),
                                   "--format", "exr,depth.npy"])
    assert res.exit_code == 0, res.output
    ref = expected_of(load_case(TIE_CASE), tolerances=False)
    z = np.load(out / "vis.depth.constant_tie.depth.npy")
    assert z.dtype == np.float32 and np.array_equal(z, ref.depth)
    assert np.any(z == 0.625) and np.any(z == 1.0)
    import OpenEXR

    with OpenEXR.File(str(out / "vis.depth.constant_tie.exr")) as f:
        assert np.array_equal(f.channels()["Z"].pixels, ref.depth)


def test_near_tie_interval_holds_both_surfaces() -> None:
    """Green drawn over red 2⁻¹⁹ nearer (window depth), less than a correct renderer's
    depth error (strict ``depth_abs`` 2⁻¹⁶): either may win, so the interval holds both
    colours, while a clear depth difference keeps one."""
    def frame(dz: float):
        green = [[x, y, 0.25 - dz, w] for x, y, _, w in
                 ([[-0.9, -0.8, 0, 1.0], [0.7, -0.9, 0, 1.0], [-0.6, 0.9, 0, 1.0]])]
        return expected_of(make_case(mesh(RED_TRIANGLE, color=(1.0, 0.0, 0.0, 1.0)),
                                mesh(green, color=(0.0, 1.0, 0.0, 1.0)), width=W, height=H,
                                state={"depth": {"test": True, "func": "less"}},
                                checks=("coverage", "color")))

    near = frame(2.0**-18)
    inside = near.coverage == MUST
    assert inside.sum() > 200
    assert np.all(near.color[inside][:, 1] == 1.0)  # green is nearer
    assert np.all(near.lo[inside][:, 1] < 0.5) and np.all(near.hi[inside][:, 0] > 0.5)
    far = frame(2.0**-10)
    assert np.all(far.lo[inside][:, 1] > 0.5) and np.all(far.hi[inside][:, 0] < 0.5)
