"""Verdict policy: from the metrics of a comparison to ``pass``, ``warn`` or ``fail``.

The policy is data (:data:`THRESHOLDS`, and the profiles' tiers,
:data:`renderconf.model.profiles.PROFILE_TIERS`), so that a report can show
each threshold with its value, limit, margin and the reason the limit is what it is.

A case's tolerance profile names an ordered list of *tiers* (:data:`PROFILE_TIERS`). Each
tier is a set of thresholds, evaluated on the comparison made with the intervals of its
reference profile (:data:`~renderconf.model.profiles.TIER_REFERENCE`; the reference is
rendered once per reference profile). The verdict is ``pass`` when every
threshold of the first tier holds, ``warn`` when the first fails but the second holds, and
``fail`` otherwise:

- ``strict`` cases: tiers ``strict`` then ``weak`` (pass, or warn within the weak policy);
- ``weak`` cases: the ``weak`` tier alone (strict is skipped: passing it is a pass);
- ``perceptual`` cases (cross-paradigm comparisons): only the perceptual metrics decide —
  the limits below pass, up to twice them warns;
- ``statistical`` (a stochastic target's profile, never a case's): the per-pixel test of
  :mod:`renderconf.judge.statistical` alone, pass or fail.

Which thresholds of a tier apply follows the case's ``checks``: ``coverage``, ``color``,
``depth``, ``perceptual`` (perceptual thresholds apply to every ``perceptual``-profile case);
the statistical threshold applies to the ``statistical`` profile.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, replace
from typing import Any

from renderconf.judge.compare import Comparison
from renderconf.judge.verdict import Check
from renderconf.model.case import Case
from renderconf.model.profiles import PROFILE_TIERS, STATISTICAL, TIER_REFERENCE

#: How far beyond the perceptual limits a result still warns instead of failing.
WARN_FACTOR = 2.0


@dataclass(frozen=True)
class Threshold:
    """``value ≤ limit``, where value is the metric at the dotted path ``metric`` (or
    ``1 − metric`` with ``complement``) and the limit is ``max(limit, ⌊fraction × pixels⌋)``
    (a count of pixels stays a whole number)."""

    name: str  # the Check's name
    #: what enables it: the case check coverage | color | depth | perceptual, or
    #: statistical (the profile)
    when: str
    metric: str  # dotted path into Comparison.metrics
    limit: float
    reason: str
    fraction: float = 0.0
    complement: bool = False

    def effective_limit(self, pixels: int) -> float:
        return max(self.limit, math.floor(self.fraction * pixels)) if self.fraction \
            else self.limit


_COV_STRICT = ("Every pixel whose centre is inside the primitive under every legal snapping "
               "and tie rule must be drawn, every pixel outside under all of them must not "
               "(pixels where it could go either way are 'may' and not counted).")
_COV_WEAK = ("At most one pixel or 0.1% of the image, whichever is more: a rasterizer with "
             "coarser arithmetic may decide a pixel whose centre lies within its error of an "
             "edge the other way.")
_DELTAE = ("ΔE2000 ≈ 1 is about one just-noticeable difference and ≈ 2 is perceptible only "
           "side by side; the 95th percentile lets edge pixels (5%) differ more.")
_FLIP = ("FLIP's mean error (0 = identical, 1 = maximal) at 67 pixels per degree; 0.05 is "
         "hard to notice when flipping between the two images.")
_SSIM = ("1 − SSIM (7×7 windows): 0.05 keeps local luminance, contrast and structure "
         "nearly intact; a shifted edge, missing highlight or wrong gradient costs more.")

PERCEPTUAL: tuple[Threshold, ...] = (
    Threshold("deltae.p95", "perceptual", "deltae.p95", 2.0, _DELTAE),
    Threshold("flip.mean", "perceptual", "flip.mean", 0.05, _FLIP),
    Threshold("ssim.dissimilarity", "perceptual", "ssim.mean", 0.05, _SSIM, complement=True),
)
PERCEPTUAL_WARN: tuple[Threshold, ...] = tuple(
    replace(t, limit=WARN_FACTOR * t.limit,
            reason=f"Warn band: up to {WARN_FACTOR:g}× the perceptual limit. {t.reason}")
    for t in PERCEPTUAL
)

#: tier → its thresholds. Coverage, value and depth thresholds read the comparison made
#: with that tier's intervals (comparisons[tier]); perceptual metrics do not depend on them.
THRESHOLDS: dict[str, tuple[Threshold, ...]] = {
    "strict": (
        Threshold("coverage.missed_must", "coverage", "coverage.missed_must", 0, _COV_STRICT),
        Threshold("coverage.extra_must_not", "coverage", "coverage.extra_must_not", 0,
                  _COV_STRICT),
        Threshold("value.outside", "color", "value.outside", 0,
                  "Every checked channel inside the strict interval: float32 arithmetic and "
                  "a 1/256-pixel sample shift (docs/precision.md)."),
        Threshold("depth.outside", "depth", "depth.outside", 0,
                  "Every checked depth inside the strict interval (2^-16 and a 1/256-pixel "
                  "sample shift; docs/precision.md)."),
        *PERCEPTUAL,
    ),
    "weak": (
        Threshold("coverage.missed_must", "coverage", "coverage.missed_must", 1, _COV_WEAK,
                  fraction=0.001),
        Threshold("coverage.extra_must_not", "coverage", "coverage.extra_must_not", 1,
                  _COV_WEAK, fraction=0.001),
        Threshold("value.outside", "color", "value.outside", 0,
                  "Every checked channel inside the weak interval: 2^-8 arithmetic and a "
                  "1/32-pixel sample shift (docs/precision.md)."),
        Threshold("depth.outside", "depth", "depth.outside", 0,
                  "Every checked depth inside the weak interval (2^-12 and a 1/32-pixel "
                  "sample shift; docs/precision.md)."),
        *PERCEPTUAL_WARN,
    ),
    "perceptual": PERCEPTUAL,
    "perceptual-warn": PERCEPTUAL_WARN,
    "statistical": (
        Threshold("statistical.rejected", "statistical", "statistical.rejected", 0,
                  "No pixel's mean over the independent renders may differ from the "
                  "reference's pixel integral by more than its allowance and noise: "
                  "Student's t per pixel and channel, Bonferroni-corrected so that a correct "
                  "renderer fails with probability at most 0.001 (renderconf.judge.statistical)."),
    ),
}

_PERCEPTUAL_FAMILIES = ("deltae", "flip", "ssim")
_MISSING_REASON = {
    "coverage": "The case checks coverage: the comparison needs the reference's classes.",
    "color": "The case checks values: the comparison needs the reference's intervals.",
    "depth": "The case checks depth: the target must return a depth buffer.",
    "statistical": "The target is judged statistically: its frame must carry independent "
                   "renders (samples).",
}


def _get(metrics: dict[str, Any], path: str) -> Any:
    node: Any = metrics
    for key in path.split("."):
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def _applies(t: Threshold, case: Case, profile: str, checks: Collection[str]) -> bool:
    """Whether threshold ``t`` is judged: its check is among ``checks`` (the case's
    checks the target makes), or the profile calls for it."""
    if t.when == "perceptual":
        return "perceptual" in checks or profile == "perceptual"
    if t.when == STATISTICAL:
        return profile == STATISTICAL
    return t.when in checks


def reads_perceptual(case: Case, profile: str | None = None,
                     checks_made: Collection[str] | None = None) -> bool:
    """Whether a verdict on ``case`` judged with ``profile`` (None: the case's own) reads a
    perceptual metric: some tier of the profile has a perceptual threshold that applies
    (``checks_made`` as in :func:`evaluate_tier`). When none does, SSIM, ΔE2000 and FLIP
    are shown beside the verdict and never change it."""
    profile = profile or case.tolerance.profile
    made = case.case.checks if checks_made is None else checks_made
    return any(t.when == "perceptual" and _applies(t, case, profile, made)
               for tier in PROFILE_TIERS[profile] for t in THRESHOLDS[tier])


def _comparison_for(tier: str, comparisons: dict[str, Comparison]) -> Comparison:
    """The comparison a tier's thresholds read: the one made with the intervals of its
    reference profile (:data:`~renderconf.model.profiles.TIER_REFERENCE`)."""
    key = TIER_REFERENCE[tier]
    if key not in comparisons:
        raise ValueError(f"judging the {tier} tier needs the comparison made with the "
                         f"{key!r} reference; got {sorted(comparisons)}")
    return comparisons[key]


def _pixels(case: Case) -> int:
    return case.output.width * case.output.height


def evaluate_tier(case: Case, tier: str, comparisons: dict[str, Comparison],
                  profile: str | None = None, checks_made: Collection[str] | None = None,
                  ) -> tuple[list[Check], list[str]]:
    """The checks of one tier for a case judged with ``profile`` (None: the case's own),
    and a sentence for each that failed. ``checks_made``: the case's checks the target is
    judged on (None: all of the case's ``checks``; docs/design.md §4.2)."""
    profile = profile or case.tolerance.profile
    made = case.case.checks if checks_made is None else checks_made
    checks: list[Check] = []
    sentences: list[str] = []
    metrics = _comparison_for(tier, comparisons).metrics
    for t in THRESHOLDS[tier]:
        if not _applies(t, case, profile, made):
            continue
        raw = _get(metrics, t.metric)
        if raw is None:
            family = t.metric.split(".")[0]
            if family in _PERCEPTUAL_FAMILIES:
                continue  # undefined for this image (SSIM on images under 3×3): not judged
            name = f"{family}.missing"
            if any(c.name == name for c in checks):
                continue
            checks.append(Check(name, 1.0, 0.0, False, tier, _MISSING_REASON[t.when]))
            sentences.append(_missing_sentence(t.when))
            continue
        value = 1.0 - float(raw) if t.complement else float(raw)
        limit = float(t.effective_limit(_pixels(case)))
        passed = value <= limit
        checks.append(Check(t.name, value, limit, passed, tier, t.reason))
        if not passed:
            sentences.append(describe(t, metrics, value, limit, tier))
    return checks, sentences


def decide(case: Case, comparisons: dict[str, Comparison], profile: str | None = None,
           checks_made: Collection[str] | None = None) -> tuple[str, list[Check], list[str]]:
    """The verdict (``pass`` | ``warn`` | ``fail``) of a case judged with ``profile`` (None:
    the case's own), every check of every tier of that profile, and the failures:
    sentences naming pixels and numbers — for ``warn`` what misses the first tier; for
    ``fail`` what misses the last, then whatever else misses the first. ``comparisons``
    holds the comparison with each reference profile its tiers read (reference profile →
    comparison); ``checks_made`` as in :func:`evaluate_tier`."""
    profile = profile or case.tolerance.profile
    tiers = PROFILE_TIERS[profile]
    all_checks: list[Check] = []
    per_tier: list[tuple[bool, list[str], list[tuple[str, str]]]] = []
    for tier in tiers:
        checks, sentences = evaluate_tier(case, tier, comparisons, profile, checks_made)
        all_checks.extend(checks)
        named = list(zip([c.name for c in checks if not c.passed], sentences, strict=True))
        per_tier.append((all(c.passed for c in checks), sentences, named))
    if per_tier[0][0]:
        return "pass", all_checks, []
    if len(per_tier) > 1 and per_tier[1][0]:
        return "warn", all_checks, per_tier[0][1]
    # fail: first what fails even the last tier, then what else misses the first
    last = per_tier[-1][1]
    failed_last = {c.name for c in all_checks if c.policy == tiers[-1] and not c.passed}
    more = [s for c, s in per_tier[0][2] if c not in failed_last] if len(tiers) > 1 else []
    return "fail", all_checks, last + more


# --------------------------------------------------------------------------------------
# Sentences
# --------------------------------------------------------------------------------------

def _plural(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def _at(xy: Any) -> str:
    return f"({xy[0]}, {xy[1]})" if xy else "(?)"


def _missing_sentence(when: str) -> str:
    if when == "depth":
        return "depth: the case checks depth but the target returned no depth buffer"
    if when == "statistical":
        return "statistical: the target returned no independent renders to test"
    return f"{when}: no metrics to judge (the reference frame lacks them)"


def _g(v: Any) -> str:
    return f"{float(v):.4f}" if v is not None else "?"


def describe(t: Threshold, metrics: dict[str, Any], value: float, limit: float,
             tier: str) -> str:
    """One sentence for a failed threshold, naming pixels and numbers (x, y from the top)."""
    allowed = f" (the {tier} policy allows {limit:g})" if limit > 0 else ""
    if t.name in ("coverage.missed_must", "coverage.extra_must_not"):
        key = t.name.split(".")[1]
        first = _get(metrics, f"coverage.examples.{key}") or []
        n = int(value)
        verb = "is" if n == 1 else "are"
        what = (f"must be covered but {verb} not" if key == "missed_must"
                else f"must not be covered but {verb}")
        return (f"coverage: {_plural(n, 'pixel', 'pixels')} {what}{allowed}, first at "
                f"{_at(first[0] if first else None)} (x, y from the top)")
    if t.name in ("value.outside", "depth.outside"):
        family = t.name.split(".")[0]
        m = metrics[family]
        w = m.get("worst") or {}
        n = int(value)
        label = "color" if family == "value" else "depth"
        channel = f" {w['channel']}" if "channel" in w else ""
        return (f"{label}: {_plural(n, 'pixel', 'pixels')} outside the {tier} tolerance, "
                f"worst at ({w.get('x')}, {w.get('y')}){channel} = {_g(w.get('value'))} "
                f"not in [{_g(w.get('lo'))}, {_g(w.get('hi'))}] (x, y from the top)")
    if t.name == "deltae.p95":
        m = metrics["deltae"]
        return (f"perceptual: ΔE2000 p95 = {value:.3g} > {limit:g} (mean {m['mean']:.3g}, "
                f"worst {m['max']:.3g} at {_at(m.get('max_at'))}, x, y from the top)")
    if t.name == "flip.mean":
        m = metrics["flip"]
        return (f"perceptual: FLIP mean = {value:.3g} > {limit:g} (p99 {m['p99']:.3g}, "
                f"worst {m['max']:.3g} at {_at(m.get('max_at'))}, x, y from the top)")
    if t.name == "ssim.dissimilarity":
        m = metrics["ssim"]
        low = f", lowest {m['min']:.3g} at {_at(m.get('min_at'))}" if m.get("min") is not None \
            else ""
        return (f"perceptual: SSIM mean = {1.0 - value:.4g} < {1.0 - limit:g}{low} "
                f"(x, y from the top)")
    if t.name == "statistical.rejected":
        m = metrics["statistical"]
        w = m["worst"]
        t_text = f"t = {w['t']:.3g}" if w["t"] is not None else "no noise there"
        return (f"statistical: {_plural(int(value), 'pixel', 'pixels')} of {m['renders']} "
                f"independent renders differ from the reference's pixel integral beyond "
                f"noise (t > {m['critical_t']:.3g}), worst at ({w['x']}, {w['y']}) {w['channel']}"
                f": mean {w['mean']:.5g} ± {w['se']:.2g} against {w['expected']:.5g} "
                f"± {w['allowance']:.2g} ({t_text}; x, y from the top)")
    return f"{t.name}: {value:g} > {limit:g}"
