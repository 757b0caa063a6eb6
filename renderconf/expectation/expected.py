"""The expected frame of a case for a target: the reference's image with, per pixel, the
coverage class (:mod:`.coverage`) and the tolerance intervals (:mod:`.intervals`) that a
target of the declared precision is judged by (docs/precision.md)."""

from __future__ import annotations

import time

import numpy as np

from renderconf.expectation import intervals
from renderconf.expectation.coverage import coverage_classes
from renderconf.model.case import Case
from renderconf.model.frame import MAY, ReferenceFrame
from renderconf.model.precision import GL, Precision
from renderconf.reference_impl.pipeline import CENTRE, render


def with_profile(case: Case, profile: str) -> Case:
    """``case`` with its tolerance profile replaced by ``profile`` (its overrides kept)."""
    return case.model_copy(update={"tolerance": case.tolerance.model_copy(
        update={"profile": profile})})


def reference_precision(target: Precision) -> Precision:
    """How the reference rasterizes for a target declaring ``target``: as the target
    declares where it declares both a grid and a tie rule — the exact frame of that
    rasterizer, so that a pixel centre on an edge two triangles share goes to the owner
    the declared rule names — and GL's precision (8 bits, ``left-bottom``) where it
    declares either as unknown or does not snap (the coverage classes then hold what the
    declaration leaves open: docs/design.md §5.2)."""
    if target.subpixel_bits is None or target.tie_rule is None:
        return GL
    return target


def expected_frame(case: Case, precision: Precision, profile: str, *,
                   reference: Precision | None = None, tolerances: bool = True
                   ) -> ReferenceFrame:
    """What a target declaring ``precision`` is expected to render for ``case`` under the
    tolerance profile ``profile``: the reference's image (rasterized with ``reference``,
    by default :func:`reference_precision` of ``precision``), coverage classes for
    ``precision``, and ``[lo, hi]`` intervals of colour and depth from the profile's
    variants, its position step at least one step of the target's grid
    (:func:`~renderconf.expectation.intervals.on_grid`; with ``tolerances=False`` the
    centre alone: the intervals then hold the arithmetic widening only). Values are
    checked (``value_mask``) wherever coverage is sure."""
    t0 = time.perf_counter()
    reference = reference_precision(precision) if reference is None else reference
    case = with_profile(case, profile)
    model = intervals.on_grid(intervals.precision_model(case.tolerance), precision)
    out = case.output
    unorm8 = out.format == "unorm8"
    depth_tested = any(m.state.depth.test for m in case.mesh)
    variants = intervals.variants(model, unorm8, depth_tested) if tolerances else CENTRE
    rendering = render(case, reference, variants)
    coverage = coverage_classes(rendering, reference, precision)
    lo, hi = intervals.color_interval(rendering.color, model, unorm8)
    dlo, dhi = intervals.depth_interval(rendering.depth, model)
    frame = rendering.frame
    meta = {"renderer": frame.meta["renderer"], **reference.as_dict(),
            "target_precision": precision.as_dict(), "format": out.format,
            "seconds": time.perf_counter() - t0}
    return ReferenceFrame(
        color=frame.color, encoding=frame.encoding, depth=frame.depth,
        stencil=frame.stencil, meta=meta, coverage=coverage,
        lo=lo.astype(np.float32), hi=hi.astype(np.float32), value_mask=coverage != MAY,
        depth_lo=dlo.astype(np.float32), depth_hi=dhi.astype(np.float32))
