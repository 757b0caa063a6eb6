"""The precision model: how far a correct renderer's value may lie from the reference's.

A pixel's tolerance interval ``[lo, hi]`` (per channel) is built in two steps:

1. **Position.** The fragment stage and the visibility tests are evaluated not only at the
   pixel centre but also with the sample moved by ``±position_px`` along x and along y
   (five samples in all). ``[lo, hi]`` starts as the range of the five results. This
   covers what a different but legal rasterizer does to values: other snapping and
   interpolation positions, a spotlight's cut-off or a depth test's outcome right at the
   centre, steep highlights.
2. **Arithmetic.** The range is widened by ``color_abs + color_rel·|v|`` for float32 output
   (float32 shading against the reference's float64), and additionally by one 8-bit code
   (1/255) for ``unorm8`` output, since rounding at a half may go either way.

Depth gets the same position step and ``±depth_abs``.

Pixels whose *coverage* is uncertain (class ``may``) are not value-checked at all: there the
coverage check decides. The numbers per profile are below; a case may override any of them
in its ``[tolerance]`` table, with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderconf.case import Tolerance

Array = np.ndarray


@dataclass(frozen=True)
class PrecisionModel:
    color_abs: float
    color_rel: float
    position_px: float
    depth_abs: float


#: ``strict``: what a float32 GPU pipeline reaches (2^-12 ≈ 2.4e-4: a few hundred float32
#: ulps at 1.0, room for pow(x, s) with s up to ~128 and for approximate transcendental
#: functions; a position step of 1/256 pixel, one 8-bit subpixel step).
#: ``weak``: 2^-8 ≈ 0.004 and 1/32 pixel, for renderers with coarser arithmetic.
#: ``perceptual``: 2^-6 and 1/8 pixel, for cross-paradigm comparisons.
PROFILES: dict[str, PrecisionModel] = {
    "strict": PrecisionModel(2.0**-12, 2.0**-12, 2.0**-8, 2.0**-16),
    "weak": PrecisionModel(2.0**-8, 2.0**-8, 2.0**-5, 2.0**-12),
    "perceptual": PrecisionModel(2.0**-6, 2.0**-6, 2.0**-3, 2.0**-10),
}


def precision_model(tolerance: Tolerance) -> PrecisionModel:
    """The case's profile with its overrides applied."""
    base = PROFILES[tolerance.profile]
    return PrecisionModel(
        *(getattr(tolerance, k) if getattr(tolerance, k) is not None else getattr(base, k)
          for k in ("color_abs", "color_rel", "position_px", "depth_abs"))
    )


def sample_offsets(position_px: float) -> Array:
    """The five sample positions relative to the pixel centre: the centre itself first."""
    d = position_px
    return np.array([[0.0, 0.0], [d, 0.0], [-d, 0.0], [0.0, d], [0.0, -d]])


def color_interval(variants: Array, model: PrecisionModel, unorm8: bool) -> tuple[Array, Array]:
    """``[lo, hi]`` from the V×…×4 stored values of all sample positions."""
    lo, hi = variants.min(axis=0), variants.max(axis=0)
    lo = lo - (model.color_abs + model.color_rel * np.abs(lo))
    hi = hi + (model.color_abs + model.color_rel * np.abs(hi))
    if unorm8:
        lo, hi = lo - 1.0 / 255.0, hi + 1.0 / 255.0
    return lo, hi


def depth_interval(variants: Array, model: PrecisionModel) -> tuple[Array, Array]:
    return variants.min(axis=0) - model.depth_abs, variants.max(axis=0) + model.depth_abs
