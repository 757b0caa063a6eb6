"""The statistical test for stochastic targets (renderconf.judge.statistical) against closed forms:
the pixel integrals of shapes whose covered areas are known, the midpoint rule's exactness
for linear colour, and the test's false-alarm rate and power on noise drawn from known
distributions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from casebuild import make_case, win_mesh

from renderconf.expectation import expected_frame
from renderconf.expectation import statistical as expectation
from renderconf.judge import statistical
from renderconf.judge.validation import validate_frame
from renderconf.model.capabilities import Capabilities
from renderconf.model.features import FEATURES
from renderconf.model.frame import Frame
from renderconf.model.precision import GL
from renderconf.running import runner

W, H = 16, 8
COLOUR = (0.8, 0.6, 0.4, 1.0)
CLEAR = (0.1, 0.2, 0.3, 1.0)


def half_pixel_edge_case():
    """A rectangle over window x ∈ [0, 10.5], the whole height: column 10 is half covered."""
    quad = [(0, 0), (10.5, 0), (10.5, H), (0, 0), (10.5, H), (0, H)]
    return make_case(win_mesh(quad, W, H, color=COLOUR), width=W, height=H,
                     output={"clear_color": list(CLEAR)}, checks=("coverage", "color"))


def test_a_half_covered_pixel_expects_half_of_each_colour() -> None:
    """Pixel integral = covered area × colour + the rest × clear colour: 1 left of the
    edge, ½ in column 10 (the 8 sub-samples per row at 10 + (k + ½)/8, four of them left of
    10.5), 0 right of it."""
    exp = expectation.expectation(half_pixel_edge_case(), s=8)
    c, k = np.array(COLOUR[:3]), np.array(CLEAR[:3])
    np.testing.assert_allclose(exp.mean[:, :10], np.broadcast_to(c, (H, 10, 3)), atol=1e-6)
    np.testing.assert_allclose(exp.mean[:, 10], np.broadcast_to((c + k) / 2, (H, 3)),
                               atol=1e-6)
    np.testing.assert_allclose(exp.mean[:, 11:], np.broadcast_to(k, (H, 5, 3)), atol=1e-6)
    assert exp.edge[:, 10].all() and not exp.edge[:, 11:].any() and not exp.edge[:, :3].any()
    # the edge's allowance: the jump over s, plus the arithmetic floor
    np.testing.assert_allclose(exp.allowance[0, 10], np.abs(c - k) / 8 + expectation.FLOOR_ABS
                               + expectation.FLOOR_REL * (c + k) / 2, rtol=1e-6)


def test_the_pixel_integral_of_a_linear_colour_is_its_centre_value() -> None:
    """Vertex colours linear across the screen (w = 1): the mean over a pixel of a linear
    function is its value at the centre, which the reference's ordinary frame gives."""
    full = [(0, 0), (W, 0), (W, H), (0, 0), (W, H), (0, H)]
    colours = [(x / W, y / H, 0.5, 1.0) for x, y in full]
    case = make_case(win_mesh(full, W, H, colors=colours), width=W, height=H,
                     checks=("color",))
    exp = expectation.expectation(case, s=8)
    centre = expected_frame(case, GL, "strict", tolerances=False).color[..., :3]
    np.testing.assert_allclose(exp.mean, centre, atol=1e-6)


def test_pixel_sized_content_cannot_be_supersampled() -> None:
    line = win_mesh([(1, 1), (7, 5)], 8, 8, color=COLOUR, primitive="lines")
    with pytest.raises(ValueError, match="lines"):
        expectation.supersampled_case(make_case(line), 8)


def flat_expectation(value: float = 0.3, allowance: float = 1e-5, h: int = 32,
                     w: int = 32) -> expectation.Expectation:
    return expectation.Expectation(np.full((h, w, 3), value), np.full((h, w, 3), allowance),
                                  np.zeros((h, w), bool), 8)


@pytest.mark.parametrize("tests", [1, 12, 3 * 64 * 64, 3 * 256 * 256])
def test_the_critical_value_is_the_students_t_quantile(tests: int) -> None:
    """P(|T| > t) = α / tests, against closed forms of Student's t: with one degree of
    freedom (Cauchy) F(t) = ½ + atan(t)/π, so for the upper tail q, t = tan(π(½ − q)) =
    1 / tan(πq); with two, F(t) = ½ + t / (2√(2 + t²)), so t = (1 − 2q) / √(2q(1 − q)) (both
    written so that no 1 − q rounds away the tail); and against SciPy's own distribution
    for more degrees of freedom."""
    from scipy import stats

    q = statistical.ALPHA / tests / 2.0
    assert statistical.critical_value(1, tests) == pytest.approx(1.0 / np.tan(np.pi * q),
                                                                 rel=1e-9)
    assert statistical.critical_value(2, tests) == pytest.approx(
        (1.0 - 2.0 * q) / np.sqrt(2.0 * q * (1.0 - q)), rel=1e-9)
    for dof in (3, 15, 63):
        assert statistical.critical_value(dof, tests) == pytest.approx(
            float(stats.t.isf(q, dof)), rel=1e-12)


def test_a_correct_noisy_renderer_fails_at_most_alpha_of_the_time() -> None:
    """Renders drawn from N(μ, σ²) with μ the expectation: Bonferroni bounds the chance of
    any rejection by α = 0.001, so 400 images (3072 pixel-channels each) give about 0.4
    false alarms; 4 or more would happen with probability below 10⁻³ (Poisson, mean 0.4)."""
    rng = np.random.default_rng(11)
    exp = flat_expectation()
    alarms = 0
    for _ in range(400):
        samples = rng.normal(0.3, 0.05, size=(16, 32, 32, 3))
        metrics, _ = statistical.test(samples, exp)
        alarms += metrics["rejected"] > 0
    assert alarms <= 3


def test_one_biased_pixel_is_found_and_named() -> None:
    """The same noise with one pixel's mean moved by 12 standard errors (σ/√K): beyond the
    critical t (≈ 8.6 for 15 degrees of freedom and 3072 tests), so it is rejected, alone."""
    rng = np.random.default_rng(12)
    samples = rng.normal(0.3, 0.05, size=(16, 32, 32, 3))
    samples[:, 20, 7, 1] += 12 * 0.05 / 4
    metrics, t_map = statistical.test(samples, flat_expectation())
    assert 8 < metrics["critical_t"] < 9.5
    assert metrics["rejected"] == 1 and metrics["examples"] == [[7, 20]]
    worst = metrics["worst"]
    assert (worst["x"], worst["y"], worst["channel"]) == (7, 20, "G")
    assert t_map[20, 7] > metrics["critical_t"] > t_map[0, 0]


def test_without_noise_only_the_allowance_counts() -> None:
    """Identical renders (se = 0): within the allowance passes, beyond it is rejected with
    no t to show."""
    exp = flat_expectation(allowance=1e-3)
    samples = np.full((4, 32, 32, 3), 0.3 + 0.9e-3)
    assert statistical.test(samples, exp)[0]["rejected"] == 0
    samples[:, 3, 5, 0] = 0.3 + 1.1e-3
    metrics, _ = statistical.test(samples, exp)
    assert metrics["rejected"] == 1 and metrics["worst"]["t"] is None
    assert (metrics["worst"]["x"], metrics["worst"]["y"]) == (5, 3)


@pytest.mark.parametrize(("samples", "expected"), [
    (np.zeros((1, 8, 8, 3), np.float32), "at least 2"),
    (np.zeros((4, 8, 7, 3), np.float32), "expected K×8×8×3"),
    (np.zeros((8, 8, 3), np.float32), "K×H×W×3"),
    (np.full((4, 8, 8, 3), np.nan, np.float32), "finite"),
])
def test_bad_samples_are_an_error_naming_them(samples: np.ndarray, expected: str) -> None:
    case = make_case(win_mesh([(0, 0), (8, 0), (0, 8)], 8, 8, color=COLOUR))
    frame = Frame(color=np.zeros((8, 8, 4), np.float32), samples=samples)
    problem = validate_frame(frame, case)
    assert problem is not None and problem.startswith("samples") and expected in problem


STATISTICAL = Capabilities(features=frozenset(FEATURES), stochastic=True,
                           judged_as="statistical")


def test_the_judge_tests_samples_and_fails_a_target_without_them() -> None:
    """Through the runner's judge: renders scattered around the true pixel integrals pass;
    the same frame without its renders fails, saying why; 2 % darker renders fail
    (0.012 against a standard error of 0.0025: beyond the critical t wherever the noise
    drawn does not hide it)."""
    case = half_pixel_edge_case()
    exp = expectation.expectation(case)
    rng = np.random.default_rng(13)
    samples = (exp.mean + rng.normal(0.0, 0.01, size=(16, H, W, 3))).astype(np.float32)
    colour = np.concatenate([samples.mean(axis=0), np.ones((H, W, 1), np.float32)], axis=-1)
    refs = runner.ReferenceCache()
    v = runner.judged(case, Frame(color=colour, samples=samples), STATISTICAL, refs)
    assert v.verdict == "pass", v.reason
    assert [c.name for c in v.checks] == ["statistical.rejected"]
    v = runner.judged(case, Frame(color=colour), STATISTICAL, refs)
    assert v.verdict == "fail" and "no independent renders" in v.reason
    darker = dataclasses.replace(Frame(color=colour), samples=samples * 0.98)
    v = runner.judged(case, darker, STATISTICAL, refs)
    assert v.verdict == "fail" and v.reason.startswith("statistical:")
    assert "pixels of 16" in v.reason


def test_the_reference_cache_keeps_the_expectation() -> None:
    """The runner's cache makes the 8× expectation once per case (a second judging of the
    case reuses it), and it is the expectation made directly."""
    case = half_pixel_edge_case()
    refs = runner.ReferenceCache()
    first = refs.statistical(case)
    assert refs.statistical(case) is first and len(refs) == 1
    direct = expectation.expectation(case)
    np.testing.assert_array_equal(first.mean, direct.mean)
    np.testing.assert_array_equal(first.allowance, direct.allowance)
    other = half_pixel_edge_case().model_copy(update={"output": half_pixel_edge_case(
        ).output.model_copy(update={"clear_color": (0.0, 0.0, 0.0, 1.0)})})
    assert refs.statistical(other) is not first and len(refs) == 2
