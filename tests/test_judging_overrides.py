"""Judging details that sit between the comparison and the policy: targets judged with a
profile of their own, and perceptual metrics that leave coverage-ambiguous pixels to the
coverage check."""

from __future__ import annotations

import dataclasses

import numpy as np

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.judge import compare
from renderconf.model.case import Case
from renderconf.model.frame import MAY, Frame
from renderconf.model.library import find_cases
from renderconf.running.runner import ReferenceCache, judged


def _case(case_id: str) -> Case:
    return find_cases([case_id])[0]


def test_a_target_can_be_judged_perceptually_whatever_the_case_says() -> None:
    case = _case("shade.phong.highlight_sphere")
    assert case.tolerance.profile == "strict"
    caps = ReferenceAdapter.capabilities
    frame = ReferenceAdapter().render(case)
    # half a percent brighter: outside the strict intervals (2^-12 + 2^-12·|v|) wherever
    # the sphere is brighter than about 0.05, invisible to a person (ΔE2000 well under 1)
    off = Frame(frame.color * np.float32(1.005), frame.encoding, frame.depth)
    off.color[..., 3] = frame.color[..., 3]
    strict_verdict = judged(case, off, caps, ReferenceCache()).verdict
    assert strict_verdict in ("warn", "fail")
    perceptual = dataclasses.replace(caps, judged_as="perceptual")
    v = judged(case, off, perceptual, ReferenceCache())
    assert v.verdict == "pass", v.reason
    assert v.checks and all(c.policy.startswith("perceptual") for c in v.checks)


def test_perceptual_metrics_ignore_pixels_whose_coverage_is_ambiguous() -> None:
    case = _case("raster.pixel_centre.vertices_on_centres")
    ref = ReferenceCache().get(case, ReferenceAdapter.capabilities, "strict")
    # an unsnapped target with unknown ties: centres on the silhouette become "may"
    from renderconf.expectation import expected_frame
    from renderconf.model.precision import Precision

    loose = expected_frame(case, Precision(None, None), case.tolerance.profile)
    may = loose.coverage == MAY
    assert may.any()
    changed = ref.color.copy()
    changed[may, :3] = 1.0  # white wherever coverage may go either way
    test = Frame(changed, ref.encoding)
    metrics = compare.compare(loose, test, case).metrics
    assert metrics["deltae"]["max"] == 0.0 and metrics["flip"]["mean"] == 0.0
    # the same change judged against classes without "may" is seen
    strict_metrics = compare.compare(ref, test, case).metrics
    assert strict_metrics["deltae"]["max"] > 10.0
