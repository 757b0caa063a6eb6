"""What the comparison does not compute again, held to what computing gives.

The perceptual metrics of two images with the same colours are not computed but known
(SSIM 1, ΔE2000 0, FLIP 0 at every pixel): equal, bit for bit, to what scikit-image,
colour-science and flip-evaluator compute on such pairs — library frames and synthetic
ones, every encoding, values outside [0, 1], images too small for SSIM's window — and
never taken for images that differ in one pixel's colour. What is derived from one frame
(its coverage, its colours in linear light) is reused by the frame's content: a run of
comparisons that interleaves frames and references, and changes a frame in place, gives
exactly what each comparison gives from scratch, and the linear error is the sRGB curve's
(IEC 61966-2-1) worked out here."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from renderconf.expectation import expected_frame
from renderconf.judge import compare as C
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.library import find_cases
from renderconf.model.precision import GL

LIBRARY = ("raster.fill_rule.fan", "shade.phong.highlight_sphere", "color.srgb.half_grey",
           "interp.smooth.tilted_gradient")


def _same(a: tuple[dict[str, Any], dict[str, np.ndarray]],
          b: tuple[dict[str, Any], dict[str, np.ndarray]]) -> None:
    """Metrics equal as numbers (==, so 1.0 and 1.0, never approximately) and maps equal
    in shape, type and every value."""
    assert a[0] == b[0]
    assert set(a[1]) == set(b[1])
    for name, m in a[1].items():
        assert m.dtype == b[1][name].dtype and m.shape == b[1][name].shape, name
        assert np.array_equal(m, b[1][name]), name


def _synthetic() -> list[tuple[np.ndarray, str]]:
    rng = np.random.default_rng(16)
    out = []
    for (h, w), encoding in [((64, 64), "srgb"), ((24, 40), "linear"), ((9, 6), "gamma"),
                             ((5, 5), "srgb"), ((2, 3), "linear"), ((1, 1), "srgb")]:
        img = rng.uniform(-0.2, 1.3, (h, w, 4)).astype(np.float32)
        img[: h // 2, : w // 2, :3] = 0.25  # a flat part, where SSIM's variances are 0
        out.append((img, encoding))
    return out


def _library() -> list[tuple[np.ndarray, str]]:
    return [(expected_frame(case, GL, case.tolerance.profile).color, case.output.encoding)
            for case in find_cases(LIBRARY)]


@pytest.mark.parametrize("image,encoding", _synthetic() + _library())
def test_the_metrics_of_identical_colours_are_what_the_libraries_compute(
        image: np.ndarray, encoding: str) -> None:
    other = image.copy()
    other[..., 3] = 1.0 - other[..., 3]  # alpha is ignored: still the same colours
    known = C._identical(image.shape[0], image.shape[1])
    _same(known, C._computed(image, other, encoding))
    _same(known, C._perceptual(image, other, encoding))
    if min(image.shape[:2]) >= C.SSIM_MIN_WIN:
        assert known[0]["ssim"]["mean"] == 1.0 and known[0]["flip"]["max"] == 0.0


@pytest.mark.parametrize("image,encoding", _synthetic()[:3] + _library()[:2])
def test_one_differing_pixel_is_computed(image: np.ndarray, encoding: str) -> None:
    other = image.copy()
    y, x = image.shape[0] - 1, image.shape[1] - 1
    other[y, x, 1] = 0.5 if other[y, x, 1] != 0.5 else 0.75
    got = C._perceptual(image, other, encoding)
    _same(got, C._computed(image, other, encoding))
    assert got[0]["deltae"]["max"] > 0.0 and got[0]["deltae"]["max_at"] == [x, y]


def _from_scratch(ref: ReferenceFrame, test: Frame, case: Case) -> C.Comparison:
    C._DERIVED.clear()
    C._PERCEPTUAL_CACHE.clear()
    return C.compare(ref, test, case)


def _same_comparison(a: C.Comparison, b: C.Comparison) -> None:
    _same((a.metrics, a.maps), (b.metrics, b.maps))


def test_what_is_reused_is_the_frames_own() -> None:
    """Two cases of the same size, a target frame of each and a changed copy, compared
    in an interleaved order (the derived values of every frame in the caches at once),
    and a frame changed in place between two comparisons: each comparison equals the
    same comparison made with empty caches."""
    cases = find_cases(["shade.phong.highlight_sphere", "interp.smooth.tilted_gradient"])
    refs = [expected_frame(c, GL, c.tolerance.profile) for c in cases]
    tests = []
    for case, ref in zip(cases, refs, strict=True):
        shifted = ref.color.copy()
        shifted[:, 1:] = ref.color[:, :-1]
        tests += [(case, ref, Frame(color=ref.color.copy(), encoding=case.output.encoding)),
                  (case, ref, Frame(color=shifted, encoding=case.output.encoding))]
    order = [0, 2, 1, 3, 0, 3, 2, 1, 1, 0]
    C._DERIVED.clear()
    C._PERCEPTUAL_CACHE.clear()
    results = [C.compare(tests[i][1], tests[i][2], tests[i][0]) for i in order]
    for i, got in zip(order, results, strict=True):
        _same_comparison(got, _from_scratch(tests[i][1], tests[i][2], tests[i][0]))
    case, ref, frame = tests[0]
    C.compare(ref, frame, case)
    mask = np.ones(frame.color.shape[:2], bool) if ref.value_mask is None else \
        np.asarray(ref.value_mask, bool)
    y, x = np.argwhere(mask)[int(mask.sum()) // 2]
    frame.color[y, x, :3] = 1.0 - frame.color[y, x, :3] + 0.25  # the same array, changed
    changed = C.compare(ref, frame, case)
    _same_comparison(changed, _from_scratch(ref, frame, case))
    assert changed.metrics["value"]["max_abs_error"] > 0.0


def test_the_linear_error_is_the_srgb_curves() -> None:
    """An sRGB case's frame with one channel of one pixel moved from its reference value
    v to w: the largest linear error is |f(w) − f(v)|, f the sRGB decoding
    (V/12.92 up to 0.04045, ((V + 0.055)/1.055)^2.4 above), also when the same frames
    come again."""
    case = find_cases(["color.srgb.half_grey"])[0]
    assert case.output.encoding == "srgb"
    ref = expected_frame(case, GL, case.tolerance.profile)
    color = ref.color.copy()
    v = float(color[0, 0, 0])
    w = 0.9 if v < 0.5 else 0.1
    color[0, 0, 0] = w

    def f(x: float) -> float:
        return x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4

    expected = abs(f(float(np.float32(w))) - f(v))
    mask = ref.value_mask is None or bool(np.asarray(ref.value_mask)[0, 0])
    assert mask
    for _ in range(2):
        got = C.compare(ref, Frame(color=color, encoding="srgb"), case)
        assert got.metrics["value"]["max_abs_error_linear"] == pytest.approx(expected,
                                                                             rel=1e-12)
