"""The catalogue of known mistakes (renderconf.diagnosis.catalogue) and the reference with
a mistake (renderconf.diagnosis.mistaken): every entry documented and made by one means,
every one visible in some case of the library, patches confined and restored, frame steps
undone exactly, the mistaken expected frame passing the mistaken renderer's frame, pairs."""

from __future__ import annotations

import dataclasses
import importlib
import re
from collections import Counter
from collections.abc import Iterator

import numpy as np
import pytest

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import mistaken
from renderconf.diagnosis.catalogue import CATALOGUE, UnknownMistake, by_id, ids
from renderconf.diagnosis.model import STAGES, Mistake
from renderconf.judge import judge
from renderconf.model.case import Case
from renderconf.model.frame import Frame, identical
from renderconf.model.library import load_library
from renderconf.model.precision import GL
from renderconf.model.profiles import REFERENCE_PROFILES
from renderconf.reference_impl.pipeline import render

CASES: list[Case] = load_library()
BY_ID: dict[str, Case] = {c.id: c for c in CASES}
TEXT_FIELDS = ("title", "looks_like", "fix", "reads")
PLACEHOLDER = re.compile(r"\b(todo|tbd|fixme|xxx|lorem|placeholder)\b|\.\.\.|…$", re.I)


@pytest.fixture(scope="module", autouse=True)
def patches_allowed() -> Iterator[None]:
    """This test process may apply patches while the module runs, and not afterwards."""
    before = mistaken.patches_allowed()
    mistaken.allow_patches()
    yield
    mistaken.allow_patches(before)


class References:
    """The correct reference's frame of each case, rendered once."""

    def __init__(self) -> None:
        self._frames: dict[str, Frame] = {}

    def __call__(self, case: Case) -> Frame:
        if case.id not in self._frames:
            self._frames[case.id] = render(case).frame
        return self._frames[case.id]


@pytest.fixture(scope="module")
def references() -> References:
    return References()


# --------------------------------------------------------------------------------------
# The entries
# --------------------------------------------------------------------------------------

def test_size_ids_and_stages() -> None:
    assert len(CATALOGUE) >= 40
    names = [m.id for m in CATALOGUE]
    assert len(set(names)) == len(names), Counter(names).most_common(3)
    assert list(ids()) == names
    for name in names:
        assert re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", name), name
    per_stage = Counter(m.stage for m in CATALOGUE)
    assert set(per_stage) == set(STAGES)
    assert min(per_stage.values()) >= 3, per_stage
    order = [STAGES.index(m.stage) for m in CATALOGUE]
    assert order == sorted(order), "the catalogue is in pipeline order"


@pytest.mark.parametrize("mistake", CATALOGUE, ids=lambda m: m.id)
def test_documented(mistake: Mistake) -> None:
    for name in TEXT_FIELDS:
        text = getattr(mistake, name)
        assert isinstance(text, str) and len(text.split()) >= 3, (mistake.id, name, text)
        assert "\n" not in text and not PLACEHOLDER.search(text), (mistake.id, name, text)
    assert mistake.title[0].isupper() and not mistake.title.endswith("."), mistake.title
    assert re.search(r"Course: |Spec: |IEC 61966", mistake.reads), mistake.reads
    assert mistake.looks_like != mistake.fix


@pytest.mark.parametrize("mistake", CATALOGUE, ids=lambda m: m.id)
def test_made_by_exactly_one_means(mistake: Mistake) -> None:
    means = {"case": mistake.transform is not None or mistake.precision is not None,
             "patch": bool(mistake.patches),
             "frame": mistake.frame is not None or mistake.undo is not None}
    assert [k for k, v in means.items() if v] == [mistake.kind], means
    if mistake.kind == "frame":
        assert mistake.frame is not None and mistake.undo is not None
    if mistake.precision is not None:
        assert mistake.precision.tie_rule not in (None, GL.tie_rule)
    for module, attribute, replacement in mistake.patches:
        original = getattr(importlib.import_module(module), attribute)
        assert replacement is not original, (module, attribute)
        assert callable(replacement) == callable(original), (module, attribute)


def test_by_id() -> None:
    assert by_id("pixel-corner-sampling").stage == "rasterization"
    with pytest.raises(KeyError) as info:
        by_id("sampling-at-corners")
    assert isinstance(info.value, UnknownMistake)
    assert "'sampling-at-corners'" in str(info.value)
    assert "pixel-corner-sampling" in str(info.value) and "y-flip" in str(info.value)


# --------------------------------------------------------------------------------------
# Every mistake shows in the library
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("mistake", CATALOGUE, ids=lambda m: m.id)
def test_changes_a_case_of_the_library(mistake: Mistake, references: References) -> None:
    ordered = sorted(CASES, key=lambda c: c.stage != mistake.stage)  # its own stage first
    for case in ordered:
        if not identical(mistaken.frame(mistake, case), references(case)):
            return
    pytest.fail(f"{mistake.id} changes no image of the library")


# --------------------------------------------------------------------------------------
# Patches
# --------------------------------------------------------------------------------------

def _current() -> list[object]:
    return [getattr(importlib.import_module(module), attribute)
            for m in CATALOGUE for module, attribute, _ in m.patches]


def test_patches_are_applied_and_restored() -> None:
    saved = _current()
    for m in CATALOGUE:
        if not m.patches:
            continue
        with mistaken.applied(m):
            for module, attribute, replacement in m.patches:
                assert getattr(importlib.import_module(module), attribute) is replacement
        assert _current() == saved, m.id
    with pytest.raises(ZeroDivisionError), mistaken.applied(by_id("ties-all-in")):
        _ = 1 / 0
    assert all(a is b for a, b in zip(_current(), saved, strict=True))


def test_patches_refused_unless_allowed() -> None:
    saved = _current()
    mistaken.allow_patches(False)
    try:
        assert not mistaken.patches_allowed()
        with pytest.raises(mistaken.PatchesNotAllowed, match="diagnosis worker"), \
                mistaken.applied(by_id("no-near-clipping")):
            pytest.fail("the block ran")
        with pytest.raises(mistaken.PatchesNotAllowed):
            mistaken.frame(by_id("ties-all-in"), BY_ID["raster.fill_rule.fan"])
        # a mistake that patches nothing needs no permission
        frame = mistaken.frame(by_id("no-srgb-encoding"), BY_ID["color.srgb.half_grey"])
        assert frame.color.shape[:2] == (BY_ID["color.srgb.half_grey"].output.height,
                                         BY_ID["color.srgb.half_grey"].output.width)
    finally:
        mistaken.allow_patches()
    assert all(a is b for a, b in zip(_current(), saved, strict=True))


# --------------------------------------------------------------------------------------
# Frame steps, expected frames, pairs
# --------------------------------------------------------------------------------------

FRAME_MISTAKES = [m for m in CATALOGUE if m.kind == "frame"]


@pytest.mark.parametrize("mistake", FRAME_MISTAKES, ids=lambda m: m.id)
@pytest.mark.parametrize("case_id", ["color.srgb.half_grey", "vis.stencil.count_overlaps",
                                     "color.xyz.linear_srgb_patches"])
def test_undo_inverts_the_frame_step(mistake: Mistake, case_id: str,
                                     references: References) -> None:
    case = BY_ID[case_id]
    wrong = mistaken.frame(mistake, case)
    back = mistaken.undone(mistake, case, wrong)
    ref = references(case)
    np.testing.assert_allclose(back.color, ref.color, rtol=0, atol=2e-6)
    for a, b in ((back.depth, ref.depth), (back.stencil, ref.stencil)):
        assert (a is None) == (b is None) and (a is None or np.array_equal(a, b))
    assert wrong.color is not back.color  # undone() copies


def test_undo_needs_a_frame_step() -> None:
    case = BY_ID["raster.fill_rule.fan"]
    with pytest.raises(ValueError, match="no frame step"):
        mistaken.undone(by_id("ties-all-in"), case, render(case).frame)


@pytest.mark.parametrize("mistake_id, case_id", [
    ("no-srgb-encoding", "color.srgb.half_grey"),  # case transform
    ("wrong-tie-rule", "raster.fill_rule.fan"),  # tie rule
    ("ties-all-in", "raster.fill_rule.fan"),  # patch
    ("attributes-at-pixel-corner", "interp.smooth.pixel_centre_sampling"),  # patch
    ("y-flip", "transform.viewport.offset"),  # frame step, undone
])
def test_expected_frame_passes_the_mistaken_renderer(mistake_id: str, case_id: str,
                                                     references: References) -> None:
    """The mistaken renderer's frame fails against the correct reference and passes
    against the mistaken expected frame (a frame step undone on it first)."""
    m, case = by_id(mistake_id), BY_ID[case_id]
    caps = ReferenceAdapter.capabilities
    frame = mistaken.frame(m, case)
    correct = {p: mistaken.expected(dataclasses.replace(
        m, transform=None, precision=None, patches=(), frame=None, undo=None), case,
        caps.precision, p) for p in REFERENCE_PROFILES}
    assert judge(case, frame, caps, correct).verdict == "fail"
    wrong = {p: mistaken.expected(m, case, caps.precision, p) for p in REFERENCE_PROFILES}
    judged = mistaken.undone(m, case, frame) if m.kind == "frame" else frame
    verdict = judge(case, judged, caps, wrong)
    assert verdict.verdict == "pass", verdict.reason
    assert wrong["strict"].encoding == case.output.encoding
    assert wrong["strict"].coverage is not None and wrong["strict"].lo is not None


def test_combined_makes_both(references: References) -> None:
    case = BY_ID["color.xyz.linear_srgb_patches"]
    both = mistaken.combined(by_id("y-flip"), by_id("swapped-channels"))
    assert both.kind == "frame" and both.id == "y-flip+swapped-channels"
    np.testing.assert_array_equal(mistaken.frame(both, case).color,
                                  references(case).color[::-1][..., [2, 1, 0, 3]])
    back = mistaken.undone(both, case, mistaken.frame(both, case))
    np.testing.assert_array_equal(back.color, references(case).color)

    darks = BY_ID["color.unorm8.srgb_encoded"]
    pair = mistaken.combined(by_id("no-srgb-encoding"), by_id("truncating-unorm8"))
    assert pair.kind == "patch" and pair.transform is not None
    made = mistaken.frame(pair, darks)
    with mistaken.applied(by_id("truncating-unorm8")):
        by_hand = render(by_id("no-srgb-encoding").transform(darks)).frame  # type: ignore[misc]
    np.testing.assert_array_equal(made.color, by_hand.color)
    for single in ("no-srgb-encoding", "truncating-unorm8"):
        assert not identical(made, mistaken.frame(by_id(single), darks)), single
    assert not identical(made, references(darks))


def test_combined_refuses_what_cannot_be_made_together() -> None:
    with pytest.raises(ValueError, match=r"raster\.tie_bias"):
        mistaken.combined(by_id("ties-all-in"), by_id("ties-all-out"))
    with pytest.raises(ValueError, match="itself"):
        mistaken.combined(by_id("y-flip"), by_id("y-flip"))
