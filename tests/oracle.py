"""The reference as the tests use it: the image alone (:func:`image`), or the expected
frame of a target with its coverage classes and intervals (:func:`expected`)."""

from __future__ import annotations

from renderconf.expectation import expected_frame
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.precision import GL, Precision
from renderconf.reference_impl.pipeline import render


def image_of(case: Case, precision: Precision = GL) -> Frame:
    """The reference's image of ``case``, rasterized with ``precision``."""
    return render(case, precision).frame


def expected_of(case: Case, reference: Precision = GL, target: Precision | None = None,
             tolerances: bool = True) -> ReferenceFrame:
    """The expected frame of ``case`` under its own tolerance profile, the reference
    rasterizing with ``reference`` and the coverage classes for ``target`` (by default the
    reference's own precision)."""
    return expected_frame(case, target or reference, case.tolerance.profile,
                          reference=reference, tolerances=tolerances)
