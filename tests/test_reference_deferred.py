"""Deferred shading in the reference pipeline: visibility is resolved on depth (and stencil)
first, and the fragment stage runs only for the fragment each pixel keeps — where the
triangles must overlap (their total area exceeds their bounding box) and nothing blends.

The counts below are closed forms: a window of W×H pixels fully covered keeps one fragment
per pixel, so the fragment stage sees ``S·W·H`` rows at S sample positions however many
layers were drawn, against ``S·L·W·H`` when every one of L layers is shaded."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from casebuild import ADD, make_case, win_mesh

from renderconf.expectation import intervals
from renderconf.model.case import Case
from renderconf.model.precision import GL
from renderconf.reference_impl import clip, pipeline, raster
from renderconf.reference_impl.pipeline import CENTRE, render

W = H = 8
QUAD = [(0, 0), (W, 0), (W, H), (0, H)]
TWO = [[0, 1, 2], [0, 2, 3]]
FOUR = [*TWO, [4, 5, 6], [4, 6, 7]]  # two quads given one after the other


def _quad(z: float, color: tuple[float, float, float, float], **state: Any
          ) -> dict[str, Any]:
    """A quad over the whole window at NDC depth ``z`` in one colour."""
    return win_mesh(QUAD, W, H, z=z, indices=TWO, color=color, **state)


def _layers(*quads: dict[str, Any], **state: Any) -> Case:
    return make_case(*quads, width=W, height=H, state={"depth": {"test": True}, **state})


def _overdraw_of(points: list[tuple[float, float]], triangles: list[list[int]]) -> float:
    xy = np.array([[points[i] for i in t] for t in triangles], dtype=np.float64)
    fixed = raster.snap(xy, 8)
    return pipeline.overdraw(fixed, clip.signed_area2(fixed))


def test_overdraw_is_the_total_area_over_the_bounding_box() -> None:
    """Σ area / box area: a right triangle with legs of 4 px has area 8 in a 4×4 box (½);
    the quad of the whole window fills its box once, drawn twice twice."""
    assert _overdraw_of([(0, 0), (4, 0), (0, 4)], [[0, 1, 2]]) == pytest.approx(0.5)
    assert _overdraw_of(QUAD, TWO) == pytest.approx(1.0)
    assert _overdraw_of(QUAD, TWO + TWO) == pytest.approx(2.0)
    # two quads side by side touch along an edge: their box once
    assert _overdraw_of([(0, 0), (4, 0), (4, 8), (0, 8), (8, 0), (8, 8)],
                        [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]]) == pytest.approx(1.0)
    assert _overdraw_of([(0, 0), (6, 0), (0, 6), (6, 6)], [[0, 1, 2], [1, 3, 2], [0, 1, 3]]) \
        == pytest.approx(1.5)


class _Rows:
    """Counts the rows the fragment stage is given."""

    def __init__(self, stage: Any) -> None:
        self.stage, self.rows = stage, 0

    def __call__(self, scene: Any, draw: Any, values: np.ndarray, *rest: Any) -> Any:
        self.rows += len(values)
        return self.stage(scene, draw, values, *rest)


@pytest.fixture
def rows(monkeypatch: pytest.MonkeyPatch) -> _Rows:
    counter = _Rows(pipeline._fragment_stage)
    monkeypatch.setattr(pipeline, "_fragment_stage", counter)
    return counter


FAR, NEAR = (0.25, 0.0, 0.0, 1.0), (0.0, 0.5, 0.0, 1.0)


@pytest.mark.parametrize("order", ["far-first", "near-first"])
def test_only_the_kept_fragment_of_each_pixel_is_shaded(rows: _Rows, order: str) -> None:
    """Two quads over the whole window, one drawn over the other in one draw: W·H rows at
    the pixel centre (not 2·W·H), and every pixel the near quad's colour."""
    near, far = win_mesh(QUAD, W, H, z=-0.5, color=NEAR), win_mesh(QUAD, W, H, z=0.5,
                                                                    color=FAR)
    first, second = (far, near) if order == "far-first" else (near, far)
    one_draw = {**first, "positions": first["positions"] + second["positions"],
                "colors": first["colors"] + second["colors"],
                "indices": FOUR}
    frame = render(_layers(one_draw), GL, CENTRE).frame
    assert rows.rows == W * H
    np.testing.assert_allclose(frame.color, np.broadcast_to(NEAR, (H, W, 4)), atol=1e-12)


def test_every_sample_position_shades_one_fragment_per_pixel(rows: _Rows) -> None:
    """With the strict profile's variants (five sample positions, two depth slacks far
    smaller than the quads' separation) the fragment stage sees 5·W·H rows: the depth
    variants keep the centre's fragments and share their colours."""
    case = make_case(win_mesh(QUAD + QUAD, W, H, z=0.0, color=FAR,
                              indices=FOUR),
                     width=W, height=H, state={"depth": {"test": True, "func": "lequal"}})
    model = intervals.precision_model(case.tolerance)
    variants = intervals.variants(model, unorm8=False, depth_test=True)
    assert len({(v.dx, v.dy) for v in variants}) == 5 and len(variants) == 7
    render(case, GL, variants)
    assert rows.rows == 5 * W * H


def _forward_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pipeline, "_defers", lambda scene, draw, prims: False)


STENCILLED = {"test": True, "func": "equal", "ref": 0, "pass": "incr", "depth_fail": "incr"}


@pytest.mark.parametrize("state, mask", [
    ({"depth": {"test": True, "func": "less"}}, (True, True, True, True)),
    ({"depth": {"test": True, "func": "lequal", "write": False}}, (True, False, True, True)),
    ({"depth": {"test": True}, "stencil": STENCILLED}, (True, True, True, True)),
    ({}, (True, True, True, True)),  # no test: each pixel keeps its last fragment
])
def test_deferred_frame_is_the_frame_of_shading_every_fragment(
        monkeypatch: pytest.MonkeyPatch, state: dict[str, Any],
        mask: tuple[bool, ...]) -> None:
    """Overlapping, sloped triangles under depth and stencil tests and a colour mask, at
    every variant of the strict profile with 8-bit output: the buffers deferred shading
    leaves are, bit for bit, those of shading every fragment and writing it in order."""
    pts = [(0.3, 0.2, -0.4), (7.6, 1.1, 0.6), (3.9, 7.7, 0.1), (0.1, 6.9, 0.5),
           (7.9, 7.2, -0.7), (4.2, 0.4, 0.2)]
    tri = win_mesh([p[:2] for p in pts], W, H,
                   colors=[(0.9, 0.1, 0.2, 1), (0.1, 0.8, 0.3, 1), (0.2, 0.3, 0.9, 1),
                           (0.7, 0.7, 0.1, 1), (0.1, 0.6, 0.6, 1), (0.5, 0.2, 0.8, 1)],
                   indices=[[0, 1, 2], [3, 4, 5], [0, 4, 2], [3, 1, 5]])
    assert _overdraw_of([p[:2] for p in pts], tri["indices"]) > 1.0  # so it is deferred
    for vertex, p in zip(tri["positions"], pts, strict=True):
        vertex[2] = p[2]
    case = make_case(tri, width=W, height=H, output={"format": "unorm8"},
                     state={**state, "color_mask": list(mask)})
    model = intervals.precision_model(case.tolerance)
    variants = intervals.variants(model, unorm8=True, depth_test="depth" in state)
    deferred = render(case, GL, variants)
    _forward_only(monkeypatch)
    forward = render(case, GL, variants)
    for a, b in ((deferred.color, forward.color), (deferred.depth, forward.depth),
                 (deferred.written, forward.written),
                 (deferred.frame.stencil, forward.frame.stencil)):
        np.testing.assert_array_equal(a, b)


def test_blending_shades_every_fragment(rows: _Rows) -> None:
    """Blending reads each fragment's colour: both quads are shaded (2·W·H rows) and add."""
    quads = win_mesh(QUAD + QUAD, W, H, color=(0.25, 0.25, 0.25, 1.0),
                     indices=FOUR, blend=ADD)
    frame = render(make_case(quads, width=W, height=H), GL, CENTRE).frame
    assert rows.rows == 2 * W * H
    np.testing.assert_allclose(frame.color[..., :3], 0.5, atol=1e-12)
