"""The gl-fixed-function target (old-style OpenGL on a compatibility context) against the
reference: every library case it can express passes with the strict policy, the rest are
not-supported with reasons; extra scenes cover the fixed-function lighting the library's
cases leave out (spotlights, attenuation, local viewer, colour material, HDR)."""

from __future__ import annotations

import gl_sided_scenes as scenes
import pytest
from doctor_probe import DoctorProbe, doctor_fixture
from gl_variants import variants
from gltargets import (
    check_library_case,
    check_pass,
    feature_tests,
    library,
    library_fixtures,
)

from renderconf.model.case import parse_case
from renderconf.running import runner

#: one worker runs the module: its library run is made once (tests/library_runs.py)
pytestmark = [pytest.mark.gl, pytest.mark.xdist_group("target-gl-fixed-function")]

CASES = library()
IDS = [c.id for c in CASES]


target, references, results = library_fixtures("gl-fixed-function")


@pytest.mark.parametrize("case_id", IDS)
def test_library_case(results: dict[str, runner.Result], case_id: str) -> None:
    check_library_case(results[case_id])


def test_not_supported_have_reasons(results: dict[str, runner.Result]) -> None:
    unsupported = {k: r.reason for k, r in results.items() if r.verdict == "not-supported"}
    assert unsupported, "fixed-function GL cannot express every case"
    assert all(reason.strip() for reason in unsupported.values()), unsupported
    # the fixed-function lighting cases are all supported
    for case in CASES:
        if case.shading.model == "gl-fixed-function":
            assert case.id not in unsupported, unsupported[case.id]
    # and what needs shaders is not
    for case in CASES:
        if case.shading.model in ("phong", "blinn-phong", "lambert"):
            assert case.id in unsupported


@pytest.mark.parametrize("case", variants(), ids=lambda c: c.id)
def test_fixed_function_lighting_variants(target: runner.TargetProcess,
                                          references: runner.ReferenceCache, case) -> None:
    check_pass(runner.evaluate(case, target, references))


test_two_sided_lighting, test_normalize, test_xyz_colors = feature_tests(
    ("per-vertex",), ("gl-fixed-function",))



def test_unnormalized_normals_need_a_rigid_view(target: runner.TargetProcess) -> None:
    """A scaled view changes eye-space normal lengths: refused, with the reason."""
    data = scenes.normals_case(False).model_dump(mode="json", by_alias=True,
                                                 exclude_defaults=True)
    data["camera"] = {"type": "matrices", "view": [[2.0, 0, 0, 0], [0, 2.0, 0, 0],
                                                   [0, 0, 2.0, -3.0], [0, 0, 0, 1.0]],
                      "projection": [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -0.5, -2.0],
                                     [0, 0, 0, 1.0]]}
    outcome = target.render(parse_case(data))
    assert outcome.status == "not-supported"
    assert "non-rigid" in outcome.message and "GL_NORMALIZE" in outcome.message


doctor = doctor_fixture()


def test_info_and_doctor(target: runner.TargetProcess, doctor: DoctorProbe) -> None:
    assert "Compatibility" in target.info["GL_VERSION"] or target.info["platform"] == "osmesa"
    assert target.capabilities is not None
    assert target.capabilities.precision.subpixel_bits == int(target.info["GL_SUBPIXEL_BITS"])
    row = doctor.rows["gl-fixed-function"]
    assert row["available"], row["why"]
    assert row["info"]["GL_RENDERER"] == target.info["GL_RENDERER"]
