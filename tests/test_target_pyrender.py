"""The pyrender targets on Mesa llvmpipe: every supported library case passes the strict
policy, every unsupported one says why, depth comes back as window-space depth for both
camera types (and converts to eye distance in closed form), and pyrender's own PBR shading
renders plausibly.

The adapters run in their worker process (:class:`renderconf.running.runner.TargetProcess`), one
per test module, as in a real run. Without pyrender or EGL the tests skip with the reason,
except in CI (``CI`` set), where that is a failure.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import gl_sided_scenes as scenes
import library_runs
import numpy as np
import pytest
from casebuild import make_case
from gltargets import feature_tests

from renderconf.model.camera import orthographic, perspective
from renderconf.model.case import Case
from renderconf.model.library import load_library
from renderconf.running.results import Result
from renderconf.running.runner import ReferenceCache, TargetProcess, evaluate

#: one worker runs the module: its library run is made once (tests/library_runs.py)
pytestmark = [pytest.mark.gl, pytest.mark.xdist_group("target-pyrender")]

LIBRARY = load_library()

#: Cases the target renders correctly but the strict policy cannot pass yet, with why.
KNOWN_WARN = {
    "clip.line.clipped_endpoints": (
        "llvmpipe interpolates line attributes with the major-axis parameter "
        "t = (y − y_a)/(y_b − y_a), the reference with the projection of the pixel centre "
        "onto the line (GL 4.6 eq. 14.5); raw moderngl on llvmpipe gives the same 0.0200 "
        "at pixel (21, 23) where the strict interval is [0.0234, 0.0242]"),
}


def _worker(target: str) -> Iterator[TargetProcess]:
    proc = TargetProcess(target, timeout_s=120.0)
    try:
        if not proc.ensure():
            message = f"{target} unavailable here: {proc.why}"
            if os.environ.get("CI"):
                pytest.fail(message)
            pytest.skip(message)
        yield proc
    finally:
        proc.close()


@pytest.fixture(scope="module")
def pyrender_target() -> Iterator[TargetProcess]:
    yield from _worker("pyrender")


@pytest.fixture(scope="module")
def pbr_target() -> Iterator[TargetProcess]:
    yield from _worker("pyrender-pbr")


@pytest.fixture(scope="module")
def references() -> ReferenceCache:
    return ReferenceCache()


def test_info_has_gl_strings(pyrender_target: TargetProcess) -> None:
    info = pyrender_target.info
    for key in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION", "pyrender", "PyOpenGL"):
        assert info.get(key), key
    assert pyrender_target.capabilities is not None
    assert pyrender_target.capabilities.output in ("float32", "unorm8")


@pytest.fixture(scope="module")
def library_results(pyrender_target: TargetProcess, tmp_path_factory: pytest.TempPathFactory
                    ) -> dict[str, Result]:
    """The session's run of pyrender on the whole library (tests/library_runs.py)."""
    return library_runs.library_results(tmp_path_factory, pyrender_target.target)


@pytest.mark.parametrize("case", LIBRARY, ids=[c.id for c in LIBRARY])
def test_library_case(case: Case, library_results: dict[str, Result]) -> None:
    result = library_results[case.id]
    if result.verdict == "not-supported":
        assert result.reason.strip(), "a not-supported verdict needs its reason"
        return
    if case.id in KNOWN_WARN:
        assert result.verdict in ("pass", "warn"), result.reason
        if result.verdict == "warn":
            pytest.xfail(KNOWN_WARN[case.id])
    assert result.verdict == "pass", f"{result.verdict}: {result.reason}"


def test_not_supported_reasons_are_given(pyrender_target: TargetProcess) -> None:
    caps = pyrender_target.capabilities
    assert caps is not None
    for case in LIBRARY:
        why = caps.why_not(case)
        if why is not None:
            for name in caps.missing(case):
                assert caps.reasons.get(name, "").strip(), f"{case.id}: no reason for {name}"


def _plane_case(camera: dict[str, Any], distance: float) -> Case:
    """A quad filling the view at ``z_eye = −distance`` (camera at the origin looking down
    −z), depth test on, depth checked."""
    s = 4.0 * distance
    quad = {"positions": [[-s, -s, -distance], [s, -s, -distance], [s, s, -distance],
                          [-s, s, -distance]],
            "indices": [[0, 1, 2], [0, 2, 3]]}
    return make_case(quad, width=16, height=16, camera=camera, state={"depth": {"test": True}},
                     stage="transform", checks=("depth",))


@pytest.mark.parametrize("camera", [
    {"type": "perspective", "fovy_deg": 60.0, "near": 0.5, "far": 20.0},
    {"type": "orthographic", "left": -1.0, "right": 1.0, "bottom": -1.0, "top": 1.0,
     "near": 0.5, "far": 20.0},
], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("distance", [0.75, 3.0, 12.5])
def test_depth_closed_form(camera: dict[str, Any], distance: float,
                           pyrender_target: TargetProcess) -> None:
    from renderconf.adapters.pyrender_target import window_to_eye_distance

    outcome = pyrender_target.render(_plane_case(camera, distance))
    assert outcome.status == "ok", outcome.message
    assert outcome.frame is not None and outcome.frame.depth is not None
    n, f = camera["near"], camera["far"]
    if camera["type"] == "perspective":
        P = perspective(camera["fovy_deg"], 1.0, n, f)
        z_ndc = (f + n) / (f - n) - 2.0 * f * n / ((f - n) * distance)
    else:
        P = orthographic(-1.0, 1.0, -1.0, 1.0, n, f)
        z_ndc = 2.0 * (distance - n) / (f - n) - 1.0
    expected = 0.5 * z_ndc + 0.5
    depth = outcome.frame.depth
    assert np.allclose(depth, expected, atol=2.0**-20), (depth.min(), depth.max(), expected)
    eye = window_to_eye_distance(depth, P)
    assert np.allclose(eye, distance, rtol=1e-4 if camera["type"] == "perspective" else 1e-5)


def test_window_to_eye_distance_inverts_both_projections() -> None:
    from renderconf.adapters.pyrender_target import window_to_eye_distance

    d = np.array([0.6, 1.0, 5.0, 19.0])
    for P in (perspective(45.0, 1.5, 0.5, 20.0),
              orthographic(-2.0, 1.0, -1.0, 3.0, 0.5, 20.0)):
        clip = P @ np.stack([np.zeros(4), np.zeros(4), -d, np.ones(4)])
        z_win = 0.5 * clip[2] / clip[3] + 0.5
        assert np.allclose(window_to_eye_distance(z_win, P), d)


def _without_light(case: Case) -> Case:
    dark = [light.model_copy(update={"diffuse": (0.0, 0.0, 0.0), "specular": (0.0, 0.0, 0.0)})
            for light in case.light]
    return case.model_copy(update={"light": dark})


def test_pbr_renders_lit_brighter_than_unlit(pbr_target: TargetProcess) -> None:
    case = next(c for c in LIBRARY if c.id == "shade.phong.highlight_sphere")
    lit = pbr_target.render(case)
    dark = pbr_target.render(_without_light(case))
    assert lit.status == "ok" and dark.status == "ok", (lit.message, dark.message)
    assert lit.frame is not None and dark.frame is not None
    assert lit.frame.meta["model"] == "pyrender-pbr"
    assert "differs from the reference" in lit.frame.meta["note"]
    a, b = lit.frame.color[..., :3], dark.frame.color[..., :3]
    assert np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0
    covered = a.sum(axis=-1) > b.sum(axis=-1)
    assert covered.mean() > 0.2  # the lit half of the sphere at least
    assert a.mean() > b.mean() + 0.05
    assert not (a < b - 1e-6).any()  # a light never darkens a pixel


def test_pbr_declines_unlit_cases(pbr_target: TargetProcess,
                                  references: ReferenceCache) -> None:
    case = next(c for c in LIBRARY if c.id == "interp.smooth.pixel_centre_sampling")
    result = evaluate(case, pbr_target, references)
    assert result.verdict == "not-supported" and "unlit" in result.reason


@pytest.fixture(scope="module")
def target(pyrender_target: TargetProcess) -> TargetProcess:
    """The ``pyrender`` target under the name :func:`gltargets.feature_tests` uses."""
    return pyrender_target


# pyrender has no glFrontFace: counter-clockwise front faces only
test_two_sided_lighting, test_normalize, test_xyz_colors = feature_tests(
    ("per-vertex", "per-fragment"), ("gl-fixed-function", "blinn-phong"), ("ccw",))


def test_front_face_cw_is_declined(pyrender_target: TargetProcess,
                                   references: ReferenceCache) -> None:
    case = scenes.sided_case(True, "behind", front_face="cw")
    result = evaluate(case, pyrender_target, references)
    assert result.verdict == "not-supported" and "glFrontFace" in result.reason


@pytest.mark.parametrize("case,word", [
    (scenes.sided_case(True, "behind", frequency="per-fragment", model="blinn-phong"),
     "back material"),
    (scenes.normals_case(False, frequency="per-fragment", model="blinn-phong"), "normalizes"),
], ids=["two-sided", "unnormalized"])
def test_pbr_declines_what_its_shader_cannot_express(case: Case, word: str,
                                                     pbr_target: TargetProcess,
                                                     references: ReferenceCache) -> None:
    result = evaluate(case, pbr_target, references)
    assert result.verdict == "not-supported" and word in result.reason, result.reason
