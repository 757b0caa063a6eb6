"""Shared fixtures of the GL target tests: one worker process per target for a module,
skipping (or failing, under CI) when the target cannot run here."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any, NoReturn

import gl_sided_scenes as scenes
import numpy as np
import pytest
from library_runs import library_results

from renderconf.model.case import Case
from renderconf.model.library import find_entries
from renderconf.running import runner
from renderconf.running.results import Result


def library() -> list[Case]:
    return [e.case for e in find_entries(["*"])]


def unavailable(target: str, why: str) -> NoReturn:
    """Skip the test (fail it, under CI) because ``target`` cannot run here, for ``why``."""
    message = f"{target} is not available here: {why}"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


def start(target: str, options: dict[str, Any] | None = None) -> Iterator[runner.TargetProcess]:
    proc = runner.TargetProcess(target, timeout_s=120, options=options)
    proc.ensure()
    if not proc.available:
        proc.close()
        unavailable(target, proc.why)
    yield proc
    proc.close()


def check_pass(result: Result) -> None:
    """Assert a strict pass. (Where Mesa differs from the specification the reference
    models, the case's tolerance says so, with the reason: clip.line.clipped_endpoints.)"""
    assert result.verdict == "pass", (f"{result.case_id}: {result.verdict}: {result.reason}\n"
                                      + "\n".join(result.failures) + "\n" + result.log[-3000:])


def library_fixtures(target: str, diagnose: bool = True) -> tuple[Any, Any, Any]:
    """The module-scoped fixtures of a GL target's test module — ``target`` (its worker
    process), ``references`` (a reference cache) and ``results`` (every library case
    evaluated on it) — to be bound to those names there:
    ``target, references, results = library_fixtures("moderngl")``. The module should
    run on one xdist worker (``pytest.mark.xdist_group``): the library run is made once
    per session (:func:`library_runs.library_results`); ``diagnose=False`` where the
    module checks verdicts only (no findings are made)."""

    @pytest.fixture(scope="module", name="target")
    def target_fixture() -> Iterator[runner.TargetProcess]:
        yield from start(target)

    @pytest.fixture(scope="module", name="references")
    def references_fixture() -> runner.ReferenceCache:
        return runner.ReferenceCache()

    @pytest.fixture(scope="module", name="results")
    def results_fixture(target: runner.TargetProcess,
                        tmp_path_factory: pytest.TempPathFactory) -> dict[str, Result]:
        # the target's worker is up (``target`` skips or fails where it cannot run); the
        # library run is the session's, shared with the diagnosis validation
        return library_results(tmp_path_factory, target.target, diagnose=diagnose)

    return target_fixture, references_fixture, results_fixture


def check_library_case(result: Result) -> None:
    """A library case's result: skipped when not supported (with the reason), else
    :func:`check_pass`."""
    if result.verdict == "not-supported":
        pytest.skip(result.reason)
    check_pass(result)


def render_ok(target: runner.TargetProcess, case: Case) -> Any:
    """The target's frame of ``case`` as linear float RGBA (H×W×4); fails on anything but
    a frame."""
    outcome = target.render(case)
    assert outcome.status == "ok" and outcome.frame is not None, (
        f"{case.id}: {outcome.status}: {outcome.message}\n{outcome.log[-3000:]}")
    assert outcome.frame.encoding == "linear"
    return np.asarray(outcome.frame.color, dtype=np.float64)


def check_uniform(target: runner.TargetProcess, case: Case, expected: Any,
                  atol: float = 1e-5) -> None:
    """Every pixel of the target's frame is ``expected`` (RGBA) within ``atol``: the
    closed form of a scene that covers the frame with one colour."""
    image = render_ok(target, case)
    err = np.abs(image - np.asarray(expected, dtype=np.float64)).max(axis=(0, 1))
    assert (err <= atol).all(), (f"{case.id}: max |frame − closed form| per channel {err}; "
                                 f"expected {np.round(expected, 6)}, centre pixel "
                                 f"{np.round(image[image.shape[0] // 2, image.shape[1] // 2], 6)}")


def check_xyz_blocks(target: runner.TargetProcess, case: Case, atol: float = 1e-5) -> None:
    """Each 16×16 block of the XYZ scene (tests/gl_sided_scenes.py) holds its linear sRGB
    colour within ``atol``."""
    image = render_ok(target, case)
    for k, want in enumerate(scenes.XYZ_TARGETS):
        r0, c0 = (1 - k // 3) * scenes.SIZE, (k % 3) * scenes.SIZE
        block = image[r0:r0 + scenes.SIZE, c0:c0 + scenes.SIZE]
        err = float(np.abs(block - np.asarray(want)).max())
        assert err <= atol, f"{case.id}: block {k} (linear sRGB {want}): max error {err:.3g}"


def sided_params(frequencies: tuple[str, ...], front_faces: tuple[str, ...] = ("ccw", "cw")
                 ) -> list[Any]:
    """pytest parameters (case, closed form) of the two-sided scenes for a target: one- and
    two-sided lighting, the light on the quad's front or behind it, its back or its front
    seen, each front-face winding and lighting frequency given."""
    out = []
    for two_sided in (False, True):
        for light in scenes.LIGHTS:
            for facing in ("back", "front"):
                expected = scenes.sided_expected(two_sided, light, facing)
                for front_face in front_faces:
                    for frequency in frequencies:
                        case = scenes.sided_case(two_sided, light, facing=facing,
                                                 front_face=front_face, frequency=frequency)
                        out.append(pytest.param(case, expected, id=case.id))
    return out


def normals_params(frequencies: tuple[str, ...],
                   models: tuple[str, ...] = ("gl-fixed-function",)) -> list[Any]:
    """pytest parameters (case, closed form) of normals of length 0.5 with GL_NORMALIZE off
    (the terms scale) and on (they must come out unit)."""
    return [pytest.param(case, scenes.normals_expected(normalize), id=case.id)
            for normalize in (False, True) for frequency in frequencies for model in models
            for case in [scenes.normals_case(normalize, frequency=frequency, model=model)]]


def feature_tests(frequencies: tuple[str, ...], normal_models: tuple[str, ...],
                  front_faces: tuple[str, ...] = ("ccw", "cw")) -> tuple[Any, Any, Any]:
    """The tests of two-sided lighting, GL_NORMALIZE and XYZ colours for a GL target's
    module, which binds them to ``test_*`` names and provides the fixtures ``target`` and
    ``references``: each scene of tests/gl_sided_scenes.py equals its closed form and
    passes against the reference."""

    @pytest.mark.parametrize("case,expected", sided_params(frequencies, front_faces))
    def two_sided(target: runner.TargetProcess, references: runner.ReferenceCache,
                  case: Case, expected: Any) -> None:
        """A back-facing quad is lit with −n and the back material only under two-sided
        lighting (GL 2.1 §2.14.1), whichever winding is front."""
        check_uniform(target, case, expected)
        check_pass(runner.evaluate(case, target, references))

    @pytest.mark.parametrize("case,expected", normals_params(frequencies, normal_models))
    def normalize(target: runner.TargetProcess, references: runner.ReferenceCache,
                  case: Case, expected: Any) -> None:
        """Normals of length 0.5: GL_NORMALIZE off halves nᵀl and nᵀh; on, they are unit."""
        check_uniform(target, case, expected)
        check_pass(runner.evaluate(case, target, references))

    @pytest.mark.parametrize("model", ["unlit", "gl-fixed-function"])
    def xyz_colors(target: runner.TargetProcess, references: runner.ReferenceCache,
                   model: str) -> None:
        """CIE XYZ vertex colours of white, the primaries, a grey and a translucent colour
        come out as those linear sRGB colours (unlit, and tracked as the diffuse colour)."""
        case = scenes.xyz_case(model)
        check_xyz_blocks(target, case)
        check_pass(runner.evaluate(case, target, references))

    return two_sided, normalize, xyz_colors
