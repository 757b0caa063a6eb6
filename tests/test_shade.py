"""Stage 4, fragment shading: every expected value is derived by hand from the equation
(docs/design.md §2.4, the course's Phong slides, GL 2.1 §2.14.1, Mitsuba 3's spot emitter)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from renderconf.model.case import Case, Light, Material, Shading, load_case
from renderconf.model.precision import GL
from renderconf.reference_impl import raster
from renderconf.reference_impl.pipeline import render
from renderconf.reference_impl.shade import (
    apply_hdr,
    attenuation,
    hdr_max,
    light_vectors,
    shade,
    shade_back,
    shade_faces,
    spot_factor,
)

CASES = Path(__file__).resolve().parent.parent / "cases"
Z = (0.0, 0.0, 1.0)
BLACK = (0.0, 0.0, 0.0, 1.0)
WHITE = (1.0, 1.0, 1.0, 1.0)
DIFFUSE_ONLY = Material(ambient=BLACK, diffuse=WHITE, specular=BLACK)
SPECULAR_ONLY = Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=1.0)


def toward(theta_deg: float) -> tuple[float, float, float]:
    """The unit vector θ degrees from +z, tilted towards +x (in the xz plane)."""
    t = math.radians(theta_deg)
    return (math.sin(t), 0.0, math.cos(t))


def sun(l: tuple[float, float, float], **kw: object) -> Light:
    """A directional light shining *from* the direction ``l`` (it travels along −l)."""
    return Light(type="directional", direction=tuple(-c for c in l), **kw)


def run(model: str, lights: list[Light], material: Material, normals=None, *,
        positions=None, colors=None, viewer_direction=Z, eye=(0.0, 0.0, 10.0),
        viewer: str = "infinite", scene_ambient=BLACK, color_material: str = "none"):
    normals = np.atleast_2d(np.asarray(Z if normals is None else normals, dtype=float))
    n = len(normals)
    positions = np.zeros((n, 3)) if positions is None else np.asarray(positions, float)
    colors = np.ones((n, 4)) if colors is None else np.atleast_2d(np.asarray(colors, float))
    shading = Shading(model=model, scene_ambient=scene_ambient, viewer=viewer,
                      color_material=color_material)
    return shade(model, positions, normals, colors, material, lights, shading,
                 np.asarray(eye, float), np.asarray(viewer_direction, float))


# --- unlit, inputs -------------------------------------------------------------------------


def test_unlit_returns_the_interpolated_colours():
    colors = np.array([[0.1, 0.2, 0.3, 0.4], [2.0, -1.0, 0.5, 1.0]])
    out = shade("unlit", np.zeros((2, 3)), None, colors, Material(), [], Shading(),
                np.zeros(3), np.array(Z))
    np.testing.assert_array_equal(out, colors)


def test_lit_models_need_normals():
    with pytest.raises(ValueError, match="normals"):
        shade("phong", np.zeros((1, 3)), None, np.ones((1, 4)), Material(), [], Shading(),
              np.zeros(3), np.array(Z))


def test_normals_need_not_be_unit():
    lights = [sun(toward(60))]
    unit = run("phong", lights, DIFFUSE_ONLY, [Z])
    scaled = run("phong", lights, DIFFUSE_ONLY, [(0.0, 0.0, 7.5)])
    np.testing.assert_allclose(scaled, unit, rtol=1e-15)
    assert unit[0, 0] == pytest.approx(0.5)  # cos 60°


# --- the course's Phong --------------------------------------------------------------------


def test_lambert_cosine_at_known_angles():
    # I_D·D·max(0, lᵀn) with I_D = D = 1: cos 0° = 1, cos 60° = ½, cos 90° = 0, behind → 0
    normals = [toward(0), toward(-60), toward(90), toward(135)]  # l = +z, n at those angles
    out = run("phong", [sun(Z)], DIFFUSE_ONLY, normals)
    np.testing.assert_allclose(out[:, 0], [1.0, 0.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out[:, 3], 1.0)  # alpha = D's alpha


def test_ambient_alone_is_not_attenuated_and_needs_no_facing():
    # I_A·A + a_cs·A = 0.5·(0.3, 0.2, 0.1) + 0.5·(0.2, 0.2, 0.2) = (0.25, 0.2, 0.15), for a
    # point light 2 away behind the surface with inverse-square attenuation
    material = Material(ambient=(0.5, 0.5, 0.5), diffuse=WHITE, specular=WHITE, shininess=8)
    light = Light(type="point", position=(0, 0, -2), ambient=(0.3, 0.2, 0.1),
                  attenuation=(0, 0, 1))
    out = run("phong", [light], material, scene_ambient=(0.2, 0.2, 0.2))
    np.testing.assert_allclose(out[0, :3], [0.25, 0.2, 0.15], atol=1e-15)


def test_phong_peak_is_at_the_mirror_direction():
    # l 30° off n; r = 2(nᵀl)n − l is 30° the other way. With v = r, (rᵀv)^s = 1 → I_S·S
    material = Material(ambient=BLACK, diffuse=BLACK, specular=(0.7, 0.7, 0.7), shininess=10)
    light = [sun(toward(30), specular=(1.0, 1.0, 1.0))]
    peak = run("phong", light, material, viewer_direction=toward(-30))[0, 0]
    assert peak == pytest.approx(0.7, rel=1e-14)
    # v moved β away from r: 0.7·cos(β)^10; β = 20° → 0.7·0.939693^10 = 0.7·0.536857 = 0.375800
    off = [run("phong", light, material, viewer_direction=toward(-30 + b))[0, 0]
           for b in (5, 10, 20, 40)]
    assert off[2] == pytest.approx(0.7 * math.cos(math.radians(20)) ** 10, rel=1e-12)
    assert off[2] == pytest.approx(0.375800, abs=1e-6)
    assert peak > off[0] > off[1] > off[2] > off[3] > 0


def test_phong_local_viewer_uses_eye_minus_p():
    # eye placed on the reflected ray r = (−½, 0, √3/2) from p: v = normalize(eye − p) = r
    material = Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=50)
    p = np.array([[1.0, 2.0, 0.0]])
    eye = p[0] + 3.0 * np.array(toward(-30))
    local = run("phong", [sun(toward(30))], material, positions=p, eye=eye, viewer="local",
                viewer_direction=toward(40))
    infinite = run("phong", [sun(toward(30))], material, positions=p, eye=eye,
                   viewer_direction=toward(40))
    assert local[0, 0] == pytest.approx(1.0, rel=1e-12)  # (rᵀv)^50 = 1
    assert infinite[0, 0] == pytest.approx(math.cos(math.radians(70)) ** 50)  # v 70° from r


def test_blinn_phong_vs_phong_hand_derived():
    # n = z, l 30° off n, v = n, s = 4:
    #   Phong: rᵀv = cos 30° → cos⁴30° = (3/4)² = 0.5625
    #   Blinn: h halfway between l and v, 15° off n → cos⁴15° = ((1 + cos 30°)/2)² = 0.870513
    material = Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=4)
    light = [sun(toward(30))]
    assert run("phong", light, material)[0, 0] == pytest.approx(0.5625, rel=1e-12)
    blinn = run("blinn-phong", light, material)[0, 0]
    assert blinn == pytest.approx(((1 + math.sqrt(3) / 2) / 2) ** 2, rel=1e-12)
    assert blinn == pytest.approx(0.870513, abs=1e-6)


def test_phong_specular_below_the_horizon_is_kept():
    # l 100° off n (10° below the horizon), v 60° off n on the other side, s = 1:
    #   Phong:  r = (−sin 100°, 0, cos 100°), rᵀv = sin100°sin60° + cos100°cos60° = cos 40°
    #   Blinn:  h bisects l and v, (100° − 60°)/2 = 20° off n → cos 20° = 0.939693
    #   GL:     nᵀl < 0 → f = 0, no highlight
    light = [sun(toward(100))]
    v = toward(-60)
    phong = run("phong", light, SPECULAR_ONLY, viewer_direction=v)[0, 0]
    blinn = run("blinn-phong", light, SPECULAR_ONLY, viewer_direction=v)[0, 0]
    gl = run("gl-fixed-function", light, SPECULAR_ONLY, viewer_direction=v,
             scene_ambient=BLACK)[0, 0]
    assert phong == pytest.approx(math.cos(math.radians(40)), rel=1e-12)
    assert blinn == pytest.approx(math.cos(math.radians(20)), rel=1e-12)
    assert gl == 0.0


def test_two_lights_add_linearly():
    # "two 0.2 red lights produce a 0.4 red light": 0.2·1·cos 0 + 0.2·1·cos 0
    red = (0.2, 0.0, 0.0)
    lights = [sun(Z, diffuse=red), sun(Z, diffuse=red)]
    np.testing.assert_allclose(run("phong", lights, DIFFUSE_ONLY)[0, :3], [0.4, 0.0, 0.0],
                               atol=1e-15)
    np.testing.assert_allclose(run("lambert", lights, DIFFUSE_ONLY)[0, :3],
                               [0.4 / math.pi, 0.0, 0.0], atol=1e-15)


# --- point and spot lights -----------------------------------------------------------------


def test_inverse_square_falloff():
    # light at z = 1 straight above fragments at z = 0, −1, −3: d = 1, 2, 4 → 1, ¼, 1/16
    light = Light(type="point", position=(0, 0, 1), attenuation=(0, 0, 1))
    p = np.array([[0.0, 0, 0], [0.0, 0, -1], [0.0, 0, -3]])
    out = run("phong", [light], DIFFUSE_ONLY, [Z, Z, Z], positions=p)
    np.testing.assert_allclose(out[:, 0], [1.0, 0.25, 0.0625], rtol=1e-14)


def test_general_attenuation_hand_computed():
    # d = 2, (k_c, k_l, k_q) = (1, 0.5, 0.25): 1/(1 + 0.5·2 + 0.25·4) = 1/3
    light = Light(type="point", position=(0, 0, 2), attenuation=(1, 0.5, 0.25))
    assert run("phong", [light], DIFFUSE_ONLY)[0, 0] == pytest.approx(1 / 3, rel=1e-14)
    # d = 3, (0.5, 0, 0.5): 1/(0.5 + 4.5) = 0.2; (0, 2, 0): 1/6
    p = np.array([[0.0, 0.0, -1.0]])
    for k, expected in (((0.5, 0, 0.5), 0.2), ((0, 2, 0), 1 / 6)):
        light = Light(type="point", position=(0, 0, 2), attenuation=k)
        _, d = light_vectors(light, p)
        assert d[0] == pytest.approx(3.0)
        assert attenuation(light, d)[0] == pytest.approx(expected, rel=1e-14)


def test_directional_light_is_not_attenuated():
    # the case loader refuses attenuation on a directional light; shade ignores it anyway
    light = sun(Z).model_copy(update={"attenuation": (0.0, 0.0, 1.0)})
    p = np.array([[0.0, 0.0, -100.0]])
    assert run("phong", [light], DIFFUSE_ONLY, positions=p)[0, 0] == pytest.approx(1.0)


def _on_spot_cone(angles_deg: list[float], height: float = 1.0):
    """Points on z = 0 seen from a spot at (0, 0, h) pointing down at the given angles off
    its axis, with normals facing the light (so the cosine factor is 1)."""
    t = np.radians(angles_deg)
    p = np.stack([height * np.tan(t), np.zeros_like(t), np.zeros_like(t)], axis=1)
    normals = np.array([0.0, 0.0, height]) - p
    return p, normals


def test_gl_spot_cutoff_edges():
    # cutoff 30°, exponent 0, no attenuation: 1 just inside the cone, 0 just outside
    light = Light(type="spot", position=(0, 0, 1), direction=(0, 0, -1), spot_cutoff_deg=30)
    p, normals = _on_spot_cone([0.0, 29.9, 30.1, 60.0])
    out = run("phong", [light], DIFFUSE_ONLY, normals, positions=p)
    np.testing.assert_allclose(out[:, 0], [1.0, 1.0, 0.0, 0.0], atol=1e-12)


def test_gl_spot_exponent():
    # exponent 4, 20° off the axis (inside 30°): cos⁴20° = 0.939693⁴ = 0.779728; on the axis: 1
    light = Light(type="spot", position=(0, 0, 1), direction=(0, 0, -1), spot_cutoff_deg=30,
                  spot_exponent=4)
    p, normals = _on_spot_cone([0.0, 20.0])
    out = run("phong", [light], DIFFUSE_ONLY, normals, positions=p)
    np.testing.assert_allclose(out[:, 0], [1.0, math.cos(math.radians(20)) ** 4], rtol=1e-12)
    assert out[1, 0] == pytest.approx(0.779728, abs=1e-6)


def test_mitsuba_spot_falloff():
    # cutoff 30°, beam 10°: flat 1 up to 10°, then (30 − θ)/20: θ = 20° → ½, 25° → ¼; 0 past 30°
    light = Light(type="spot", position=(0, 0, 1), direction=(0, 0, -1), spot_model="mitsuba",
                  spot_cutoff_deg=30, spot_beam_width_deg=10)
    angles = [0.0, 5.0, 10.0, 20.0, 25.0, 30.5, 80.0]
    p, _ = _on_spot_cone(angles)
    l, _ = light_vectors(light, p)
    np.testing.assert_allclose(spot_factor(light, l), [1, 1, 1, 0.5, 0.25, 0, 0], atol=1e-12)


def test_spot_factor_of_directional_and_point_lights_is_one():
    p = np.array([[3.0, -2.0, 1.0], [0.0, 0.0, -5.0]])
    for light in (sun(Z), Light(type="point", position=(0, 0, 1))):
        l, _ = light_vectors(light, p)
        np.testing.assert_array_equal(spot_factor(light, l), [1.0, 1.0])


# --- GL fixed function ---------------------------------------------------------------------


def test_gl_per_light_ambient_is_attenuated_and_spotted():
    # point light 2 away, behind the surface, inverse square, I_A = 0.8, A = 0.5:
    #   GL: att·I_A·A = ¼·0.4 = 0.1;  course's Phong: I_A·A = 0.4, unattenuated
    material = Material(ambient=(0.5, 0.5, 0.5), diffuse=WHITE, specular=BLACK)
    light = Light(type="point", position=(0, 0, -2), ambient=(0.8, 0.8, 0.8),
                  attenuation=(0, 0, 1))
    assert run("gl-fixed-function", [light], material)[0, 0] == pytest.approx(0.1, rel=1e-14)
    assert run("phong", [light], material)[0, 0] == pytest.approx(0.4, rel=1e-14)
    # a spot pointing away from the fragment: spot = 0 → not even ambient reaches it
    spot = Light(type="spot", position=(0, 0, 1), direction=(0, 0, 1), spot_cutoff_deg=45,
                 ambient=(0.8, 0.8, 0.8))
    assert run("gl-fixed-function", [spot], material)[0, 0] == 0.0
    assert run("phong", [spot], material)[0, 0] == pytest.approx(0.4, rel=1e-14)


def test_gl_emission_and_scene_ambient():
    # no lights: c = e_cm + a_cm·a_cs = (0.1, 0.2, 0.3) + 0.5·(0.2, 0.4, 0.6)
    material = Material(emission=(0.1, 0.2, 0.3), ambient=(0.5, 0.5, 0.5, 1.0),
                        diffuse=(0.8, 0.8, 0.8, 0.25))
    out = run("gl-fixed-function", [], material, scene_ambient=(0.2, 0.4, 0.6))
    np.testing.assert_allclose(out[0], [0.2, 0.4, 0.6, 0.25], atol=1e-15)  # alpha: d_cm's
    # the course's Phong has no emission term: a_cs·A only
    out = run("phong", [], material, scene_ambient=(0.2, 0.4, 0.6))
    np.testing.assert_allclose(out[0, :3], [0.1, 0.2, 0.3], atol=1e-15)


def test_gl_full_equation_hand_computed():
    # one sun 60° off n, v = n, s = 2; h is 30° off n:
    #   e + a·a_cs + a·I_A + cos60·D·I_D + cos²30·S·I_S
    #   = 0.05 + 0.2·0.1 + 0.2·0.5 + 0.5·0.6·1 + 0.75·0.4·0.5 = 0.62
    material = Material(emission=(0.05, 0, 0), ambient=(0.2, 0, 0), diffuse=(0.6, 0, 0),
                        specular=(0.4, 0, 0), shininess=2)
    light = sun(toward(60), ambient=(0.5, 0, 0), diffuse=(1, 0, 0), specular=(0.5, 0, 0))
    out = run("gl-fixed-function", [light], material, scene_ambient=(0.1, 0.1, 0.1))
    assert out[0, 0] == pytest.approx(0.62, rel=1e-14)


def test_gl_shininess_zero_is_one_when_lit():
    # s = 0: f·(nᵀh)₊⁰ = 1 whenever nᵀl > 0 (0⁰ = 1), even with v facing away (nᵀh < 0)
    material = Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=0)
    out = run("gl-fixed-function", [sun(toward(10))], material, viewer_direction=toward(179))
    assert out[0, 0] == 1.0


# --- lambert (physically based) ------------------------------------------------------------


def test_lambert_is_albedo_over_pi_times_irradiance_times_cos():
    # D/π·E·cos θ = 0.6/π·2·cos 60° = 0.6/π
    material = Material(diffuse=(0.6, 0.6, 0.6, 0.5))
    out = run("lambert", [sun(toward(60), diffuse=(2, 2, 2))], material)
    np.testing.assert_allclose(out[0], [0.6 / math.pi] * 3 + [0.5], rtol=1e-14)


def test_lambert_point_light_inverse_square_and_environment():
    # radiant intensity 4 at d = 2, inverse square: E = 4/4 = 1 along n → D/π;
    # plus a constant environment of radiance 0.1: + 0.1·D
    material = Material(diffuse=(0.5, 0.25, 1.0), specular=WHITE, emission=WHITE)
    light = Light(type="point", position=(0, 0, 2), diffuse=(4, 4, 4), attenuation=(0, 0, 1),
                  ambient=(1, 1, 1))
    out = run("lambert", [light], material, scene_ambient=(0.1, 0.1, 0.1))
    d = np.array([0.5, 0.25, 1.0])
    np.testing.assert_allclose(out[0, :3], d / math.pi + 0.1 * d, rtol=1e-14)


# --- color_material ------------------------------------------------------------------------


def test_color_material_diffuse():
    # D replaced by the vertex colour (1, 0, 0, 0.5): I_D·D·cos 60° = (0.5, 0, 0), alpha 0.5
    material = Material(ambient=(0.5, 0.5, 0.5), diffuse=(0, 1, 0, 1), specular=BLACK)
    colors = [(1.0, 0.0, 0.0, 0.5)]
    out = run("phong", [sun(toward(60))], material, colors=colors, color_material="diffuse",
              scene_ambient=(0.2, 0.2, 0.2))
    np.testing.assert_allclose(out[0], [0.5 + 0.1, 0.1, 0.1, 0.5], atol=1e-15)  # + a_cs·A
    none = run("phong", [sun(toward(60))], material, colors=colors,
               scene_ambient=(0.2, 0.2, 0.2))
    np.testing.assert_allclose(none[0], [0.1, 0.5 + 0.1, 0.1, 1.0], atol=1e-15)


def test_color_material_ambient_and_diffuse_per_fragment():
    # two fragments, two colours; A and D both follow them: a_cs·C + I_D·C·cos 0 = 1.2·C
    material = Material(ambient=(0.5, 0.5, 0.5), diffuse=(0, 1, 0, 1), specular=BLACK)
    colors = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.5, 0.75]])
    out = run("phong", [sun(Z)], material, [Z, Z], colors=colors,
              color_material="ambient_and_diffuse", scene_ambient=(0.2, 0.2, 0.2))
    np.testing.assert_allclose(out[:, :3], 1.2 * colors[:, :3], atol=1e-15)
    np.testing.assert_allclose(out[:, 3], [1.0, 0.75])


def test_color_material_specular_and_emission():
    # specular follows the colour: highlight along v = r is I_S·C = (0, 0.3, 0)
    colors = [(0.0, 0.3, 0.0, 1.0)]
    out = run("phong", [sun(Z)], SPECULAR_ONLY, colors=colors, color_material="specular")
    np.testing.assert_allclose(out[0, :3], [0.0, 0.3, 0.0], atol=1e-15)
    # emission follows the colour in GL: no lights, no ambient → the colour itself
    out = run("gl-fixed-function", [], Material(), colors=colors, color_material="emission",
              scene_ambient=BLACK)
    np.testing.assert_allclose(out[0, :3], [0.0, 0.3, 0.0], atol=1e-15)


# --- HDR -----------------------------------------------------------------------------------

HDR_MATERIAL = Material(ambient=(0.2, 0.2, 0.2), diffuse=(0.8, 0.5, 0.1),
                        specular=(1.0, 1.0, 1.0), emission=(0.1, 0.0, 0.0), shininess=5)
HDR_LIGHTS = [sun(Z, ambient=(0.1, 0.1, 0.1), diffuse=(1, 1, 1), specular=(0.5, 0.5, 0.5))] * 2


def test_hdr_max_hand_computed():
    # phong: a_cs·A + 2·(I_A·A + I_D·D + I_S·S), red = 0.04 + 2·(0.02 + 0.8 + 0.5) = 2.68
    shading = Shading(model="phong", scene_ambient=(0.2, 0.2, 0.2))
    assert hdr_max(HDR_MATERIAL, HDR_LIGHTS, shading) == pytest.approx(2.68, rel=1e-14)
    # gl adds the emission: 2.68 + 0.1
    shading = Shading(model="gl-fixed-function", scene_ambient=(0.2, 0.2, 0.2))
    assert hdr_max(HDR_MATERIAL, HDR_LIGHTS, shading) == pytest.approx(2.78, rel=1e-14)
    # lambert: a_cs·D + D/π·ΣE, red = 0.2·0.8 + 0.8/π·2 = 0.16 + 1.6/π
    shading = Shading(model="lambert", scene_ambient=(0.2, 0.2, 0.2))
    assert hdr_max(HDR_MATERIAL, HDR_LIGHTS, shading) == pytest.approx(0.16 + 1.6 / math.pi)
    # unlit: the brightest colour channel
    colors = np.array([[0.5, 3.0, 0.0, 1.0], [1.0, 0.0, 0.0, 9.0]])
    assert hdr_max(HDR_MATERIAL, [], Shading(model="unlit"), colors) == 3.0


def test_hdr_max_is_reached_where_every_factor_is_one():
    # l = v = n: every cosine and (rᵀv)^s is 1, so the shaded value is hdr_max itself
    for model in ("phong", "blinn-phong", "gl-fixed-function", "lambert"):
        shading = Shading(model=model, scene_ambient=(0.2, 0.2, 0.2))
        out = run(model, HDR_LIGHTS, HDR_MATERIAL, scene_ambient=(0.2, 0.2, 0.2))
        assert out[0, :3].max() == pytest.approx(hdr_max(HDR_MATERIAL, HDR_LIGHTS, shading))


def test_hdr_max_under_color_material_uses_the_brightest_colour():
    # D follows colours; brightest red 2.0: red = 0.04 + 2·(0.02 + 2.0 + 0.5) = 5.08
    shading = Shading(model="phong", scene_ambient=(0.2, 0.2, 0.2), color_material="diffuse")
    colors = np.array([[2.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0]])
    assert hdr_max(HDR_MATERIAL, HDR_LIGHTS, shading, colors) == pytest.approx(5.08)


def test_apply_hdr():
    rgba = np.array([[2.68, 1.34, -0.1, 1.5]])
    np.testing.assert_allclose(apply_hdr(rgba, "clamp", 2.68), [[1.0, 1.0, 0.0, 1.0]])
    # RGB / 2.68 = (1, 0.5, −0.037) → clamped (1, 0.5, 0); alpha clamped to 1
    np.testing.assert_allclose(apply_hdr(rgba, "max-normalize", 2.68), [[1.0, 0.5, 0.0, 1.0]])
    np.testing.assert_allclose(apply_hdr(rgba, "max-normalize", 4.0),
                               [[0.67, 0.335, 0.0, 1.0]])
    np.testing.assert_array_equal(apply_hdr(rgba, "none", 2.68), rgba)
    # a black scene (max 0) is not divided
    np.testing.assert_array_equal(apply_hdr(np.zeros((1, 4)), "max-normalize", 0.0),
                                  np.zeros((1, 4)))


# --- two-sided lighting and GL_NORMALIZE ---------------------------------------------------

FRONT = Material(ambient=(0.5, 0.5, 0.5), diffuse=(0.8, 0.6, 0.4), specular=BLACK)
BACK = Material(ambient=(0.1, 0.2, 0.3), diffuse=(0.2, 0.4, 0.9), specular=(0.1, 0.0, 0.05),
                shininess=8.0)
A_CS = (0.2, 0.2, 0.2, 1.0)


def _gl(normals, light_from, material=FRONT, **shading):
    """gl-fixed-function at the origin, the infinite viewer on +z, one white sun."""
    sh = Shading(model="gl-fixed-function", scene_ambient=A_CS, **shading)
    return sh, (np.zeros((len(normals), 3)), np.asarray(normals, float), np.ones((len(normals), 4)),
                material, [sun(light_from)], sh, np.array([0.0, 0.0, 10.0]),
                np.array(Z))


def test_back_colour_is_lit_with_the_reversed_normal_and_the_back_material():
    # n = (0, 0, −1), the light and the viewer on +z: l = v = h = (0, 0, 1).
    # GL 2.1 §2.14.1, back colour: n → −n = (0, 0, 1), so (−n)ᵀl = 1 and (−n)ᵀh = 1:
    # c = a_cs·A_b + I_D·D_b + I_S·S_b·1^8 = 0.2·(0.1, 0.2, 0.3) + (0.2, 0.4, 0.9) + (0.1, 0, 0.05)
    #   = (0.32, 0.44, 1.01); alpha = the back diffuse alpha 1
    sh, (p, n, c, _, lights, _, eye, vd) = _gl([(0.0, 0.0, -1.0)], Z)
    out = shade_back("gl-fixed-function", p, n, c, BACK, lights, sh, eye, vd)
    np.testing.assert_allclose(out, [[0.32, 0.44, 1.01, 1.0]], rtol=1e-14)
    # the front colour with n itself: nᵀl = −1, no diffuse and (f = 0) no specular:
    # c = a_cs·A_f = 0.2·0.5 = 0.1
    front = shade("gl-fixed-function", p, n, c, FRONT, lights, sh, eye, vd)
    np.testing.assert_allclose(front, [[0.1, 0.1, 0.1, 1.0]], rtol=1e-14)


def test_shade_faces_picks_each_points_side():
    # two points, same normal (0, 0, 1), light from +z: the front one gets
    # a_cs·A_f + D_f = (0.9, 0.7, 0.5); the back one −n·l = −1: a_cs·A_b = (0.02, 0.04, 0.06)
    sh, (p, n, c, _, lights, _, eye, vd) = _gl([Z, Z], Z)
    out = shade_faces("gl-fixed-function", p, n, c, (FRONT, BACK), np.array([False, True]),
                      lights, sh, eye, vd)
    np.testing.assert_allclose(out[:, :3], [[0.9, 0.7, 0.5], [0.02, 0.04, 0.06]], rtol=1e-14)


def test_normalize_off_uses_the_normals_length():
    # GL_NORMALIZE off: n = (0, 0, ½) is used as it is, nᵀl = ½ with l = (0, 0, 1):
    # c = a_cs·A + ½·D = 0.1 + ½·(0.8, 0.6, 0.4) = (0.5, 0.4, 0.3); on: 0.1 + D
    for normalize, expected in ((False, [0.5, 0.4, 0.3]), (True, [0.9, 0.7, 0.5])):
        sh, args = _gl([(0.0, 0.0, 0.5)], Z, normalize=normalize)
        np.testing.assert_allclose(shade("gl-fixed-function", *args)[0, :3], expected,
                                   rtol=1e-14)
    # the course's Phong, specular only, s = 1, n = (0, 0, 2), l = v = (0, 0, 1):
    # r = 2(nᵀl)n − l = 2·2·(0, 0, 2) − (0, 0, 1) = (0, 0, 7), (rᵀv)^1 = 7
    sh = Shading(model="phong", normalize=False)
    out = shade("phong", np.zeros((1, 3)), np.array([[0.0, 0.0, 2.0]]), np.ones((1, 4)),
                SPECULAR_ONLY, [sun(Z)], sh, np.zeros(3), np.array(Z))
    assert out[0, 0] == pytest.approx(7.0, rel=1e-14)


# --- what the fragment stage reads ------------------------------------------------------------

def _with_grid_color(case: Case, rgba: tuple[float, float, float, float],
                     color_material: str) -> Case:
    """``case`` with its (one, generated) mesh painted ``rgba`` and ``color_material``."""
    m = case.mesh[0]
    painted = m.model_copy(update={"generator": m.generator.model_copy(update={"color": rgba})})
    shading = case.shading.model_copy(update={"color_material": color_material})
    return case.model_copy(update={"mesh": [painted], "shading": shading})


def test_untracked_vertex_colours_are_neither_read_nor_interpolated(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Lit per fragment with glColorMaterial tracking nothing, the material alone gives the
    colour and its alpha (the diffuse material's, GL 2.1 §2.14.3): any vertex colour gives
    the same frame, and only position and normal (3 + 3 columns) are interpolated. When
    the diffuse colour follows the vertex colour, the colour is interpolated too (4 more)
    and a red vertex colour leaves only red light."""
    case = load_case(CASES / "shading" / "spot_cutoff_hard_edge.toml")
    assert case.shading.frequency == "per-fragment"
    columns: list[int] = []
    smooth = raster.interpolate_smooth

    def counted(weights: np.ndarray, inv_w: np.ndarray, values: np.ndarray) -> np.ndarray:
        columns.append(values.shape[-1])
        return smooth(weights, inv_w, values)

    monkeypatch.setattr(raster, "interpolate_smooth", counted)
    white = render(_with_grid_color(case, WHITE, "none"), GL).frame
    red = render(_with_grid_color(case, (1.0, 0.0, 0.0, 0.5), "none"), GL).frame
    assert set(columns) == {6}
    np.testing.assert_array_equal(white.color, red.color)
    assert white.color[..., :3].max() > 0.1  # the spot lights part of the floor
    columns.clear()
    tracked = render(_with_grid_color(case, (1.0, 0.0, 0.0, 0.5), "diffuse"), GL).frame
    assert set(columns) == {10}
    assert tracked.color[..., 1:3].max() < white.color[..., 1:3].max()
