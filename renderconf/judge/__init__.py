"""The judge: a target's frame against the expected frame — validation, metrics, the
policy and its profiles, the statistical test, the verdict. It never renders: the expected
frames are handed to it (docs/design.md, "The judge")."""

from __future__ import annotations

from renderconf.judge import compare, policy, statistical
from renderconf.judge.validation import validate_frame
from renderconf.judge.verdict import Check, Verdict
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Expectation, Frame, ReferenceFrame
from renderconf.model.profiles import REFERENCE_PROFILES, STATISTICAL, JudgedProfile

__all__ = ["Check", "Verdict", "judge", "judged_profile", "needs_expectation"]


def judged_profile(case: Case, caps: Capabilities) -> JudgedProfile:
    """The profile ``case`` is judged with on a target: the target's ``judged_as``, else
    the case's own."""
    return caps.judged_as if caps.judged_as is not None else case.tolerance.profile


def _tested(case: Case, caps: Capabilities, frame: Frame) -> bool:
    """Whether the statistical test applies: the target is judged ``statistical`` and the
    frame carries independent renders."""
    return judged_profile(case, caps) == STATISTICAL and frame.samples is not None


def needs_expectation(case: Case, caps: Capabilities, frame: Frame) -> bool:
    """Whether judging ``frame`` needs the statistical expectation of ``case``: the
    statistical test applies and the frame can be judged at all."""
    return _tested(case, caps, frame) and validate_frame(frame, case) is None


def judge(case: Case, frame: Frame, caps: Capabilities,
          expected: dict[str, ReferenceFrame],
          statistical_expectation: Expectation | None = None, *,
          all_metrics: bool = True) -> Verdict:
    """The verdict on a target's ``frame`` of ``case``: ``error`` when the frame cannot be
    judged (:func:`~renderconf.judge.validation.validate_frame`), else the frame compared
    with the reference frame of each of :data:`REFERENCE_PROFILES` in ``expected``
    (profile → frame, for the target's precision ``caps.precision``) and the policy of its
    profile (:func:`judged_profile`) applied to the checks the target makes
    (``caps.checks_made``; a check it cannot make is named in the reason, e.g. "depth not
    checked: the target does not read back depth"). A target judged ``statistical`` whose frame
    carries independent renders needs ``statistical_expectation``
    (:func:`needs_expectation`).

    With ``all_metrics`` False only what the verdict needs is computed (diagnosis judges
    thousands of frames for their verdicts alone): the perceptual metrics only where the
    policy applies a perceptual threshold
    (:func:`~renderconf.judge.policy.reads_perceptual`), and there one at a time, cheapest
    first, until the verdict is ``fail`` whatever the rest would be (:func:`_lazily`). The
    verdict is the same; a failing one may name fewer failures and carry fewer metrics."""
    problem = validate_frame(frame, case)
    if problem is not None:
        return Verdict("error", problem, failures=[problem])
    profile = judged_profile(case, caps)
    made = caps.checks_made(case)
    comparisons = {p: compare.compare(expected[p], frame, case, all_metrics)
                   for p in REFERENCE_PROFILES}
    if not all_metrics and policy.reads_perceptual(case, profile, made):
        _lazily(case, frame, expected, comparisons, profile, made)
    strict = comparisons["strict"]
    if _tested(case, caps, frame):
        if statistical_expectation is None:
            raise ValueError("judging a statistical target's independent renders needs the "
                             "statistical expectation of the case")
        assert frame.samples is not None
        strict.metrics["statistical"], strict.maps["statistical_t"] = statistical.test(
            frame.samples, statistical_expectation)
    verdict, checks, failures = policy.decide(case, comparisons, profile, made)
    reason = "; ".join(failures[:3]) if failures else ""
    if verdict == "warn" and not reason:
        failing = [c.name for c in checks if not c.passed and c.policy == "strict"]
        reason = "within the weak policy only: " + ", ".join(failing)
    notes = [f"{check} not checked: {why}" for check, why in caps.unchecked(case).items()]
    reason = "; ".join([reason, *notes] if reason else notes)
    return Verdict(verdict, reason, checks, failures, strict.metrics, strict.maps)


def _lazily(case: Case, frame: Frame, expected: dict[str, ReferenceFrame],
            comparisons: dict[str, compare.Comparison], profile: str,
            checks_made: tuple[str, ...]) -> None:
    """The perceptual metrics into ``comparisons``, one at a time
    (:func:`renderconf.judge.compare.perceptual_of`), until the verdict is ``fail`` on what
    is there. That is final: a metric not yet computed is not judged
    (:func:`~renderconf.judge.policy.evaluate_tier`), and one more check can only make a
    tier fail, never pass."""
    steps = {p: compare.perceptual_of(expected[p], frame, case) for p in comparisons}
    for _ in compare.PERCEPTUAL_ORDER:
        if policy.decide(case, comparisons, profile, checks_made)[0] == "fail":
            return
        for p, step in steps.items():
            metrics, maps = next(step)
            comparisons[p].metrics.update(metrics)
            comparisons[p].maps.update(maps)
