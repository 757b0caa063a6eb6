"""Scores: each case's points from its result, by the rubric (docs/grading.md, "Scoring").

A case earns ``credit × points``: the credit of :meth:`Rubric.credit` (1 for pass, a part
of the points for warn, 0 otherwise) and the points of :meth:`Rubric.points`. Under
``not_supported = "exclude"`` a case the submission could not be given is left out of the
total; a case it *declined* (a feature it does not claim, its own not-supported answer)
keeps its points and earns none, so that declining is never worth more than trying
(docs/security.md).

Every point value is a multiple of the rubric's ``round_to`` (:func:`round_points`, the one
rounding): a case's worth is rounded (a stage's ``total`` apportioned so that its shares
still add up to it, :meth:`Rubric.max_points`), a case's earned points are
``credit × worth`` rounded, and every total — a stage's, the submission's, a likely
cause's cost — is the sum of those rounded parts (:func:`sum_points`), so that the
numbers on a sheet add up.

Where the maximum is below the rubric's (cases excluded as not supported), the sheet says
by how much and why (:meth:`SubmissionScore.maximum_text`).

The likely causes of a submission's failures are its run's findings (docs/diagnosis.md),
each with the points it costs: the points lost on the cases it explains
(:func:`likely_causes`); each case says the mistake its frame matches.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from renderconf.model.case import STAGES, Case
from renderconf.reports.causes import diagnosis_view, target_findings
from renderconf.running.results import FAILING, VERDICTS, Result

from .rubric import DEFAULT_STEP, Rubric, points_text, round_points, sum_points

SCORE_SCHEMA = "renderconf.score/1"
#: (FAILING, the run's failing verdicts, are failures whatever the points; a ``warn`` or a
#: declined ``not-supported`` case counts as failing when it loses points.)
#: What a case excluded from the total was, in words.
EXCLUDED_WHY = "not supported by what the submission could render; rubric not_supported " \
               "= \"exclude\""


@dataclass
class CaseScore:
    case_id: str
    title: str
    stage: str
    verdict: str
    points: float  # earned
    max_points: float  # 0 for an excluded case
    hidden: bool = False
    excluded: bool = False
    credit: str = ""  # how the points were computed
    reason: str = ""
    failures: list[str] = field(default_factory=list)
    page: str | None = None  # the case's page in report/, relative to the score sheet
    judged_as: str = ""  # the tolerance profile the rubric judged it with
    judged_by: str = ""  # what set that profile: "the case file" or the rubric's key
    #: the known mistake the case's frame matches (mistake, title, fix, reads, …:
    #: :func:`renderconf.reports.causes.diagnosis_view`), or None
    likely_cause: dict[str, Any] | None = None
    why: str = ""  # the case file's ``why``: what the case tests, and why it matters

    @property
    def lost(self) -> bool:
        """Whether it counts as failing: a case in the total that failed, or that earned
        less than its points (a warn with partial credit, a declined case)."""
        return not self.excluded and (self.verdict in FAILING or
                                      self.points < self.max_points)

    def public(self) -> dict[str, Any]:
        """What the student's files may say: everything for a visible case; id, title,
        stage, verdict and points for a hidden one."""
        d = asdict(self)
        if self.hidden:
            for k in ("credit", "reason", "failures", "page", "judged_as", "judged_by",
                      "likely_cause", "why"):
                d.pop(k)
        return d


@dataclass
class SubmissionScore:
    name: str
    kind: str
    score: float
    max_score: float
    cases: list[CaseScore]
    error: str = ""  # the submission's own problem (malformed, build failed)
    grader_error: str = ""  # a crash of the grading itself (not the student's doing)
    seconds: float = 0.0
    #: how it was judged beyond each case's profile: for a command submission, the
    #: precision the rubric judged it at and what its submission.toml claimed
    judging: dict[str, Any] = field(default_factory=dict)
    #: the likely causes of its failures, most likely first (:func:`likely_causes`)
    findings: list[dict[str, Any]] = field(default_factory=list)
    #: the rubric's ``round_to``: every point value is a multiple of it
    step: float = DEFAULT_STEP
    #: the rubric's maximum, with no case excluded; None: ``max_score``
    full_max: float | None = None

    @property
    def rubric_max(self) -> float:
        """The most the rubric gives for these cases when none is excluded."""
        return self.max_score if self.full_max is None else self.full_max

    def excluded(self) -> list[CaseScore]:
        """The cases left out of the total (not supported, ``not_supported = "exclude"``)."""
        return [c for c in self.cases if c.excluded]

    def failing(self) -> list[CaseScore]:
        """The cases that failed or lost points (:attr:`CaseScore.lost`), in order."""
        return [c for c in self.cases if c.lost]

    def maximum_text(self, ids: bool = True) -> str:
        """Why the maximum is what it is: ``maximum 13 of 15: 1 case excluded (why): id``
        (without the ids when ``ids`` is false) when cases were excluded, else
        ``maximum 15 (no case excluded)``."""
        out = self.excluded()
        if not out:
            return f"maximum {points_text(self.max_score)} (no case excluded)"
        head = (f"maximum {points_text(self.max_score)} of {points_text(self.rubric_max)}: "
                f"{len(out)} case{'s' if len(out) != 1 else ''} excluded ({EXCLUDED_WHY})")
        return f"{head}: {', '.join(c.case_id for c in out)}" if ids else head

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(VERDICTS, 0)
        for c in self.cases:
            out[c.verdict] += 1
        return out

    def stages(self) -> dict[str, dict[str, Any]]:
        """Per stage with cases: points earned, points possible, cases per verdict."""
        out: dict[str, dict[str, Any]] = {}
        for s in STAGES:
            mine = [c for c in self.cases if c.stage == s]
            if not mine:
                continue
            out[s] = {"score": sum_points((c.points for c in mine), self.step),
                      "max_score": sum_points((c.max_points for c in mine), self.step),
                      "counts": {v: sum(c.verdict == v for c in mine) for v in VERDICTS},
                      "failing": [c.case_id for c in mine if c.lost]}
        return out

    def to_json(self) -> dict[str, Any]:
        """``score.json`` (schema :data:`SCORE_SCHEMA`); each case as
        :meth:`CaseScore.public` says it."""
        step = self.step
        return {"schema": SCORE_SCHEMA, "submission": self.name, "kind": self.kind,
                "score": round_points(self.score, step),
                "max_score": round_points(self.max_score, step),
                "rubric_max_score": round_points(self.rubric_max, step), "round_to": step,
                "maximum": self.maximum_text(),
                "excluded": [c.case_id for c in self.excluded()],
                "failing": [c.case_id for c in self.failing()],
                # the trace stays with the instructor (_hidden/NAME/grader-error.txt)
                "error": self.error, "grader_error": bool(self.grader_error),
                "seconds": round(self.seconds, 3), "counts": self.counts(),
                "stages": self.stages(), "judging": self.judging,
                "findings": list(self.findings),
                "cases": [c.public() for c in self.cases]}


    @classmethod
    def from_json(cls, document: Mapping[str, Any]) -> SubmissionScore:
        """The score a ``score.json`` (:meth:`to_json`) was written from, as far as that
        says it: every number as written, a hidden case by what the student's file keeps
        of it, the grader's failure as ``"yes"`` (its trace is the instructor's, in the
        hidden folder). What the gradebook reads of a submission not regraded."""
        if document.get("schema") != SCORE_SCHEMA:
            raise ValueError(f"schema: expected {SCORE_SCHEMA!r}, got "
                             f"{document.get('schema')!r}")
        return cls(name=document["submission"], kind=document["kind"],
                   score=document["score"], max_score=document["max_score"],
                   cases=[CaseScore(**c) for c in document["cases"]],
                   error=document["error"],
                   grader_error="yes" if document["grader_error"] else "",
                   seconds=document["seconds"], judging=document["judging"],
                   findings=document["findings"], step=document["round_to"],
                   full_max=document["rubric_max_score"])


def score_results(rubric: Rubric, cases: Sequence[Case], results: Mapping[str, Result],
                  hidden: Iterable[str] = (), declined: Iterable[str] = ()
                  ) -> list[CaseScore]:
    """Each case's points from its result (a case without one is an error): the credit
    of :meth:`Rubric.credit` times the points of :meth:`Rubric.max_points`, rounded to
    the rubric's step, with the
    not-supported cases excluded first when the rubric says so — but never those in
    ``declined``, which the submission chose not to render
    (:func:`renderconf.grading.submission.declined_cases`): they
    keep their points and earn none."""
    hidden = set(hidden)
    declined = set(declined)
    results = dict(results)
    for c in cases:
        if c.id not in results:
            results[c.id] = Result(c.id, "", c.stage, c.case.title, "error",
                                   reason="no result: the run ended before this case")
    exclude = rubric.head.not_supported == "exclude"
    excluded = {c.id for c in cases if results[c.id].verdict == "not-supported"
                and c.id not in declined} if exclude else set()
    points = rubric.max_points(cases, excluded)
    out = []
    for c in cases:
        r = results[c.id]
        if c.id in excluded:
            credit, note = 0.0, ("not-supported: excluded from the total (rubric "
                                 "not_supported = \"exclude\")")
        elif c.id in declined and exclude:
            credit, note = 0.0, ("not-supported: no points (the submission declined the "
                                 "case: a feature it does not claim, or its own "
                                 "not-supported answer; only what the job protocol cannot "
                                 "carry is excluded)")
        else:
            credit, note = rubric.credit(r)
        profile, source = rubric.profile(c)
        out.append(CaseScore(c.id, c.case.title, c.stage, r.verdict,
                             round_points(credit * points[c.id], rubric.step),
                             points[c.id], hidden=c.id in hidden, excluded=c.id in excluded,
                             credit=note, reason=r.reason, failures=list(r.failures),
                             judged_as=profile, judged_by=source,
                             likely_cause=diagnosis_view(r.diagnosis)
                             if r.verdict in ("fail", "warn", "error") else None,
                             why=c.case.why.strip()))
    return out


def submission_score(rubric: Rubric, cases: Sequence[Case], scores: Sequence[CaseScore],
                     name: str, kind: str, **extra: Any) -> SubmissionScore:
    """A submission's score from its cases' (:func:`score_results` on ``cases``): the
    total and the maximum as sums of the rounded parts (:func:`sum_points`), and the
    rubric's maximum with no case excluded, which :meth:`SubmissionScore.maximum_text`
    compares it with. ``extra``: the other fields of :class:`SubmissionScore`."""
    step = rubric.step
    return SubmissionScore(name, kind, sum_points((s.points for s in scores), step),
                           sum_points((s.max_points for s in scores), step), list(scores),
                           step=step,
                           full_max=sum_points(rubric.max_points(cases).values(), step),
                           **extra)


#: What a score file keeps of a finding (docs/diagnosis.md), besides its points.
FINDING_KEYS = ("mistake", "title", "explanation", "fix", "reads", "explains",
                "contradicts", "confidence", "rank", "kind", "parts")


def likely_causes(findings: Iterable[Any], target: str, cases: Sequence[CaseScore],
                  step: float = DEFAULT_STEP) -> list[dict[str, Any]]:
    """The findings of ``target`` (a run's ``findings``), most likely first, each with
    ``points``: what it costs, the points lost on the scored cases it explains (a case
    explained by two findings counts for both). Cases it names that are not scored here
    (hidden ones run apart) are left out of ``explains``, so that a student's file names
    only the cases it shows."""
    by_id = {c.case_id: c for c in cases if not c.hidden}
    out = []
    for f in target_findings(findings, target):
        explains = [c for c in f["explains"] if c in by_id]
        lost = sum_points((by_id[c].max_points - by_id[c].points for c in explains
                           if not by_id[c].excluded), step)
        out.append({**{k: f[k] for k in FINDING_KEYS}, "explains": explains,
                    "contradicts": [c for c in f["contradicts"] if c in by_id],
                    "points": lost})
    return out
