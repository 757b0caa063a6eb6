"""The moderngl target (GLSL 330 on EGL) against the reference: every library case it
supports passes with the strict policy; student shaders are graded; broken ones are errors
with the driver's log."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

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
    start,
)

from renderconf.running import runner

#: one worker runs the module: its library run is made once (tests/library_runs.py)
pytestmark = [pytest.mark.gl, pytest.mark.xdist_group("target-moderngl")]

ROOT = Path(__file__).resolve().parents[1]
SHADERS = ROOT / "examples" / "shaders"
CASES = library()
IDS = [c.id for c in CASES]


target, references, results = library_fixtures("moderngl")


@pytest.mark.parametrize("case_id", IDS)
def test_library_case(results: dict[str, runner.Result], case_id: str) -> None:
    check_library_case(results[case_id])


def test_not_supported_have_reasons(results: dict[str, runner.Result]) -> None:
    unsupported = {k: r.reason for k, r in results.items() if r.verdict == "not-supported"}
    assert all(reason.strip() for reason in unsupported.values()), unsupported
    # everything in the library is expressible in GLSL with exact GL state
    assert unsupported == {}


@pytest.mark.parametrize("case", variants(), ids=lambda c: c.id)
def test_fixed_function_model_variants(target: runner.TargetProcess,
                                       references: runner.ReferenceCache, case) -> None:
    check_pass(runner.evaluate(case, target, references))


def test_capabilities_report_driver(target: runner.TargetProcess) -> None:
    caps = target.capabilities
    assert caps is not None
    assert caps.precision.subpixel_bits == int(target.info["GL_SUBPIXEL_BITS"])
    assert caps.precision.tie_rule == "left-bottom" and caps.output == "float32"
    for key in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION", "GL_SHADING_LANGUAGE_VERSION",
                "moderngl"):
        assert target.info[key]


test_two_sided_lighting, test_normalize, test_xyz_colors = feature_tests(
    ("per-vertex", "per-fragment"), ("gl-fixed-function", "blinn-phong"))



def test_student_shaders_without_the_new_uniforms(references: runner.ReferenceCache) -> None:
    """A pair written before u_two_sided and u_normalize: two-sided and unnormalised cases
    are not-supported with the reason; a one-sided Phong case still passes."""
    two_sided = scenes.sided_case(True, "behind", frequency="per-fragment", model="phong")
    one_sided = scenes.sided_case(False, "behind", frequency="per-fragment", model="phong")
    unnormalized = scenes.normals_case(False, frequency="per-fragment", model="phong")
    for proc in _student("phong_per_fragment.vert", "phong_per_fragment.frag"):
        for case, uniform in ((two_sided, "u_two_sided"), (unnormalized, "u_normalize")):
            result = runner.evaluate(case, proc, references)
            assert result.verdict == "not-supported" and uniform in result.reason, result
        check_pass(runner.evaluate(one_sided, proc, references))


def _student(vert: str, frag: str) -> Iterator[runner.TargetProcess]:
    yield from start("moderngl", {"shaders": [str(SHADERS / vert), str(SHADERS / frag)]})


@pytest.mark.parametrize("pair,frequency", [
    (("phong_per_fragment.vert", "phong_per_fragment.frag"), "per-fragment"),
    (("phong_per_vertex.vert", "phong_per_vertex.frag"), "per-vertex"),
])
def test_student_shaders_pass_the_phong_cases(pair: tuple[str, str], frequency: str,
                                              references: runner.ReferenceCache) -> None:
    """The example pairs pass every Phong case of their frequency they read the uniforms
    for (they do not read u_two_sided or u_normalize: those cases are not-supported, see
    test_student_shaders_without_the_new_uniforms)."""
    phong = [c for c in CASES if c.shading.model == "phong"
             and c.shading.frequency == frequency
             and not c.shading.two_sided and c.shading.normalize]
    assert phong
    for proc in _student(*pair):
        for case in phong:
            check_pass(runner.evaluate(case, proc, references))
        unlit = next(c for c in CASES if c.shading.model == "unlit")
        result = runner.evaluate(unlit, proc, references)
        assert result.verdict == "not-supported" and result.reason


def test_broken_shader_is_an_error_with_the_log(target: runner.TargetProcess, tmp_path: Path,
                                                references: runner.ReferenceCache) -> None:
    """With GL working here (the ``target`` fixture), a shader that does not compile makes
    the target unavailable with the driver's log, and each case it could render an error."""
    frag = tmp_path / "broken.frag"
    frag.write_text("#version 330 core\nout vec4 frag_color;\n"
                    "void main() { frag_color = vec4(1.0) }\n")  # missing semicolon
    vert = SHADERS / "phong_per_fragment.vert"
    case = next(c for c in CASES if c.id == "shade.phong.highlight_sphere")
    proc = runner.TargetProcess("moderngl", timeout_s=120,
                                options={"shaders": [str(vert), str(frag)]})
    try:
        assert not proc.ensure()
        assert "do not compile or link" in proc.why
        assert "error" in proc.why.lower() and "0:" in proc.why  # the driver's log
        result = runner.evaluate(case, proc, references)
    finally:
        proc.close()
    assert result.verdict == "error"
    assert "do not compile or link" in result.reason and "0:" in result.reason


doctor = doctor_fixture()


def test_doctor_shows_gl_strings(target: runner.TargetProcess, doctor: DoctorProbe) -> None:
    row = doctor.rows["moderngl"]
    assert row["available"], row["why"]
    assert row["info"]["GL_RENDERER"] == target.info["GL_RENDERER"]
    assert row["info"]["GL_VERSION"]
