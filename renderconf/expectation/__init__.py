"""The verifier layer: what a target of a declared precision is expected to render.

It wraps the reference pipeline (:func:`renderconf.reference_impl.pipeline.render`, its
one public entry point) and adds what a verdict needs beyond the image: coverage classes
for the target's precision (:mod:`.coverage`) and tolerance intervals of colour and depth
(:mod:`.intervals`), put together by :func:`expected_frame` (:mod:`.expected`), or by
:func:`expected_frames` for several tolerance profiles from one render."""

from renderconf.expectation.expected import (
    expected_frame,
    expected_frames,
    reference_precision,
)

__all__ = ["expected_frame", "expected_frames", "reference_precision"]
