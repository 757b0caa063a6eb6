"""The Blender targets: every case they claim, judged against the reference; the light
units against closed forms; the camera (pixel aspect, shift) against the reference; the
refusals and the worker's failures.

Skipped, with the reason, where the Blender environment (.venv-blender, ``make setup``)
is missing. One worker per target serves the module (the targets' fixtures); the library
runs are made once per session (tests/library_runs.py).

The library runs are of a representative subset of the claimed cases (:func:`representative`:
about a third of the claimed cases Blender renders; a render costs seconds, a refusal nothing):
every claimed case Blender refuses (decided before Blender is asked), every case EEVEE is
known to render otherwise, and — among the cases Blender renders — the first, in library
order, of each stage, of each feature a claimed case requires and of each check a claimed
case makes. The subset so exercises what the full run does: each stage, each claimed
feature (camera, light type, encoding, output format ...) and each check (coverage,
colour, depth) is rendered and judged on at least one case, and every refusal and known
difference is still asserted; what it leaves out is a second case of the same stage,
features and checks. The whole library on either target is ``renderconf run --targets
blender-eevee,blender-cycles``.
"""

from __future__ import annotations

import ast
import sys
import threading
import time
from pathlib import Path

import library_runs
import numpy as np
import pytest

from renderconf.adapters import NotSupported, RenderError
from renderconf.adapters.blender import process
from renderconf.adapters.blender.target import REASONS, BlenderCycles, BlenderEevee, describe
from renderconf.model.capabilities import FEATURES, Capabilities, requirements
from renderconf.model.case import Case, parse_case
from renderconf.model.library import load_library
from renderconf.running.results import Result
from renderconf.running.runner import ReferenceCache, judged

HAVE_BLENDER = process.blender_python().exists()
pytestmark = [pytest.mark.xdist_group("target-blender"),
              pytest.mark.skipif(not HAVE_BLENDER, reason=(
                  f"no Blender environment at {process.blender_env()} (make setup builds "
                  "it)"))]

CASES = load_library()
BY_ID = {c.id: c for c in CASES}

#: Claimed cases refused when rendered, with the reason (their content, not their feature
#: names, is what Blender cannot express).
REFUSED = {
    # clip-space vertices at w ≤ 0: no finite triangle in any world
    "clip.behind.all_w_negative", "clip.near.clip_space_crossing", "clip.near.clipped_depth",
    # several draws without the depth test: a ray shows the nearest, GL the last drawn
    "raster.tie.diagonal_lower_first", "raster.tie.diagonal_upper_first",
    "raster.tie.horizontal_bottom_first", "raster.tie.horizontal_top_first",
    "raster.tie.vertical_left_first", "raster.tie.vertical_right_first",
    "transform.pvm.perspective_divide",
    # pixel centres exactly on an edge shared by triangles of different colours
    "raster.tie.fan_forward", "raster.tie.fan_reverse",
    # a facet facing away from the light its vertex normals face (self-shadowing)
    "shade.lambert.sphere_point_perspective",
    "shade.one_sided.back_face_lambert",  # one-sided lighting seen from behind
    "shade.two_sided.lambert_physical",  # a back material of its own
    "transform.matrices.pvm_order",  # an orthographic projection that reverses depth
    "transform.perspective.depth_hyperbolic",  # depth cleared below 1
    "vis.depth.constant_tie",  # two draws in one plane
}

#: Claimed cases EEVEE renders otherwise than the reference (docs/targets/blender.md,
#: "EEVEE"): its film clamps the negative linear values of an out-of-gamut colour to 0.
#: Its half floats, its world lighting and the fade of its lights towards their influence
#: distance leave some others a warn.
EEVEE_FAILS = {"color.xyz.out_of_gamut"}


def representative(caps: Capabilities, cases: list[Case]) -> list[Case]:
    """The claimed cases of ``cases`` a library test renders (the module's docstring):
    every refused and known-different one, and among the rest the first, in ``cases``'
    order, of each stage, each required feature and each check not already rendered."""
    claimed = [c for c in cases if caps.why_not(c) is None]
    kept = {c.id for c in claimed if c.id in REFUSED | EEVEE_FAILS}
    seen: set[tuple[str, str]] = set()
    for case in (c for c in claimed if c.id not in REFUSED):
        if case.id in kept or _shows(case) - seen:
            kept.add(case.id)
            seen |= _shows(case)
    return [c for c in claimed if c.id in kept]


def _shows(case: Case) -> set[tuple[str, str]]:
    """What rendering ``case`` exercises: its stage, its checks, its required features."""
    return {("stage", case.stage), *(("check", k) for k in case.case.checks),
            *(("feature", f) for f in requirements(case))}


CYCLES_CASES = representative(BlenderCycles.capabilities, CASES)
EEVEE_CASES = representative(BlenderEevee.capabilities, CASES)


@pytest.fixture(scope="module")
def cycles() -> BlenderCycles:
    target = BlenderCycles()
    ok, why = target.available()
    assert ok, why
    yield target
    target.close()


@pytest.fixture(scope="module")
def references() -> ReferenceCache:
    return ReferenceCache()


def _timed_library_run(factory: pytest.TempPathFactory, target: str, cases: list[Case]
                       ) -> dict[str, Result]:
    """The session's run of ``target`` on ``cases``, undiagnosed (the tests read verdicts
    only), its time reported."""
    t0 = time.perf_counter()
    results = library_runs.library_results(factory, target, diagnose=False,
                                           cases=[c.id for c in cases])
    print(f"\n{target} library run: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return results


@pytest.fixture(scope="module")
def cycles_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Result]:
    return _timed_library_run(tmp_path_factory, "blender-cycles", CYCLES_CASES)


@pytest.fixture(scope="module")
def eevee_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Result]:
    return _timed_library_run(tmp_path_factory, "blender-eevee", EEVEE_CASES)


@pytest.mark.parametrize("case", CYCLES_CASES, ids=[c.id for c in CYCLES_CASES])
def test_cycles_passes_every_case_it_claims(case: Case,
                                            cycles_results: dict[str, Result]) -> None:
    result = cycles_results[case.id]
    if case.id in REFUSED:
        assert result.verdict == "not-supported" and result.reason, result.reason
        return
    assert result.verdict == "pass", f"{result.verdict}: {result.reason}"
    assert [c.name for c in result.checks] == ["statistical.rejected"]


@pytest.mark.parametrize("case", EEVEE_CASES, ids=[c.id for c in EEVEE_CASES])
def test_eevee_on_every_case_it_claims(case: Case, eevee_results: dict[str, Result]) -> None:
    result = eevee_results[case.id]
    if case.id in REFUSED:
        assert result.verdict == "not-supported" and result.reason, result.reason
        return
    expected = {"fail"} if case.id in EEVEE_FAILS else {"pass", "warn"}
    assert result.verdict in expected, f"{result.verdict}: {result.reason}"
    assert result.informative


@pytest.mark.parametrize("target", [BlenderCycles, BlenderEevee])
def test_the_library_subset_keeps_the_full_runs_coverage(target: type) -> None:
    """Every stage, required feature and check of the claimed cases Blender renders is
    rendered by a case of the subset, and every refusal and known difference is in it."""
    def shown(cases: list[Case]) -> set[tuple[str, str]]:
        return {k for c in cases if c.id not in REFUSED for k in _shows(c)}

    claimed = [c for c in CASES if target.capabilities.why_not(c) is None]
    subset = representative(target.capabilities, CASES)
    assert shown(subset) == shown(claimed)
    assert {c.id for c in claimed} & (REFUSED | EEVEE_FAILS) <= {c.id for c in subset}
    assert len(subset) < len(claimed)


def test_unclaimed_cases_say_why() -> None:
    """Every feature the targets lack has its reason, and each unclaimed case names it."""
    assert set(FEATURES) - BlenderCycles.capabilities.features <= set(REASONS)
    for case in CASES:
        why = BlenderCycles.capabilities.why_not(case)
        assert why is None or "(" in why, case.id
    why = BlenderCycles.capabilities.why_not(BY_ID["shade.phong.highlight_perspective_local"])
    assert why is not None and "microfacet" in why
    why = BlenderEevee.capabilities.why_not(BY_ID["shade.spot.mitsuba_beam_width"])
    assert why is not None and "smoothstep" in why


def test_opt_in_and_declared() -> None:
    from renderconf import adapters

    assert {"blender-cycles", "blender-eevee"} <= adapters.OPT_IN
    assert "blender-cycles" not in adapters.default_targets()
    assert BlenderCycles.capabilities.stochastic
    assert BlenderCycles.capabilities.judged_as == "statistical"
    assert BlenderEevee.capabilities.judged_as is None  # each case's own policy
    assert BlenderEevee.capabilities.informative and not BlenderEevee.capabilities.stochastic


def test_eevee_is_deterministic_and_samples_pixel_centres() -> None:
    """One EEVEE sample a pixel lands on its centre: an unlit quad of vertex colours gives,
    twice over, the barycentric colour at the centres (to half-float precision, 2⁻¹¹
    relative) and no partial coverage at its edges (the pixels whose centres miss the quad
    are the clear colour exactly) — what justifies judging it by the cases' own policies."""
    quad = _unlit_quad(_frustum(-0.4, 0.4, -0.4, 0.4, 1.0, 10.0), 12, 12)
    eevee = BlenderEevee()
    try:
        first, second = eevee.render(quad), eevee.render(quad)
    finally:
        eevee.close()
    assert np.array_equal(first.color, second.color)
    # pixel centres in NDC, then on the quad z = 0 seen from 4 units: x = 4·0.4·x_ndc
    t = ((np.arange(12) + 0.5) / 12 * 2 - 1) * 4 * 0.4
    x, y = np.meshgrid(t, -t)
    upper = y > x  # triangle (0, 2, 3), else (0, 1, 2)
    c = np.where(upper, (y - x) / 2, (x - y) / 2)  # weight of vertex 3 or of vertex 1
    b = (x + y + 2 - 2 * c) / 4  # of vertex 2 (x + y = 4b + 2c − 2 in either triangle)
    a = 1 - b - c  # of vertex 0
    red = a + np.where(upper, c, 0.0)  # vertices 0 (red) and 3 (yellow) carry red
    inside = (np.abs(x) < 1) & (np.abs(y) < 1)
    np.testing.assert_allclose(first.color[..., 0][inside], red[inside], atol=2e-3)
    assert np.all(first.color[..., :3][~inside] == 0.0)  # the black clear colour, whole


def _plane(light: dict, size: int = 8, camera: dict | None = None) -> Case:
    """A Lambert grid of albedo (0.5, 0.25, 1) in z = 0 under one light, filling the image."""
    return parse_case({
        "case": {"id": "test.blender.plane", "title": "t", "stage": "shading",
                 "why": "closed form", "checks": ["color"]},
        "output": {"width": size, "height": size},
        "camera": camera or {"type": "orthographic", "left": -1, "right": 1, "bottom": -1,
                             "top": 1, "near": 1, "far": 10, "eye": [0, 0, 5],
                             "target": [0, 0, 0], "up": [0, 1, 0]},
        "shading": {"model": "lambert", "scene_ambient": [0, 0, 0], "hdr": "none"},
        "materials": {"m": {"diffuse": [0.5, 0.25, 1.0]}},
        "light": [light],
        "mesh": [{"material": "m", "generator": {"type": "grid", "size": [4, 4]}}]})


ALBEDO = np.array([0.5, 0.25, 1.0])


def test_sun_strength_is_irradiance(cycles: BlenderCycles) -> None:
    """A sun of strength E (W/m²) on a Lambert plane: L = ρ·E·cosθ/π, here E = 2 and
    cos θ = 0.8, noise-free (a delta light, a plane)."""
    case = _plane({"type": "directional", "direction": [0.0, -0.6, -0.8],
                   "diffuse": [2.0, 2.0, 2.0]})
    frame = cycles.render(case)
    np.testing.assert_allclose(frame.color[..., :3], np.broadcast_to(
        ALBEDO * 2.0 * 0.8 / np.pi, frame.color[..., :3].shape), rtol=1e-6)
    assert np.all(frame.color[..., 3] == 1.0)


def test_point_power_is_four_pi_intensity(cycles: BlenderCycles) -> None:
    """A point light of intensity I = 48 W/sr at height h = 4 over the plane (power
    P = 4π·I in Blender): L = ρ/π·I·cosθ/d² = ρ/π·I·h/d³ at (x, y), d² = x² + y² + h². A
    pixel is the mean over its square (box filter of one pixel): the closed form averaged
    over a 64×64 grid of points in each pixel (it varies by under 1 % across a pixel, so 128
    samples estimate it to about 0.1 %; a power read as I·π or I/π would be off by π)."""
    I, h, n = 48.0, 4.0, 8
    case = _plane({"type": "point", "position": [0.0, 0.0, h], "diffuse": [I, I, I],
                   "attenuation": [0.0, 0.0, 1.0]}, size=n)
    frame = cycles.render(case)
    t = (np.arange(n * 64) + 0.5) / (n * 64) * 2.0 - 1.0  # 64 points per pixel, in [−1, 1]
    x, y = np.meshgrid(t, -t)
    radiance = I * h / (x**2 + y**2 + h**2) ** 1.5 / np.pi
    pixel = radiance.reshape(n, 64, n, 64).mean(axis=(1, 3))
    np.testing.assert_allclose(frame.color[..., :3], pixel[..., None] * ALBEDO, rtol=5e-3)


def _unlit_quad(projection: list[list[float]], width: int, height: int) -> Case:
    """An unlit quad of four vertex colours seen through an explicit projection."""
    return parse_case({
        "case": {"id": "test.blender.camera", "title": "t", "stage": "transform",
                 "why": "camera", "checks": ["coverage", "color"]},
        "output": {"width": width, "height": height},
        "camera": {"type": "matrices", "projection": projection,
                   "view": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -4], [0, 0, 0, 1]]},
        "mesh": [{"primitive": "triangles",
                  "positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                  "colors": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]],
                  "indices": [[0, 1, 2], [0, 2, 3]]}]})


def _frustum(left: float, right: float, bottom: float, top: float, near: float,
             far: float) -> list[list[float]]:
    """glFrustum (GL 2.1 §2.11.2)."""
    return [[2 * near / (right - left), 0, (right + left) / (right - left), 0],
            [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
            [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, -1, 0]]


@pytest.mark.parametrize("frustum, size", [
    ((-0.2, 0.4, -0.3, 0.15, 1.0, 10.0), (24, 16)),  # off-centre: shift
    ((-0.3, 0.3, -0.3, 0.3, 1.0, 10.0), (24, 12)),  # non-square pixels: pixel aspect
    ((-0.1, 0.5, -0.2, 0.2, 1.0, 10.0), (12, 24)),  # both
])
def test_camera_shift_and_pixel_aspect_against_the_reference(
        cycles: BlenderCycles, references: ReferenceCache, frustum: tuple, size: tuple
        ) -> None:
    case = _unlit_quad(_frustum(*frustum), *size)
    result = judged(case, cycles.render(case), cycles.capabilities, references)
    assert result.verdict == "pass", result.reason


def test_a_wrong_scene_fails(cycles: BlenderCycles, references: ReferenceCache) -> None:
    """Real Cycles renders of the sun-lit plane with a 2 % brighter sun, judged against the
    case as written: rejected by the statistical test."""
    case = BY_ID["shade.lambert.directional_physical"]
    brighter = case.model_copy(update={"light": [case.light[0].model_copy(update={
        "diffuse": tuple(1.02 * v for v in case.light[0].diffuse)})]})
    result = judged(case, cycles.render(brighter), cycles.capabilities, references)
    assert result.verdict == "fail"


@pytest.mark.parametrize("case_id, words", [
    ("shade.one_sided.back_face_lambert", "seen from behind"),
    ("vis.depth.constant_tie", "overlap in one plane"),
    ("shade.lambert.sphere_point_perspective", "facet faces away"),
    ("shade.two_sided.lambert_physical", "back material"),
])
def test_case_level_refusals(case_id: str, words: str) -> None:
    with pytest.raises(NotSupported, match=words):
        describe(BY_ID[case_id])


def _vertex_alpha(alpha: float, color_material: str) -> Case:
    """shade.color_material.diffuse_no_ambient made lambert, its vertex colours of
    ``alpha``, its ``color_material`` as given (its diffuse material alpha stays 1)."""
    case = BY_ID["shade.color_material.diffuse_no_ambient"]
    mesh = case.mesh[0].model_copy(update={
        "colors": [(*c[:3], alpha) for c in case.mesh[0].colors]})
    shading = case.shading.model_copy(update={"model": "lambert",
                                              "color_material": color_material})
    return case.model_copy(update={"mesh": [mesh], "shading": shading})


@pytest.mark.parametrize("color_material", ["diffuse", "ambient_and_diffuse"])
def test_a_lit_vertex_alpha_tracked_as_diffuse_is_refused(color_material: str) -> None:
    """GL's lit alpha is the diffuse alpha, the vertex colour's where color_material
    tracks the diffuse colour (GL 2.1 §2.14.1, §2.14.3); Blender's film alpha is the
    coverage: a vertex alpha of 0.5 tracked so has no counterpart."""
    describe(_vertex_alpha(1.0, color_material))
    with pytest.raises(NotSupported, match="surface alpha"):
        describe(_vertex_alpha(0.5, color_material))


@pytest.mark.parametrize("color_material", ["none", "ambient"])
def test_a_lit_vertex_alpha_not_tracked_as_diffuse_is_rendered(color_material: str) -> None:
    """Without the diffuse colour tracking it, the vertex alpha is not GL's alpha (the
    material's diffuse alpha, 1, is): nothing to refuse."""
    describe(_vertex_alpha(0.5, color_material))


def test_render_timeout_is_below_the_runners_and_startup_keeps_its_allowance() -> None:
    """Blender's own limit per render fires before the runner's per case (adapters are
    not told the runner's): its timeout, Blender's log, a fresh worker — not the whole
    target's worker killed; the start (bpy, EEVEE's shaders) keeps the runner's start-up
    allowance."""
    from renderconf.running.runner import DEFAULT_TIMEOUT_S, STARTUP_TIMEOUT_S

    for target in (BlenderCycles(), BlenderEevee()):
        assert target.worker.timeout_s < DEFAULT_TIMEOUT_S
    assert process.STARTUP_TIMEOUT_S <= STARTUP_TIMEOUT_S


def test_a_skewed_projection_is_refused() -> None:
    skewed = _frustum(-0.3, 0.3, -0.3, 0.3, 1.0, 10.0)
    skewed[0][1] = 0.1
    with pytest.raises(NotSupported, match="skewed"):
        describe(_unlit_quad(skewed, 16, 16))


def test_a_worker_past_its_timeout_is_stopped_and_restarted() -> None:
    """A render past the timeout is a RenderError ``timeout`` with Blender's log; the next
    request starts a fresh worker."""
    target = BlenderCycles(spp=2, renders=2)
    try:
        assert target.available()[0]
        target.worker.timeout_s = 1e-3
        with pytest.raises(RenderError, match=r"^timeout: Blender gave no answer"):
            target.render(BY_ID["shade.lambert.directional_physical"])
        assert target.worker._proc is None  # stopped
        target.worker.timeout_s = process.RENDER_TIMEOUT_S
        frame = target.render(BY_ID["shade.lambert.directional_physical"])
        assert frame.color.shape == (32, 32, 4)
    finally:
        target.close()


def test_a_worker_that_dies_while_rendering_is_an_error_with_its_log_and_restarts(
        ) -> None:
    """A worker killed in the middle of a render (one of 2²⁰ samples per pixel) is a
    RenderError ``crash`` carrying Blender's log (here the lines of the render before);
    the next request starts a fresh worker."""
    target = BlenderCycles(spp=2, renders=2)
    try:
        target.render(BY_ID["shade.lambert.directional_physical"])
        proc = target.worker._proc
        assert proc is not None
        target.samples = 2**20
        killer = threading.Timer(2.0, proc.kill)
        killer.start()
        with pytest.raises(RenderError, match=r"^crash: the Blender worker exited") as err:
            target.render(BY_ID["shade.lambert.directional_physical"])
        killer.join()
        assert "Saved:" in err.value.log
        target.samples = 1
        assert target.render(BY_ID["shade.lambert.directional_physical"]).color.shape[0] == 32
    finally:
        target.close()


def test_missing_environment_is_unavailable_with_the_reason(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(process.ENV_VARIABLE, str(tmp_path / "nowhere"))
    ok, why = BlenderCycles().available()
    assert not ok and "make setup" in why and "nowhere" in why


def test_the_worker_imports_only_bpy_numpy_and_the_standard_library() -> None:
    tree = ast.parse(process.WORKER.read_text())
    names = {alias.name.split(".")[0] for node in ast.walk(tree)
             if isinstance(node, ast.Import) for alias in node.names}
    names |= {node.module.split(".")[0] for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.module}
    assert names - {"bpy", "numpy"} <= set(sys.stdlib_module_names) | {"__future__"}
