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
from renderconf.reference_impl.pipeline import CENTRE, Variant, render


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
    return expected_frames(case, precision, (profile,), reference=reference,
                           tolerances=tolerances)[profile]


def expected_frames(case: Case, precision: Precision, profiles: tuple[str, ...], *,
                    reference: Precision | None = None, tolerances: bool = True
                    ) -> dict[str, ReferenceFrame]:
    """:func:`expected_frame` for each of ``profiles``, from one render: the reference
    runs once with every profile's variants (the pixel centre, which they share, first;
    each other variant once), and each profile's intervals are taken over its own
    variants. Each variant is rendered on its own (docs/design.md §5.2), so every frame
    is the one :func:`expected_frame` makes for its profile alone; the work the profiles
    share — the vertices, clipping, rasterization, the centre's shading and the coverage
    classes — is done once."""
    t0 = time.perf_counter()
    reference = reference_precision(precision) if reference is None else reference
    out = case.output
    unorm8 = out.format == "unorm8"
    depth_tested = any(m.state.depth.test for m in case.mesh)
    models = {p: intervals.on_grid(intervals.precision_model(
        with_profile(case, p).tolerance), precision) for p in profiles}
    union: list[Variant] = list(CENTRE)
    chosen: dict[str, list[int]] = {}
    for p, model in models.items():
        own = intervals.variants(model, unorm8, depth_tested) if tolerances else CENTRE
        assert own[0] == CENTRE[0]
        for v in own[1:]:
            if v not in union:
                union.append(v)
        chosen[p] = [union.index(v) for v in own]
    rendering = render(case, reference, tuple(union))
    coverage = coverage_classes(rendering, reference, precision)
    frame = rendering.frame
    meta = {"renderer": frame.meta["renderer"], **reference.as_dict(),
            "target_precision": precision.as_dict(), "format": out.format,
            "seconds": time.perf_counter() - t0}
    frames = {}
    for p, model in models.items():
        lo, hi = intervals.color_interval(_extremes(rendering.color, chosen[p]), model,
                                          unorm8)
        dlo, dhi = intervals.depth_interval(_extremes(rendering.depth, chosen[p]), model)
        frames[p] = ReferenceFrame(
            color=frame.color, encoding=frame.encoding, depth=frame.depth,
            stencil=frame.stencil, meta=dict(meta), coverage=coverage,
            lo=lo.astype(np.float32), hi=hi.astype(np.float32), value_mask=coverage != MAY,
            depth_lo=dlo.astype(np.float32), depth_hi=dhi.astype(np.float32))
    return frames


def _extremes(values: np.ndarray, chosen: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and the largest of ``values[i]`` over the variants ``chosen`` (V×…),
    taken one variant at a time, without gathering them into a new V×… array."""
    lo = hi = values[chosen[0]]
    for i in chosen[1:]:
        lo, hi = np.minimum(lo, values[i]), np.maximum(hi, values[i])
    return lo, hi
