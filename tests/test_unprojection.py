"""Un-projection of clip-space cases (renderconf.model.unprojection): the world under the
chosen camera draws, on the reference pipeline, the same pixels as the clip-space vertices
— the same coverage, the same colours (GL's perspective-correct interpolation with 1/w),
the same window depth — and a primitive that no camera can show is refused with the
reason."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from renderconf.model.camera import look_at, perspective
from renderconf.model.case import Case, ClipCamera, MatricesCamera, parse_case
from renderconf.model.library import load_library
from renderconf.model.unprojection import UnprojectionError, unproject
from renderconf.reference_impl.pipeline import render

CLIP_CASES = [c for c in load_library() if isinstance(c.camera, ClipCamera)]


def _unprojectable(case: Case) -> bool:
    try:
        unproject(case)
    except UnprojectionError:
        return False
    return True


def assert_same_pixels(case: Case) -> Case:
    """Render ``case`` and its un-projection on the reference: same written pixels, colours
    and depths (to float64 rounding of the un-projection and its projection)."""
    world = unproject(case)
    assert isinstance(world.camera, MatricesCamera)
    assert all(m.model == ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
               for m in world.mesh)
    a, b = render(case), render(world)
    assert a.written.any(), "the case draws nothing: a test that cannot fail"
    assert np.array_equal(a.written, b.written)
    np.testing.assert_allclose(b.frame.color, a.frame.color, atol=1e-9)
    np.testing.assert_allclose(b.frame.depth, a.frame.depth, atol=1e-9)
    return world


UNPROJECTABLE = [c for c in CLIP_CASES if _unprojectable(c)]


def test_most_clip_space_cases_of_the_library_unproject() -> None:
    assert len(UNPROJECTABLE) >= 40


@pytest.mark.parametrize("case", UNPROJECTABLE, ids=[c.id for c in UNPROJECTABLE])
def test_library_case_unprojects_to_the_same_pixels(case: Case) -> None:
    assert_same_pixels(case)


def _case(positions: list[list[float]], colors: list[list[float]], *,
          checks: tuple[str, ...] = ("coverage", "color", "depth"), depth_test: bool = True,
          shading: dict[str, Any] | None = None) -> Case:
    data: dict[str, Any] = {
        "case": {"id": "test.unprojection", "title": "t", "stage": "clipping", "why": "w",
                 "checks": list(checks)},
        "output": {"width": 24, "height": 16},
        "camera": {"type": "clip"},
        "mesh": [{"positions": positions, "colors": colors,
                  "state": {"depth": {"test": depth_test}}}],
    }
    if shading is not None:
        data["shading"] = shading
    return parse_case(data)


#: A world seen by a GL camera (gluPerspective, gluLookAt), independent of the module: its
#: clip coordinates are P·V·p, so c_z + A·c_w = B at every vertex.
P_TRUE = perspective(50.0, 1.5, 0.5, 6.0)
V_TRUE = look_at(np.array([0.3, 0.4, 3.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]))


def _clip(points: list[list[float]], scale: float = 1.0) -> list[list[float]]:
    hom = np.concatenate([np.array(points, float), np.ones((len(points), 1))], axis=1)
    return (scale * hom @ (P_TRUE @ V_TRUE).T).tolist()


RGB3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]


def test_a_tilted_triangle_with_varying_w() -> None:
    """w from 2.1 to 4.0 across one triangle: the colours must follow 1/w."""
    case = _case(_clip([[-1.0, -0.8, 1.2], [1.2, -0.5, -1.0], [0.0, 1.0, -0.2]]), RGB3)
    ws = [p[3] for p in case.mesh[0].positions]
    assert max(ws) / min(ws) > 1.9
    world = assert_same_pixels(case)
    assert world.camera.projection[3] == (0.0, 0.0, -1.0, 0.0)  # a perspective camera


def test_primitives_scaled_apart_in_homogeneous_space() -> None:
    """Each triangle's clip coordinates multiplied by its own positive factor (1 and 2.5):
    the same NDC, and c_z + A·c_w one value per triangle, not one for the whole case."""
    first = _clip([[-1.0, -0.8, 1.2], [1.2, -0.5, -1.0], [0.0, 1.0, -0.2]])
    second = _clip([[-1.5, 0.2, 0.5], [-0.2, 0.0, -2.0], [-0.6, 1.2, 0.8]], scale=2.5)
    assert_same_pixels(_case(first + second, RGB3 + RGB3))


def test_crossing_the_near_and_far_planes() -> None:
    """One triangle from in front of the near plane (0.5) to beyond the far plane (6), all
    at w > 0: GL clips it at z = ±w; the camera's world must be clipped the same way."""
    case = _case(_clip([[-0.6, -0.3, 2.8], [0.8, -0.2, -4.5], [0.0, 0.9, -1.0]]), RGB3)
    ndc_z = [p[2] / p[3] for p in case.mesh[0].positions]
    assert min(ndc_z) < -1 and max(ndc_z) > 1
    assert_same_pixels(case)


def test_depth_free_world_where_depth_is_not_seen() -> None:
    """z = 0 at every vertex and w from 1 to 4: no perspective camera has c_z + A·c_w
    constant over it, but without depth checks or tests the world that keeps x, y and w
    shows the same coverage and colours."""
    positions = [[-0.75, -2.0, 0.0, 1.0], [1.5, -4.0, 0.0, 2.0], [0.0, 10.0, 0.0, 4.0]]
    world = assert_same_pixels(_case(positions, RGB3, checks=("coverage", "color"),
                                     depth_test=False))
    assert world.camera.projection[3] == (0.0, 0.0, -1.0, 0.0)
    with pytest.raises(UnprojectionError, match="nor is depth unseen"):
        unproject(_case(positions, RGB3))  # the same, with depth read back


def test_a_vertex_at_w_zero_or_behind_is_refused_with_the_reason() -> None:
    for w in (0.0, -0.5):
        case = _case([[0, 0, 0, 1], [0.5, 0, 0, 1], [0, 0.5, 0, w]], RGB3)
        with pytest.raises(UnprojectionError, match=r"w = .* ≤ 0.*no finite triangle"):
            unproject(case)


def test_a_lit_clip_space_case_is_refused() -> None:
    data = _case(_clip([[-1.0, -0.8, 1.2], [1.2, -0.5, -1.0], [0.0, 1.0, -0.2]]), RGB3)
    lit = data.model_copy(update={"shading": data.shading.model_copy(
        update={"model": "lambert"})})
    with pytest.raises(UnprojectionError, match="lit in clip space"):
        unproject(lit)


def test_a_case_with_a_camera_is_not_unprojected() -> None:
    case = next(c for c in load_library() if not isinstance(c.camera, ClipCamera))
    with pytest.raises(UnprojectionError, match="camera already"):
        unproject(case)
