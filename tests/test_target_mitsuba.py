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

import numpy as np
import pytest

from renderconf.expectation.statistical import expectation
from renderconf.model.case import Case, parse_case
from renderconf.model.library import load_library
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
           "shade.phong.red_plastic_sphere"}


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


@pytest.mark.parametrize("case", SUPPORTED, ids=[c.id for c in SUPPORTED])
def test_supported_case_passes(case, target, references) -> None:
    result = evaluate(case, target, references)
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
def test_a_tessellated_sphere_differs_only_at_its_shadow_terminator(
        path_target: MitsubaPath, references: ReferenceCache, case_id: str) -> None:
    """What docs/targets/mitsuba.md says of the spheres: the path integrator's shadow rays
    let the facets shadow each other, so at the terminator — where the interpolated normal
    still sees the light and the reference's smooth sphere is faintly lit — Mitsuba's pixel
    is black or darker. Those few pixels, and nothing else, are rejected."""
    case = _library_case(case_id)
    frame = path_target.render(case)
    result = judged(case, frame, path_target.capabilities, references)
    stats = result.metrics["statistical"]
    assert result.verdict == "fail" and 0 < stats["rejected"] <= 8
    assert frame.samples is not None
    mean = frame.samples.mean(axis=0)
    expected = expectation(case).mean
    for x, y in stats["examples"]:
        assert 0.0 < expected[y, x].max() < 0.02, (x, y)  # faintly lit: the terminator
        assert np.all(mean[y, x] <= expected[y, x]) and mean[y, x].max() < 0.6 * \
            expected[y, x].max(), (x, y)  # shadowed, wholly or in part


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
