"""Tolerance profiles and the tiers of the verdict policy: the one table of their names.

A *profile* says how a case is judged. A case file names one of :data:`CASE_PROFILES`
(``[tolerance] profile``; a rubric's or a renderer file's ``judged_as`` may replace it by
another of them); a target whose frames carry independent Monte-Carlo renders is judged
``statistical`` (:data:`JUDGED_PROFILES`), which no case file names: the per-pixel test of
:mod:`renderconf.judge.statistical` then decides alone (docs/design.md, "The judge").

Each profile is an ordered list of *tiers* (:data:`PROFILE_TIERS`), each a set of
thresholds of :mod:`renderconf.judge.policy`: the first tier that holds gives ``pass``, the
second ``warn``. A tier's coverage, value and depth thresholds read the comparison made
with the intervals of one reference profile (:data:`TIER_REFERENCE`); the reference is
rendered once per :data:`REFERENCE_PROFILES` for judging.
"""

from __future__ import annotations

from typing import Literal, get_args

#: What a case file (and a rubric's or renderer file's ``judged_as``) may name.
CaseProfile = Literal["strict", "weak", "perceptual"]
#: What a result may be judged with: a case's profile, or ``statistical`` for a stochastic
#: target.
JudgedProfile = Literal["strict", "weak", "perceptual", "statistical"]
CASE_PROFILES: tuple[str, ...] = get_args(CaseProfile)
JUDGED_PROFILES: tuple[str, ...] = get_args(JudgedProfile)
STATISTICAL = "statistical"

#: The tiers of the verdict policy (:data:`renderconf.judge.policy.THRESHOLDS`).
Tier = Literal["strict", "weak", "perceptual", "perceptual-warn", "statistical"]
TIERS: tuple[str, ...] = get_args(Tier)

#: profile → its tiers in order: the first that holds gives pass, the second warn.
#: ``strict`` passes strict or warns within weak; ``weak`` has the weak tier alone;
#: ``perceptual`` passes within the perceptual limits and warns up to twice them;
#: ``statistical`` passes or fails.
PROFILE_TIERS: dict[str, tuple[str, ...]] = {
    "strict": ("strict", "weak"),
    "weak": ("weak",),
    "perceptual": ("perceptual", "perceptual-warn"),
    "statistical": ("statistical",),
}

#: The profiles whose intervals the reference is rendered with for judging.
REFERENCE_PROFILES: tuple[str, ...] = ("strict", "weak")

#: tier → the reference profile whose comparison its thresholds read. The perceptual
#: metrics do not depend on the intervals: the perceptual tiers, and the statistical test
#: (which records its metrics beside them), read the strict comparison.
TIER_REFERENCE: dict[str, str] = {
    "strict": "strict", "weak": "weak", "perceptual": "strict",
    "perceptual-warn": "strict", "statistical": "strict",
}

#: A profile's first tier → its second, for the profiles that can warn.
WARN_TIERS: tuple[tuple[str, str], ...] = tuple(
    (tiers[0], tiers[1]) for tiers in PROFILE_TIERS.values() if len(tiers) > 1)

