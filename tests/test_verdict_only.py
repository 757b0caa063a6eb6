"""Judging for the verdict alone (``judge.judge(..., all_metrics=False)``, what diagnosis
does thousands of times) held to the full judge: on library cases of every kind of check,
each judged with its own profile and as a perceptual target, frames that pass, warn and
fail — the reference's own image, a one-pixel shift, a slight and a strong change of
brightness, noise — get the same verdict, and where it passes or warns the same checks.
What it leaves out is left out: no perceptual metric where no perceptual threshold
applies, and no FLIP once SSIM alone fails a perceptual case."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from renderconf import judge
from renderconf.adapters.reference import ReferenceAdapter
from renderconf.expectation import expected_frames
from renderconf.judge import policy
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.library import find_cases
from renderconf.model.profiles import REFERENCE_PROFILES

CAPS = ReferenceAdapter.capabilities
PERCEPTUAL = replace(CAPS, judged_as="perceptual")
CASES = ("raster.fill_rule.fan", "shade.phong.highlight_sphere", "color.srgb.half_grey",
         "interp.smooth.tilted_gradient", "vis.depth.interpenetrating_triangles")


def _frames(case: Case, ref: ReferenceFrame) -> dict[str, Frame]:
    """Frames from the reference's image: itself, shifted by a pixel, 3 % brighter, 40 %
    darker, and with noise."""
    c = np.asarray(ref.color, dtype=np.float32)
    shifted = c.copy()
    shifted[:, 1:] = c[:, :-1]
    noisy = c + np.random.default_rng(7).normal(0, 0.08, c.shape).astype(np.float32)
    out = {"same": c.copy(), "shifted": shifted, "brighter": c * 1.03, "darker": c * 0.6,
           "noisy": noisy}
    for v in out.values():
        v[..., 3] = c[..., 3]
        np.clip(v, 0.0, 1.0, out=v)
    return {k: Frame(color=v, encoding=case.output.encoding,
                     depth=None if ref.depth is None else np.array(ref.depth))
            for k, v in out.items()}


@pytest.fixture(scope="module")
def judged() -> list[tuple[str, Case, Frame, dict[str, ReferenceFrame]]]:
    out = []
    for case in find_cases(list(CASES)):
        expected = expected_frames(case, CAPS.precision, REFERENCE_PROFILES)
        for name, frame in _frames(case, expected["strict"]).items():
            out.append((name, case, frame, expected))
    return out


@pytest.mark.parametrize("caps", [CAPS, PERCEPTUAL], ids=["own-profile", "perceptual"])
def test_the_verdict_is_the_full_judges(judged: list, caps: object) -> None:
    seen = set()
    for name, case, frame, expected in judged:
        full = judge.judge(case, frame, caps, expected)
        lean = judge.judge(case, frame, caps, expected, all_metrics=False)
        assert lean.verdict == full.verdict, (case.id, name)
        seen.add(full.verdict)
        for family in ("coverage", "value", "depth"):
            assert lean.metrics.get(family) == full.metrics.get(family), (case.id, name)
        if full.verdict != "fail":
            assert lean.checks == full.checks, (case.id, name)
    assert {"pass", "fail"} <= seen  # the frames reach both sides of the policy


def test_no_perceptual_metric_where_none_is_judged(judged: list) -> None:
    for name, case, frame, expected in judged:
        if policy.reads_perceptual(case, None, CAPS.checks_made(case)):
            continue
        lean = judge.judge(case, frame, CAPS, expected, all_metrics=False)
        assert not {"ssim", "deltae", "flip"} & set(lean.metrics), (case.id, name)


def test_flip_is_left_out_once_ssim_fails(judged: list) -> None:
    """As a perceptual target, the noisy frames fail SSIM beyond the warn band (twice its
    limit): the verdict is then ``fail`` whatever FLIP says, and FLIP is not computed."""
    limit = policy.WARN_FACTOR * next(t.limit for t in policy.PERCEPTUAL
                                      if t.name == "ssim.dissimilarity")
    tried = 0
    for name, case, frame, expected in judged:
        full = judge.judge(case, frame, PERCEPTUAL, expected)
        if full.metrics["ssim"]["mean"] is None or 1 - full.metrics["ssim"]["mean"] <= limit:
            continue
        tried += 1
        lean = judge.judge(case, frame, PERCEPTUAL, expected, all_metrics=False)
        assert lean.verdict == "fail" and "ssim" in lean.metrics, (case.id, name)
        assert "flip" not in lean.metrics and "deltae" not in lean.metrics, (case.id, name)
    assert tried >= 3
