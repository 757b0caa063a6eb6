"""Stage 1, vertex transform: gluPerspective, glOrtho, gluLookAt, the viewport and the depth
range against values worked out by hand from their definitions (GL 4.6 §13.8.1, the GLU
manual pages)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from casebuild import WHITE, lit, make_case, mesh, yup
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import expected_of

from renderconf.model import camera
from renderconf.reference_impl import transform


def project(p: np.ndarray, xyz: tuple[float, float, float]) -> np.ndarray:
    """NDC of an eye-space point under the projection ``p``."""
    c = p @ np.array([*xyz, 1.0])
    return c[:3] / c[3]


def test_perspective_matrix_entries() -> None:
    # fovy 90° → f = cot 45° = 1; aspect 2 → P00 = 1/2; n = 1, f = 3:
    # (f+n)/(n-f) = 4/-2 = -2, 2fn/(n-f) = 6/-2 = -3
    expected = [[0.5, 0, 0, 0], [0, 1, 0, 0], [0, 0, -2, -3], [0, 0, -1, 0]]
    np.testing.assert_allclose(camera.perspective(90.0, 2.0, 1.0, 3.0), expected,
                               atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(near=st.floats(0.01, 10.0), ratio=st.floats(1.01, 1000.0),
       fovy=st.floats(5.0, 170.0), aspect=st.floats(0.2, 5.0))
def test_perspective_near_far_and_frustum_edges(near: float, ratio: float, fovy: float,
                                                aspect: float) -> None:
    far = near * ratio
    p = camera.perspective(fovy, aspect, near, far)
    assert project(p, (0.0, 0.0, -near))[2] == pytest.approx(-1.0, abs=1e-9)
    assert project(p, (0.0, 0.0, -far))[2] == pytest.approx(1.0, abs=1e-9)
    # the half-angle fovy/2 reaches the top edge y_ndc = 1 at every depth; x reaches the
    # right edge at aspect·tan(fovy/2)·d
    d = 0.5 * (near + far)
    t = math.tan(math.radians(fovy) / 2)
    ndc = project(p, (aspect * t * d, t * d, -d))
    assert ndc[0] == pytest.approx(1.0) and ndc[1] == pytest.approx(1.0)
    # depth grows monotonically with distance
    zs = [project(p, (0.0, 0.0, -z))[2] for z in np.linspace(near, far, 7)]
    assert all(a < b for a, b in itertools.pairwise(zs))


def test_orthographic_maps_box_corners() -> None:
    # glOrtho(l=-1, r=3, b=-2, t=2, n=1, f=5): the box [-1,3]×[-2,2]×[-1,-5] to the cube
    p = camera.orthographic(-1.0, 3.0, -2.0, 2.0, 1.0, 5.0)
    np.testing.assert_allclose(project(p, (-1.0, -2.0, -1.0)), [-1, -1, -1], atol=1e-15)
    np.testing.assert_allclose(project(p, (3.0, 2.0, -5.0)), [1, 1, 1], atol=1e-15)
    np.testing.assert_allclose(project(p, (1.0, 0.0, -3.0)), [0, 0, 0], atol=1e-15)
    assert (p @ [1.0, 0.0, -3.0, 1.0])[3] == 1.0  # orthographic: w stays 1


def test_look_at_identity_at_origin() -> None:
    v = camera.look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(v, np.identity(4), atol=1e-15)


def test_look_at_translation_and_rotation() -> None:
    up = np.array([0.0, 1.0, 0.0])
    v = camera.look_at(np.array([0.0, 0.0, 5.0]), np.zeros(3), up)
    # only a translation by -5 along z: the origin is 5 in front of the eye
    np.testing.assert_allclose(v @ [0, 0, 0, 1], [0, 0, -5, 1], atol=1e-15)
    np.testing.assert_allclose(v[:3, :3], np.identity(3), atol=1e-15)
    # eye on +x looking at the origin: forward f = -x, right s = f × up = -z, up u = +y.
    v = camera.look_at(np.array([5.0, 0.0, 0.0]), np.zeros(3), up)
    np.testing.assert_allclose(v @ [0, 0, 0, 1], [0, 0, -5, 1], atol=1e-15)
    np.testing.assert_allclose(v @ [0, 0, 1, 1], [-1, 0, -5, 1], atol=1e-15)  # +z is left
    np.testing.assert_allclose(v @ [0, 1, 0, 1], [0, 1, -5, 1], atol=1e-15)
    np.testing.assert_allclose(v @ [4, 0, 0, 1], [0, 0, -1, 1], atol=1e-15)
    assert np.linalg.det(v[:3, :3]) == pytest.approx(1.0)


def test_viewport_with_offset_and_non_square_size() -> None:
    ndc = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.5, -0.5, 0.5]])
    win = transform.viewport_transform(ndc, (10, 20, 64, 32), (0.0, 1.0))
    # x = (x_ndc+1)·64/2 + 10, y = (y_ndc+1)·32/2 + 20, z = (z_ndc+1)/2
    np.testing.assert_allclose(win, [[10, 20, 0], [74, 52, 1], [42, 36, 0.5],
                                     [58, 28, 0.75]], atol=1e-12)


def test_depth_range_mapping() -> None:
    z = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    # n + (z_ndc+1)/2·(f−n) with n = 0.25, f = 0.75
    win = transform.viewport_transform(z, (0, 0, 1, 1), (0.25, 0.75))
    np.testing.assert_allclose(win[:, 2], [0.25, 0.75, 0.5, 0.625], atol=1e-15)
    # a reversed range (1, 0): -1 → 1, +1 → 0
    win = transform.viewport_transform(z, (0, 0, 1, 1), (1.0, 0.0))
    np.testing.assert_allclose(win[:, 2], [1.0, 0.0, 0.5, 0.25], atol=1e-15)


def test_perspective_divide() -> None:
    np.testing.assert_allclose(transform.perspective_divide(np.array([[2.0, -4.0, 1.0, 2.0]])),
                               [[1.0, -2.0, 0.5]])
    for w in (0.0, -1.0):
        with pytest.raises(ValueError):
            transform.perspective_divide(np.array([[1.0, 1.0, 1.0, w]]))


FULL_QUAD = [[-1.0, -1.0, 0.0, 1.0], [1.0, -1.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0],
             [-1.0, 1.0, 0.0, 1.0]]


def test_pipeline_viewport_offset_covers_its_rectangle() -> None:
    # the whole NDC square through the viewport (x0=2, y0=1, w=6, h=3) of a 10×8 frame
    # covers window x in [2, 8], y in [1, 4]: pixels i = 2..7, j = 1..3
    c = make_case(mesh(FULL_QUAD, color=WHITE, indices=[[0, 1, 2], [0, 2, 3]],
                       viewport=[2, 1, 6, 3]), width=10, height=8)
    f = expected_of(c, tolerances=False)
    assert f.color.shape == (8, 10, 4)
    assert lit(f.color) == {(i, j) for i in range(2, 8) for j in range(1, 4)}


def test_pipeline_depth_range() -> None:
    # z_ndc = -0.5 with depth range (0.2, 0.6): 0.2 + (−0.5 + 1)/2 · 0.4 = 0.3
    quad = [[x, y, -0.5, 1.0] for x, y, _, _ in FULL_QUAD]
    c = make_case(mesh(quad, color=WHITE, indices=[[0, 1, 2], [0, 2, 3]],
                       depth={"test": True, "func": "always"}, depth_range=[0.2, 0.6]),
                  width=4, height=4)
    f = expected_of(c, tolerances=False)
    assert f.depth is not None
    np.testing.assert_allclose(f.depth, 0.3, atol=1e-7)


def test_pipeline_perspective_point_lands_on_hand_pixel() -> None:
    # gluLookAt(eye (0,0,2) → origin), gluPerspective(90°, 1): the world point
    # (0.6, -0.9, 0) is at eye (0.6, -0.9, -2), NDC (0.3, -0.45), window on 16×16
    # ((0.3+1)·8, (−0.45+1)·8) = (10.4, 4.4): pixel (10, 4)
    cam = {"type": "perspective", "fovy_deg": 90.0, "near": 0.5, "far": 10.0,
           "eye": [0.0, 0.0, 2.0], "target": [0.0, 0.0, 0.0]}
    c = make_case(mesh([[0.6, -0.9, 0.0]], primitive="points", color=WHITE),
                  width=16, height=16, camera=cam)
    f = expected_of(c, tolerances=False)
    assert lit(f.color) == {(10, 4)}
    assert yup(f.color)[4, 10, 0] == 1.0
