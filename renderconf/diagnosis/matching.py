"""Matching: which known mistake a target's failing frames match (docs/diagnosis.md,
"Matching").

For each target with failing or warning results, each *plausible* mistake — one the target
could make at all (its :attr:`~renderconf.diagnosis.model.Mistake.needs` among the target's
features), from the catalogue or proposed by a detector (:mod:`.detectors`) — is tried on
each failing or warning case whose image it changes: the target's frame is judged again,
by the normal judge (:func:`renderconf.judge.judge`), against the expected frames of the
reference rendered with the mistake (strict and weak, as the runner judges), made in
worker processes (:mod:`.worker`). A mistake with a frame step is tried by undoing it on
the target's frame (:func:`~renderconf.diagnosis.mistaken.undone`) and judging that.

**The score** of a mistake on a case: 1 when the frame passes or warns against the
mistaken reference; otherwise how much closer it comes, ``1 − bad_mistaken / bad_correct``
(at least 0), where *bad* counts the failing pixels of the strict comparison — ``must``
pixels missed, ``must-not`` pixels covered, pixels whose value lies outside the tolerance
interval, and outside the depth interval. A case that fails on no pixel (an aggregate
check: SSIM, ΔE, FLIP) is scored by its mean ΔE2000 the same way. The mistake **explains**
the case when its score is at least :data:`EXPLAINS`.

**Across the run**, per target: a mistake *contradicts* a case the target passes when it
changes that case's image and the target's frame fails against it. The mistakes are ranked
by the number of cases they explain (most first), then by the cases they contradict
(fewest first), then catalogue before pair before detector, then by their mean score. A
mistake is kept as a finding only when it explains at least one case and contradicts no
more cases than it explains. Its confidence is ``explained / failing × explained /
(explained + contradicted)``. When no single mistake explains every failing case, the
pairs of the best :data:`PAIR_SINGLES` singles are tried
(:func:`~renderconf.diagnosis.mistaken.combined`); a pair is kept when it explains more
cases than either of its parts. A finding is listed only when it explains a case that no
better-ranked finding explains, or is a catalogue mistake that explains and contradicts
exactly what a better-ranked one does (an alternative the cases cannot tell apart): the
list then reads as the causes that together account for the failures.

Each failing or warning result is then given the best-ranked finding that explains it, with
the mistaken reference's image (saved as the array role ``mistaken_reference``).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from renderconf import judge
from renderconf.judge import compare, policy
from renderconf.judge.validation import validate_frame
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.profiles import PROFILE_TIERS, STATISTICAL, TIER_REFERENCE
from renderconf.running.results import Result

from . import detectors
from .model import Finding, Mistake
from .worker import MistakePool, Spec

#: A score at least this explains the case: the frame passes against the mistaken
#: reference, or 90 % of its failing pixels go away.
EXPLAINS = 0.9
#: How many of the best single mistakes are tried in pairs.
PAIR_SINGLES = 4
#: How many passing cases a candidate is tried on at once when looking for the cases it
#: contradicts (:func:`_contradictions`): enough to keep the pool's processes busy, few
#: enough that little is rendered in vain once the candidate is ruled out.
CONTRADICTION_WINDOW = 8
#: The order of kinds among findings that explain and contradict as many cases.
KIND_ORDER = {"catalogue": 0, "pair": 1, "detector": 2}
#: The verdicts diagnosis looks at, and those that count as the target passing a case.
FAILING = ("fail", "warn")
PASSING = ("pass",)

#: ``(frame, case) → H×W bool``: the pixels the frame drew (:func:`compare.covered`).
Covered = Callable[[Frame, Case], np.ndarray]
#: ``(result) → the target's frame`` of a judged result (None when it cannot be read).
FramesOf = Callable[[Result], Frame | None]
#: ``(target) → its capabilities`` (None when unknown).
CapsOf = Callable[[str], Capabilities | None]
#: ``(done, total, what)``: called as diagnosis goes.
Progress = Callable[[int, int, str], None]


class References(Protocol):
    """What the correct expected frames come from: ``expected(case, caps)`` gives
    reference profile → frame (the runner's reference cache is one)."""

    def expected(self, case: Case, caps: Capabilities) -> dict[str, ReferenceFrame]: ...


@dataclass(frozen=True)
class Candidate:
    """A mistake tried on a target: from the catalogue (``spec`` its ids, rendered by the
    pool), a pair of them, or a detector's (``spec`` None: its transform is applied here
    and the pool renders the unchanged reference of the mistaken case)."""

    mistake: Mistake
    kind: str  # catalogue | pair | detector
    spec: Spec | None
    parts: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        return self.mistake.id


@dataclass(frozen=True)
class Match:
    """A mistake tried on one case: the frame's verdict against the mistaken reference,
    its score, and the mistaken reference's image."""

    verdict: str
    score: float
    image: np.ndarray


@dataclass
class Diagnosis:
    """What :func:`diagnose` found: the ranked findings of every target, per result the
    best mistake (:attr:`Result.diagnosis`'s fields) and its mistaken reference image, and
    the mistakes that could not be tried on a case, with why."""

    findings: list[Finding] = field(default_factory=list)
    per_result: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    images: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------
# One mistake on one case
# --------------------------------------------------------------------------------------

def bad_pixels(metrics: dict[str, Any]) -> int:
    """The failing pixels of a strict comparison's ``metrics``: ``must`` missed,
    ``must-not`` covered, value and depth outside their intervals."""
    cov = metrics.get("coverage") or {}
    depth = metrics.get("depth") or {}
    return int(cov.get("missed_must", 0) + cov.get("extra_must_not", 0)
               + (metrics.get("value") or {}).get("outside", 0) + depth.get("outside", 0))


def _mean_deltae(metrics: dict[str, Any]) -> float:
    return float((metrics.get("deltae") or {}).get("mean") or 0.0)


def score(under_mistake: judge.Verdict, correct: Result) -> float:
    """How well the mistake accounts for a failing frame (the module's docstring): 1 for a
    pass or warn against the mistaken reference, else the share of the failing pixels (or
    of the mean ΔE2000, when no pixel fails) that the mistake removes."""
    if under_mistake.verdict in ("pass", "warn"):
        return 1.0
    before, after = bad_pixels(correct.metrics), bad_pixels(under_mistake.metrics)
    if before == 0:
        before_e, after_e = _mean_deltae(correct.metrics), _mean_deltae(under_mistake.metrics)
        return float(np.clip(1.0 - after_e / before_e, 0.0, 1.0)) if before_e > 0 else 0.0
    return float(np.clip(1.0 - after / before, 0.0, 1.0))


#: The threshold families a comparison's pixel counts decide (the rest are perceptual).
PIXEL_CHECKS = ("coverage", "color", "depth")


def _outside(values: Any, ref: Any, lo: Any, hi: Any, mask: Any) -> int:
    """The pixels of ``mask`` (None: all) with a value outside the reference's interval
    (``lo``/``hi`` None: the reference's value itself), counted as
    :func:`renderconf.judge.compare.value_metrics` and
    :func:`~renderconf.judge.compare.depth_metrics` count ``outside``."""
    # interval_excess is max(lo − v, v − hi, 0), and in IEEE arithmetic (gradual
    # underflow) a − b > 0 exactly when a > b: so a value lies outside exactly when
    # v < lo or v > hi, compared in the arrays' own types (numpy compares float32 with
    # float64 exactly), without the float64 copies and the subtractions
    v = np.asarray(values)
    lo = np.asarray(ref if lo is None else lo)
    hi = np.asarray(ref if hi is None else hi)
    out = (v < lo) | (v > hi)
    if out.ndim == 3:
        out = compare.any_channel(out)
    if mask is not None:
        out &= np.asarray(mask, dtype=bool)
    return int(np.count_nonzero(out))


def _pixel_metrics(case: Case, frame: Frame, frame_covered: np.ndarray,
                   ref: ReferenceFrame, covered: Covered = compare.covered) -> dict[str, Any]:
    """The counts of the strict comparison's pixel metrics that its thresholds and
    :func:`bad_pixels` read — ``coverage.missed_must``, ``coverage.extra_must_not``,
    ``value.outside``, ``depth.outside`` — made as :func:`renderconf.judge.compare.compare`
    makes them (:func:`~renderconf.judge.compare.coverage_faults`,
    :func:`~renderconf.judge.compare.interval_excess`), without its other statistics and
    examples, nor the perceptual metrics (the costly part); ``frame_covered`` is
    ``covered(frame, case)``, the same for every profile (``covered`` is
    :func:`renderconf.judge.compare.covered` or a cache of it)."""
    metrics: dict[str, Any] = {"coverage": None, "depth": None}
    if ref.coverage is not None:
        missed, extra = compare.coverage_faults(np.asarray(ref.coverage), frame_covered,
                                                covered(ref, case))
        metrics["coverage"] = {"missed_must": int(missed.sum()),
                               "extra_must_not": int(extra.sum())}
    metrics["value"] = {"outside": _outside(frame.color, ref.color, ref.lo, ref.hi,
                                            ref.value_mask)}
    if ref.depth is not None and frame.depth is not None:
        metrics["depth"] = {"outside": _outside(frame.depth, ref.depth, ref.depth_lo,
                                                ref.depth_hi, ref.value_mask)}
    return metrics


def surely_fails(case: Case, frame: Frame, caps: Capabilities,
                 expected: dict[str, ReferenceFrame], covered: Covered = compare.covered
                 ) -> tuple[bool, dict[str, Any]]:
    """Whether the judge's verdict on ``frame`` against ``expected`` is ``fail`` for
    certain from the pixel counts alone — every tier of the judged profile has a coverage,
    value or depth threshold (:data:`renderconf.judge.policy.THRESHOLDS`) it misses — and
    the strict comparison's pixel counts (:func:`_pixel_metrics`). Diagnosis then need not
    compute the perceptual metrics: the verdict and the score are what the full judge would
    give. A reference profile's counts are made only when a tier asks for them (the
    strict one always)."""
    profile = judge.judged_profile(case, caps)
    frame_covered = covered(frame, case)
    metrics: dict[str, dict[str, Any]] = {}

    def counts(p: str) -> dict[str, Any]:
        if p not in metrics:
            metrics[p] = _pixel_metrics(case, frame, frame_covered, expected[p], covered)
        return metrics[p]

    strict = counts("strict")
    pixels = case.output.width * case.output.height
    for tier in PROFILE_TIERS.get(profile, ()):
        if not _misses(case, tier, counts(TIER_REFERENCE[tier]), pixels):
            return False, strict
    return bool(PROFILE_TIERS.get(profile)), strict


def _misses(case: Case, tier: str, tier_metrics: dict[str, Any], pixels: int) -> bool:
    """Whether ``tier_metrics`` miss a pixel-count threshold of ``tier`` the case checks."""
    missed = False
    for t in policy.THRESHOLDS[tier]:
        if t.when not in PIXEL_CHECKS or t.when not in case.case.checks:
            continue
        family, _, name = t.metric.partition(".")
        value = (tier_metrics.get(family) or {}).get(name)
        missed |= value is not None and value > t.effective_limit(pixels)
    return missed


#: Two images whose values all lie within this of each other are the same to diagnosis.
SAME_ATOL = 1e-7


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Whether two arrays (or two Nones) are the same: of one shape, each pair of values
    within :data:`SAME_ATOL`, the same infinity or both NaN — ``np.allclose(a, b, rtol=0,
    atol=SAME_ATOL, equal_nan=True)``, with its temporaries made only where a pair is not
    within the tolerance (diagnosis asks this of thousands of frames)."""
    if a is None or b is None:
        return a is None and b is None
    if a.shape != b.shape:
        return False
    a, b = np.asarray(a), np.asarray(b)
    with np.errstate(invalid="ignore", over="ignore"):
        close = np.abs(a - b) <= SAME_ATOL
    if close.all():
        return True
    x, y = a[~close], b[~close]
    return bool(((x == y) | (np.isnan(x) & np.isnan(y))).all())


def changes(image: Frame, correct: ReferenceFrame) -> bool:
    """Whether a mistaken reference differs from the correct one: its colour, depth or
    (for a reference frame) coverage classes."""
    if not (_same(np.asarray(image.color), np.asarray(correct.color))
            and _same(image.depth, correct.depth)):
        return True
    coverage = getattr(image, "coverage", None)
    return coverage is not None and not _same(coverage, correct.coverage)


def _as_frame(ref: ReferenceFrame) -> Frame:
    return Frame(color=np.array(ref.color, copy=True), encoding=ref.encoding,
                 depth=None if ref.depth is None else np.array(ref.depth, copy=True),
                 stencil=ref.stencil, meta=dict(ref.meta))


def unchanged_case(c: Candidate, case: Case) -> bool:
    """A transform-only catalogue mistake that leaves this case as it is (nothing to
    render: the mistake cannot show here)."""
    m = c.mistake
    return (c.spec is not None and m.kind == "case" and m.precision is None
            and m.transform is not None and m.transform(case) == case)


class Matcher:
    """Tries mistakes on the cases of one target, each (mistake, case) once.

    Trying one is two steps, each asked of the pool for many at once (it renders them in
    parallel): the frame a renderer with the mistake draws (one render, no tolerance
    variants), to see whether the mistake shows on the case at all; where it does, the
    mistaken expected frames, for the judge."""

    def __init__(self, target: str, caps: Capabilities, pool: MistakePool,
                 references: References, frames_of: FramesOf) -> None:
        self.target, self.caps, self.pool = target, caps, pool
        self.references, self.frames_of = references, frames_of
        self.errors: list[str] = []
        self._done: dict[tuple[str, str], Match | None] = {}
        self._images: dict[tuple[str, str], Frame | None] = {}
        self._frames: dict[str, Frame | None] = {}
        self._correct_of: dict[str, dict[str, ReferenceFrame]] = {}
        self._unchanged: dict[tuple[str, str], bool] = {}
        self._contradicted: dict[tuple[str, str], bool] = {}

    def frame(self, result: Result) -> Frame | None:
        if result.case_id not in self._frames:
            self._frames[result.case_id] = self.frames_of(result)
        return self._frames[result.case_id]

    def _correct(self, case: Case) -> dict[str, ReferenceFrame]:
        """The correct expected frames of ``case`` (a target's cases have distinct ids),
        asked of :attr:`references` once."""
        if case.id not in self._correct_of:
            self._correct_of[case.id] = self.references.expected(case, self.caps)
        return self._correct_of[case.id]

    def _unchanged_case(self, c: Candidate, case: Case) -> bool:
        """:func:`unchanged_case`, worked out once per (mistake, case) — per pool, for a
        catalogue mistake (it depends on the mistake and the case's content only)."""
        key = (c.id, case.id)
        if key not in self._unchanged:
            self._unchanged[key] = unchanged_case(c, case) if c.spec is None else \
                self.pool.remembered(("unchanged", c.spec, self.pool.content_key(case)),
                                     lambda: unchanged_case(c, case))
        return self._unchanged[key]

    def _covered(self, frame: Frame, case: Case) -> np.ndarray:
        """:func:`renderconf.judge.compare.covered`, once per pool for a frame object: a
        target's frame is judged against many mistakes, a mistaken reference for many
        targets."""
        return self.pool.remembered(("covered", id(frame), id(case)),
                                    lambda: compare.covered(frame, case), keep=(frame, case))

    def _changes(self, c: Candidate, image: Frame, correct: ReferenceFrame) -> bool:
        """:func:`changes`, worked out once per pool for a frame the pool rendered (the
        same objects, whichever target asks) and once per call for one made here."""
        if c.spec is None and c.mistake.frame is not None:  # made here (_make_image)
            return changes(image, correct)
        return self.pool.remembered(("changes", id(image), id(correct)),
                                    lambda: changes(image, correct), keep=(image, correct))

    def _failed(self, c: Candidate, case: Case, exc: Exception) -> None:
        self.errors.append(f"{c.id} on {case.id} for {self.target}: "
                           f"{type(exc).__name__}: {exc}")

    def _needs_expected(self, c: Candidate) -> bool:
        """Whether the mistake changes the expected frame (not only the finished frame)."""
        m = c.mistake
        return m.frame is None or m.transform is not None or bool(m.patches) \
            or m.precision is not None

    def _expected_soon(self, c: Candidate, case: Case) -> Future[dict[str, ReferenceFrame]]:
        if c.spec is not None:
            return self.pool.expected_soon(c.spec, case, self.caps.precision)
        assert c.mistake.transform is not None and not c.mistake.patches
        return self.pool.expected_soon((), c.mistake.transform(case), self.caps.precision)

    def _image_soon(self, c: Candidate, case: Case) -> Future[Any] | None:
        """The mistaken renderer's frame, asked of the pool (None: made here)."""
        if c.spec is not None:
            return self.pool.frame_soon(c.spec, case)
        if c.mistake.frame is None:
            return self._expected_soon(c, case)
        return None

    def prefetch_images(self, c: Candidate, cases: Iterable[Case]) -> None:
        for case in cases:
            if (c.id, case.id) not in self._images and not self._unchanged_case(c, case):
                self._image_soon(c, case)

    def image(self, c: Candidate, case: Case) -> Frame | None:
        """The mistaken renderer's frame of ``case``, when it differs from the correct
        reference's (None: the mistake does not show on this case)."""
        key = (c.id, case.id)
        if key not in self._images:
            self._images[key] = None
            try:
                if not self._unchanged_case(c, case):
                    image = self._make_image(c, case)
                    if self._changes(c, image, self._correct(case)["strict"]):
                        self._images[key] = image
            except Exception as exc:  # one mistake on one case; the others go on
                self._failed(c, case, exc)
        return self._images[key]

    def _make_image(self, c: Candidate, case: Case) -> Frame:
        soon = self._image_soon(c, case)
        if soon is None:
            assert c.mistake.frame is not None
            return c.mistake.frame(case, _as_frame(self._correct(case)["strict"]))
        out = soon.result()
        return out["strict"] if isinstance(out, dict) else out

    def prefetch_expected(self, c: Candidate, cases: Iterable[Case]) -> None:
        if self._needs_expected(c):
            for case in cases:
                self._expected_soon(c, case)

    def match(self, c: Candidate, case: Case, result: Result) -> Match | None:
        """The mistake ``c`` tried on ``case`` (None when it does not change the case's
        image, or could not be tried: :attr:`errors` says why)."""
        key = (c.id, case.id)
        if key not in self._done:
            self._done[key] = None
            image, frame = self.image(c, case), self.frame(result)
            if image is not None and frame is not None:
                try:
                    self._done[key] = self._match(c, case, result, frame, image)
                except Exception as exc:  # one mistake on one case; the others go on
                    self._failed(c, case, exc)
        return self._done[key]

    def contradicts(self, c: Candidate, case: Case, result: Result) -> bool:
        """Whether the target's frame of ``case``, a case it passes, fails against the
        reference with the mistake ``c`` (False where the mistake does not show, or could
        not be tried). Only the verdict counts here, not the score: so the pixel counts
        decide it whenever they can (:func:`surely_fails`), and the judge only otherwise."""
        key = (c.id, case.id)
        if key not in self._contradicted:
            self._contradicted[key] = False
            image, frame = self.image(c, case), self.frame(result)
            if image is not None and frame is not None:
                try:
                    expected, frame = self._judged_against(c, case, frame)
                    self._contradicted[key] = self._fails(case, frame, expected)
                except Exception as exc:  # one mistake on one case; the others go on
                    self._failed(c, case, exc)
        return self._contradicted[key]

    def _fails(self, case: Case, frame: Frame, expected: dict[str, ReferenceFrame]
               ) -> bool:
        if validate_frame(frame, case) is None and surely_fails(
                case, frame, self.caps, expected, self._covered)[0]:
            return True
        return judge.judge(case, frame, self.caps, expected,
                           all_metrics=False).verdict == "fail"

    def _judged_against(self, c: Candidate, case: Case, frame: Frame
                        ) -> tuple[dict[str, ReferenceFrame], Frame]:
        """The expected frames the mistake ``c`` gives ``case``, and the target's frame as
        it is judged against them (its frame step undone, for a mistake with one)."""
        m = c.mistake
        expected = self._expected_soon(c, case).result() if self._needs_expected(c) \
            else self._correct(case)
        if m.frame is not None:
            from .mistaken import undone

            frame = undone(m, case, frame)
        return expected, frame

    def _match(self, c: Candidate, case: Case, result: Result, frame: Frame,
               image: Frame) -> Match:
        expected, frame = self._judged_against(c, case, frame)
        color = np.asarray(image.color, dtype=np.float32)
        pixels_fail = bool(bad_pixels(result.metrics))
        if validate_frame(frame, case) is None and pixels_fail:
            fails, metrics = surely_fails(case, frame, self.caps, expected, self._covered)
            if fails:
                return Match("fail", score(judge.Verdict("fail", metrics=metrics), result),
                             color)
        # the score reads the mean ΔE2000 only where no pixel of the correct result fails
        verdict = judge.judge(case, frame, self.caps, expected, all_metrics=not pixels_fail)
        return Match(verdict.verdict, score(verdict, result), color)


# --------------------------------------------------------------------------------------
# Across a target's run
# --------------------------------------------------------------------------------------

@dataclass
class Tally:
    """One candidate across a target's cases."""

    candidate: Candidate
    matches: dict[str, Match] = field(default_factory=dict)  # case id → match
    contradicts: list[str] = field(default_factory=list)

    @property
    def explains(self) -> list[str]:
        return [k for k, m in self.matches.items() if m.score >= EXPLAINS]

    def mean_score(self) -> float:
        s = [m.score for k, m in self.matches.items() if m.score >= EXPLAINS]
        return float(np.mean(s)) if s else 0.0

    def kept(self) -> bool:
        return len(self.explains) >= 1 and len(self.contradicts) <= len(self.explains)

    def rank_key(self) -> tuple[Any, ...]:
        return (-len(self.explains), len(self.contradicts),
                KIND_ORDER[self.candidate.kind], -self.mean_score(), self.candidate.id)


@dataclass
class TargetCases:
    """A target's judged cases: those it fails or warns on, and those it passes."""

    name: str
    caps: Capabilities
    failing: list[tuple[Case, Result]]
    passing: list[tuple[Case, Result]]


class Steps:
    """Progress across the whole diagnosis: the total grows as work is planned."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress, self.done, self.total = progress, 0, 0

    def plan(self, n: int) -> None:
        self.total += n
        self._tell("")

    def step(self, what: str) -> None:
        self.done += 1
        self._tell(what)

    def _tell(self, what: str) -> None:
        if self.progress is not None:
            self.progress(self.done, self.total, what)


def _shown(matcher: Matcher, tallies: list[Tally], cases: list[tuple[Case, Result]]
           ) -> list[tuple[Tally, Case, Result]]:
    """Each (candidate, case) where the mistake shows, the renders it needs asked for."""
    for t in tallies:
        matcher.prefetch_images(t.candidate, (c for c, _ in cases))
    shown = [(t, case, result) for t in tallies for case, result in cases
             if matcher.image(t.candidate, case) is not None]
    for t, case, _ in shown:
        matcher.prefetch_expected(t.candidate, [case])
    return shown


def _try(matcher: Matcher, tallies: list[Tally], cases: list[tuple[Case, Result]],
         counter: Steps) -> None:
    """Every candidate of ``tallies`` on the failing ``cases``."""
    counter.plan(len(tallies) * len(cases))
    shown = _shown(matcher, tallies, cases)
    counter.done += len(tallies) * len(cases) - len(shown)
    for t, case, result in shown:
        counter.step(f"{t.candidate.id} on {case.id} @ {matcher.target}")
        match = matcher.match(t.candidate, case, result)
        if match is not None:
            t.matches[case.id] = match


def _contradictions(matcher: Matcher, tallies: list[Tally], target: TargetCases,
                    counter: Steps) -> None:
    """The passing cases each explaining candidate would break — as many as decide whether
    it is kept: once it contradicts more cases than it explains it is not
    (:meth:`Tally.kept`), whatever the other cases say, and they are not tried. A kept
    candidate has been tried on every passing case. The cases are asked of the pool
    :data:`CONTRADICTION_WINDOW` at a time."""
    useful = [t for t in tallies if t.explains and not t.contradicts]
    counter.plan(len(useful) * len(target.passing))
    for t in useful:
        todo = list(target.passing)
        while todo and len(t.contradicts) <= len(t.explains):
            window, todo = todo[:CONTRADICTION_WINDOW], todo[CONTRADICTION_WINDOW:]
            shown = _shown(matcher, [t], window)
            counter.done += len(window) - len(shown)
            for _, case, result in shown:
                counter.step(f"{t.candidate.id} on {case.id} @ {matcher.target}")
                if len(t.contradicts) <= len(t.explains) and \
                        matcher.contradicts(t.candidate, case, result):
                    t.contradicts.append(case.id)
        counter.done += len(todo)


def _pairs(singles: list[Tally], n_failing: int) -> list[Candidate]:
    """Pairs of the best singles from the catalogue, when none explains every case."""
    from .mistaken import combined

    best = [t for t in sorted(singles, key=Tally.rank_key)
            if t.candidate.kind == "catalogue" and t.kept()][:PAIR_SINGLES]
    if not best or len(best[0].explains) >= n_failing:
        return []
    out = []
    for a, b in itertools.combinations(best, 2):
        try:
            m = combined(a.candidate.mistake, b.candidate.mistake)
        except ValueError:  # they cannot be made together
            continue
        out.append(Candidate(m, "pair", (a.candidate.id, b.candidate.id),
                             (a.candidate.id, b.candidate.id)))
    return out


def _failing_items(matcher: Matcher, target: TargetCases) -> list[detectors.Failing]:
    out = []
    for case, result in target.failing:
        frame = matcher.frame(result)
        if frame is not None:
            correct = matcher.references.expected(case, target.caps)["strict"]
            out.append(detectors.Failing(case, frame, correct, result))
    return out


def _candidates(matcher: Matcher, target: TargetCases, catalogue: Iterable[Mistake]
                ) -> list[Candidate]:
    """The catalogue's mistakes the target could make, and the detectors' proposals."""
    out = [Candidate(m, "catalogue", (m.id,)) for m in catalogue
           if m.needs <= target.caps.features]

    def render(case: Case, precision: Any) -> Future[dict[str, ReferenceFrame]]:
        return matcher.pool.expected_soon((), case, precision)

    try:
        found = detectors.detect(_failing_items(matcher, target), target.caps.precision,
                                 render)
    except Exception as exc:  # a detector's failure never stops matching
        matcher.errors.append(f"detectors for {target.name}: {type(exc).__name__}: {exc}")
        found = []
    return out + [Candidate(m, "detector", None) for m in found]


def match_target(target: TargetCases, catalogue: Iterable[Mistake], pool: MistakePool,
                 references: References, frames_of: FramesOf, counter: Steps
                 ) -> tuple[list[Tally], Matcher]:
    """The kept tallies of one target, ranked (rank 1 first), and its matcher."""
    matcher = Matcher(target.name, target.caps, pool, references, frames_of)
    singles = [Tally(c) for c in _candidates(matcher, target, catalogue)]
    _try(matcher, singles, target.failing, counter)
    _contradictions(matcher, singles, target, counter)
    pairs = [Tally(c) for c in _pairs(singles, len(target.failing))]
    if pairs:
        _try(matcher, pairs, target.failing, counter)
        by_id = {t.candidate.id: t for t in singles}
        pairs = [p for p in pairs if len(p.explains) > max(
            len(by_id[i].explains) for i in p.candidate.parts)]
        _contradictions(matcher, pairs, target, counter)
    ranked = sorted((t for t in singles + pairs if t.kept()), key=Tally.rank_key)
    return informative(ranked), matcher


def informative(ranked: list[Tally]) -> list[Tally]:
    """The ranked tallies that tell the student something: each explains a case that no
    better-ranked one explains, or is a catalogue mistake that explains (and contradicts)
    exactly what a better-ranked catalogue mistake does — an alternative the cases cannot
    tell apart."""
    out: list[Tally] = []
    seen: set[str] = set()
    for t in ranked:
        explains = set(t.explains)
        twin = t.candidate.kind == "catalogue" and any(
            o.candidate.kind == "catalogue" and set(o.explains) == explains
            and len(o.contradicts) == len(t.contradicts) for o in out)
        if explains - seen or twin:
            out.append(t)
        seen |= explains
    return out


# --------------------------------------------------------------------------------------
# Findings
# --------------------------------------------------------------------------------------

def _sentence(text: str) -> str:
    """``text`` ending in exactly one full stop (or its own ``!``/``?``)."""
    text = text.strip()
    return text if text.endswith((".", "!", "?")) else text + "."


def _finding(t: Tally, target: TargetCases, rank: int) -> Finding:
    m, c = t.candidate.mistake, t.candidate
    explains, n = t.explains, len(target.failing)
    contradicted = len(t.contradicts)
    confidence = len(explains) / n * len(explains) / (len(explains) + contradicted)
    accounts = (f"It accounts for {len(explains)} of the {n} failing or warning case"
                f"{'s' if n != 1 else ''}")
    if contradicted:
        accounts += (f", but {contradicted} case{'s' if contradicted != 1 else ''} you "
                     "pass would fail with it")
    explanation = " ".join(_sentence(s) for s in (
        m.title, f"What it looks like: {m.looks_like}", f"What to change: {m.fix}",
        f"Where to read: {m.reads}", accounts))
    return Finding(target=target.name, mistake=m.id, title=m.title,
                   explanation=explanation, fix=m.fix, reads=m.reads, explains=explains,
                   contradicts=list(t.contradicts), confidence=round(confidence, 3),
                   rank=rank, kind=c.kind, parts=list(c.parts))


def _per_result(kept: list[Tally], target: TargetCases, out: Diagnosis) -> None:
    """Each failing or warning result's best-ranked explaining finding, and its image."""
    for case, _ in target.failing:
        for t in kept:
            match = t.matches.get(case.id)
            if match is None or match.score < EXPLAINS:
                continue
            m = t.candidate.mistake
            key = (case.id, target.name)
            out.per_result[key] = {"mistake": m.id, "title": m.title, "fix": m.fix,
                                   "reads": m.reads, "kind": t.candidate.kind,
                                   "score": round(match.score, 3), "verdict": match.verdict}
            out.images[key] = match.image
            break


def judged_targets(cases: Iterable[Case], results: Iterable[Result], caps_of: CapsOf
                   ) -> list[TargetCases]:
    """The targets worth diagnosing, with their failing and passing cases: those with a
    ``fail`` or ``warn`` among their results and known capabilities. A stochastic target,
    or one judged statistically, is left out: its frames are noisy estimates, and a
    mistaken reference cannot be matched to one pixel by pixel."""
    by_id = {c.id: c for c in cases}
    mine: dict[str, list[Result]] = {}
    for r in results:
        if r.case_id in by_id:
            mine.setdefault(r.target, []).append(r)
    out = []
    for name, rs in mine.items():
        caps = caps_of(name)
        if caps is None or caps.stochastic or caps.judged_as == STATISTICAL:
            continue
        failing = [(by_id[r.case_id], r) for r in rs if r.verdict in FAILING]
        if failing:
            out.append(TargetCases(name, caps, failing,
                                   [(by_id[r.case_id], r) for r in rs
                                    if r.verdict in PASSING]))
    return out


def diagnose(cases: Iterable[Case], results: Iterable[Result], frames_of: FramesOf,
             caps_of: CapsOf, references: References, pool: MistakePool,
             catalogue: Iterable[Mistake] | None = None,
             progress: Progress | None = None) -> Diagnosis:
    """The findings of every target of a run (ranked per target, rank 1 the most likely
    cause), and per failing or warning result the mistake it matches best with its image.

    ``results`` are the run's judged results; ``frames_of(result)`` reads a result's frame
    back, ``caps_of(target)`` gives a target's capabilities, ``references`` the correct
    expected frames (the run's reference cache), ``pool`` renders the mistaken references;
    ``catalogue`` is :data:`renderconf.diagnosis.catalogue.CATALOGUE` unless given."""
    if catalogue is None:
        from .catalogue import CATALOGUE

        catalogue = CATALOGUE
    mistakes = list(catalogue)
    out = Diagnosis()
    counter = Steps(progress)
    for target in judged_targets(list(cases), list(results), caps_of):
        kept, matcher = match_target(target, mistakes, pool, references, frames_of, counter)
        out.findings.extend(_finding(t, target, k) for k, t in enumerate(kept, 1))
        _per_result(kept, target, out)
        out.errors.extend(matcher.errors)
    return out
