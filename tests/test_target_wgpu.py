"""The wgpu target (WebGPU/WGSL through wgpu-py on Mesa's lavapipe) against the reference:
every library case it supports passes with the strict policy, except the ones where
lavapipe applies GL's rasterization rules in WebGPU's y-down framebuffer (shown here by a
mirror experiment against the reference); its declared tie rule is the one two shared-edge
experiments find; the cases WebGPU cannot express are not-supported with the reason; GL's
clip z is mapped onto WebGPU's exactly.

One worker process serves the module, and each library case is rendered on it once: the
claim is about verdicts, so the library is judged without diagnosis (no target of the
diagnosis validation is this one), and the frames judged are the ones the mirror
experiments compare with."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from casebuild import make_case, mesh
from gltargets import check_library_case, feature_tests, library, start

from renderconf import adapters, cli
from renderconf.adapters import wgpu_target as wt
from renderconf.model.case import Case, State
from renderconf.model.precision import TIE_RULES, Precision
from renderconf.reference_impl import pipeline
from renderconf.running import runner
from renderconf.running.results import Result

pytestmark = [pytest.mark.xdist_group("target-wgpu")]

CASES = library()
IDS = [c.id for c in CASES]

#: cases whose frames on lavapipe differ from GL's because WebGPU rasterizes in a y-down
#: framebuffer. The lines (two cases, and the line of interp.flat.provoking_last on window
#: y = 29) lie along a pixel edge: GL's diamond exit taken with y measured downwards draws
#: the row above, and the reference's lines follow no declared tie rule: they fail. The
#: fans' spokes go to the owner of the declared rule, ``left-top``, which the reference
#: then follows (test_tie_cases_follow_the_declared_rule): they pass.
#: test_lavapipe_rules_are_y_down explains all five.
Y_DOWN = ("raster.tie.fan_forward", "raster.tie.fan_reverse", "raster.line.pixel_edge_forward",
          "raster.line.pixel_edge_reverse", "interp.flat.provoking_last")
TIE_CASES = ("raster.tie.fan_forward", "raster.tie.fan_reverse")
#: the cases lavapipe fails: its lines along a pixel edge follow the diamond-exit rule in
#: y-down framebuffer coordinates (the tie cases pass: the declared rule is Mesa's there)
LINE_FAILS = tuple(c for c in Y_DOWN if c not in TIE_CASES)
#: what WebGPU cannot express, and a word its reason must hold
NOT_SUPPORTED = {"raster.point.sizes": "points are one pixel",
                 "cull.backface.front_and_back_spares_lines": "points are one pixel",
                 "raster.wide_line.diagonal": "wide-lines",
                 "raster.wide_line.width_3": "wide-lines",
                 "raster.wide_line.width_5": "wide-lines",
                 "transform.depth_range.reversed": "minDepth ≤ maxDepth"}


@pytest.fixture(scope="module")
def target() -> Iterator[runner.TargetProcess]:
    yield from start("wgpu")


@pytest.fixture(scope="module")
def references() -> runner.ReferenceCache:
    return runner.ReferenceCache()


@pytest.fixture(scope="module")
def judged(target: runner.TargetProcess, references: runner.ReferenceCache
           ) -> dict[str, tuple[Result, np.ndarray | None]]:
    """Case id → its result on the module's worker and the colour of the frame judged
    (None where there was no frame): every library case, rendered once."""
    out = {}
    for case in CASES:
        result, arrays = runner.evaluated(case, target, references)
        out[case.id] = (result, arrays.get("target"))
    return out


@pytest.fixture(scope="module")
def results(judged: dict[str, tuple[Result, np.ndarray | None]]) -> dict[str, Result]:
    return {case_id: result for case_id, (result, _) in judged.items()}


@pytest.mark.parametrize("case_id", IDS)
def test_library_case(results: dict[str, Result], case_id: str) -> None:
    result = results[case_id]
    if case_id in LINE_FAILS:  # lavapipe's, explained by test_lavapipe_rules_are_y_down
        assert result.verdict == "fail", (case_id, result.verdict)
        return
    check_library_case(result)


def test_not_supported_have_reasons(results: dict[str, Result]) -> None:
    unsupported = {k: r.reason for k, r in results.items() if r.verdict == "not-supported"}
    assert set(unsupported) == set(NOT_SUPPORTED), unsupported
    for case_id, words in NOT_SUPPORTED.items():
        assert words in unsupported[case_id], (case_id, unsupported[case_id])


def _mirrored(case: Case) -> Case:
    """The case with clip y negated (and the winding swapped to keep the same faces
    front): its image is the case's, upside down, under any y-symmetric rule."""
    meshes = []
    for m in case.mesh:
        flipped = "cw" if m.state.front_face == "ccw" else "ccw"
        meshes.append(m.model_copy(update={
            "positions": [(p[0], -p[1], *p[2:]) for p in m.positions],
            "state": m.state.model_copy(update={"front_face": flipped})}))
    return case.model_copy(update={"mesh": meshes})


def _differing(a: np.ndarray, b: np.ndarray) -> int:
    """How many pixels of two H×W×4 colour arrays differ by more than 1e-6."""
    return int((np.abs(np.asarray(a) - np.asarray(b)).max(axis=2) > 1e-6).sum())


@pytest.mark.parametrize("case_id", Y_DOWN)
def test_lavapipe_rules_are_y_down(target: runner.TargetProcess,
                                   judged: dict[str, tuple[Result, np.ndarray | None]],
                                   case_id: str) -> None:
    """The minimal experiment behind each case of Y_DOWN: the case mirrored in y, rendered
    on lavapipe and turned upside down, is the reference's frame of the case pixel for
    pixel — lavapipe owns tie pixels and lines along a pixel edge by GL's rules (GL 4.6
    §14.6.1 top-left rule, §14.5.1 diamond exit) in framebuffer coordinates, whose y
    points down in WebGPU, where the case, the reference and GL count y up; the frame of
    the case itself (the one judged) differs from the reference's."""
    case = next(c for c in CASES if c.id == case_id)
    outcome = target.render(_mirrored(case))
    assert outcome.status == "ok", outcome.message
    expected = pipeline.render(case).frame.color
    differing = _differing(np.asarray(outcome.frame.color)[::-1], expected)
    assert differing == 0, f"{case_id}: {differing} pixels differ"
    direct = judged[case_id][1]
    assert direct is not None and _differing(direct, expected) > 0


@pytest.mark.parametrize("case_id", TIE_CASES)
def test_tie_cases_follow_the_declared_rule(
        target: runner.TargetProcess, judged: dict[str, tuple[Result, np.ndarray | None]],
        case_id: str) -> None:
    """The frame judged of each tie case is the reference's rasterized with the target's
    declared precision pixel for pixel; under GL's rule it is not."""
    case = next(c for c in CASES if c.id == case_id)
    declared = target.capabilities.precision
    frame = judged[case_id][1]
    assert frame is not None
    assert _differing(frame, pipeline.render(case, declared).frame.color) == 0
    assert _differing(frame, pipeline.render(case).frame.color) > 0


#: window coordinate 4.5 (a row or column of pixel centres of an 8×8 frame) in NDC
EDGE_NDC = 4.5 / 4.0 - 1.0
RED, GREEN = (1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0)


def _shared_edge_case(horizontal: bool) -> Case:
    """Two triangles of one mesh sharing an edge through the centres of row 4 (window
    y = 4.5, ``horizontal``) or of column 4 (x = 4.5) of an 8×8 frame: red below (left),
    green above (right), apexes at the frame's edge. No other centre lies on an edge: on
    the slanted ones, from (0, 4.5) to (4, 0) say, a centre would need
    16(4 − j) = 9(2i + 1), even = odd."""
    c = EDGE_NDC
    tris = [[(-1, c), (1, c), (0, -1)], [(-1, c), (1, c), (0, 1)]]
    if not horizontal:
        tris = [[(y, x) for x, y in t] for t in tris]
    positions = [(x, y, 0.0, 1.0) for t in tris for x, y in t]
    return make_case(mesh(positions, colors=[RED] * 3 + [GREEN] * 3,
                          indices=[(0, 1, 2), (3, 4, 5)]), width=8, height=8,
                     checks=("coverage", "color"))


@pytest.mark.parametrize("horizontal,owner,rules", [
    (True, RED, {"left-top", "right-top"}), (False, GREEN, {"left-top", "left-bottom"})])
def test_shared_edge_owner(target: runner.TargetProcess, horizontal: bool,
                           owner: tuple[float, ...], rules: set[str]) -> None:
    """A centre on an edge two triangles share goes to one of them. Mesa's top-left rule
    with the origin at the top-left (a Vulkan framebuffer) gives a centre on a horizontal
    edge to the triangle below it in y-up terms (the edge is its top edge) and one on a
    vertical edge to the triangle right of it (its left edge). The frame is the reference's
    exactly under the tie rules with that preference on the edge's axis, and the two
    experiments together leave one rule, the declared one."""
    outcome = target.render(_shared_edge_case(horizontal))
    assert outcome.status == "ok", outcome.message
    color = np.asarray(outcome.frame.color)
    line = color[3, :] if horizontal else color[:, 4]  # row 4 from the bottom is row 3
    assert np.array_equal(line, np.tile(owner, (8, 1))), line
    matching = {rule for rule in TIE_RULES if _differing(
        color, pipeline.render(_shared_edge_case(horizontal), Precision(8, rule)).frame.color
    ) == 0}
    assert matching == rules
    assert target.capabilities.precision.tie_rule in rules


def _adapter_with(info: dict[str, object]) -> wt.WgpuAdapter:
    """A WgpuAdapter that believes it opened a device whose adapter reports ``info``."""
    adapter = wt.WgpuAdapter()
    adapter._device = object()
    adapter._adapter = SimpleNamespace(info=info)
    return adapter


LAVAPIPE_INFO = {"backend_type": "Vulkan", "vendor_id": 0x10005,
                 "device": "llvmpipe (LLVM 15.0.6, 256 bits)",
                 "description": "Mesa 22.3.6 (LLVM 15.0.6)"}


@pytest.mark.parametrize("change", [{}, {"vendor_id": 0x10DE}, {"device": "NVIDIA H100"},
                                    {"description": "NVIDIA 550.54"}])
def test_precision_is_lavapipe_s_only_on_lavapipe(change: dict[str, object]) -> None:
    """Mesa's 8 bits and ``left-top`` are declared from the adapter info of lavapipe alone
    (Mesa's vendor id, device and driver); any other adapter declares the coarsest grid
    Vulkan allows (4 bits) and an unknown tie rule."""
    expected = Precision(8, "left-top") if not change else Precision(4, None)
    assert _adapter_with({**LAVAPIPE_INFO, **change}).precision() == expected


def _depth_quad(z_over_w: float, w: float, depth_range: tuple[float, float]) -> Case:
    """A full-frame quad in clip space at z = z_over_w·w, w = w, depth test on."""
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    positions = [(x * w, y * w, z_over_w * w, w) for x, y in corners]
    return make_case(mesh(positions, color=(1, 1, 1, 1), indices=[(0, 1, 2), (0, 2, 3)],
                          depth={"test": True, "func": "always"},
                          depth_range=list(depth_range)), width=8, height=8)


@pytest.mark.parametrize("z_over_w,w,depth_range", [
    (0.3, 2.0, (0.0, 1.0)), (-0.6, 0.5, (0.25, 0.75)), (0.999, 3.0, (0.1, 0.2)),
    (-0.999, 1.0, (0.0, 1.0))])
def test_window_depth_is_gl_s(target: runner.TargetProcess, z_over_w: float, w: float,
                              depth_range: tuple[float, float]) -> None:
    """GL's window depth n + (f − n)(z/w + 1)/2 (GL 4.6 §13.8.1) from WebGPU's
    n + (f − n)·z'/w with z' = (z + w)/2: the closed form, read back from the depth
    buffer, to float32 rounding."""
    n, f = depth_range
    outcome = target.render(_depth_quad(z_over_w, w, depth_range))
    assert outcome.status == "ok", outcome.message
    expected = n + (f - n) * (z_over_w + 1.0) / 2.0
    depth = np.asarray(outcome.frame.depth, dtype=np.float64)
    assert np.abs(depth - expected).max() <= 4e-7, (expected, depth[4, 4])


@pytest.mark.parametrize("z_over_w,drawn", [(-1.01, False), (-0.99, True), (0.99, True),
                                            (1.01, False)])
def test_clip_volume_is_gl_s(target: runner.TargetProcess, z_over_w: float,
                             drawn: bool) -> None:
    """GL clips to −w ≤ z ≤ w; WebGPU to 0 ≤ z' ≤ w, which z' = (z + w)/2 makes the same
    inequalities: a quad just inside the near or far plane is drawn, just outside is not."""
    outcome = target.render(_depth_quad(z_over_w, 1.0, (0.0, 1.0)))
    assert outcome.status == "ok", outcome.message
    assert bool(np.asarray(outcome.frame.color)[..., 0].min() == 1.0) is drawn


def test_z_map_closed_form() -> None:
    """Z maps −w ↦ 0 and w ↦ w (GL's near and far planes onto WebGPU's), x, y, w kept."""
    for x, y, z, w in [(0.3, -0.2, -2.0, 2.0), (1.0, 2.0, 0.5, 0.5), (0.0, 0.0, 0.7, 1.3)]:
        out = wt.GL_TO_WEBGPU_Z @ np.array([x, y, z, w])
        assert np.allclose(out, [x, y, (z + w) / 2.0, w], rtol=0, atol=1e-15)


def test_viewport_is_counted_from_the_top() -> None:
    """GL's (x, y from the bottom, w, h) on an H-row target is WebGPU's y = H − y − h."""
    state = State(viewport=(2, 1, 4, 3), depth_range=(0.25, 0.5))
    assert wt.viewport(state, 10, 8) == (2.0, 4.0, 4.0, 3.0, 0.25, 0.5)
    with pytest.raises(Exception, match="viewport"):
        wt.viewport(State(viewport=(6, 0, 8, 8)), 10, 8)


def test_blend_constant_alpha_is_exact() -> None:
    """GL's constant_alpha factor is WebGPU's constant with (A_c, A_c, A_c, A_c); both GL
    factors in one draw with R, G, B ≠ A cannot be said."""
    alpha = State.model_validate({"blend": {"enabled": True, "src": "constant_alpha",
                                            "dst": "zero", "constant": [0.1, 0.2, 0.3, 0.4]}})
    assert wt.blend_constant(alpha) == (0.4, 0.4, 0.4, 0.4)
    both = alpha.model_copy(update={"blend": alpha.blend.model_copy(
        update={"dst": "constant_color"})})
    with pytest.raises(Exception, match="one blend constant"):
        wt.blend_constant(both)


def test_rows_are_padded_to_256_bytes() -> None:
    assert [wt.padded_row(w, 16) for w in (1, 16, 17, 100)] == [256, 256, 512, 1792]


def test_capabilities_and_info(target: runner.TargetProcess) -> None:
    caps = target.capabilities
    assert caps is not None
    assert caps.precision == Precision(8, "left-top")  # Mesa's, on lavapipe
    assert caps.precision.subpixel_bits == int(target.info["subpixel_bits"])
    assert caps.precision.tie_rule == target.info["tie_rule"]
    assert "wide-lines" not in caps.features and "wide-lines" in caps.reasons
    assert target.info["backend"] == "Vulkan" and "llvmpipe" in target.info["device"]
    assert target.info["wgpu"] and target.info["driver"].startswith("Mesa")


test_two_sided_lighting, test_normalize, test_xyz_colors = feature_tests(
    ("per-vertex", "per-fragment"), ("gl-fixed-function", "blinn-phong"))

@pytest.fixture(scope="module")
def doctor_row() -> dict[str, Any]:
    """``renderconf doctor``'s row of this target, probed as doctor probes each (a process
    of its own), without starting every other target."""
    return cli._probe("wgpu", None)


def test_doctor_lists_the_adapter(target: runner.TargetProcess,
                                  doctor_row: dict[str, Any]) -> None:
    assert "wgpu" in adapters.TARGETS and "wgpu" not in adapters.OPT_IN
    assert doctor_row["available"], doctor_row["why"]
    assert "llvmpipe" in doctor_row["why"] and "Vulkan" in doctor_row["why"]
    assert doctor_row["info"]["device"] == target.info["device"]
    assert (doctor_row["subpixel_bits"], doctor_row["tie_rule"]) == (8, "left-top")
