"""The Mitsuba 3 target: every case it supports passes in exact mode, the rest say why.

Skipped where mitsuba cannot be imported, except under CI (env ``CI`` set), where a missing
Mitsuba is a failure: ``make test`` installs it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import library_runs
import numpy as np
import pytest

from renderconf.expectation.statistical import expectation
from renderconf.model.case import Case, parse_case
from renderconf.model.library import load_library
from renderconf.running.results import Result
from renderconf.running.runner import ReferenceCache, TargetProcess, evaluate, judged

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
if not HAVE_MITSUBA:
    if os.environ.get("CI"):
        raise ImportError("mitsuba is not installed, and CI must run these tests "
                          "(pip install -e '.[dev]')")
    pytest.skip("mitsuba is not installed", allow_module_level=True)

from renderconf.adapters.mitsuba import MitsubaExact, MitsubaPath  # noqa: E402
from renderconf.adapters.mitsuba import variant as mv  # noqa: E402
from renderconf.adapters.mitsuba.geometry import planar_without_overlap  # noqa: E402
from renderconf.adapters.mitsuba.support import UNSUPPORTED  # noqa: E402

#: one worker runs the module: its library run is made once (tests/library_runs.py)
pytestmark = pytest.mark.xdist_group("target-mitsuba")

CASES = load_library()
SUPPORTED = [c for c in CASES if MitsubaExact.capabilities.why_not(c) is None]
NOT_SUPPORTED = [c for c in CASES if MitsubaExact.capabilities.why_not(c) is not None]

#: Supported cases whose verdict is not a pass for a reason outside this target (see
#: docs/targets/mitsuba.md): the perceptual metrics count the 'may' pixels that the coverage
#: and colour checks leave out.
KNOWN_WARN = {"interp.smooth.tilted_gradient"}


#: Cases whose features Mitsuba has but whose content it cannot express, refused when
#: rendered (the course's constant ambient term; a GL off-centre frustum…).
REFUSED = {"shade.ambient.clamped_diffuse", "shade.phong.multiple_lights",
           "shade.phong.red_plastic_sphere", "cull.back.projection_flip",
           "shade.color_material.ambient_and_diffuse_phong",
           "shade.color_material.diffuse_phong",
           # clip-space vertices at w ≤ 0: no finite triangle in any world
           "clip.behind.all_w_negative", "clip.near.clip_space_crossing",
           "clip.near.clipped_depth",
           # pixel centres exactly on edges shared by differently coloured triangles
           "raster.tie.diagonal_lower_first", "raster.tie.diagonal_upper_first",
           "raster.tie.fan_forward", "raster.tie.fan_reverse",
           "raster.tie.horizontal_bottom_first", "raster.tie.horizontal_top_first",
           "raster.tie.vertical_left_first", "raster.tie.vertical_right_first",
           # a Lambert surface seen from behind its normal, lit on its front
           "shade.one_sided.back_face_lambert"}


@pytest.fixture(scope="module")
def target() -> TargetProcess:
    proc = TargetProcess("mitsuba")
    assert proc.ensure(), proc.why
    yield proc
    proc.close()


@pytest.fixture(scope="module")
def references() -> ReferenceCache:
    return ReferenceCache()


@pytest.fixture(scope="module")
def adapter() -> MitsubaExact:
    a = MitsubaExact()
    ok, why = a.available()
    assert ok, why
    return a


@pytest.fixture(scope="module")
def library_results(target: TargetProcess, tmp_path_factory: pytest.TempPathFactory
                    ) -> dict[str, Result]:
    """The session's run of the exact target on the whole library, shared with the
    diagnosis validation (tests/library_runs.py)."""
    return library_runs.library_results(tmp_path_factory, target.target)


@pytest.mark.parametrize("case", SUPPORTED, ids=[c.id for c in SUPPORTED])
def test_supported_case_passes(case: Case, library_results: dict[str, Result]) -> None:
    result = library_results[case.id]
    if case.id in REFUSED:
        assert result.verdict == "not-supported" and result.reason, result.reason
        return
    allowed = {"pass", "warn"} if case.id in KNOWN_WARN else {"pass"}
    assert result.verdict in allowed, f"{result.verdict}: {result.reason}"


def test_library_has_physically_expressible_cases() -> None:
    ids = {c.id for c in SUPPORTED}
    for wanted in ("shade.lambert.directional_physical",
                   "shade.lambert.point_inverse_square_physical",
                   "shade.spot.mitsuba_beam_width",
                   "shade.phong.highlight_perspective_local",
                   "shade.lambert.ambient_environment"):
        assert wanted in ids


def test_not_supported_cases_say_why(adapter) -> None:
    assert NOT_SUPPORTED
    for case in NOT_SUPPORTED:
        why = MitsubaExact.capabilities.why_not(case)
        assert why and "(" in why, case.id  # every missing feature comes with its reason
    assert all(UNSUPPORTED[f] for f in UNSUPPORTED)


def test_case_level_refusals_have_reasons(adapter) -> None:
    from renderconf.adapters import NotSupported

    case = next(c for c in CASES if c.id == "shade.phong.red_plastic_sphere")
    with pytest.raises(NotSupported, match="ambient"):
        adapter.render(case)


def test_variant_probe() -> None:
    variant, llvm, why = mv.choose_variant()
    assert variant in ("llvm_ad_rgb", "scalar_rgb") and why
    if llvm is not None:
        ok, msg = mv.probe_llvm(llvm)
        assert ok, msg
    ok, msg = mv.probe_llvm("/nonexistent/libLLVM-99.so")
    assert not ok and "failed" in msg
    assert mv.llvm_version("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1") == (19, 1)
    assert mv.llvm_version("/usr/lib/x86_64-linux-gnu/libLLVM-15.so") >= (15,)
    assert mv.llvm_version("/usr/lib/llvm-18/lib/libLLVM.so") == (18,)


LAMBERT_PLANE = {
    "case": {"id": "test.mitsuba.lambert_plane", "title": "t", "stage": "shading",
             "why": "closed form", "checks": ["color"]},
    "output": {"width": 8, "height": 8},
    "camera": {"type": "orthographic", "left": -1, "right": 1, "bottom": -1, "top": 1,
               "near": 1, "far": 10, "eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0]},
    "shading": {"model": "lambert", "scene_ambient": [0, 0, 0], "hdr": "none"},
    "materials": {"m": {"diffuse": [0.5, 0.25, 1.0]}},
    "light": [{"type": "directional", "direction": [0.0, -0.6, -0.8],
               "diffuse": [2.0, 2.0, 2.0]}],
    "mesh": [{"material": "m", "generator": {"type": "grid", "size": [4, 4]}}],
}

#: ρ·E·cosθ/π of the plane of LAMBERT_PLANE, linear
PLANE_LINEAR = np.array([0.5, 0.25, 1.0]) * 2.0 * 0.8 / np.pi


def test_lambert_plane_closed_form(adapter) -> None:
    """ρ·E·cosθ/π at a pixel: the plane's normal is +z, the light arrives with cos θ = 0.8."""
    frame = adapter.render(parse_case(LAMBERT_PLANE))
    np.testing.assert_allclose(frame.color[3, 5, :3], PLANE_LINEAR, rtol=1e-5)
    assert frame.color[3, 5, 3] == 1.0 and frame.encoding == "linear"



def _plane_with_output(**output: object) -> Case:
    data = {**LAMBERT_PLANE, "output": {**LAMBERT_PLANE["output"], **output}}
    return parse_case(data)



def _iec_srgb(v: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1, written out here: 12.92·v up to 0.0031308, 1.055·v^(1/2.4) − 0.055."""
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


def test_srgb_output_is_mitsubas_own_conversion(adapter) -> None:
    """sRGB is Mitsuba's Bitmap.convert(srgb_gamma=True): the frame holds the IEC curve of
    the linear value (to float32), alpha untouched, and says it is sRGB-encoded; sRGB is
    not declared emulated."""
    frame = adapter.render(_plane_with_output(encoding="srgb"))
    assert frame.encoding == "srgb"
    np.testing.assert_allclose(frame.color[3, 5, :3], _iec_srgb(PLANE_LINEAR), rtol=2e-6)
    assert frame.color[3, 5, 3] == 1.0
    assert "srgb-encoding" not in MitsubaExact.capabilities.emulated


def test_gamma_output_is_emulated_and_declared(adapter) -> None:
    """Mitsuba has no power-law gamma: the adapter's output stage encodes v^(1/γ) and the
    capabilities declare gamma-encoding (and the 8-bit quantisation) as emulated."""
    frame = adapter.render(_plane_with_output(encoding="gamma", gamma=1.8))
    assert frame.encoding == "gamma"
    np.testing.assert_allclose(frame.color[3, 5, :3], PLANE_LINEAR ** (1 / 1.8), rtol=1e-5)
    for caps in (MitsubaExact.capabilities, MitsubaPath.capabilities):
        assert {"gamma-encoding", "unorm8-output"} <= caps.emulated


def test_unorm8_output_is_rounded_not_dithered(adapter) -> None:
    """8-bit output is round(255·sRGB(v)) at every pixel of the uniformly lit plane —
    the same code everywhere, where Mitsuba's own 8-bit conversion would dither."""
    frame = adapter.render(_plane_with_output(encoding="srgb", format="unorm8"))
    codes = np.floor(255 * _iec_srgb(PLANE_LINEAR) + 0.5)
    assert np.array_equal(np.round(frame.color[..., :3] * 255), np.broadcast_to(
        codes, frame.color[..., :3].shape))


def test_the_package_never_imports_the_reference() -> None:
    """The target is judged against the reference, so none of its modules may use it."""
    import ast

    import renderconf.adapters.mitsuba as package

    folder = Path(package.__file__).parent
    for file in sorted(folder.glob("*.py")):
        tree = ast.parse(file.read_text())
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not [m for m in names if "reference_impl" in m], file.name

def test_image_orientation_matches_gl(adapter) -> None:
    """A small quad at the upper right in GL lands at the upper right of the frame (row 0
    at the top): the film's y points down and its x is not mirrored."""
    data = {
        "case": {"id": "test.mitsuba.orientation", "title": "t", "stage": "transform",
                 "why": "asymmetric", "checks": ["coverage"]},
        "output": {"width": 16, "height": 8},
        "camera": {"type": "perspective", "fovy_deg": 60, "near": 0.5, "far": 10,
                   "eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0]},
        "mesh": [{"positions": [[1, 0.5, 0], [2, 0.5, 0], [2, 1, 0], [1, 1, 0]],
                  "indices": [[0, 1, 2], [0, 2, 3]]}],
    }
    frame = adapter.render(parse_case(data))
    ys, xs = np.nonzero(frame.color[..., 0] > 0)
    assert len(xs) and xs.min() >= 8 and ys.max() < 4


def test_path_target_renders(adapter) -> None:
    path = MitsubaPath(spp=16)
    assert path.capabilities.stochastic
    ok, why = path.available()
    assert ok, why
    frame = path.render(parse_case(LAMBERT_PLANE))
    expected = np.array([0.5, 0.25, 1.0]) * 2.0 * 0.8 / np.pi
    np.testing.assert_allclose(frame.color[3, 5, :3], expected, rtol=1e-3)


@pytest.fixture(scope="module")
def path_target() -> MitsubaPath:
    path = MitsubaPath()  # 256 spp in 16 independent renders
    ok, why = path.available()
    assert ok, why
    return path


def _library_case(case_id: str):
    return next(c for c in CASES if c.id == case_id)


@pytest.mark.parametrize("case_id", ["shade.lambert.directional_physical",
                                     "shade.spot.mitsuba_beam_width",
                                     "shade.lambert.ambient_environment",
                                     "clip.near.floor_behind_camera"])
def test_path_target_passes_the_statistical_test_where_physics_agrees(
        path_target: MitsubaPath, references: ReferenceCache, case_id: str) -> None:
    """Mitsuba's path-traced pixels, noisy (environment light, antialiased edges) or not,
    average to the reference's pixel integrals (renderconf.judge.statistical)."""
    case = _library_case(case_id)
    frame = path_target.render(case)
    assert frame.samples is not None and frame.samples.shape[0] == path_target.renders
    result = judged(case, frame, path_target.capabilities, references)
    assert result.verdict == "pass", result.reason
    assert [c.name for c in result.checks] == ["statistical.rejected"]


def test_path_target_renders_are_over_the_clear_colour(
        path_target: MitsubaPath, references: ReferenceCache) -> None:
    """The renders the test reads are composited over the clear colour as the image is:
    with a grey background behind the plane's antialiased edges, they still average to the
    reference's pixel integrals (the library's Mitsuba cases all clear to black)."""
    case = _library_case("shade.lambert.directional_physical")
    case = case.model_copy(update={"output": case.output.model_copy(
        update={"clear_color": (0.2, 0.3, 0.4, 1.0)})})
    frame = path_target.render(case)
    assert frame.samples is not None
    assert np.allclose(frame.samples[:, 0, 0], (0.2, 0.3, 0.4))  # a corner the plane misses
    result = judged(case, frame, path_target.capabilities, references)
    assert result.verdict == "pass", result.reason


def test_a_path_traced_image_of_another_scene_fails_the_statistical_test(
        path_target: MitsubaPath, references: ReferenceCache) -> None:
    """Real Mitsuba renders the plane with a 2 % brighter reflectance, judged against the
    case as written: rejected, noise-free pixels (delta light) and all."""
    case = _library_case("shade.lambert.directional_physical")
    brighter = case.model_copy(update={"materials": {
        name: m.model_copy(update={"diffuse": tuple(1.02 * v for v in m.diffuse[:3])
                                   + tuple(m.diffuse[3:])})
        for name, m in case.materials.items()}})
    result = judged(case, path_target.render(brighter), path_target.capabilities, references)
    assert result.verdict == "fail" and result.reason.startswith("statistical:")
    # every lit pixel that no edge crosses
    exp = expectation(case)
    interior = int(((exp.mean.max(axis=-1) > 0.05) & ~exp.edge).sum())
    assert interior > 100 and result.metrics["statistical"]["rejected"] >= interior


@pytest.mark.parametrize("case_id", ["shade.lambert.sphere_point_perspective",
                                     "shade.phong.highlight_sphere",
                                     "shade.blinn_phong.highlight_sphere",
                                     "shade.phong.highlight_perspective_local"])
def test_a_sphere_that_shadows_itself_at_its_terminator_is_refused_by_the_path_target(
        path_target: MitsubaPath, case_id: str) -> None:
    """What docs/targets/mitsuba.md says of the spheres: shadow rays let the facets shadow
    each other, so at the terminator — where the interpolated normal still sees the light
    and the reference's smooth sphere is faintly lit — a ray-traced pixel is black or darker.
    The exact target leaves a convex draw out of its own shadow rays; the path integrator
    cannot, so it refuses the case. The evidence: Mitsuba's own exact evaluation with the
    self-shadowing differs from the one without at a few faintly lit pixels only, and is
    darker there."""
    from renderconf.adapters import NotSupported
    from renderconf.adapters.mitsuba.evaluator import ExactScene

    case = _library_case(case_id)
    with pytest.raises(NotSupported, match=r"shadows itself at [0-9]+ pixels near its "
                                           r"terminator"):
        path_target.render(case)
    free = ExactScene(case).render()[0][..., :3]
    shadowed = ExactScene(case).shadowing_itself().render()[0][..., :3]
    differ = np.abs(free - shadowed).max(axis=-1) > 2.0**-16
    assert 0 < differ.sum() <= 8
    assert np.all(shadowed[differ] <= free[differ] + 1e-9)  # shadowed, wholly or in part
    assert np.all(free[differ].max(axis=-1) < 0.02)  # faintly lit: the terminator


def _tris(*triangles: list[list[float]]) -> np.ndarray:
    return np.array([[[*p, 0.0] if len(p) == 2 else p for p in t] for t in triangles], float)


@pytest.mark.parametrize(("triangles", "expected"), [
    # a quad's two halves share the diagonal: one layer
    ([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], True),
    # two quads side by side, sharing an edge, and a triangle touching at a vertex only
    ([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]], [[1, 0], [2, 0], [2, 1]],
      [[1, 0], [2, 1], [1, 1]], [[2, 1], [3, 1], [3, 2]]], True),
    # the same quad drawn twice: every ray meets two faces
    ([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 0], [1, 1]]], False),
    # a small triangle inside a big one (no edge crosses)
    ([[[0, 0], [4, 0], [0, 4]], [[0.5, 0.5], [1, 0.5], [0.5, 1]]], False),
    # crossing edges: a star of David
    ([[[0, 0], [2, 0], [1, 2]], [[0, 1.4], [2, 1.4], [1, -0.6]]], False),
    # folded along the diagonal: not planar
    ([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 1]]], False),
])
def test_planar_without_overlap_by_hand(triangles: list, expected: bool) -> None:
    assert planar_without_overlap(_tris(*triangles)) is expected
    # the answer does not depend on where the plane is or how it is turned
    a = np.radians(30)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    moved = _tris(*triangles) @ rot.T + np.array([3.0, -2.0, 5.0])
    assert planar_without_overlap(moved) is expected


def test_a_run_on_the_path_target_reports_the_statistical_test(tmp_path: Path) -> None:
    """End to end: `renderconf run --targets mitsuba-path` judges statistically, writes the
    test's numbers into results.json and its t map onto the case page."""
    out = tmp_path / "report"
    subprocess.run([sys.executable, "-m", "renderconf", "run",
                    "shade.lambert.ambient_environment", "--targets", "mitsuba-path",
                    "-o", str(out)], check=True, capture_output=True, timeout=600)
    result = json.loads((out / "results.json").read_text())["results"][0]
    assert result["verdict"] == "pass" and result["informative"]
    stats = result["metrics"]["statistical"]
    assert stats["renders"] == 16 and stats["rejected"] == 0 and stats["tested"] > 0
    assert [c["name"] for c in result["checks"]] == ["statistical.rejected"]
    page = (out / "cases" / "shade.lambert.ambient_environment.html").read_text()
    assert "Statistical test" in page and "critical" in page


# -- clip-space cases, un-projected --------------------------------------------------------

def _clip_case(positions: list[list[float]], *, checks: tuple[str, ...] = (
        "coverage", "color", "depth")) -> Case:
    return parse_case({
        "case": {"id": "test.mitsuba.clip", "title": "t", "stage": "clipping", "why": "w",
                 "checks": list(checks)},
        "output": {"width": 24, "height": 16},
        "camera": {"type": "clip"},
        "mesh": [{"positions": positions, "colors": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                  "state": {"depth": {"test": True}}}],
    })


def _through_gl_camera(points: list[list[float]]) -> list[list[float]]:
    """Clip coordinates P·V·p of world points under gluPerspective(50°, 1.5, 0.5, 6) and
    gluLookAt((0.3, 0.4, 3), 0, +y), written out here (independent of the adapter)."""
    from renderconf.model.camera import look_at, perspective

    m = perspective(50.0, 1.5, 0.5, 6.0) @ look_at(np.array([0.3, 0.4, 3.0]), np.zeros(3),
                                                   np.array([0.0, 1.0, 0.0]))
    hom = np.concatenate([np.array(points, float), np.ones((len(points), 1))], axis=1)
    return (hom @ m.T).tolist()


def test_a_clip_space_triangle_crossing_near_and_far_passes(
        target: TargetProcess, references: ReferenceCache) -> None:
    """Vertices from in front of the near plane to beyond the far plane, w from 0.8 to 7.5:
    Mitsuba's camera, clipping along its z axis at the un-projection's near and far, shows
    GL's clipped, perspective-correctly coloured triangle and its window depth."""
    case = _clip_case(_through_gl_camera([[-0.6, -0.3, 2.8], [0.8, -0.2, -4.5],
                                          [0.0, 0.9, -1.0]]))
    ndc_z = [p[2] / p[3] for p in case.mesh[0].positions]
    assert min(ndc_z) < -1 < 1 < max(ndc_z)
    result = evaluate(case, target, references)
    assert result.verdict == "pass", result.reason


def test_the_depth_range_maps_window_depth_and_a_reversing_one_is_refused(
        adapter) -> None:
    """glDepthRange(0.25, 0.75) maps NDC z to z_w = 0.25 + (z_ndc + 1)/4 (OpenGL 4.6
    §13.8.1): a triangle at z_ndc = 0.2 reads back 0.55. Under the depth test, a reversed
    range [1, 0] makes 'less' keep the farthest surface, which a ray cannot find."""
    from renderconf.adapters import NotSupported

    tri = [[-0.8, -0.8, 0.2, 1], [0.8, -0.8, 0.2, 1], [0, 0.8, 0.2, 1]]
    case = _clip_case(tri)
    ranged = case.model_copy(update={"mesh": [case.mesh[0].model_copy(update={
        "state": case.mesh[0].state.model_copy(update={"depth_range": (0.25, 0.75)})})]})
    frame = adapter.render(ranged)
    assert frame.depth is not None
    covered = np.asarray(frame.color)[..., :3].max(axis=-1) > 0  # the clear colour is black
    assert covered.any()
    assert np.allclose(np.asarray(frame.depth)[covered], 0.55, atol=1e-6)
    reversed_ = ranged.model_copy(update={"mesh": [ranged.mesh[0].model_copy(update={
        "state": ranged.mesh[0].state.model_copy(update={"depth_range": (1.0, 0.0)})})]})
    with pytest.raises(NotSupported, match="depth range reverses depth"):
        adapter.render(reversed_)


def test_color_material_takes_the_interpolated_vertex_colour(adapter) -> None:
    """glColorMaterial(GL_DIFFUSE) with every ambient 0: D is the vertex colour, (1, 0, 0)
    at the left edge and (0, 0.5, 1) at the right, and lᵀn = 0.5, so pixel i of 16 is
    0.5·(1 − t, 0.5t, t) with t = (i + ½)/16 (Mitsuba's mesh_attribute texture for the
    albedo of course_phong)."""
    case = _library_case("shade.color_material.diffuse_no_ambient")
    assert MitsubaExact.capabilities.why_not(case) is None
    rgb = np.asarray(adapter.render(case).color)[..., :3]
    t = (np.arange(16) + 0.5) / 16
    expected = 0.5 * np.stack([1 - t, 0.5 * t, t], axis=-1)
    assert np.allclose(rgb, expected[None], atol=1e-5)


def test_a_clip_space_vertex_at_w_zero_or_below_is_refused(adapter) -> None:
    from renderconf.adapters import NotSupported

    for w in (0.0, -1.0):
        case = _clip_case([[0, 0, 0, 1], [0.5, 0, 0, 1], [0, 0.5, 0, w]])
        assert MitsubaExact.capabilities.why_not(case) is None  # claimed by feature
        with pytest.raises(NotSupported, match=r"clip w = .* ≤ 0.*no finite triangle"):
            adapter.render(case)


def test_rays_end_at_the_far_plane(adapter) -> None:
    """A plane beyond the far plane (z = −12 with the eye at z = 5 and far = 10) is not
    drawn; at z = −4 it is: the rays carry the camera's far clip as their length."""
    data = {**LAMBERT_PLANE, "shading": {"model": "unlit"}, "light": [], "materials": {},
            "camera": {"type": "perspective", "fovy_deg": 60, "near": 1, "far": 10,
                       "eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0]}}
    for z, drawn in ((-12, False), (-4, True)):
        data["mesh"] = [{"generator": {"type": "grid", "size": [40, 40]},
                         "model": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, z], [0, 0, 0, 1]]}]
        covered = adapter.render(parse_case(data)).color[..., :3] > 0
        assert np.all(covered) if drawn else not np.any(covered)


def test_ties_on_shared_edges_are_refused_with_the_reason(adapter) -> None:
    from renderconf.adapters import NotSupported

    case = _library_case("raster.tie.fan_forward")
    with pytest.raises(NotSupported, match="tie rule"):
        adapter.render(case)


# -- sides ---------------------------------------------------------------------------------

def _lambert_quad(*, two_sided: bool, normal_z: float = -1.0, ccw: bool = False) -> Case:
    """A quad in z = 0 seen from +z (orthographic), wound clockwise as seen (a back face)
    unless ``ccw``, its normals ``(0, 0, normal_z)``, lit along −z with E = 2."""
    corners = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    indices = [[0, 1, 2], [0, 2, 3]] if ccw else [[0, 2, 1], [0, 3, 2]]
    data = {**LAMBERT_PLANE,
            "shading": {"model": "lambert", "scene_ambient": [0, 0, 0], "hdr": "none",
                        "two_sided": two_sided},
            "materials": {"m": {"diffuse": [0.5, 0.25, 1.0]},
                          "b": {"diffuse": [0.2, 0.6, 0.4]}},
            "light": [{"type": "directional", "direction": [0.0, 0.0, -1.0],
                       "diffuse": [2.0, 2.0, 2.0]}],
            "mesh": [{"material": "m", "positions": corners, "indices": indices,
                      "normals": [[0, 0, normal_z]] * 4}]}
    if two_sided:
        data["mesh"][0]["back_material"] = "b"
    return parse_case(data)


def test_a_lambert_surface_seen_from_behind_its_normal_is_refused(adapter) -> None:
    """The camera (at +z) sees the quad from behind its normal n = −z. Lit from −z (the
    light travels +z), GL's one-sided lighting gives ρ·E·(nᵀl)₊/π > 0 with n, where
    Mitsuba's diffuse BSDF gives 0 towards a viewer behind n: refused. Lit from +z, both
    give 0 (nᵀl < 0)."""
    from renderconf.adapters import NotSupported

    lit_behind = _lambert_quad(two_sided=False, normal_z=-1.0)
    lit_behind = lit_behind.model_copy(update={"light": [lit_behind.light[0].model_copy(
        update={"direction": (0.0, 0.0, 1.0)})]})
    with pytest.raises(NotSupported, match="seen from behind its normal"):
        adapter.render(lit_behind)
    frame = adapter.render(_lambert_quad(two_sided=False, normal_z=-1.0))
    assert np.all(frame.color[2:6, 2:6, :3] == 0)


def test_two_sided_lighting_lights_the_back_with_its_material(adapter) -> None:
    """GL 2.1 §2.14.1: the back face (clockwise as seen) is lit with −n = +z and the back
    material: ρ_back·E·cos θ/π = (0.2, 0.6, 0.4)·2/π; its front, ρ·E/π with the front's."""
    assert MitsubaExact.capabilities.why_not(_lambert_quad(two_sided=True)) is None
    back = adapter.render(_lambert_quad(two_sided=True, normal_z=-1.0))
    np.testing.assert_allclose(back.color[3, 3, :3], np.array([0.2, 0.6, 0.4]) * 2 / np.pi,
                               rtol=1e-5)
    front = adapter.render(_lambert_quad(two_sided=True, normal_z=1.0, ccw=True))
    np.testing.assert_allclose(front.color[3, 3, :3], np.array([0.5, 0.25, 1.0]) * 2 / np.pi,
                               rtol=1e-5)


def test_two_sided_lighting_with_normals_against_the_winding_is_refused(adapter) -> None:
    """A front face (CCW as seen) whose normals point away from the camera: GL lights it
    with n and the front material, Mitsuba's twosided (side by the normal) with −n and the
    back material."""
    from renderconf.adapters import NotSupported

    with pytest.raises(NotSupported, match="winding"):
        adapter.render(_lambert_quad(two_sided=True, normal_z=-1.0, ccw=True))


# -- colours and normals -------------------------------------------------------------------

def test_xyz_vertex_colours_are_converted_to_linear_srgb(adapter) -> None:
    """The XYZ of the sRGB red primary at full intensity, IEC 61966-2-1's first column
    (0.4124, 0.2126, 0.0193), comes out as linear sRGB (1, 0, 0) to the standard's
    4-digit rounding."""
    data = {**LAMBERT_PLANE, "shading": {"model": "unlit"}, "light": [], "materials": {}}
    data["mesh"] = [{"positions": [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]],
                     "indices": [[0, 1, 2], [0, 2, 3]], "color_space": "cie-xyz",
                     "colors": [[0.4124, 0.2126, 0.0193]] * 4}]
    case = parse_case(data)
    assert MitsubaExact.capabilities.why_not(case) is None
    np.testing.assert_allclose(adapter.render(case).color[4, 4, :3], [1, 0, 0], atol=2e-4)


def test_unnormalized_normals_are_not_supported() -> None:
    data = {**LAMBERT_PLANE, "shading": {**LAMBERT_PLANE["shading"], "normalize": False}}
    why = MitsubaExact.capabilities.why_not(parse_case(data))
    assert why and "unit normals" in why


def test_the_path_target_refuses_a_depth_buffer_cleared_below_one() -> None:
    """GL's depth test against clear_depth = 0.6 hides the farther quad; the path
    integrator has no depth buffer, so it would show it."""
    from renderconf.adapters import NotSupported

    path = MitsubaPath(spp=16)
    ok, why = path.available()
    assert ok, why
    with pytest.raises(NotSupported, match=r"cleared to 0\.6"):
        path.render(_library_case("transform.perspective.depth_hyperbolic"))
