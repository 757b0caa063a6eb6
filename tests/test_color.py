"""Stage 6, colour: closed forms, and colour-science as an independent implementation."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from renderconf.reference_impl import color

os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")
_print_options = np.get_printoptions()
import colour  # noqa: E402  (the environment variable must be set first)

np.set_printoptions(**_print_options)  # importing colour switches numpy to legacy printing

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
signed = st.floats(min_value=-4.0, max_value=4.0, allow_nan=False)


# --- sRGB ----------------------------------------------------------------------------------


def test_srgb_half_is_0_735357():
    # 1.055·0.5^(1/2.4) − 0.055 = 0.7353569…  (the course's "RGB(0.5) vs. sRGB(0.73)")
    assert color.srgb_encode(0.5) == pytest.approx(0.735357, abs=1e-6)
    assert color.srgb_decode(0.735357) == pytest.approx(0.5, abs=1e-6)


def test_srgb_end_points_and_linear_segment():
    assert color.srgb_encode(0.0) == 0.0
    assert color.srgb_encode(1.0) == pytest.approx(1.0, abs=1e-12)  # 1.055 − 0.055
    # below the threshold the curve is the straight line 12.92·v
    assert color.srgb_encode(0.002) == pytest.approx(12.92 * 0.002, rel=1e-12)
    assert color.srgb_decode(0.03) == pytest.approx(0.03 / 12.92, rel=1e-12)


def test_srgb_continuous_at_the_thresholds():
    # both pieces meet at v = 0.0031308 (to the standard's rounding, ≈ 1e-8)
    t = color.SRGB_LINEAR_THRESHOLD
    below, above = color.srgb_encode(np.array([t, np.nextafter(t, 1.0)]))
    assert below == pytest.approx(12.92 * t, rel=1e-12)  # the linear branch, at t itself
    assert above == pytest.approx(1.055 * t ** (1 / 2.4) - 0.055, rel=1e-12)  # the power one
    assert abs(above - below) < 1e-7
    t = color.SRGB_ENCODED_THRESHOLD
    below, above = color.srgb_decode(np.array([t, np.nextafter(t, 1.0)]))
    assert below == pytest.approx(t / 12.92, rel=1e-12)
    assert abs(above - below) < 1e-8


def test_srgb_against_colour_science():
    v = np.linspace(0.0, 1.0, 4097)
    np.testing.assert_allclose(color.srgb_encode(v), colour.models.eotf_inverse_sRGB(v),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(color.srgb_decode(v), colour.models.eotf_sRGB(v),
                               rtol=0, atol=1e-12)


def test_negative_inputs_are_mirrored():
    v = np.array([0.001, 0.2, 0.5, 2.0])
    np.testing.assert_array_equal(color.srgb_encode(-v), -color.srgb_encode(v))
    np.testing.assert_array_equal(color.srgb_decode(-v), -color.srgb_decode(v))
    np.testing.assert_array_equal(color.gamma_encode(-v, 2.2), -color.gamma_encode(v, 2.2))
    assert not np.isnan(color.gamma_decode(-v, 2.2)).any()


# The standard's two thresholds do not quite agree (0.04045 / 12.92 = 0.00313080… ≠
# 0.0031308), so a value right at the knee comes back off by up to ~3e-8: allow 1e-7 there.
KNEE = 1e-7


@given(signed)
def test_srgb_round_trip(v):
    assert color.srgb_decode(color.srgb_encode(v)) == pytest.approx(v, rel=1e-9, abs=KNEE)


@given(signed)
def test_srgb_round_trip_from_encoded(v):
    assert color.srgb_encode(color.srgb_decode(v)) == pytest.approx(v, rel=1e-9, abs=KNEE)


def test_srgb_round_trip_is_tight_away_from_the_knee():
    v = np.concatenate([np.linspace(0.0, 0.0031, 200), np.linspace(0.0032, 4.0, 2000)])
    np.testing.assert_allclose(color.srgb_decode(color.srgb_encode(v)), v, rtol=1e-12,
                               atol=1e-15)


# --- gamma ---------------------------------------------------------------------------------


def test_gamma_closed_form():
    assert color.gamma_encode(0.5, 2.2) == pytest.approx(0.5 ** (1 / 2.2), rel=1e-14)
    assert color.gamma_encode(0.25, 2.0) == pytest.approx(0.5, rel=1e-14)  # √0.25
    assert color.gamma_decode(0.5, 2.0) == pytest.approx(0.25, rel=1e-14)  # 0.5²


def test_gamma_2_2_differs_from_srgb_at_half():
    # 0.5^(1/2.2) = 0.729740 vs sRGB 0.735357: close ("sRGB ≈ RGB^(1/2.2)") but not equal
    g, s = color.gamma_encode(0.5, 2.2), color.srgb_encode(0.5)
    assert g == pytest.approx(0.729740, abs=1e-6)
    assert abs(g - s) > 5e-3


@given(signed, st.sampled_from([1.0, 1.8, 2.2, 2.4]))
def test_gamma_round_trip(v, gamma):
    assert color.gamma_decode(color.gamma_encode(v, gamma), gamma) == pytest.approx(
        v, rel=1e-9, abs=1e-12)


# --- encode / decode on RGBA ---------------------------------------------------------------


@given(st.lists(unit, min_size=4, max_size=4), st.sampled_from(["linear", "srgb", "gamma"]))
def test_encode_decode_round_trip_keeps_alpha(rgba, encoding):
    rgba = np.array([rgba])
    enc = color.encode(rgba, encoding, 2.2)
    assert enc[0, 3] == rgba[0, 3]  # alpha untouched
    np.testing.assert_allclose(color.decode(enc, encoding, 2.2), rgba, rtol=1e-9, atol=1e-12)


def test_encode_applies_the_named_curve_to_rgb_only():
    rgba = np.array([[0.5, 0.25, 0.0, 0.5]])
    np.testing.assert_array_equal(color.encode(rgba, "linear", 2.2), rgba)
    srgb = color.encode(rgba, "srgb", 2.2)
    np.testing.assert_allclose(srgb[0, :3], colour.models.eotf_inverse_sRGB(rgba[0, :3]))
    assert srgb[0, 3] == 0.5
    gamma = color.encode(rgba, "gamma", 2.0)
    np.testing.assert_allclose(gamma[0], [np.sqrt(0.5), 0.5, 0.0, 0.5])
    with pytest.raises(ValueError, match="encoding"):
        color.encode(rgba, "log", 2.2)


# --- quantisation --------------------------------------------------------------------------


def test_quantize_unorm8():
    v = np.array([0.5, 1.0, 0.0, -0.3, 1.7, 1 / 255, 0.5 / 255, 0.49 / 255, np.nan])
    # 255·0.5 + 0.5 = 128 → 128 (round half up); ±out of range clamps; 0.5/255 → 1; NaN → 0
    expected = [128, 255, 0, 0, 255, 1, 1, 0, 0]
    u = color.quantize_unorm8(v)
    assert u.dtype == np.uint8
    np.testing.assert_array_equal(u, expected)


def test_quantize_is_round_255v_and_dequantize_inverts_it():
    u = np.arange(256, dtype=np.uint8)
    np.testing.assert_array_equal(color.quantize_unorm8(color.dequantize_unorm8(u)), u)
    v = np.linspace(0.0, 1.0, 1001)
    away_from_halves = (255 * v) % 1 != 0.5
    # away from exact halves, floor(255·v + ½) is numpy's round(255·v) (which rounds halves
    # to even); at a half it rounds up: 255·0.3 = 76.5 → 77, where numpy gives 76
    np.testing.assert_array_equal(color.quantize_unorm8(v)[away_from_halves],
                                  np.round(255 * v[away_from_halves]).astype(np.uint8))
    assert 255 * 0.3 == 76.5
    assert color.quantize_unorm8(0.3) == 77
    assert color.dequantize_unorm8(np.uint8(51)) == pytest.approx(0.2)  # 51/255


# --- colour spaces -------------------------------------------------------------------------


def test_srgb_matrix_against_colour_science():
    srgb = colour.RGB_COLOURSPACES["sRGB"]
    derived = colour.normalised_primary_matrix(srgb.primaries, srgb.whitepoint)
    np.testing.assert_allclose(color.LINEAR_SRGB_TO_XYZ, derived, rtol=0, atol=1e-12)
    # colour-science's sRGB carries IEC 61966-2-1's matrix rounded to 4 decimals
    np.testing.assert_allclose(color.LINEAR_SRGB_TO_XYZ, srgb.matrix_RGB_to_XYZ,
                               rtol=0, atol=5e-5)
    rgb = np.array([[0.2, 0.5, 0.9], [1.0, 0.0, 0.0], [0.3, 0.3, 0.3]])
    np.testing.assert_allclose(
        color.linear_srgb_to_xyz(rgb),
        colour.RGB_to_XYZ(rgb, srgb, apply_cctf_decoding=False),
        atol=5e-5)


def test_white_maps_to_d65_with_unit_luminance():
    xyz = color.linear_srgb_to_xyz(np.array([1.0, 1.0, 1.0]))
    assert xyz[1] == pytest.approx(1.0, abs=1e-12)
    x, y = xyz[0] / xyz.sum(), xyz[1] / xyz.sum()
    assert (x, y) == pytest.approx((0.3127, 0.3290), abs=1e-12)


def test_primaries_map_to_their_chromaticities():
    for rgb, xy in zip(np.eye(3), color.SRGB_PRIMARIES, strict=True):
        xyz = color.linear_srgb_to_xyz(rgb)
        assert (xyz[0] / xyz.sum(), xyz[1] / xyz.sum()) == pytest.approx(xy, abs=1e-12)


def test_xyz_to_srgb_inverts():
    xyz = np.array([[0.95047, 1.0, 1.08883], [0.2, 0.3, 0.1]])
    np.testing.assert_allclose(color.linear_srgb_to_xyz(color.xyz_to_linear_srgb(xyz)), xyz,
                               atol=1e-12)
    np.testing.assert_allclose(color.XYZ_TO_LINEAR_SRGB @ color.LINEAR_SRGB_TO_XYZ, np.eye(3),
                               atol=1e-12)


def test_luminance_coefficients():
    # BT.709: Y = 0.2126 R + 0.7152 G + 0.0722 B (to the 4 decimals the standard gives)
    np.testing.assert_allclose(color.luminance(np.eye(3)), [0.2126, 0.7152, 0.0722], atol=5e-5)
    assert color.luminance(np.array([1.0, 1.0, 1.0, 0.0])) == pytest.approx(1.0)


def test_course_cie_rgb_matrix_is_verbatim():
    assert color.XYZ_TO_CIE_RGB.tolist() == [
        [0.41847, -0.15866, -0.082835],
        [-0.091169, 0.25243, 0.015708],
        [0.00092090, -0.0025498, 0.17860],
    ]


def test_course_cie_rgb_matrix_is_colour_sciences_scaled_by_red_luminance():
    # colour-science normalises CIE RGB to white: RGB (1,1,1) = E with Y = 1. The course's
    # (classic CIE) matrix instead gives the red primary unit luminance, so it is colour's
    # XYZ→RGB times Y_R = 0.17697, the red primary's luminance share in E.
    cie = colour.RGB_COLOURSPACES["CIE RGB"]
    y_red = 0.17697  # the CIE's b21, as in Y = (0.17697 R + 0.81240 G + 0.01063 B) / b21
    assert cie.matrix_RGB_to_XYZ[1, 0] == pytest.approx(y_red, abs=1e-4)
    # 5 significant digits on the slides; colour's primaries carry their own rounding
    np.testing.assert_allclose(color.XYZ_TO_CIE_RGB, y_red * cie.matrix_XYZ_to_RGB,
                               rtol=0, atol=5e-5)
    ratios = color.XYZ_TO_CIE_RGB.diagonal() / cie.matrix_XYZ_to_RGB.diagonal()
    np.testing.assert_allclose(ratios, 0.17697, rtol=1e-3)


def test_course_cie_rgb_sends_each_primary_to_an_axis():
    cie = colour.RGB_COLOURSPACES["CIE RGB"]
    primaries_xyz = colour.xy_to_XYZ(cie.primaries)  # each primary at Y = 1
    rgb = color.xyz_to_cie_rgb(primaries_xyz)
    diagonal = np.abs(rgb.diagonal())
    off = np.abs(rgb - np.diag(rgb.diagonal()))
    assert (off.max(axis=1) / diagonal < 1e-3).all()  # a multiple of a unit vector, each
    # with Y = R + 4.5907·G + 0.0601·B, a red of luminance 1 is R = 1
    assert rgb[0, 0] == pytest.approx(1.0, abs=1e-3)
    # and the equal-energy white E (X = Y = Z) has equal R, G, B
    e = color.xyz_to_cie_rgb(np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(e, e.mean(), rtol=1e-3)


# --- vertex colours given as CIE XYZ -------------------------------------------------------

#: IEC 61966-2-1's linear sRGB → XYZ matrix as the standard prints it (4 decimals): its
#: columns are the XYZ of the unit red, green and blue primaries.
IEC_RGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805],
                           [0.2126, 0.7152, 0.0722],
                           [0.0193, 0.1192, 0.9505]])


def test_xyz_vertex_colours_d65_white_is_rgb_white():
    # D65 at Y = 1, xy = (0.3127, 0.3290): X = x/y = 0.950456, Z = (1 − x − y)/y = 1.089058.
    # (0.95047, 1, 1.08883), the CIE's tabulated white, differs from it by ≤ 2.3e-4 in Z, so
    # RGB = M⁻¹·XYZ is (1, 1, 1) to within |M⁻¹|·2.3e-4 ≈ 2.5e-4; alpha as it is
    out = color.vertex_colors_linear(np.array([[0.95047, 1.0, 1.08883, 0.25]]), "cie-xyz")
    np.testing.assert_allclose(out, [[1.0, 1.0, 1.0, 0.25]], atol=3e-4)
    exact = color.vertex_colors_linear(np.array([[0.3127 / 0.329, 1.0, 0.3583 / 0.329, 1.0]]),
                                       "cie-xyz")
    np.testing.assert_allclose(exact, [[1.0, 1.0, 1.0, 1.0]], atol=1e-12)


def test_xyz_vertex_colours_of_the_primaries_are_pure_rgb():
    # the columns of IEC 61966-2-1's matrix (rounded to 4 decimals: |M⁻¹|·5e-5·3 < 1e-3)
    rgba = np.concatenate([IEC_RGB_TO_XYZ.T, np.full((3, 1), 0.5)], axis=1)
    out = color.vertex_colors_linear(rgba, "cie-xyz")
    np.testing.assert_allclose(out[:, :3], np.eye(3), atol=1e-3)
    np.testing.assert_array_equal(out[:, 3], 0.5)


def test_xyz_vertex_colours_against_colour_science():
    # colour-science's XYZ_to_RGB into sRGB, the D65 white, no chromatic adaptation, no
    # transfer function, with the matrix derived from the primaries (as the reference does)
    srgb = colour.RGB_COLOURSPACES["sRGB"].copy()
    srgb.use_derived_transformation_matrices(True)
    xyz = np.random.default_rng(7).uniform(0.0, 1.2, (200, 4))
    expected = colour.XYZ_to_RGB(xyz[:, :3], srgb, illuminant=srgb.whitepoint,
                                 chromatic_adaptation_transform=None,
                                 apply_cctf_encoding=False)
    out = color.vertex_colors_linear(xyz, "cie-xyz")
    np.testing.assert_allclose(out[:, :3], expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out[:, 3], xyz[:, 3])


def test_linear_srgb_vertex_colours_are_kept_and_unknown_spaces_refused():
    rgba = np.array([[0.2, 0.4, 0.6, 0.8]])
    np.testing.assert_array_equal(color.vertex_colors_linear(rgba, "linear-srgb"), rgba)
    with pytest.raises(ValueError, match=r"color_space 'lab'.*linear-srgb or cie-xyz"):
        color.vertex_colors_linear(rgba, "lab")
