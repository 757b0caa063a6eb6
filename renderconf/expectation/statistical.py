"""The statistical expectation: what a correct box-filtered Monte-Carlo estimator averages
to, pixel by pixel, worked out by the reference (docs/design.md, "The statistical test").

A Monte-Carlo renderer's pixel is a random variable. With a box pixel filter, its
expectation is the pixel's integral

    I(x, y) = ∫∫_pixel L(u, v) du dv        (u, v in pixel units, the pixel of area 1)

of the radiance L that the reference evaluates at single points.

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

:mod:`renderconf.judge.statistical` tests a target's independent renders against it.
"""

from __future__ import annotations

import numpy as np

from renderconf.model.capabilities import requirements
from renderconf.model.case import Case
from renderconf.model.frame import Expectation

__all__ = ["Expectation", "expectation", "supersampled_case"]

Array = np.ndarray

#: sub-samples per pixel side of the expectation (64 points per pixel)
SUPERSAMPLING = 8
#: the arithmetic floor of the allowance: absolute and relative
FLOOR_ABS = 2.0**-16
FLOOR_REL = 2.0**-13
#: features whose size is in pixels: rendering at s× the resolution would change the scene
PIXEL_SIZED = ("lines", "wide-lines", "points", "viewport-offset")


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
    from renderconf.expectation.coverage import coverage_classes
    from renderconf.model.precision import GL
    from renderconf.reference_impl.pipeline import render

    # the centre samples and their coverage classes alone: no tolerance interval enters
    fine = render(supersampled_case(case, s), GL)
    h, w = case.output.height, case.output.width
    sub = np.asarray(fine.frame.color, dtype=np.float64)[..., :3].reshape(h, s, w, s, 3)
    mean = sub.mean(axis=(1, 3))
    classes = coverage_classes(fine, GL, GL).reshape(h, s, w, s)
    edge = ~(classes == classes[:, :1, :, :1]).all(axis=(1, 3))
    jump = sub.max(axis=(1, 3)) - sub.min(axis=(1, 3))
    allowance = (np.where(edge[..., None], jump / s, 0.0)
                 + FLOOR_ABS + FLOOR_REL * np.abs(mean))
    return Expectation(mean, allowance, edge, s)
