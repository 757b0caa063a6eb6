"""The reference pipeline's two-sided lighting (GL_LIGHT_MODEL_TWO_SIDE), GL_NORMALIZE off and
CIE XYZ vertex colours, end to end, against values derived by hand from GL 2.1 §2.14.1
(the lighting equation, two-sided colour selection), §2.11.3 (normal transformation) and the
sRGB primaries (IEC 61966-2-1).

The scene: a camera at (0, 0, 3) looking down −z at a 4×4 quad in the plane z = 0 that fills
its view, so that window x and y run with world x and y; one directional light and the
infinite viewer v = (0, 0, 1), so every fragment has the same colour, and each test reads the
whole frame."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from casebuild import make_case, mesh

from renderconf.model.scene import resolve
from renderconf.reference_impl.pipeline import render

CAMERA = {"type": "perspective", "fovy_deg": 60.0, "near": 1.0, "far": 10.0,
          "eye": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0]}
QUAD = [(-2.0, -2.0, 0.0), (2.0, -2.0, 0.0), (2.0, 2.0, 0.0), (-2.0, 2.0, 0.0)]
CCW = [[0, 1, 2], [0, 2, 3]]  # counter-clockwise as the camera sees it
CW = [[0, 2, 1], [0, 3, 2]]  # clockwise: the quad seen from behind
MATERIALS = {
    "front": {"ambient": [0.5, 0.5, 0.5], "diffuse": [0.8, 0.6, 0.4], "specular": [0, 0, 0]},
    "back": {"ambient": [0.1, 0.2, 0.3], "diffuse": [0.2, 0.4, 0.8],
             "specular": [0.1, 0.0, 0.05], "shininess": 8.0},
}
FROM_BEHIND = [0.0, 0.0, 1.0]  # a light travelling +z: it shines on the side facing −z
FROM_CAMERA = [0.0, 0.0, -1.0]  # travelling −z: it shines on the side facing the camera

# Colours derived by hand (gl-fixed-function, scene ambient a_cs = 0.2, a white light with no
# ambient, no emission; c = a_cs·A + (nᵀl)₊·D + f·(nᵀh)₊^s·S):
#: the front material lit head-on, nᵀl = 1: 0.2·0.5 + (0.8, 0.6, 0.4)
FRONT_LIT = [0.9, 0.7, 0.5]
#: the front material with the light behind, nᵀl = −1 (f = 0): 0.2·0.5
FRONT_DARK = [0.1, 0.1, 0.1]
#: the back material lit head-on with −n, (−n)ᵀl = (−n)ᵀh = 1:
#: 0.2·(0.1, 0.2, 0.3) + (0.2, 0.4, 0.8) + (0.1, 0, 0.05)
BACK_LIT = [0.32, 0.44, 0.91]
#: the back material with (−n)ᵀl = −1: 0.2·(0.1, 0.2, 0.3)
BACK_DARK = [0.02, 0.04, 0.06]


def _frame(*meshes: dict[str, Any], light_direction: list[float] = FROM_CAMERA,
           **shading: Any) -> np.ndarray:
    case = make_case(*meshes, width=8, height=8, camera=CAMERA, stage="shading",
                     checks=("color",), materials=MATERIALS,
                     lights=[{"type": "directional", "direction": light_direction}],
                     shading={"model": "gl-fixed-function",
                              "scene_ambient": [0.2, 0.2, 0.2], **shading},
                     output={"clear_color": [-1.0, -1.0, -1.0, 1.0]})
    return render(case).frame.color


def _quad(indices: list[list[int]], normal: tuple[float, float, float] = (0.0, 0.0, -1.0),
          back: bool = True, **kw: Any) -> dict[str, Any]:
    """The quad with its front material, its back material (when ``back``) and ``normal``
    at every vertex. The default normal, −z, points away from the camera: the camera
    sees the quad's back."""
    m = mesh(QUAD, indices=indices, **kw)
    m.update(normals=[list(normal)] * 4, material="front")
    if back:
        m["back_material"] = "back"
    return m


def _assert_everywhere(frame: np.ndarray, rgb: list[float]) -> None:
    np.testing.assert_allclose(frame[..., :3], np.broadcast_to(rgb, frame[..., :3].shape),
                               rtol=0, atol=1e-6)


FREQUENCIES = ["per-vertex", "per-fragment"]


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_seen_from_behind_light_on_its_front(frequency: str) -> None:
    # n = (0, 0, −1) and the light shines from −z (l = (0, 0, −1)): nᵀl = 1.
    # One-sided: every polygon is lit with n and the front material, whichever side is seen.
    one = _frame(_quad(CW, back=False), light_direction=FROM_BEHIND, frequency=frequency)
    _assert_everywhere(one, FRONT_LIT)
    # Two-sided: the clockwise quad is back-facing, lit with −n: (−n)ᵀl = −1, ambient only
    # of the back material
    two = _frame(_quad(CW), light_direction=FROM_BEHIND, frequency=frequency, two_sided=True)
    _assert_everywhere(two, BACK_DARK)


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_seen_from_behind_light_on_the_camera_side(frequency: str) -> None:
    # the light shines from +z, l = (0, 0, 1) = v = h: nᵀl = −1, (−n)ᵀl = (−n)ᵀh = 1.
    one = _frame(_quad(CW, back=False), frequency=frequency)
    _assert_everywhere(one, FRONT_DARK)  # n faces away: ambient only, no highlight (f = 0)
    two = _frame(_quad(CW), frequency=frequency, two_sided=True)
    _assert_everywhere(two, BACK_LIT)  # −n and the back material, highlight included


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_front_facing_polygons_keep_n_and_the_front_material(frequency: str) -> None:
    # the counter-clockwise quad with n = (0, 0, 1) towards the camera and the light:
    # two-sided changes nothing for a front-facing polygon
    for two_sided in (False, True):
        frame = _frame(_quad(CCW, normal=(0.0, 0.0, 1.0), back=two_sided),
                       frequency=frequency, two_sided=two_sided)
        _assert_everywhere(frame, FRONT_LIT)


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_front_face_cw_makes_the_clockwise_quad_front_facing(frequency: str) -> None:
    # front_face = "cw": the clockwise quad is front-facing, so two-sided lighting lights it
    # with n = (0, 0, −1) and the front material: light from −z → FRONT_LIT, from +z → dark
    for light, rgb in ((FROM_BEHIND, FRONT_LIT), (FROM_CAMERA, FRONT_DARK)):
        frame = _frame(_quad(CW, front_face="cw"), light_direction=light,
                       frequency=frequency, two_sided=True)
        _assert_everywhere(frame, rgb)
    # and the counter-clockwise quad, n = (0, 0, 1) towards the camera and the light, is
    # then back-facing: lit with −n, (−n)ᵀl = −1, the back material's ambient
    frame = _frame(_quad(CCW, normal=(0.0, 0.0, 1.0), front_face="cw"), frequency=frequency,
                   two_sided=True)
    _assert_everywhere(frame, BACK_DARK)


def test_flat_per_vertex_takes_the_provoking_vertexs_back_colour() -> None:
    frame = _frame(_quad(CW), frequency="per-vertex", interpolation="flat", two_sided=True)
    _assert_everywhere(frame, BACK_LIT)


def test_lines_are_front_facing() -> None:
    # GL: lines (and points) are always front-facing — lit with n and the front material.
    # Over the back-facing quad (BACK_LIT, the light from +z), a horizontal line across the
    # middle with the quad's normal n = (0, 0, −1): nᵀl = −1, FRONT_DARK on its row
    line = mesh([(-2.0, 0.0, 0.0), (2.0, 0.0, 0.0)], primitive="lines")
    line.update(normals=[[0.0, 0.0, -1.0]] * 2, material="front", back_material="back")
    frame = _frame(_quad(CW), line, two_sided=True)
    on_line = np.all(np.isclose(frame[..., :3], FRONT_DARK, atol=1e-6), axis=-1)
    assert on_line.sum() == 8 and on_line.sum(axis=1).max() == 8  # one whole row
    np.testing.assert_allclose(frame[~on_line][:, :3], np.broadcast_to(BACK_LIT, (56, 3)),
                               atol=1e-6)


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_normalize_off_halves_the_diffuse_of_half_length_normals(frequency: str) -> None:
    # n = (0, 0, ½) towards the light l = (0, 0, 1): with GL_NORMALIZE nᵀl = 1 → FRONT_LIT;
    # without, nᵀl = ½: 0.1 + ½·(0.8, 0.6, 0.4) = (0.5, 0.4, 0.3)
    quad = _quad(CCW, normal=(0.0, 0.0, 0.5), back=False)
    _assert_everywhere(_frame(quad, frequency=frequency), FRONT_LIT)
    _assert_everywhere(_frame(quad, frequency=frequency, normalize=False), [0.5, 0.4, 0.3])


@pytest.mark.parametrize("frequency", FREQUENCIES)
def test_normalize_off_under_a_model_scale_of_two(frequency: str) -> None:
    # M = diag(2, 2, 2, 1) on a quad of half the size, unit normals (0, 0, 1). GL 2.1
    # §2.11.3 carries normals by (M₃ₓ₃⁻¹)ᵀ = ½·I, so n' = (0, 0, ½): without GL_NORMALIZE the
    # diffuse term halves, (0.5, 0.4, 0.3); with it n' is renormalized → FRONT_LIT
    quad = _quad(CCW, normal=(0.0, 0.0, 1.0), back=False)
    quad["positions"] = [[x / 2, y / 2, z] for x, y, z in QUAD]
    quad["model"] = [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]
    _assert_everywhere(_frame(quad, frequency=frequency), FRONT_LIT)
    _assert_everywhere(_frame(quad, frequency=frequency, normalize=False), [0.5, 0.4, 0.3])


def test_normalize_renormalizes_before_and_after_interpolation() -> None:
    # Per fragment, GL_NORMALIZE renormalizes the normal after the normal matrix (at the
    # vertices) and again after interpolation. The left vertices (x = −2) carry
    # â = (sin 45°, 0, cos 45°), the right ones (x = 2) 3·b̂, b̂ = (−sin 45°, 0, cos 45°). The
    # plane z = 0 is parallel to the image, so the interpolation is linear in x: at world x,
    # t = (x + 2)/4 and n = (1 − t)·â + t·b̂ (the length 3 gone at the vertices), and with
    # l = (0, 0, 1): c = 0.1 + 0.8·n_z/|n| in red. Pixel column i has its centre at
    # x_ndc = (i + ½)/4 − 1, x = √3·x_ndc (the view's half-width at distance 3, tan 30°·3).
    s45 = np.sqrt(0.5)
    a, b = np.array([s45, 0.0, s45]), np.array([-s45, 0.0, s45])
    quad = _quad(CCW, back=False)
    quad["normals"] = [list(a), list(3 * b), list(3 * b), list(a)]
    frame = _frame(quad, frequency="per-fragment")
    t = (np.sqrt(3.0) * ((np.arange(8) + 0.5) / 4 - 1) + 2) / 4
    n = (1 - t)[:, None] * a + t[:, None] * b
    red = 0.1 + 0.8 * n[:, 2] / np.linalg.norm(n, axis=1)
    np.testing.assert_allclose(frame[..., 0], np.broadcast_to(red, (8, 8)), atol=1e-6)


def test_max_normalize_bounds_the_back_material() -> None:
    # hdr_max over the front and the back material: front a_cs·A + D + S = 0.1 + 0.8 = 0.9
    # (red), back 0.02 + 0.2 + 0.1 = 0.32, green 0.04 + 0.4 = 0.44, blue 0.06 + 0.8 + 0.05
    # = 0.91: the largest channel is the back blue, 0.91 (the front alone: 0.9)
    case = make_case(_quad(CW), camera=CAMERA, materials=MATERIALS, stage="shading",
                     checks=("color",), lights=[{"type": "directional",
                                                 "direction": FROM_CAMERA}],
                     shading={"model": "gl-fixed-function", "two_sided": True,
                              "hdr": "max-normalize", "scene_ambient": [0.2, 0.2, 0.2]})
    assert resolve(case).hdr_max == pytest.approx(0.91, rel=1e-14)
    # the back-facing quad then shows BACK_LIT / 0.91, its blue exactly 1
    np.testing.assert_allclose(render(case).frame.color[4, 4, :3],
                               np.array(BACK_LIT) / 0.91, atol=1e-6)


# --- CIE XYZ vertex colours ----------------------------------------------------------------

#: IEC 61966-2-1's sRGB → XYZ matrix as printed (4 decimals); its columns are the XYZ of
#: the red, green and blue primaries
IEC_RGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805],
                           [0.2126, 0.7152, 0.0722],
                           [0.0193, 0.1192, 0.9505]])


def _unlit_xyz(xyz: list[float], **shading: Any) -> Any:
    m = mesh(QUAD, indices=CCW, color=xyz)
    m["color_space"] = "cie-xyz"
    return make_case(m, camera=CAMERA, stage="color", checks=("color",),
                     shading={"model": "unlit", **shading})


def test_xyz_white_and_primaries_render_as_rgb() -> None:
    # D65 white (0.95047, 1, 1.08883) → RGB (1, 1, 1) (to 3e-4: the CIE's tabulated white
    # is the xy = (0.3127, 0.3290) white rounded); each primary's XYZ → a unit R, G or B;
    # alpha as given
    for xyz, rgb in [([0.95047, 1.0, 1.08883], [1.0, 1.0, 1.0])] + [
            (list(col), list(axis)) for col, axis in zip(IEC_RGB_TO_XYZ.T, np.eye(3),
                                                         strict=True)]:
        frame = render(_unlit_xyz([*xyz, 0.5])).frame.color
        _assert_close_everywhere(frame, [*rgb, 0.5], atol=1e-3)


def _assert_close_everywhere(frame: np.ndarray, rgba: list[float], atol: float) -> None:
    np.testing.assert_allclose(frame, np.broadcast_to(rgba, frame.shape), rtol=0, atol=atol)


def test_xyz_colours_are_converted_before_lighting() -> None:
    # glColorMaterial(diffuse) tracks the converted colour: the red primary's XYZ is
    # RGB (1, 0, 0), lit head-on (nᵀl = 1) with no ambient: c = D = (1, 0, 0)
    m = _quad(CCW, normal=(0.0, 0.0, 1.0), back=False, color=list(IEC_RGB_TO_XYZ[:, 0]))
    m["color_space"] = "cie-xyz"
    frame = _frame(m, color_material="diffuse", scene_ambient=[0.0, 0.0, 0.0])
    _assert_close_everywhere(frame, [1.0, 0.0, 0.0, 1.0], atol=1e-3)


def test_max_normalize_of_xyz_colours_divides_by_their_rgb() -> None:
    # unlit max-normalize divides by the largest RGB channel: XYZ = 2·white is RGB (2, 2, 2)
    # (not its largest XYZ value, Z = 2·1.089); the white then renders as 1
    case = _unlit_xyz([2 * 0.3127 / 0.329, 2.0, 2 * 0.3583 / 0.329], hdr="max-normalize")
    assert resolve(case).hdr_max == pytest.approx(2.0, rel=1e-12)
    _assert_close_everywhere(render(case).frame.color, [1.0, 1.0, 1.0, 1.0], atol=1e-6)
