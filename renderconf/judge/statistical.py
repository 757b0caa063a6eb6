"""The per-pixel statistical test for stochastic targets (DESIGN §5).

A Monte-Carlo renderer's pixel is a random variable. With a box pixel filter, its
expectation is the pixel's integral

    I(x, y) = ∫∫_pixel L(u, v) du dv        (u, v in pixel units, the pixel of area 1)

of the radiance L that the reference evaluates at single points. So the test has two parts:

**The expectation.** The reference renders the case at ``s``× the resolution (the same
scene, camera and matrices; the window simply has ``s²`` sample points per pixel, at
``x + (i + ½)/s``, ``y + (j + ½)/s``) in linear light before the output stage
(``hdr = "none"``, float32, linear: the clamp and the encoding are not linear, so the mean
of clamped, encoded renders is not the clamped, encoded mean), and each pixel's ``s × s``
block is averaged: the midpoint rule for ``I``. Its error is bounded by an *allowance*:

- inside a surface (every sub-sample of the pixel in the same coverage class) the midpoint
  rule's error is ``(1/24)(1/s)²·(∂²L/∂u² + ∂²L/∂v²)``: below a thousandth of the change of
  L over a pixel at ``s = 8``, and covered by the arithmetic floor below;
- where an edge crosses the pixel, counting sub-samples gets the covered area wrong by at
  most ``1/s`` (half a sub-sample per row of ``s``, and as much again for the slope of the
  edge within a row), so the allowance is ``(max − min of the sub-samples) / s``;
- and everywhere an arithmetic floor, ``2⁻¹⁶ + 2⁻¹³·|I|``: both sides compute in floating
  point, a renderer typically in float32 (about 2⁻²⁴ per operation, over a few dozen
  operations and a power for the highlight).

**The test.** The target returns ``K`` independent renders (its frame's ``samples``, each
the mean of its own samples per pixel). Per pixel and channel, with ``m`` their mean and
``se = sd/√K`` the standard error of ``m`` (``sd`` the sample standard deviation), the
hypothesis "the expectation lies within the allowance of ``I``" is rejected when

    t = max(|m − I| − allowance, 0) / se  >  t_crit,

``t_crit`` the two-sided Student-t quantile with ``K − 1`` degrees of freedom at level
``α / N`` for ``N`` tested pixel-channels (Bonferroni: the chance that a correct renderer
has *any* pixel rejected is at most ``α``). A pixel without noise (``se = 0``, e.g. lit by
delta lights alone) is rejected by any excess over its allowance. The renders' means are
taken as normally distributed (central limit theorem over the samples of each render).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.judge.compare import _num, _xy_list
from renderconf.model.capabilities import requirements
from renderconf.model.case import Case

Array = np.ndarray

#: sub-samples per pixel side of the expectation (64 points per pixel)
SUPERSAMPLING = 8
#: the family-wise error rate: the chance that a correct renderer fails the test
ALPHA = 1e-3
#: the arithmetic floor of the allowance: absolute and relative
FLOOR_ABS = 2.0**-16
FLOOR_REL = 2.0**-13
#: features whose size is in pixels: rendering at s× the resolution would change the scene
PIXEL_SIZED = ("lines", "wide-lines", "points", "viewport-offset")
#: how many rejected pixels are listed by position
EXAMPLES = 8


@dataclass(frozen=True)
class Expectation:
    """What a correct box-filtered estimator averages to, pixel by pixel (row 0 at the
    top): ``mean`` and ``allowance`` H×W×3 linear RGB, ``edge`` H×W (an edge crosses the
    pixel), and the supersampling ``s`` they came from."""

    mean: Array
    allowance: Array
    edge: Array
    s: int


def supersampled_case(case: Case, s: int) -> Case:
    """``case`` with ``s × s`` sample points per pixel, in linear light before the output
    stage: width and height times ``s``, float32, linear encoding, ``hdr = "none"``.
    Raises ValueError for a case whose content is sized in pixels or normalised by the
    image (``PIXEL_SIZED``, ``hdr = "max-normalize"``)."""
    sized = sorted(requirements(case) & set(PIXEL_SIZED))
    if sized:
        raise ValueError(f"the statistical test renders the reference at {s}× the "
                         f"resolution, which changes what is sized in pixels: "
                         f"{', '.join(sized)}")
    if case.shading.hdr == "max-normalize":
        raise ValueError("the statistical test needs the radiance before the output stage; "
                         "max-normalize divides by a bound of the whole scene")
    out = case.output.model_copy(update={"width": case.output.width * s,
                                         "height": case.output.height * s,
                                         "format": "float32", "encoding": "linear"})
    shading = case.shading.model_copy(update={"hdr": "none"})
    # the reference's centre samples only: its tolerance profile does not enter
    tolerance = case.tolerance.model_copy(update={"profile": "strict"})
    return case.model_copy(update={"output": out, "shading": shading, "tolerance": tolerance})


def expectation(case: Case, s: int = SUPERSAMPLING) -> Expectation:
    """The pixel integrals of ``case`` by the midpoint rule on the reference's ``s``×
    frame, with their allowance (module docstring)."""
    from renderconf.reference_impl.pipeline import render

    fine = render(supersampled_case(case, s), tolerances=False)
    h, w = case.output.height, case.output.width
    sub = np.asarray(fine.color, dtype=np.float64)[..., :3].reshape(h, s, w, s, 3)
    mean = sub.mean(axis=(1, 3))
    assert fine.coverage is not None
    classes = np.asarray(fine.coverage).reshape(h, s, w, s)
    edge = ~(classes == classes[:, :1, :, :1]).all(axis=(1, 3))
    jump = sub.max(axis=(1, 3)) - sub.min(axis=(1, 3))
    allowance = (np.where(edge[..., None], jump / s, 0.0)
                 + FLOOR_ABS + FLOOR_REL * np.abs(mean))
    return Expectation(mean, allowance, edge, s)


def critical_value(dof: int, tests: int, alpha: float = ALPHA) -> float:
    """Two-sided Student-t quantile with ``dof`` degrees of freedom at level
    ``alpha / tests`` (Bonferroni): ``t`` with ``P(|T| > t) = alpha / tests``."""
    from scipy import stats

    return float(stats.t.isf(alpha / (2.0 * tests), dof))


def check_samples(samples: Any, height: int, width: int) -> str | None:
    """What is wrong with a frame's ``samples`` for an H×W case, or None: a K×H×W×3 (or
    ×4, alpha ignored) floating-point array, K ≥ 2, all finite."""
    if not isinstance(samples, np.ndarray) or samples.ndim != 4:
        shape = tuple(samples.shape) if isinstance(samples, np.ndarray) else \
            type(samples).__name__
        return f"samples: expected a K×H×W×3 array of independent renders, got {shape}"
    k, h, w, c = samples.shape
    if (h, w) != (height, width) or c not in (3, 4):
        return (f"samples: expected K×{height}×{width}×3, got {k}×{h}×{w}×{c}")
    if k < 2:
        return "samples: the statistical test needs at least 2 independent renders"
    if not np.issubdtype(samples.dtype, np.floating) or not np.isfinite(samples).all():
        return "samples: expected finite floating-point values"
    return None


def test(samples: Array, expected: Expectation, alpha: float = ALPHA
         ) -> tuple[dict[str, Any], Array]:
    """The test of the module docstring on ``samples`` (K×H×W×3, linear, K independent
    renders) against ``expected``: its metrics and the H×W map of ``t`` (the largest over
    the channels; infinite where a noise-free pixel exceeds its allowance)."""
    x = np.asarray(samples, dtype=np.float64)[..., :3]
    k = x.shape[0]
    m = x.mean(axis=0)
    se = x.std(axis=0, ddof=1) / np.sqrt(k)
    excess = np.maximum(np.abs(m - expected.mean) - expected.allowance, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(excess > 0, excess / se, 0.0)  # excess/0 = inf: rejected
    crit = critical_value(k - 1, t.size, alpha)
    rejected = (t > crit).any(axis=-1)
    tmap = t.max(axis=-1)
    metrics: dict[str, Any] = {
        "renders": int(k), "supersampling": expected.s, "alpha": alpha,
        "tested": int(t.size), "critical_t": crit, "edge_pixels": int(expected.edge.sum()),
        "rejected": int(rejected.sum()), "examples": _xy_list(rejected, EXAMPLES),
        "max_t": _num(tmap.max())}
    # the worst: among noise-free rejections (t infinite) the largest excess, else the
    # largest t
    score = np.where(np.isinf(t), excess, -np.inf) if np.isinf(t).any() else t
    y, xx, c = (int(i) for i in np.unravel_index(np.argmax(score), score.shape))
    metrics["worst"] = {"x": xx, "y": y, "channel": "RGB"[c], "mean": float(m[y, xx, c]),
                        "se": float(se[y, xx, c]), "expected": float(expected.mean[y, xx, c]),
                        "allowance": float(expected.allowance[y, xx, c]),
                        "t": _num(t[y, xx, c]),
                        "edge": bool(expected.edge[y, xx])}
    return metrics, tmap.astype(np.float32)
