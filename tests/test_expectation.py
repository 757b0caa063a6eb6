"""The verifier layer (renderconf.expectation) over the reference's public entry point:
the render API it builds on (variants, the rasterized primitives), the coverage classes
for a target's declared precision, and the tolerance intervals from the variants."""

from __future__ import annotations

import numpy as np
import pytest
from casebuild import WHITE, lit, make_case, mesh, win_mesh, yup
from oracle import expected_of

from renderconf.expectation import expected_frame
from renderconf.expectation.coverage import (
    SNAP_EPSILON_PX,
    coverage_classes,
    shared_edges,
    vertex_uncertainty,
)
from renderconf.expectation.intervals import PROFILES, precision_model, variants
from renderconf.model.frame import MAY, MUST, MUST_NOT
from renderconf.model.precision import GL, Precision
from renderconf.reference_impl import raster
from renderconf.reference_impl.pipeline import Variant, render

# A right triangle whose edges run through pixel centres: the bottom edge y = 1.5 (centres
# on it are in under GL's rule), the left edge x = 1.5 (in) and the hypotenuse (out).
CENTRED = [(1.5, 1.5), (6.5, 1.5), (1.5, 6.5)]


def centred_case():
    return make_case(win_mesh(CENTRED, 8, 8, color=WHITE), width=8, height=8)


# --------------------------------------------------------------------------------------
# render: the image, the variants and the primitives
# --------------------------------------------------------------------------------------

def test_render_is_the_expected_frames_image() -> None:
    c = centred_case()
    img, exp = render(c).frame, expected_frame(c, GL, "strict")
    for a, b in ((img.color, exp.color), (img.depth, exp.depth), (img.stencil, exp.stencil)):
        np.testing.assert_array_equal(a, b)
    assert img.meta["subpixel_bits"] == 8 and img.meta["tie_rule"] == "left-bottom"
    assert "target_precision" not in img.meta  # a verifier's notion, not the renderer's


def test_render_runs_every_variant() -> None:
    c = centred_case()
    half = Variant(color=lambda rgba: 0.5 * rgba)
    r = render(c, GL, (Variant(), Variant(dx=0.25, dy=-0.25), half))
    assert r.color.shape == (3, 8, 8, 4) and r.depth.shape == (3, 8, 8)
    np.testing.assert_array_equal(r.color[0], r.frame.color)
    drawn = r.written
    assert drawn.sum() == len(lit(r.frame.color))
    np.testing.assert_array_equal(r.color[2][drawn][:, :3], 0.5)  # white, halved
    np.testing.assert_array_equal(r.color[1][drawn][:, :3], 1.0)  # unlit: same colour


def test_render_hands_back_the_rasterized_primitives() -> None:
    c = centred_case()
    (prims,) = render(c).primitives
    assert prims.kind == "triangles" and prims.viewport == (0, 0, 8, 8)
    np.testing.assert_allclose(prims.window[0], CENTRED)
    np.testing.assert_array_equal(prims.fixed, raster.snap(prims.window, 8))
    assert not prims.generated.any()
    # a triangle crossing the near plane: the clipper's vertices are marked
    crossing = make_case(mesh([[-0.5, -0.5, -2.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]],
                              color=WHITE), width=8, height=8)
    (clipped,) = render(crossing).primitives
    assert clipped.generated.any() and not clipped.generated.all()


def test_render_refuses_a_precision_it_cannot_rasterize_with() -> None:
    with pytest.raises(ValueError, match="subpixel bits"):
        render(centred_case(), Precision(None, "left-bottom"))
    with pytest.raises(ValueError, match="tie rule"):
        render(centred_case(), Precision(8, None))


# --------------------------------------------------------------------------------------
# Coverage classes
# --------------------------------------------------------------------------------------

def test_coverage_classes_on_edge_centres() -> None:
    c = centred_case()
    own = yup(expected_of(c).coverage)
    drawn = lit(expected_of(c).color)
    # with the reference's own precision nothing is uncertain: lit ⇔ must
    assert not np.any(own == MAY)
    assert {(i, j) for j, i in zip(*np.nonzero(own == MUST), strict=True)} == drawn
    on_bottom = [(i, 1) for i in range(1, 6)]  # centres on the bottom edge: in
    on_hyp = [(i, 7 - i) for i in range(1, 7)]  # centres on the hypotenuse: out
    assert all(own[j, i] == MUST for i, j in on_bottom)
    assert all(own[j, i] == MUST_NOT for i, j in on_hyp)
    # unsnapped target, unknown tie rule: every centre on an edge may go either way
    unknown = yup(expected_of(c, target=Precision(subpixel_bits=None, tie_rule=None)).coverage)
    assert all(unknown[j, i] == MAY for i, j in on_bottom + on_hyp)
    assert unknown[2, 2] == MUST and unknown[7, 7] == MUST_NOT  # well inside / outside


def test_other_tie_rule_makes_exactly_the_edge_centres_may() -> None:
    """Under GL's rasterization, a target of another tie rule may or may not cover each
    centre on an edge (the frames a mistake of tie rule is judged by, in diagnosis)."""
    c = centred_case()
    cov = yup(expected_frame(c, Precision(8, "right-top"), "strict", reference=GL).coverage)
    on_edges = {(i, 1) for i in range(1, 7)} | {(1, j) for j in range(1, 7)} | {
        (i, 7 - i) for i in range(1, 7)}
    assert {(i, j) for j, i in zip(*np.nonzero(cov == MAY), strict=True)} == on_edges


def test_a_declared_tie_rule_is_the_reference_s_own() -> None:
    """A target declaring its grid and tie rule is judged against the reference
    rasterized by that rule: under ``right-top`` (right and top edges in) the centres on
    the bottom edge y = 1.5 and on the left edge x = 1.5 are out, those on the hypotenuse
    x + y = 8 in (the corners are on an edge that is out), so the lit pixels are
    i ≥ 2, j ≥ 2, i + j ≤ 7 — with no doubt left on any edge. Unknown rules, and unsnapped
    targets, keep GL's rasterization."""
    c = centred_case()
    exp = expected_frame(c, Precision(8, "right-top"), "strict")
    assert lit(exp.color) == {(i, j) for i in range(8) for j in range(8)
                              if i >= 2 and j >= 2 and i + j <= 7}
    assert not np.any(exp.coverage == MAY)
    assert exp.meta["tie_rule"] == "right-top"
    for undeclared in (Precision(8, None), Precision(None, None)):
        assert expected_frame(c, undeclared, "strict").meta["tie_rule"] == "left-bottom"


def test_the_position_step_is_at_least_one_step_of_the_target_s_grid() -> None:
    """A target snapping to 2^-4 pixel interpolates at vertices up to 1/32 pixel from the
    exact ones: its position variants move by one of its steps, 1/16 pixel, where the
    strict profile's own 1/256 (one 8-bit step) is less; a finer or unsnapped grid keeps
    the profile's."""
    from renderconf.expectation.intervals import on_grid

    strict = PROFILES["strict"]
    assert on_grid(strict, Precision(4, None)).position_px == 1 / 16
    assert on_grid(strict, Precision(8, "left-bottom")) == strict
    assert on_grid(strict, Precision(12, "left-bottom")) == strict
    assert on_grid(strict, Precision(None, None)) == strict
    assert on_grid(PROFILES["perceptual"], Precision(4, None)) == PROFILES["perceptual"]
    # a red→green ramp across x: over 1/16 pixel its red channel moves by Δr = (1/16)/W
    ramp = make_case(win_mesh([(0, 0), (8, 0), (8, 8), (0, 0), (8, 8), (0, 8)], 8, 8,
                              colors=[[1, 0, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0],
                                     [1, 0, 0]]),
                     width=8, height=8, checks=("coverage", "color"))
    coarse = expected_frame(ramp, Precision(4, "left-bottom"), "strict")
    fine = expected_frame(ramp, GL, "strict")
    inner = (slice(2, 6), slice(2, 6))
    assert np.all(coarse.hi[inner][..., 0] - coarse.lo[inner][..., 0] >= 2 * (1 / 16) / 8)
    assert np.all(fine.hi[inner][..., 0] - fine.lo[inner][..., 0] < 2 * (1 / 16) / 8)


def test_vertex_uncertainty() -> None:
    xy = np.array([[[1.0, 1.0], [1.0 + 0.5 / 256, 1.0]]])  # on the grid / on a midpoint
    none = np.zeros((1, 2), dtype=bool)
    np.testing.assert_array_equal(vertex_uncertainty(xy, none, 8, GL), [[0.0, 2.0]])
    np.testing.assert_array_equal(vertex_uncertainty(xy, ~none, 8, GL), [[2.0, 2.0]])
    unit = raster.fixed_scale(8)
    np.testing.assert_allclose(vertex_uncertainty(xy, none, 8, Precision(None, None)),
                               1.0 + unit * SNAP_EPSILON_PX)
    four = vertex_uncertainty(xy, none, 8, Precision(4, "left-bottom"))
    np.testing.assert_allclose(four, unit * (0.5 / 16 + 0.5 / 256 + SNAP_EPSILON_PX))


def test_shared_edges_find_the_mesh_diagonal() -> None:
    # two triangles of a quad, both counter-clockwise, sharing the diagonal (0,0)–(4,4)
    fixed = np.array([[[0, 0], [4, 0], [4, 4]], [[0, 0], [4, 4], [0, 4]]])
    orient = np.ones(2, dtype=np.int64)
    shared = shared_edges(fixed, orient)
    # edge e is opposite vertex e: triangle 0's diagonal is edge 1, triangle 1's edge 2
    np.testing.assert_array_equal(shared, [[False, True, False], [False, False, True]])
    assert not shared_edges(fixed, orient, np.zeros((2, 3), dtype=bool)).any()


def test_mesh_inner_edge_is_not_may_under_another_tie_rule() -> None:
    quad = [(1.5, 1.5), (6.5, 1.5), (6.5, 6.5), (1.5, 1.5), (6.5, 6.5), (1.5, 6.5)]
    c = make_case(win_mesh(quad, 8, 8, color=WHITE), width=8, height=8)
    r = render(c)
    cov = yup(coverage_classes(r, GL, Precision(8, "right-top")))
    diagonal = [(i, i) for i in range(2, 6)]  # on the inner edge, away from the corners
    assert all(cov[j, i] == MUST for i, j in diagonal)
    assert cov[1, 3] == MAY and cov[3, 1] == MAY  # outer edges: either way


# --------------------------------------------------------------------------------------
# Intervals
# --------------------------------------------------------------------------------------

def test_variants_per_output_and_depth_test() -> None:
    model = PROFILES["strict"]
    assert len(variants(model, unorm8=False, depth_test=False)) == 5
    assert len(variants(model, unorm8=False, depth_test=True)) == 7
    v = variants(model, unorm8=True, depth_test=True)
    assert len(v) == 9 and v[0] == Variant()
    assert {(x.dx, x.dy) for x in v[1:5]} == {(d, 0.0) for d in (
        model.position_px, -model.position_px)} | {(0.0, d) for d in (
            model.position_px, -model.position_px)}
    assert [x.depth_slack for x in v[5:7]] == [-model.depth_abs, model.depth_abs]
    c = np.array([[0.5, 0.25, 1.0, 1.0]])
    err = model.color_abs + model.color_rel * np.abs(c)
    np.testing.assert_array_equal(v[7].color(c), c - err)
    np.testing.assert_array_equal(v[8].color(c), c + err)


def test_profile_overrides_reach_the_model() -> None:
    c = centred_case()
    tol = c.tolerance.model_copy(update={"color_abs": 0.01, "reason": "test"})
    m = precision_model(tol)
    assert m.color_abs == 0.01 and m.position_px == PROFILES["strict"].position_px
    weak = expected_frame(c, GL, "weak")
    strict = expected_frame(c, GL, "strict")
    assert weak.meta["target_precision"] == GL.as_dict()
    inside = strict.coverage == MUST
    assert inside.any()
    assert np.all((weak.hi - weak.lo)[inside] > (strict.hi - strict.lo)[inside])


def _one_case_of_each_kind() -> list:
    """A library case of each stage, and the first with 8-bit output, blending, a stencil
    test, lines, points and two draws: the paths by which a profile's variants could
    reach another's."""
    from renderconf.model.library import load_library

    cases = load_library()
    kinds = {
        **{f"stage {s}": (lambda c, s=s: c.stage == s) for s in sorted({c.stage for c in cases})},
        "unorm8": lambda c: c.output.format == "unorm8",
        "blend": lambda c: any(m.state.blend.enabled for m in c.mesh),
        "stencil": lambda c: any(m.state.stencil.test for m in c.mesh),
        "lines": lambda c: any(m.primitive == "lines" for m in c.mesh),
        "points": lambda c: any(m.primitive == "points" for m in c.mesh),
        "two draws": lambda c: len(c.mesh) > 1,
    }
    chosen = {}
    for kind, wanted in kinds.items():
        found = next((c for c in cases if wanted(c)), None)
        assert found is not None, kind
        chosen[found.id] = found
    return list(chosen.values())


@pytest.mark.parametrize("precision", [GL, Precision(4, None), Precision(8, "left-top")],
                         ids=["gl", "4-bits", "left-top"])
def test_profiles_rendered_together_are_each_the_profile_alone(precision: Precision) -> None:
    # one render with the union of the profiles' variants against one render per profile:
    # every array of every frame the same, bit for bit
    from renderconf.expectation import expected_frames

    for case in _one_case_of_each_kind():
        together = expected_frames(case, precision, ("strict", "weak", "perceptual"))
        for profile, frame in together.items():
            alone = expected_frame(case, precision, profile)
            for name in ("color", "depth", "stencil", "coverage", "lo", "hi", "value_mask",
                         "depth_lo", "depth_hi"):
                a, b = getattr(alone, name), getattr(frame, name)
                assert (a is None) == (b is None), (case.id, profile, name)
                if a is not None:
                    assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), \
                        (case.id, profile, name)
