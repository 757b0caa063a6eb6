"""Tolerance intervals: how far a correct renderer's value may lie from the reference's.

A pixel's tolerance interval ``[lo, hi]`` (per channel) is built in two steps:

1. **Position.** The fragment stage and the visibility tests are evaluated not only at the
   pixel centre but also with the sample moved by ``±position_px`` along x and along y
   (five samples in all). ``[lo, hi]`` starts as the range of the five results. This
   covers what a different but legal rasterizer does to values: other snapping and
   interpolation positions, a spotlight's cut-off or a depth test's outcome right at the
   centre, steep highlights.
2. **Arithmetic.** The range is widened by ``color_abs + color_rel·|v|`` for float32 output
   (float32 shading against the reference's float64). For ``unorm8`` output the fragment
   colour is also evaluated moved by that much either way and stored like any fragment, so
   the 8-bit rounding itself decides: a value near a rounding midpoint may get either code,
   one far from it only its own.

Depth gets the same position step and ``±depth_abs``. Two more variants run the depth
test with the incoming fragment's depth moved by ``∓depth_abs``, so where two surfaces'
depths lie within a correct renderer's depth error of each other the interval holds the
values of both (an exact tie in the depth buffer's format stays a tie, see
:func:`renderconf.reference_impl.visibility.write_fragments`).

Pixels whose *coverage* is uncertain (class ``may``) are not value-checked at all: there the
coverage check decides. The numbers per profile are below; a case may override any of them
in its ``[tolerance]`` table, with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from renderconf.model.case import Tolerance
from renderconf.model.precision import Precision
from renderconf.model.profiles import CASE_PROFILES
from renderconf.reference_impl.pipeline import CENTRE, Variant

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
assert set(PROFILES) == set(CASE_PROFILES)


def precision_model(tolerance: Tolerance) -> PrecisionModel:
    """The case's profile with its overrides applied."""
    base = PROFILES[tolerance.profile]
    return PrecisionModel(
        *(getattr(tolerance, k) if getattr(tolerance, k) is not None else getattr(base, k)
          for k in ("color_abs", "color_rel", "position_px", "depth_abs"))
    )


def on_grid(model: PrecisionModel, precision: Precision) -> PrecisionModel:
    """``model`` with its position step at least one subpixel step of the target's grid,
    ``2^-b`` pixel for ``b`` declared bits (unchanged for an unsnapped target). The
    reference interpolates colour and depth at the exact vertex positions; a target
    interpolates at its snapped ones, up to half a step away, which moves every value as a
    sample moved that far would. The strict profile's 1/256 pixel is one step of GL's
    8-bit grid (twice that bound); a coarser grid gets one step of its own."""
    if precision.subpixel_bits is None:
        return model
    step = 2.0 ** -precision.subpixel_bits
    return model if model.position_px >= step else replace(model, position_px=step)


def variants(model: PrecisionModel, unorm8: bool, depth_test: bool = True
             ) -> tuple[Variant, ...]:
    """The variants the reference's fragment stage and visibility tests run at
    (:class:`renderconf.reference_impl.pipeline.Variant`): the pixel centre first, then the
    centre moved by ``±position_px`` along x and y; two at the centre whose depth test sees
    the fragment's depth moved by ``∓depth_abs`` (the surface behind may win, or the one in
    front lose, where a correct renderer's depth error allows it); for ``unorm8`` output two
    more at the centre with the fragment colour moved by ``∓(color_abs + color_rel·|c|)``,
    so that the 8-bit buffer itself shows which codes arithmetic error can reach. Without a
    depth test (``depth_test`` false) the depth variants would be the centre again, and are
    left out."""
    d = model.position_px
    out = [*CENTRE, Variant(d, 0.0), Variant(-d, 0.0), Variant(0.0, d), Variant(0.0, -d)]
    if depth_test:
        out += [Variant(depth_slack=-1.0 * model.depth_abs),
                Variant(depth_slack=1.0 * model.depth_abs)]
    if unorm8:
        out += [Variant(color=_perturb(model, -1.0)), Variant(color=_perturb(model, 1.0))]
    return tuple(out)


def _perturb(model: PrecisionModel, sign: float) -> Callable[[Array], Array]:
    """The colour moved by ``sign·(color_abs + color_rel·|c|)``."""
    def moved(rgba: Array) -> Array:
        return rgba + sign * arithmetic_error(rgba, model)
    return moved


def arithmetic_error(rgba: Array, model: PrecisionModel) -> Array:
    """``color_abs + color_rel·|c|``: how far float32 arithmetic may move a colour."""
    return model.color_abs + model.color_rel * np.abs(rgba)


def color_interval(extremes: tuple[Array, Array], model: PrecisionModel, unorm8: bool
                   ) -> tuple[Array, Array]:
    """``[lo, hi]`` from the smallest and largest stored values over the variants
    (``extremes``, …×4 each). For float32 output the range is widened by the arithmetic
    error; for ``unorm8`` the arithmetic variants already went through the 8-bit buffer,
    so a value far from a rounding midpoint keeps its one code and one near a midpoint gets
    both."""
    lo, hi = extremes
    if unorm8:
        # k/255 read back as float32 may come out one float32 step either way
        return lo - UNORM8_READBACK_SLACK, hi + UNORM8_READBACK_SLACK
    return lo - arithmetic_error(lo, model), hi + arithmetic_error(hi, model)


#: How far a float32 readback of an 8-bit value k may lie from k/255 (a few float32 ulps at
#: 1.0; far below half a code).
UNORM8_READBACK_SLACK = 2.0**-20


def depth_interval(extremes: tuple[Array, Array], model: PrecisionModel
                   ) -> tuple[Array, Array]:
    """``[lo, hi]`` from the smallest and largest depth over the variants, widened by
    ``depth_abs``."""
    return extremes[0] - model.depth_abs, extremes[1] + model.depth_abs
