"""Comparison metrics against independent references: Sharma, Wu & Dalal's CIEDE2000 test
pairs and a second, plain-Python CIEDE2000; SSIM's closed form on constant images; FLIP's
extremes; coverage and value counts on hand-made frames; frame validation; the tie-rule
suggestion on a library case rendered with another rule."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from casebuild import make_case, mesh

from renderconf.expectation import expected_frame
from renderconf.expectation.tie_rules import tie_rule_frames
from renderconf.judge import compare as C
from renderconf.judge.validation import validate_frame
from renderconf.model.case import Case, load_case
from renderconf.model.frame import MAY, MUST, MUST_NOT, Frame, ReferenceFrame
from renderconf.model.precision import GL, Precision
from renderconf.reference_impl import color as rcolor

ROOT = Path(__file__).resolve().parents[1]

# --------------------------------------------------------------------------------------
# An independent CIEDE2000 and sRGB → L*a*b*, written from the published formulas
# --------------------------------------------------------------------------------------


def ciede2000(lab1: tuple[float, float, float], lab2: tuple[float, float, float]) -> float:
    """CIEDE2000 in plain Python, after Sharma, Wu & Dalal (2005), equations (1)–(22)."""
    L1, a1, b1 = lab1
    L2, a2, b2 = lab2
    c1, c2 = math.hypot(a1, b1), math.hypot(a2, b2)
    cbar = (c1 + c2) / 2
    g = 0.5 * (1 - math.sqrt(cbar**7 / (cbar**7 + 25.0**7)))
    a1p, a2p = (1 + g) * a1, (1 + g) * a2
    c1p, c2p = math.hypot(a1p, b1), math.hypot(a2p, b2)

    def hue(b: float, ap: float) -> float:
        return 0.0 if b == 0 and ap == 0 else math.degrees(math.atan2(b, ap)) % 360

    h1p, h2p = hue(b1, a1p), hue(b2, a2p)
    dLp = L2 - L1
    dCp = c2p - c1p
    if c1p * c2p == 0:
        dhp = 0.0
    elif abs(h2p - h1p) <= 180:
        dhp = h2p - h1p
    elif h2p - h1p > 180:
        dhp = h2p - h1p - 360
    else:
        dhp = h2p - h1p + 360
    dHp = 2 * math.sqrt(c1p * c2p) * math.sin(math.radians(dhp / 2))
    Lbar = (L1 + L2) / 2
    cbarp = (c1p + c2p) / 2
    if c1p * c2p == 0:
        hbarp = h1p + h2p
    elif abs(h1p - h2p) <= 180:
        hbarp = (h1p + h2p) / 2
    elif h1p + h2p < 360:
        hbarp = (h1p + h2p + 360) / 2
    else:
        hbarp = (h1p + h2p - 360) / 2
    t = (1 - 0.17 * math.cos(math.radians(hbarp - 30)) + 0.24 * math.cos(math.radians(2 * hbarp))
         + 0.32 * math.cos(math.radians(3 * hbarp + 6))
         - 0.20 * math.cos(math.radians(4 * hbarp - 63)))
    dtheta = 30 * math.exp(-(((hbarp - 275) / 25) ** 2))
    rc = 2 * math.sqrt(cbarp**7 / (cbarp**7 + 25.0**7))
    sl = 1 + 0.015 * (Lbar - 50) ** 2 / math.sqrt(20 + (Lbar - 50) ** 2)
    sc = 1 + 0.045 * cbarp
    sh = 1 + 0.015 * cbarp * t
    rt = -math.sin(math.radians(2 * dtheta)) * rc
    return math.sqrt((dLp / sl) ** 2 + (dCp / sc) ** 2 + (dHp / sh) ** 2
                     + rt * (dCp / sc) * (dHp / sh))


#: IEC 61966-2-1:1999, linear sRGB → XYZ (D65), as the standard prints it.
IEC_SRGB_TO_XYZ = ((0.4124, 0.3576, 0.1805), (0.2126, 0.7152, 0.0722), (0.0193, 0.1192, 0.9505))


def srgb8_to_lab(rgb: tuple[float, float, float]) -> tuple[float, float, float]:
    """sRGB-encoded (0–1) → CIE L*a*b* (D65), every step written out (CIE 15:2004)."""
    lin = [v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4 for v in rgb]
    X, Y, Z = (sum(m * c for m, c in zip(row, lin, strict=True)) for row in IEC_SRGB_TO_XYZ)
    x, y = 0.3127, 0.3290
    Xn, Yn, Zn = x / y, 1.0, (1 - x - y) / y
    d = 6 / 29

    def f(t: float) -> float:
        return t ** (1 / 3) if t > d**3 else t / (3 * d * d) + 4 / 29

    fx, fy, fz = f(X / Xn), f(Y / Yn), f(Z / Zn)
    return 116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)


#: Sharma, Wu & Dalal (2005), Table 1: pairs of L*a*b* colours and their CIEDE2000.
SHARMA = [
    ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
    ((50.0, 3.1571, -77.2803), (50.0, 0.0, -82.7485), 2.8615),
    ((50.0, 2.8361, -74.0200), (50.0, 0.0, -82.7485), 3.4412),
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
    ((50.0, 2.5, 0.0), (61.0, -5.0, 29.0), 22.8977),
    ((50.0, 2.5, 0.0), (56.0, -27.0, -3.0), 31.9030),
    ((50.0, 2.5, 0.0), (58.0, 24.0, 15.0), 19.4535),
    ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
    ((22.7233, 20.0904, -46.6940), (23.0331, 14.9730, -42.5619), 2.0373),
]


@pytest.mark.parametrize(("lab1", "lab2", "expected"), SHARMA)
def test_delta_e2000_sharma_pairs(lab1: tuple[float, float, float],
                                  lab2: tuple[float, float, float], expected: float) -> None:
    assert float(C.delta_e2000(np.array(lab1), np.array(lab2))) == pytest.approx(expected,
                                                                                  abs=1e-4)
    # the oracle used below reproduces the published table too
    assert ciede2000(lab1, lab2) == pytest.approx(expected, abs=1e-4)
    assert ciede2000(lab2, lab1) == pytest.approx(expected, abs=1e-4)


@pytest.mark.parametrize(("rgb", "lab"), [
    ((1.0, 1.0, 1.0), (100.0, 0.0, 0.0)),
    ((1.0, 0.0, 0.0), (53.24, 80.09, 67.20)),
    ((0.0, 0.0, 1.0), (32.30, 79.19, -107.86)),
    ((0.5, 0.5, 0.5), (53.39, 0.0, 0.0)),
])
def test_srgb_to_lab_known_values(rgb: tuple[float, float, float],
                                  lab: tuple[float, float, float]) -> None:
    got = C.stored_to_lab(np.array([[rgb]]), "srgb")[0, 0]
    # the widely quoted values use a white point rounded differently: agree to 0.05
    np.testing.assert_allclose(got, lab, atol=0.05)
    np.testing.assert_allclose(got, srgb8_to_lab(rgb), atol=1e-6)


def constant(rgb: tuple[float, ...], h: int = 16, w: int = 16) -> np.ndarray:
    return np.broadcast_to(np.asarray(rgb, dtype=np.float64), (h, w, len(rgb))).copy()


@pytest.mark.parametrize(("a", "b"), [
    ((0.5, 0.5, 0.5), (0.52, 0.5, 0.48)),
    ((0.9, 0.1, 0.2), (0.8, 0.15, 0.25)),
    ((0.2, 0.4, 0.9), (0.25, 0.4, 0.7)),
    ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
])
def test_delta_e_pipeline_matches_hand_computation(a: tuple[float, float, float],
                                                   b: tuple[float, float, float]) -> None:
    """Encoded sRGB → linear → XYZ → Lab → ΔE2000, against every step done by hand."""
    expected = ciede2000(srgb8_to_lab(a), srgb8_to_lab(b))
    cmp = C.compare_images(constant(a), constant(b), "srgb")
    assert cmp.metrics["deltae"]["mean"] == pytest.approx(expected, abs=1e-3)
    assert cmp.metrics["deltae"]["max"] == pytest.approx(expected, abs=1e-3)
    np.testing.assert_allclose(cmp.maps["deltae"], expected, atol=1e-3)


def test_lab_conversion_equals_colour_science_rgb_to_xyz() -> None:
    """The spelled-out matrix product is colour.RGB_to_XYZ without adaptation."""
    colour = C.transfer.colour_science()
    rng = np.random.default_rng(3)
    lin = rng.random((5, 7, 3)) * 1.2
    cs = colour.RGB_COLOURSPACES["sRGB"]
    xyz = colour.RGB_to_XYZ(lin, cs, apply_cctf_decoding=False)
    np.testing.assert_allclose(C.linear_to_lab(lin), colour.XYZ_to_Lab(xyz, cs.whitepoint),
                               atol=1e-10)


def test_display_conversion_shortcut_for_srgb() -> None:
    rng = np.random.default_rng(4)
    stored = rng.random((6, 5, 4)) * 1.4 - 0.2
    slow = rcolor.srgb_encode(np.clip(C.to_linear(stored, "srgb"), 0.0, 1.0))
    np.testing.assert_allclose(C.to_display(stored, "srgb"), slow, atol=1e-12)
    lin = C.to_display(stored, "linear")
    np.testing.assert_allclose(
        lin, rcolor.srgb_encode(np.clip(stored[..., :3], 0.0, 1.0)), atol=1e-12)


def test_numpy_print_options_survive_the_colour_import() -> None:
    """In a fresh process: other tests import colour themselves."""
    code = ("import numpy as np; before = np.get_printoptions(); "
            "from renderconf.model import encoding; encoding.colour_science(); "
            "assert np.get_printoptions() == before, np.get_printoptions(); "
            "import colour; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={k: v for k, v in os.environ.items()
                                           if not k.startswith("COLOUR_SCIENCE")})
    assert out.returncode == 0, out.stderr
    assert "ok" in out.stdout
    assert "warn" not in out.stderr.lower()


def test_delta_e_respects_the_encoding() -> None:
    """The same colour stored linear and sRGB-encoded is the same colour."""
    lin = constant((0.5, 0.2, 0.05))
    enc = constant(tuple(rcolor.srgb_encode(np.array([0.5, 0.2, 0.05]))))
    a = C.stored_to_lab(lin, "linear")
    b = C.stored_to_lab(enc, "srgb")
    np.testing.assert_allclose(a, b, atol=1e-9)
    g = C.stored_to_lab(constant(tuple(np.array([0.5, 0.2, 0.05]) ** (1 / 2.2))), "gamma")
    np.testing.assert_allclose(a, g, atol=1e-9)
    # and linear values read as sRGB are darker: a real difference
    assert C.compare_images(lin, enc, "linear").metrics["deltae"]["mean"] > 10


def test_identical_images_give_perfect_scores() -> None:
    rng = np.random.default_rng(1)
    img = rng.random((24, 20, 3))
    m = C.compare_images(img, img, "srgb").metrics
    assert m["deltae"] == {"mean": 0.0, "p95": 0.0, "max": 0.0, "max_at": [0, 0]}
    assert m["ssim"]["mean"] == pytest.approx(1.0, abs=1e-6)
    assert m["flip"]["mean"] == 0.0
    assert m["flip"]["p99"] == 0.0
    assert m["value"]["max_abs_error"] == 0.0


# --------------------------------------------------------------------------------------
# SSIM
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize(("a", "b"), [(0.2, 0.3), (0.5, 0.9), (0.05, 0.0), (0.7, 0.7)])
def test_ssim_of_constant_images_closed_form(a: float, b: float) -> None:
    """Constant images: the variances and the covariance vanish, so SSIM per window is
    (2ab + C1)/(a² + b² + C1) with C1 = (0.01·L)², L = 1."""
    c1 = 0.01**2
    expected = (2 * a * b + c1) / (a * a + b * b + c1)
    m = C.compare_images(constant((a, a, a)), constant((b, b, b)), "srgb")
    # (SSIM is computed in float32)
    assert m.metrics["ssim"]["mean"] == pytest.approx(expected, abs=1e-6)
    np.testing.assert_allclose(m.maps["ssim"], expected, atol=1e-6)


@pytest.mark.parametrize(("h", "w", "win"), [(5, 9, 5), (4, 6, 3), (3, 3, 3), (2, 8, None),
                                             (1, 1, None), (7, 7, 7)])
def test_ssim_on_small_images(h: int, w: int, win: int | None) -> None:
    a = constant((0.2, 0.3, 0.4), h, w)
    b = constant((0.25, 0.3, 0.4), h, w)
    cmp = C.compare_images(a, b, "srgb")
    s = cmp.metrics["ssim"]
    assert s["win_size"] == win
    if win is None:
        assert s["mean"] is None and "ssim" not in cmp.maps
    else:
        assert 0 < s["mean"] < 1
        assert cmp.maps["ssim"].shape == (h, w)
    assert cmp.metrics["flip"]["mean"] is not None
    json.dumps(cmp.metrics, allow_nan=False)


# --------------------------------------------------------------------------------------
# FLIP
# --------------------------------------------------------------------------------------

def test_flip_black_versus_white_is_large() -> None:
    m = C.compare_images(constant((0.0, 0.0, 0.0)), constant((1.0, 1.0, 1.0)), "srgb")
    assert m.metrics["flip"]["mean"] > 0.9
    assert m.maps["flip"].shape == (16, 16)
    small = C.compare_images(constant((0.5, 0.5, 0.5)), constant((0.51, 0.5, 0.5)), "srgb")
    assert 0 < small.metrics["flip"]["mean"] < 0.05


def test_flip_refuses_bad_input_instead_of_exiting() -> None:
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        C.flip(constant((0.0, 0.0, 2.0)), constant((0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="H×W×3"):
        C.flip(constant((0.0, 0.0, 0.0, 1.0)), constant((0.0, 0.0, 0.0, 1.0)))


def test_perceptual_metrics_clip_to_display_range() -> None:
    """HDR values beyond 1 are what a display shows as 1: no difference at all."""
    a = constant((1.0, 1.0, 1.0))
    b = constant((3.0, 1.5, 1.0))
    m = C.compare_images(a, b, "linear").metrics
    assert m["flip"]["mean"] == 0.0
    assert m["ssim"]["mean"] == pytest.approx(1.0)
    assert m["value"]["max_abs_error"] == pytest.approx(2.0)


def test_compare_images_refuses_mismatched_sizes_and_nan() -> None:
    with pytest.raises(ValueError, match="size"):
        C.compare_images(constant((0, 0, 0), 4, 4), constant((0, 0, 0), 4, 5))
    bad = constant((0.0, 0.0, 0.0), 4, 4)
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"NaN.*\(3, 2\)"):
        C.compare_images(bad, constant((0, 0, 0), 4, 4))


# --------------------------------------------------------------------------------------
# Coverage and values on hand-made frames
# --------------------------------------------------------------------------------------

W, H = 6, 4
CLEAR = (0.1, 0.2, 0.3, 1.0)
FILL = (0.8, 0.5, 0.25, 1.0)


def hand_case(checks: tuple[str, ...] = ("coverage", "color"), **output: object) -> Case:
    return make_case(mesh([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1]], color=(1, 1, 1, 1)),
                     width=W, height=H, checks=checks,
                     output={"clear_color": list(CLEAR), **output})


def hand_reference() -> ReferenceFrame:
    """Columns 0–1 must-not, 2 may, 3–5 must (row 0 at the top); the interval is ±0.01
    around the colour, values unchecked at the may column."""
    classes = np.full((H, W), MUST, dtype=np.uint8)
    classes[:, :2] = MUST_NOT
    classes[:, 2] = MAY
    color = np.empty((H, W, 4), dtype=np.float32)
    color[:] = FILL
    color[classes == MUST_NOT] = CLEAR
    color[classes == MAY] = CLEAR
    depth = np.where(classes == MUST, 0.5, 1.0).astype(np.float32)
    return ReferenceFrame(color=color, encoding="linear", depth=depth, coverage=classes,
                          lo=color - 0.01, hi=color + 0.01, value_mask=classes != MAY,
                          depth_lo=depth - 0.001, depth_hi=depth + 0.001)


def test_correct_frame_has_no_errors() -> None:
    ref = hand_reference()
    test = Frame(color=ref.color.copy(), depth=ref.depth.copy())
    cmp = C.compare(ref, test, hand_case())
    cov = cmp.metrics["coverage"]
    assert (cov["must"], cov["may"], cov["must_not"]) == (12, 4, 8)
    assert cov["missed_must"] == cov["extra_must_not"] == cov["may_filled"] == 0
    assert cov["may_empty"] == 4
    assert cmp.metrics["value"]["outside"] == 0
    assert cmp.metrics["depth"]["outside"] == 0
    assert not cmp.maps["value_errors"].any()
    assert set(np.unique(cmp.maps["coverage_errors"])) == {C.COVERAGE_OK, C.COVERAGE_MAY_EMPTY}
    json.dumps(cmp.metrics, allow_nan=False)


def test_coverage_counts_and_positions() -> None:
    ref = hand_reference()
    c = ref.color.copy()
    c[1, 4] = CLEAR  # missed must at x=4, y=1
    c[3, 5] = CLEAR  # missed must at x=5, y=3
    c[2, 0] = FILL  # extra must-not at x=0, y=2
    c[0, 2] = FILL  # may filled at x=2, y=0
    # a difference of less than half an 8-bit step is no coverage
    c[3, 1, 0] = CLEAR[0] + 0.4 / 255
    cmp = C.compare(ref, Frame(color=c), hand_case())
    cov = cmp.metrics["coverage"]
    assert cov["missed_must"] == 2
    assert cov["examples"]["missed_must"] == [[4, 1], [5, 3]]
    assert cov["extra_must_not"] == 1
    assert cov["examples"]["extra_must_not"] == [[0, 2]]
    assert cov["may_filled"] == 1 and cov["may_empty"] == 3
    assert cov["examples"]["may_filled"] == [[2, 0]]
    m = cmp.maps["coverage_errors"]
    assert m.dtype == np.uint8
    assert m[1, 4] == m[3, 5] == C.COVERAGE_MISSED_MUST
    assert m[2, 0] == C.COVERAGE_EXTRA_MUST_NOT
    assert m[0, 2] == C.COVERAGE_MAY_FILLED
    assert m[1, 2] == C.COVERAGE_MAY_EMPTY
    assert m[3, 1] == C.COVERAGE_OK
    assert cmp.metrics["depth"] is None  # the target gave no depth


def test_must_pixels_drawn_in_the_clear_colour_are_hidden_not_missed() -> None:
    """A surface drawn in the background colour cannot show whether it was drawn."""
    ref = hand_reference()
    ref.color[0, 3] = CLEAR  # the reference draws this must pixel in the clear colour
    c = ref.color.copy()
    c[1, 4] = CLEAR  # a visible must pixel really missed
    cov = C.compare(ref, Frame(color=c), hand_case()).metrics["coverage"]
    assert cov["must_hidden"] == 1
    assert cov["missed_must"] == 1
    assert cov["examples"]["missed_must"] == [[4, 1]]


def test_coverage_uses_the_stored_clear_colour() -> None:
    """sRGB unorm8 output: the clear colour is encoded and quantised before comparing."""
    case = hand_case(encoding="srgb", format="unorm8")
    stored = C.clear_stored(case)
    expected = np.floor(255 * rcolor.srgb_encode(np.array(CLEAR[:3])) + 0.5) / 255
    np.testing.assert_allclose(stored[:3], expected)
    frame = Frame(color=np.broadcast_to(stored, (H, W, 4)).astype(np.float32), encoding="srgb")
    assert not C.covered(frame, case).any()


def test_value_counts_errors_and_worst_pixel() -> None:
    ref = hand_reference()
    c = ref.color.copy()
    c[2, 3, 1] = FILL[1] + 0.03  # G 0.02 above hi at x=3, y=2
    c[0, 5, 3] = 0.95  # alpha 0.04 below lo at x=5, y=0
    c[1, 2, 0] = 0.9  # the may column is not value-checked
    c[3, 4, 2] = FILL[2] + 0.005  # inside the interval
    cmp = C.compare(ref, Frame(color=c), hand_case())
    v = cmp.metrics["value"]
    assert v["checked"] == 20
    assert v["outside"] == 2
    assert v["outside_fraction"] == pytest.approx(2 / 20)
    assert v["max_excess"] == pytest.approx(0.04, abs=1e-6)
    assert v["worst"]["x"] == 5 and v["worst"]["y"] == 0 and v["worst"]["channel"] == "A"
    assert v["examples"][0]["x"] == 5 and v["examples"][0]["y"] == 0
    assert v["examples"][1] == pytest.approx(
        {"x": 3, "y": 2, "channel": "G", "value": 0.53, "lo": 0.49, "hi": 0.51,
         "excess": 0.02}, abs=1e-6)
    assert v["max_abs_error"] == pytest.approx(0.05, abs=1e-6)
    assert v["mean_abs_error"] == pytest.approx((0.03 + 0.05 + 0.005) / 80, abs=1e-6)
    # linear output: the linear errors equal the encoded ones
    assert v["max_abs_error_linear"] == pytest.approx(v["max_abs_error"])
    ve = cmp.maps["value_errors"]
    assert ve.dtype == bool and ve.sum() == 2 and ve[2, 3] and ve[0, 5]
    assert cmp.maps["diff"].shape == (H, W, 3)
    assert cmp.maps["diff"][2, 3, 1] == pytest.approx(0.03, abs=1e-6)


def test_value_errors_in_linear_light_for_srgb() -> None:
    case = hand_case(encoding="srgb")
    ref = hand_reference()
    ref.encoding = "srgb"
    c = ref.color.copy()
    c[2, 4, 0] = 0.9
    v = C.compare(ref, Frame(color=c, encoding="srgb"), case).metrics["value"]
    lin = rcolor.srgb_decode(np.array([0.9, 0.8]))
    assert v["max_abs_error"] == pytest.approx(0.1, abs=1e-6)
    assert v["max_abs_error_linear"] == pytest.approx(lin[0] - lin[1], abs=1e-6)


def test_depth_outside_interval() -> None:
    ref = hand_reference()
    d = ref.depth.copy()
    d[1, 3] = 0.51
    d[0, 0] = 0.9995  # inside [0.999, 1.001]
    cmp = C.compare(ref, Frame(color=ref.color.copy(), depth=d), hand_case())
    dm = cmp.metrics["depth"]
    assert dm["outside"] == 1
    assert dm["worst"] == pytest.approx({"x": 3, "y": 1, "value": 0.51, "lo": 0.499,
                                         "hi": 0.501, "excess": 0.009}, abs=1e-6)
    assert dm["max_abs_error"] == pytest.approx(0.01, abs=1e-6)
    assert cmp.maps["depth_errors"][1, 3]


# --------------------------------------------------------------------------------------
# validate_frame
# --------------------------------------------------------------------------------------

def test_validate_frame() -> None:
    case = hand_case()
    good = np.zeros((H, W, 4), dtype=np.float32)
    assert validate_frame(Frame(color=good), case) is None
    assert "wrong size" in validate_frame(Frame(color=np.zeros((H + 1, W, 4))), case)
    assert "6×4" in validate_frame(Frame(color=np.zeros((W, H, 4))), case)
    three = validate_frame(Frame(color=np.zeros((H, W, 3), dtype=np.float32)), case)
    assert "4 channels" in three and "got 3" in three
    assert "uint8" in validate_frame(Frame(color=np.zeros((H, W, 4), np.uint8)), case)
    assert "encoding" in validate_frame(Frame(color=good, encoding="srgb"), case)
    nan = good.copy()
    nan[1, 5, 2] = np.nan
    nan[3, 0, 0] = np.nan
    msg = validate_frame(Frame(color=nan), case)
    assert "2 NaN" in msg and "(5, 1) channel B" in msg
    inf = good.copy()
    inf[2, 1, 3] = -np.inf
    msg = validate_frame(Frame(color=inf), case)
    assert "1 Inf" in msg and "(1, 2) channel A" in msg
    both = nan.copy()
    both[0, 4, 0] = np.inf
    msg = validate_frame(Frame(color=both), case)
    assert "2 NaN and 1 Inf" in msg and "(4, 0)" in msg
    bad_depth = np.zeros((H, W), dtype=np.float32)
    bad_depth[3, 2] = np.nan
    assert "depth" in validate_frame(Frame(color=good, depth=bad_depth), case)
    assert "depth" in validate_frame(Frame(color=good, depth=np.zeros((W, H))), case)
    with pytest.raises(ValueError, match="NaN"):
        C.compare(hand_reference(), Frame(color=nan), case)


# --------------------------------------------------------------------------------------
# Library cases and the tie-rule suggestion
# --------------------------------------------------------------------------------------

def library_case(name: str) -> Case:
    return load_case(ROOT / "cases" / name)


def test_reference_against_itself_on_a_library_case() -> None:
    case = library_case("shading/phong_highlight_sphere.toml")
    ref = expected_frame(case, GL, case.tolerance.profile)
    cmp = C.compare(ref, Frame(color=ref.color.copy(), encoding=ref.encoding,
                               depth=ref.depth.copy()), case)
    assert cmp.metrics["value"]["outside"] == 0
    assert cmp.metrics["deltae"]["max"] == 0.0
    assert cmp.metrics["depth"]["outside"] == 0
    json.dumps(cmp.metrics, allow_nan=False)
    # (coverage is read off the colour: the sphere's unlit black side looks like the clear
    # colour, which is why this case does not check coverage; a coverage case does)
    case = library_case("rasterization/fill_rule_fan.toml")
    ref = expected_frame(case, GL, case.tolerance.profile)
    cov = C.compare(ref, Frame(color=ref.color.copy()), case).metrics["coverage"]
    assert cov["missed_must"] == cov["extra_must_not"] == 0
    assert cov["must"] > 0


@pytest.mark.parametrize("rule", ["left-bottom", "left-top", "right-bottom", "right-top"])
def test_suggest_tie_rule_finds_the_rule_used(rule: str) -> None:
    case = library_case("rasterization/fill_rule_fan.toml")
    alternatives = tie_rule_frames(case, Precision())
    target = alternatives[rule]
    s = C.suggest_tie_rule(case, Frame(color=target.color, encoding=target.encoding),
                           alternatives)
    assert s["best"] == rule
    assert s["agreement"][rule] == 1.0
    assert s["pixels"] > 0
    assert all(a < 1.0 for r, a in s["agreement"].items() if r != rule)


def test_suggest_tie_rule_without_ties() -> None:
    case = library_case("rasterization/fill_rule_shared_diagonal.toml")
    ref = expected_frame(case, GL, case.tolerance.profile, tolerances=False)
    s = C.suggest_tie_rule(case, Frame(color=ref.color, encoding=ref.encoding),
                           tie_rule_frames(case, Precision()))
    assert s["best"] is None and s["pixels"] == 0


def test_perceptual_results_are_reused_but_not_shared_mutably() -> None:
    rng = np.random.default_rng(5)
    a, b = rng.random((12, 10, 4)), rng.random((12, 10, 4))
    m1, maps1 = C.perceptual(a, b, "srgb")
    m1["deltae"]["mean"] = -1.0
    m2, maps2 = C.perceptual(a, b, "srgb")
    assert m2["deltae"]["mean"] > 0
    assert maps2["deltae"] is maps1["deltae"] and not maps2["deltae"].flags.writeable
    m3, _ = C.perceptual(a, b, "linear")  # another encoding is another result
    assert m3["deltae"]["mean"] != m2["deltae"]["mean"]
