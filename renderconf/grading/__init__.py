"""Grading: a class's submissions through the suite, scored by a rubric (docs/grading.md).

- :class:`Rubric` — points per stage and per case (id or glob; later entries override),
  the tolerance profile each case is judged with and the rasterizer precision a command
  submission may claim (judging is the grader's decision, never the submission's),
  partial credit as a function of the verdict and the metrics (:meth:`Rubric.credit`),
  read from TOML by :func:`load_rubric` with ``file: key: expected`` errors
  (:class:`RubricError`).
- :func:`load_submission` — one submission folder (``submission.toml``: a command, or a
  vertex and fragment shader) as the target it is run as; a missing or malformed file is
  an error of that submission, never an exception. A submission that says how it is to be
  judged (``judged_as``, ``informative``) is refused.
- :func:`grade_submission` — one submission: its optional build, one run of the visible
  cases and one of the hidden cases (both with the shared :class:`ReferenceCache`), and
  its outputs: ``report/`` (the run's HTML report), ``score.json``, ``score.html`` and a
  Gradescope ``results.json``.
- :func:`grade_all` — every submission of a folder, ``jobs`` at a time (threads; each
  submission is its own :func:`renderconf.running.runner.run`), and ``gradebook.csv``. A broken
  submission, or a crash while grading one, never stops the others.

Hidden cases run into ``OUT/_hidden/SUBMISSION/`` (the instructor's full report). The
student's folder ``OUT/SUBMISSION/`` names them only by id, title, stage, verdict and
points: no reason, failures, logs or images, since a reason or a log can carry what the
student's program printed, and the program is given the whole case.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import fnmatch
import math
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from renderconf.errors import UsageError
from renderconf.model.case import STAGES, Case, CaseError, load_case, read_toml, validation_problems
from renderconf.running.renderers import Limits
from renderconf.running.results import VERDICTS, Result, Run, write_json

SUBMISSION_FILE = "submission.toml"
#: the target name of a command submission in its report
COMMAND_TARGET = "submission"
SCORE_SCHEMA = "renderconf.score/1"
#: Names in the output folder that are not submissions' folders.
HIDDEN_FOLDER = "_hidden"
GRADEBOOK = "gradebook.csv"
#: What grading writes into a submission's output folder (removed first when regraded).
SUBMISSION_OUTPUTS = ("score.json", "score.html", "results.json", "report", "build.log")
DEFAULT_BUILD_TIMEOUT_S = 300.0
GRADESCOPE_VISIBILITY = ("visible", "hidden", "after_due_date", "after_published")
#: first tier → second tier of a profile that can warn (renderconf.judge.policy.PROFILE_TIERS)
WARN_TIERS = (("strict", "weak"), ("perceptual", "perceptual-warn"))
RUBRIC_DOC = "the rubric format; see docs/grading.md"
SUBMISSION_DOC = "the submission format; see docs/grading.md"


class RubricError(CaseError):
    """A rubric that cannot be used: ``file: key: what was expected`` per problem."""


# --------------------------------------------------------------------------------------
# The rubric
# --------------------------------------------------------------------------------------

#: The tolerance profiles a rubric may judge a case with (a case file's own profiles).
PROFILES = ("strict", "weak", "perceptual")
#: What a command submission may claim about its rasterizer when the rubric has no
#: ``[precision]``: the reference's own (8 subpixel bits, the left-bottom tie rule).
DEFAULT_SUBPIXEL_BITS: tuple[int | str, ...] = (8,)
DEFAULT_TIE_RULES: tuple[str, ...] = ("left-bottom",)
#: Claims of a submission.toml that choose how it is judged, not what it can render.
JUDGING_CLAIMS = ("judged_as", "informative")


@dataclass(frozen=True)
class StageRule:
    """``points``: each case of the stage is worth this many; ``total``: the stage's cases
    share this many, in proportion to their points (then weights); ``judged_as``: the
    profile its cases are judged with."""

    points: float | None = None
    total: float | None = None
    judged_as: str | None = None


@dataclass(frozen=True)
class CaseRule:
    match: str  # a case id or an fnmatch glob on ids
    points: float | None  # None: the entry sets only the profile
    key: str  # where it is in the rubric file, for messages
    judged_as: str | None = None


@dataclass(frozen=True)
class Rubric:
    file: str = "<rubric>"
    title: str = "renderconf grading"
    #: the library cases graded (ids or globs); None: the whole library (hidden cases
    #: are always graded)
    cases: tuple[str, ...] | None = None
    stages: Mapping[str, StageRule] = field(default_factory=dict)
    rules: tuple[CaseRule, ...] = ()
    #: "zero": a not-supported case earns 0 of its points; "exclude": it is left out of
    #: the total (its points count neither for nor against)
    not_supported: str = "zero"
    #: "ramp" (see :meth:`credit`), "full", or a fixed fraction of the points
    warn: str | float = "ramp"
    #: the ramp's credit at the end of the warn band
    warn_floor: float = 0.5
    #: Gradescope visibility of the hidden cases' tests
    hidden_visibility: str = "after_published"
    #: a command submission's limits per case (renderconf.running.renderers.Limits): what it gets
    #: where its submission.toml says nothing, and the most it may ask for
    limits: Mapping[str, Any] = field(default_factory=lambda: Limits().model_dump())
    #: the profile every case is judged with unless a stage or case entry says otherwise;
    #: None: each case file's own
    judged_as: str | None = None
    #: the rasterizer precision a command submission may claim; the first of each is what
    #: it is judged at when its submission.toml claims nothing
    subpixel_bits: tuple[int | str, ...] = DEFAULT_SUBPIXEL_BITS
    tie_rules: tuple[str, ...] = DEFAULT_TIE_RULES

    def limits_for(self, asked: Mapping[str, Any]) -> dict[str, Any]:
        """The limits a submission that asks for ``asked`` runs with: each the smaller of
        what it asks and the rubric's (CPU time defaults to the wall time)."""
        caps = dict(self.limits)
        if caps.get("cpu_s") is None:
            caps["cpu_s"] = caps["wall_s"]
        return {k: min(asked[k], cap) if asked.get(k) is not None else cap
                for k, cap in caps.items()}

    # --- points ---------------------------------------------------------------------

    def points(self, cases: Sequence[Case], excluded: Iterable[str] = ()
               ) -> dict[str, float]:
        """The points each case is worth: its case file's ``[grading] points`` (1 unless
        set), replaced by its stage's ``points``, then by every ``[[cases]]`` entry that
        matches it, in order (the last wins); a stage with a ``total`` then shares that
        total among its cases in proportion to those points. ``excluded`` cases (not
        supported, under ``not_supported = "exclude"``) are worth 0 and take no share."""
        excluded = set(excluded)
        out: dict[str, float] = {}
        for case in cases:
            p = float(case.grading.points)
            rule = self.stages.get(case.stage)
            if rule is not None and rule.points is not None:
                p = rule.points
            for r in self.rules:
                if r.points is not None and matches(r.match, case.id):
                    p = r.points
            out[case.id] = 0.0 if case.id in excluded else p
        for stage, rule in self.stages.items():
            if rule.total is None:
                continue
            ids = [c.id for c in cases if c.stage == stage]
            weight = sum(out[i] for i in ids)
            for i in ids:
                out[i] = rule.total * out[i] / weight if weight > 0 else 0.0
        return out

    # --- judging --------------------------------------------------------------------

    def profile(self, case: Case) -> tuple[str, str]:
        """The tolerance profile ``case`` is judged with, and what set it: its case file's
        ``[tolerance] profile``, replaced by the rubric's ``judged_as``, then its stage's,
        then every ``[[cases]]`` entry with a ``judged_as`` that matches it (the last
        wins)."""
        profile, source = case.tolerance.profile, "the case file"
        if self.judged_as is not None:
            profile, source = self.judged_as, "rubric.judged_as"
        rule = self.stages.get(case.stage)
        if rule is not None and rule.judged_as is not None:
            profile, source = rule.judged_as, f"stages.{case.stage}.judged_as"
        for r in self.rules:
            if r.judged_as is not None and matches(r.match, case.id):
                profile, source = r.judged_as, r.key.removesuffix(".match") + ".judged_as"
        return profile, source

    def judged(self, case: Case) -> Case:
        """``case`` as the rubric judges it: with the profile of :meth:`profile`."""
        profile, _ = self.profile(case)
        if profile == case.tolerance.profile:
            return case
        return case.model_copy(update={"tolerance": case.tolerance.model_copy(
            update={"profile": profile})})

    def precision_for(self, claimed: Mapping[str, Any]) -> tuple[dict[str, Any],
                                                                 list[tuple[str, str]]]:
        """The precision a command submission is judged at (``subpixel_bits``,
        ``tie_rule``) from what its submission.toml claims (a key it does not set is
        absent or None), and a problem for each claim the rubric does not allow."""
        decided: dict[str, Any] = {}
        problems: list[tuple[str, str]] = []
        for key, allowed in (("subpixel_bits", self.subpixel_bits),
                             ("tie_rule", self.tie_rules)):
            asked = claimed.get(key)
            if asked is None:
                decided[key] = allowed[0]
            elif asked in allowed:
                decided[key] = asked
            else:
                problems.append((f"capabilities.{key}", f"the rubric allows "
                                 f"{', '.join(map(repr, allowed))}, got {asked!r} (the "
                                 "precision a submission is judged at is the grader's "
                                 "decision: its [precision])"))
        return decided, problems

    def check_patterns(self, ids: Iterable[str], library_ids: Iterable[str] = ()) -> None:
        """Every pattern of the rubric names at least one of ``ids`` (a typo in a glob
        would silently grade nothing); its ``cases`` selection, one of ``library_ids``
        when given (it selects library cases only)."""
        ids = list(ids)
        library_ids = list(library_ids)
        problems = []
        for i, pattern in enumerate(self.cases or ()):
            if not any(matches(pattern, x) for x in library_ids or ids):
                problems.append((f"rubric.cases[{i}]", f"expected a case id or glob that "
                                 f"names a case of the library; {pattern!r} names none"))
        for r in self.rules:
            if not any(matches(r.match, x) for x in ids):
                problems.append((r.key, f"expected a case id or glob that names a case; "
                                 f"{r.match!r} names none"))
        if problems:
            raise RubricError(self.file, problems)

    # --- partial credit ---------------------------------------------------------------

    def credit(self, result: Result) -> tuple[float, str]:
        """The fraction of a case's points a result earns, and how it was computed.

        ``pass`` 1; ``fail``, ``error`` and ``not-supported`` 0 (an excluded
        not-supported case has no points at all: see :meth:`score_case`); ``warn``
        follows :attr:`warn`. The ramp: for each check that fails the first tier of the
        case's policy (``strict``, or ``perceptual``) with value ``v`` over limit ``a``,
        the same check of the second tier (``weak``, ``perceptual-warn``) has limit
        ``b``; its position in the warn band is ``t = clamp((v − a)/(b − a), 0, 1)``, or
        1 where ``b ≤ a`` (a band of no width on that scale: the tiers differ in their
        tolerance intervals, not in the count they allow). The credit is
        ``1 − (1 − warn_floor) · max t``: full points just past the strict limit, down
        to ``warn_floor`` at the weak limit.
        """
        v = result.verdict
        if v == "pass":
            return 1.0, "pass: full points"
        if v != "warn":
            return 0.0, f"{v}: no points"
        if self.warn == "full":
            return 1.0, "warn: full points (rubric warn = \"full\")"
        if not isinstance(self.warn, str):
            return float(self.warn), f"warn: {float(self.warn):g} of the points " \
                                     f"(rubric warn = {float(self.warn):g})"
        t, notes = warn_position(result)
        c = 1.0 - (1.0 - self.warn_floor) * t
        return c, (f"warn: {c:.3g} of the points = 1 − (1 − {self.warn_floor:g}) × "
                   f"{t:.3g} into the warn band ({'; '.join(notes)})")


def warn_position(result: Result) -> tuple[float, list[str]]:
    """How far into the warn band a ``warn`` result is: ``max t`` over the checks failing
    the first tier (see :meth:`Rubric.credit`), with a note per check."""
    tiers = [(second, failing) for first, second in WARN_TIERS
             if (failing := [c for c in result.checks if c.policy == first and not c.passed])]
    if not tiers:
        return 1.0, ["no failing first-tier check recorded: taken as the end of the band"]
    second, failing = tiers[0]
    t_max = 0.0
    notes = []
    for c in failing:
        partner = next((d for d in result.checks if d.policy == second and d.name == c.name),
                       None)
        if partner is None or partner.limit <= c.limit:
            t = 1.0
            notes.append(f"{c.name} = {c.value:g} over {c.limit:g}, a band of no width: t = 1")
        else:
            t = min(1.0, max(0.0, (c.value - c.limit) / (partner.limit - c.limit)))
            notes.append(f"{c.name} = {c.value:g} in [{c.limit:g}, {partner.limit:g}]: "
                         f"t = {t:.3g}")
        t_max = max(t_max, t)
    return t_max, notes


def matches(pattern: str, case_id: str) -> bool:
    return pattern == case_id or fnmatch.fnmatchcase(case_id, pattern)


_RUBRIC_KEYS = {"rubric", "stages", "cases", "gradescope", "limits", "precision"}
_RUBRIC_TABLE_KEYS = {"title", "cases", "not_supported", "warn", "warn_floor", "judged_as"}
_STAGE_KEYS = ("points", "total", "judged_as")
_CASE_KEYS = ("match", "points", "judged_as")


def _number(value: Any) -> bool:
    """A number as a file may give one: an integer or a float, finite; never a string or a
    boolean (no coercion)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def non_finite(data: Any) -> list[tuple[str, str]]:
    """Every NaN or infinity in a parsed TOML file, as (key path, what was expected): no
    file of renderconf's may hold one. Walks the tables and arrays without recursion."""
    problems: list[tuple[str, str]] = []
    todo: list[tuple[str, Any]] = [("", data)]
    while todo:
        key, value = todo.pop()
        if isinstance(value, float) and not math.isfinite(value):
            problems.append((key, f"expected a finite number, got {value!r}"))
        elif isinstance(value, Mapping):
            todo.extend((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            todo.extend((f"{key}[{i}]", v) for i, v in enumerate(value))
    return sorted(problems)


def _profile_problem(value: Any) -> str | None:
    if value is None or value in PROFILES:
        return None
    return f"expected a profile: one of {', '.join(PROFILES)}, got {value!r}"


def _choices(value: Any, valid: Callable[[Any], bool]) -> tuple[Any, ...] | None:
    """A value or a non-empty list of values, each ``valid``, as a tuple; None if not."""
    items = value if isinstance(value, list) else [value]
    if not items or not all(valid(v) for v in items):
        return None
    return tuple(dict.fromkeys(items))


def _subpixel_bits(v: Any) -> bool:
    return v == "float" or (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 16)


def parse_rubric(data: Mapping[str, Any], file: str | Path = "<rubric>") -> Rubric:
    """Validate a rubric given as a mapping (the parsed TOML); raises :class:`RubricError`
    naming every problem. No coercion: a number given as a string or a boolean is refused,
    and so is NaN or infinity anywhere."""
    file = str(file)
    problems: list[tuple[str, str]] = non_finite(data)
    said = {k for k, _ in problems}  # a key with a non-finite number: said once

    def bad(key: str, what: str) -> None:
        if key not in said:
            problems.append((key, what))

    for k in data:
        if k not in _RUBRIC_KEYS:
            bad(k, f"unknown key (not part of {RUBRIC_DOC})")
    head = data.get("rubric", {})
    if not isinstance(head, Mapping):
        bad("rubric", "expected a table")
        head = {}
    for k in head:
        if k not in _RUBRIC_TABLE_KEYS:
            bad(f"rubric.{k}", f"unknown key (not part of {RUBRIC_DOC})")
    title = head.get("title", Rubric.title)
    if not isinstance(title, str) or not title.strip():
        bad("rubric.title", "expected a non-empty string")
    selection = head.get("cases")
    if selection is not None and (not isinstance(selection, list) or not selection or
                                  not all(isinstance(s, str) and s for s in selection)):
        bad("rubric.cases", "expected a non-empty list of case ids or globs")
        selection = None
    not_supported = head.get("not_supported", "zero")
    if not_supported not in ("zero", "exclude"):
        bad("rubric.not_supported", f"expected \"zero\" or \"exclude\", got {not_supported!r}")
    warn = head.get("warn", "ramp")
    if not (warn in ("ramp", "full") or (_number(warn) and 0 <= warn <= 1)):
        bad("rubric.warn", f"expected \"ramp\", \"full\" or a fraction in [0, 1], "
                           f"got {warn!r}")
    floor = head.get("warn_floor", 0.5)
    if not (_number(floor) and 0 <= floor <= 1):
        bad("rubric.warn_floor", f"expected a fraction in [0, 1], got {floor!r}")
    judged_as = head.get("judged_as")
    if (why := _profile_problem(judged_as)) is not None:
        bad("rubric.judged_as", why)
        judged_as = None

    stages = _parse_stages(data.get("stages", {}), bad)
    rules = _parse_case_rules(data.get("cases", []), bad)
    bits, ties = _parse_precision(data.get("precision", {}), bad)

    gs = data.get("gradescope", {})
    if not isinstance(gs, Mapping):
        bad("gradescope", "expected a table")
        gs = {}
    for k in gs:
        if k != "hidden_visibility":
            bad(f"gradescope.{k}", f"unknown key (expected hidden_visibility; {RUBRIC_DOC})")
    visibility = gs.get("hidden_visibility", "after_published")
    if visibility not in GRADESCOPE_VISIBILITY:
        bad("gradescope.hidden_visibility",
            f"expected one of {', '.join(GRADESCOPE_VISIBILITY)}, got {visibility!r}")
    limits = Limits().model_dump()
    try:
        limits = Limits.model_validate(data.get("limits", {}), strict=True).model_dump()
    except ValidationError as exc:
        for key, what in validation_problems(exc, "limits", RUBRIC_DOC):
            bad(key, what)
    if problems:
        raise RubricError(file, problems)
    return Rubric(file=file, title=str(title).strip(), limits=limits,
                  cases=tuple(selection) if selection else None, stages=stages,
                  rules=tuple(rules), not_supported=str(not_supported),
                  warn=warn if isinstance(warn, str) else float(warn),
                  warn_floor=float(floor), hidden_visibility=str(visibility),
                  judged_as=judged_as, subpixel_bits=bits, tie_rules=ties)


Bad = Callable[[str, str], None]


def _parse_stages(table: Any, bad: Bad) -> dict[str, StageRule]:
    """``[stages]``: stage = points, or stage = {points, total, judged_as}."""
    stages: dict[str, StageRule] = {}
    if not isinstance(table, Mapping):
        bad("stages", "expected a table: stage = points, or stage = {points = …, total = …, "
                      "judged_as = …}")
        return stages
    for stage, spec in table.items():
        key = f"stages.{stage}"
        if stage not in STAGES:
            bad(key, f"expected a stage: one of {', '.join(STAGES)}")
            continue
        if _number(spec):
            spec = {"points": spec}
        if not isinstance(spec, Mapping) or not spec:
            bad(key, "expected points per case, or a table with points, total and/or "
                     "judged_as")
            continue
        values: dict[str, Any] = {}
        for k, v in spec.items():
            if k not in _STAGE_KEYS:
                bad(f"{key}.{k}", f"unknown key (expected points, total or judged_as; "
                                  f"{RUBRIC_DOC})")
            elif k == "judged_as":
                if (why := _profile_problem(v)) is not None:
                    bad(f"{key}.{k}", why)
                else:
                    values[k] = v
            elif not (_number(v) and v >= 0):
                bad(f"{key}.{k}", f"expected a number ≥ 0, got {v!r}")
            else:
                values[k] = float(v)
        stages[stage] = StageRule(values.get("points"), values.get("total"),
                                  values.get("judged_as"))
    return stages


def _parse_case_rules(entries: Any, bad: Bad) -> list[CaseRule]:
    """``[[cases]]``: each a match and its points, its judged_as, or both."""
    rules: list[CaseRule] = []
    if not isinstance(entries, list):
        bad("cases", "expected [[cases]] entries, each with match and points or judged_as")
        return rules
    for i, entry in enumerate(entries):
        key = f"cases[{i}]"
        if not isinstance(entry, Mapping):
            bad(key, "expected a table with match and points or judged_as")
            continue
        for k in entry:
            if k not in _CASE_KEYS:
                bad(f"{key}.{k}", f"unknown key (expected match, points and judged_as; "
                                  f"{RUBRIC_DOC})")
        match = entry.get("match")
        points = entry.get("points")
        judged_as = entry.get("judged_as")
        ok = True
        if not isinstance(match, str) or not match:
            bad(f"{key}.match", "expected a case id or a glob on ids (required)")
            ok = False
        if points is None and judged_as is None:
            bad(f"{key}.points", "expected a number ≥ 0 (required unless the entry has a "
                                 "judged_as)")
            ok = False
        elif points is not None and not (_number(points) and points >= 0):
            bad(f"{key}.points", f"expected a number ≥ 0, got {points!r}")
            ok = False
        if (why := _profile_problem(judged_as)) is not None:
            bad(f"{key}.judged_as", why)
            ok = False
        if ok:
            rules.append(CaseRule(match, None if points is None else float(points),
                                  f"{key}.match", judged_as))
    return rules


def _parse_precision(table: Any, bad: Bad) -> tuple[tuple[Any, ...], tuple[str, ...]]:
    """``[precision]``: the subpixel bits and tie rules a command submission may claim."""
    from renderconf.reference_impl.raster import TIE_RULES

    if not isinstance(table, Mapping):
        bad("precision", "expected a table with subpixel_bits and/or tie_rule")
        return DEFAULT_SUBPIXEL_BITS, DEFAULT_TIE_RULES
    for k in table:
        if k not in ("subpixel_bits", "tie_rule"):
            bad(f"precision.{k}", f"unknown key (expected subpixel_bits or tie_rule; "
                                  f"{RUBRIC_DOC})")
    bits: tuple[Any, ...] | None = DEFAULT_SUBPIXEL_BITS
    if "subpixel_bits" in table:
        bits = _choices(table["subpixel_bits"], _subpixel_bits)
        if bits is None:
            bad("precision.subpixel_bits", "expected subpixel bits (an integer 0 to 16, or "
                "\"float\") or a non-empty list of them, got "
                f"{table['subpixel_bits']!r}")
    ties: tuple[Any, ...] | None = DEFAULT_TIE_RULES
    if "tie_rule" in table:
        ties = _choices(table["tie_rule"], lambda v: isinstance(v, str) and v in TIE_RULES)
        if ties is None:
            bad("precision.tie_rule", f"expected a tie rule (one of {', '.join(TIE_RULES)}) "
                f"or a non-empty list of them, got {table['tie_rule']!r}")
    return bits or DEFAULT_SUBPIXEL_BITS, tuple(ties or DEFAULT_TIE_RULES)


def load_rubric(path: str | Path) -> Rubric:
    path = Path(path)
    return parse_rubric(read_toml(path, RubricError), path)


# --------------------------------------------------------------------------------------
# Submissions
# --------------------------------------------------------------------------------------

@dataclass
class Submission:
    """One submission folder, as the target its cases run on."""

    name: str
    folder: Path
    kind: str = ""  # "command" | "shaders"; "" when the folder cannot be graded
    target: str = ""
    options: dict[str, Any] = field(default_factory=dict)
    build: str | None = None
    error: str = ""  # why it cannot be graded (every case is then an error)
    #: the limits its submission.toml asks for (the rubric caps them)
    asked_limits: dict[str, Any] = field(default_factory=dict)
    #: what its submission.toml claims about its rasterizer and features (a key it does
    #: not set: None), shown on its score sheet; the rubric decides what it is judged at
    claims: dict[str, Any] = field(default_factory=dict)


_SUBMISSION_KEYS = {"command", "build", "capabilities", "limits", "env", "float_format",
                    "shaders"}


def load_submission(folder: Path) -> Submission:
    """Read ``folder/submission.toml``; never raises (a problem is the submission's
    ``error``). Neither the folder nor the file may be a link: the grader reads and copies
    them with its own rights, and would reach through a link to what it points at."""
    folder = Path(folder)
    sub = Submission(folder.name, folder)
    path = folder / SUBMISSION_FILE
    if folder.is_symlink():
        sub.error = "the submission folder is a link; expected a folder of its own"
        return sub
    if path.is_symlink():
        sub.error = f"{SUBMISSION_FILE} is a link; expected a file of its own"
        return sub
    if not path.is_file():
        sub.error = f"no {SUBMISSION_FILE} in the submission folder ({SUBMISSION_DOC})"
        return sub
    try:  # messages name the file as the student knows it, not where the grader keeps it
        sub = _parse_submission(sub, read_toml(path, shown=SUBMISSION_FILE),
                                Path(SUBMISSION_FILE))
    except CaseError as exc:
        sub.error = f"malformed {SUBMISSION_FILE}: {exc}"
    return sub


def _parse_submission(sub: Submission, data: dict[str, Any], path: Path) -> Submission:
    """``path``: the file's name in messages. NaN and infinity are refused anywhere, and so
    is any claim about how the submission is judged (:func:`judging_claims`)."""
    problems = non_finite(data)
    problems += [(k, f"unknown key (not part of {SUBMISSION_DOC})")
                 for k in data if k not in _SUBMISSION_KEYS]
    problems += judging_claims(data)
    if ("command" in data) == ("shaders" in data):
        given = "both are given" if "command" in data else "neither is given"
        problems.append(("", "expected either command = \"…\" or shaders = [VERT, FRAG] "
                             f"({given})"))
    if problems:
        raise CaseError(path, problems)
    if "shaders" in data:
        shaders = data["shaders"]
        extra = sorted(k for k in data if k != "shaders")
        if extra:
            raise CaseError(path, [(k, "not used with shaders (a shader submission is "
                                       "graded on the moderngl target)") for k in extra])
        if not (isinstance(shaders, list) and len(shaders) == 2
                and all(isinstance(s, str) and s for s in shaders)):
            raise CaseError(path, [("shaders", "expected [\"VERTEX.vert\", "
                                               "\"FRAGMENT.frag\"], two file names")])
        files = []
        root = sub.folder.resolve()
        for i, s in enumerate(shaders):
            f = (sub.folder / s).resolve()
            if not f.is_relative_to(root):
                raise CaseError(path, [(f"shaders[{i}]", "expected a file inside the "
                                        f"submission folder, got {s!r}")])
            if not f.is_file():
                raise CaseError(path, [(f"shaders[{i}]", f"expected a file; {s!r} does "
                                        "not exist")])
            files.append(str(f))
        sub.kind, sub.target, sub.options = "shaders", "moderngl", {"shaders": files}
        return sub
    build = data.get("build")
    if build is not None and (not isinstance(build, str) or not build.strip()):
        raise CaseError(path, [("build", "expected a command line, e.g. \"make\"")])
    try:
        from renderconf.adapters import external  # noqa: F401  (the target must load)
        from renderconf.running.renderers import parse_renderer
    except ImportError as exc:  # an installation without external renderers
        raise CaseError(path, [("command", f"command submissions need the external target, "
                                           f"which cannot be loaded here ({exc})")]) from None
    table = {k: v for k, v in data.items() if k != "build"}
    sub.options = parse_renderer(table, file=path, key="", base_dir=sub.folder)
    sub.asked_limits = dict(data.get("limits") or {})
    claimed = data.get("capabilities") or {}
    sub.claims = {k: claimed.get(k) for k in ("subpixel_bits", "tie_rule", "features")}
    # any target name that is not built in, with a command among its options, is external
    sub.kind, sub.target, sub.build = "command", COMMAND_TARGET, build
    return sub


def judging_claims(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    """A problem for each thing a submission.toml says about how it is judged rather than
    what it can render (``[capabilities] judged_as``, ``informative``): the profile is the
    rubric's, and every verdict of a submission counts."""
    caps = data.get("capabilities")
    if not isinstance(caps, Mapping):
        return []
    return [(f"capabilities.{k}", "decided by the rubric, not the submission")
            for k in JUDGING_CLAIMS if k in caps]


def find_submissions(folder: Path) -> list[Path]:
    """The submission folders: every sub-folder whose name does not start with ``.`` or
    ``_``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UsageError(f"{folder}: not a folder of submissions")
    subs = sorted((p for p in folder.iterdir()
                   if p.is_dir() and not p.name.startswith((".", "_"))),
                  key=lambda p: p.name)
    if not subs:
        raise UsageError(f"{folder}: no submission folders in it (each submission is a "
                         f"folder with a {SUBMISSION_FILE})")
    clash = [p.name for p in subs if p.name == GRADEBOOK]
    if clash:
        raise UsageError(f"{folder}: a submission may not be named {GRADEBOOK}")
    return subs


# --------------------------------------------------------------------------------------
# Scores
# --------------------------------------------------------------------------------------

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

    def public(self) -> dict[str, Any]:
        """What the student's files may say: everything for a visible case; id, title,
        stage, verdict and points for a hidden one."""
        d = asdict(self)
        if self.hidden:
            for k in ("credit", "reason", "failures", "page", "judged_as", "judged_by"):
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

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(VERDICTS, 0)
        for c in self.cases:
            out[c.verdict] += 1
        return out

    def stages(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for s in STAGES:
            mine = [c for c in self.cases if c.stage == s]
            if not mine:
                continue
            out[s] = {"score": _round(sum(c.points for c in mine)),
                      "max_score": _round(sum(c.max_points for c in mine)),
                      "counts": {v: sum(c.verdict == v for c in mine) for v in VERDICTS}}
        return out

    def to_json(self) -> dict[str, Any]:
        return {"schema": SCORE_SCHEMA, "submission": self.name, "kind": self.kind,
                "score": _round(self.score), "max_score": _round(self.max_score),
                # the trace stays with the instructor (_hidden/NAME/grader-error.txt)
                "error": self.error, "grader_error": bool(self.grader_error),
                "seconds": round(self.seconds, 3), "counts": self.counts(),
                "stages": self.stages(), "judging": self.judging,
                "cases": [c.public() for c in self.cases]}


def _round(x: float) -> float:
    return round(float(x), 4)


def score_results(rubric: Rubric, cases: Sequence[Case], results: Mapping[str, Result],
                  hidden: Iterable[str] = (), declined: Iterable[str] = ()
                  ) -> list[CaseScore]:
    """Each case's points from its result (a case without one is an error): the credit
    of :meth:`Rubric.credit` times the points of :meth:`Rubric.points`, with the
    not-supported cases excluded first when the rubric says so — but never those in
    ``declined``, which the submission chose not to render (:func:`declined_cases`): they
    keep their points and earn none."""
    hidden = set(hidden)
    declined = set(declined)
    results = dict(results)
    for c in cases:
        if c.id not in results:
            results[c.id] = Result(c.id, "", c.stage, c.case.title, "error",
                                   reason="no result: the run ended before this case")
    excluded = {c.id for c in cases if results[c.id].verdict == "not-supported"
                and c.id not in declined} if rubric.not_supported == "exclude" else set()
    points = rubric.points(cases, excluded)
    out = []
    for c in cases:
        r = results[c.id]
        if c.id in excluded:
            credit, note = 0.0, ("not-supported: excluded from the total (rubric "
                                 "not_supported = \"exclude\")")
        elif c.id in declined and rubric.not_supported == "exclude":
            credit, note = 0.0, ("not-supported: no points (the submission declined the "
                                 "case: a feature it does not claim, or its own "
                                 "not-supported answer; only what the job protocol cannot "
                                 "carry is excluded)")
        else:
            credit, note = rubric.credit(r)
        profile, source = rubric.profile(c)
        out.append(CaseScore(c.id, c.case.title, c.stage, r.verdict, credit * points[c.id],
                             points[c.id], hidden=c.id in hidden, excluded=c.id in excluded,
                             credit=note, reason=r.reason, failures=list(r.failures),
                             judged_as=profile, judged_by=source))
    return out


def declined_cases(sub: Submission, cases: Sequence[Case], results: Mapping[str, Result]
                   ) -> set[str]:
    """The not-supported cases a command submission chose not to render: it does not claim
    a feature they need, or its program answered not-supported. Only a case that needs
    what the job protocol cannot carry (renderconf.adapters.external.NOT_IN_PROTOCOL) is
    beyond it. A shader submission chooses nothing: its target decides what it supports."""
    if sub.kind != "command":
        return set()
    from renderconf.adapters.external import NOT_IN_PROTOCOL
    from renderconf.model.capabilities import requirements

    return {c.id for c in cases if c.id in results
            and results[c.id].verdict == "not-supported"
            and not requirements(c) & set(NOT_IN_PROTOCOL)}


# --------------------------------------------------------------------------------------
# Grading one submission
# --------------------------------------------------------------------------------------

#: progress(submission name, the result of one case)
Progress = Callable[[str, Result], None]


@dataclass
class GradeOptions:
    out: Path
    timeout_s: float = 120.0
    build_timeout_s: float = DEFAULT_BUILD_TIMEOUT_S
    jobs: int = 1
    #: folders a command submission's program must not see (the output folder, the
    #: hidden cases, the other submissions); the output folder is always among them
    hide: list[Path] = field(default_factory=list)


def _error_run(cases: Sequence[Case], target: str, reason: str, log: str = "") -> Run:
    meta = {"started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "command": "renderconf grade", "targets": {target: {"available": False,
                                                                 "why": reason}}}
    return Run(meta, [Result(c.id, target, c.stage, c.case.title, "error", reason=reason,
                             log=log) for c in cases])


#: seconds a worker gets beyond its program's wall-time limit (starting, judging)
WORKER_MARGIN_S = 30.0
#: what a build may use besides its time (a compiler needs more than a render)
BUILD_MEMORY_MB = 4096
BUILD_OUTPUT_MB = 1024


def _build_limits(timeout_s: float) -> Any:
    from renderconf.running import sandbox
    return sandbox.Limits(wall_s=timeout_s, cpu_s=timeout_s, memory_mb=BUILD_MEMORY_MB,
                          output_mb=BUILD_OUTPUT_MB)


def run_build(sub: Submission, folder: Path, log_path: Path, timeout_s: float,
              hide: Sequence[Path] = ()) -> str:
    """Run the submission's ``build`` (``/bin/sh -c BUILD``) in ``folder`` (its copy, from
    :func:`stage_copy`), in the same sandbox as its renders (renderconf.running.sandbox: no network,
    ``hide`` out of sight, a scrubbed environment) with ``timeout_s`` of wall and CPU time;
    "" when it worked, else why not. What it printed (the tails of stdout and stderr) goes
    to ``log_path``."""
    from renderconf.running import sandbox
    assert sub.build is not None
    done = sandbox.run(["/bin/sh", "-c", sub.build], folder, _build_limits(timeout_s),
                       hide=[Path(h) for h in hide])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.write_text(f"$ {sub.build}\n{done.stdout}{done.stderr}", encoding="utf-8")
    if done.timed_out:
        return f"build timed out after {timeout_s:g} s (see build.log)"
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:]
        return (f"build failed: {sub.build!r} exited with status {done.returncode}"
                + (f" ({tail[0][:200]})" if tail else "") + " (see build.log)")
    return ""


def _sealed(copy: Path) -> str:
    """Make what the build left read-only to every render (sandbox.seal); "" when done,
    else why it could not be (the submission's doing: a tree nested past any depth)."""
    from renderconf.running import sandbox
    try:
        sandbox.seal(copy)
    except RecursionError:
        return (f"the build left folders nested too deep to read (over "
                f"{sys.getrecursionlimit()} levels)")
    except OSError as exc:
        return f"the build left what cannot be read: {exc}"
    return ""


def stage_copy(sub: Submission, stack: contextlib.ExitStack, build_timeout_s: float
               ) -> tuple[Path | None, str]:
    """A command submission's working copy, for its build and its renders: its folder
    copied into a job directory of the sandbox (its files then readable by the box's user
    whatever their modes; the original never written), removed when ``stack`` closes.
    (the copy, "") or (None, why it could not be copied)."""
    from renderconf.running import sandbox
    try:
        return stack.enter_context(sandbox.job_dir(_build_limits(build_timeout_s),
                                                   copy_of=sub.folder)), ""
    except OSError as exc:  # shutil.Error too: a file it could not read, a full copy
        return None, f"cannot copy the submission for grading: {exc}"


def _run_cases(sub: Submission, cases: Sequence[Case], folder: Path, options: GradeOptions,
               references: Any, progress: Progress | None, failure: str, log: str
               ) -> dict[str, Result]:
    """One run of ``cases`` into ``folder`` (its report written); results by case id."""
    from renderconf import reports
    from renderconf.running import runner
    if not cases:
        return {}
    target = sub.target or "submission"
    if failure:
        the_run = _error_run(cases, target, failure, log)
        folder.mkdir(parents=True, exist_ok=True)
        runner.clear_outputs(folder, runner.RUN_OUTPUTS)
        the_run.save(folder / "results.json")
        if progress is not None:
            for r in the_run.results:
                progress(sub.name, r)
    else:
        # a command submission's program is stopped at its wall-time limit; the worker
        # that runs it gets that and some time more
        wall = sub.options.get("limits", {}).get("wall_s")
        timeout_s = max(options.timeout_s, wall + WORKER_MARGIN_S) if wall else \
            options.timeout_s
        run_options = runner.RunOptions(
            targets=[sub.target], out=folder, timeout_s=timeout_s,
            argv=["renderconf", "grade", sub.name],
            target_options={sub.target: _target_options(sub, options)},
            references=references)
        the_run = runner.run(cases, run_options,
                             progress=(lambda r: progress(sub.name, r)) if progress else None)
    reports.write_all(folder)
    return {r.case_id: r for r in the_run.results}


def _target_options(sub: Submission, options: GradeOptions) -> dict[str, Any]:
    out = dict(sub.options)
    if sub.kind == "command":
        own = sub.folder.resolve()
        out["hide"] = [str(p) for p in dict.fromkeys(
            Path(h).resolve() for h in [options.out, *options.hide]) if p != own]
        # the cases carry the rubric's profiles; the target never overrides them
        out["capabilities"] = {**out.get("capabilities", {}), "judged_as": None,
                               "informative": False}
        out["confine"] = True  # its folder (the copy) and the system's, nothing it names
    return out


def apply_precision(sub: Submission, rubric: Rubric) -> dict[str, Any]:
    """Set the precision a command submission is judged at (:meth:`Rubric.precision_for`)
    in its options, or its error when it claims one the rubric does not allow; return
    what its score sheet says of it: that precision, what it claimed, and the sandbox it
    runs in (where a mechanism is missing, the weaker one is named)."""
    if sub.kind != "command" or sub.error:
        return {}
    from renderconf.running import sandbox
    iso = sandbox.isolation()
    box = {"isolation": f"{iso.kind} ({iso.description})"}
    decided, problems = rubric.precision_for(sub.claims)
    if problems:
        sub.error = f"malformed {SUBMISSION_FILE}: " \
                    f"{CaseError(SUBMISSION_FILE, problems)}"
        return {"claimed": dict(sub.claims), **box}
    sub.options["capabilities"] = {**sub.options.get("capabilities", {}), **decided}
    return {**decided, "claimed": dict(sub.claims), **box}


def grade_submission(sub: Submission, cases: Sequence[Case], hidden: Sequence[Case],
                     rubric: Rubric, options: GradeOptions,
                     references: Any = None, progress: Progress | None = None
                     ) -> SubmissionScore:
    """Grade one submission on ``cases`` (visible) and ``hidden``; write its outputs to
    ``options.out/NAME/`` (and the hidden cases' report to ``options.out/_hidden/NAME/``)."""
    from renderconf.running import runner
    t0 = time.perf_counter()
    if references is None:
        references = runner.ReferenceCache()
    student = options.out / sub.name
    secret = options.out / HIDDEN_FOLDER / sub.name
    student.mkdir(parents=True, exist_ok=True)
    runner.clear_outputs(student, SUBMISSION_OUTPUTS)
    if secret.exists():
        shutil.rmtree(secret)
    judging = apply_precision(sub, rubric)
    failure, log = sub.error, ""
    with contextlib.ExitStack() as stack:
        if sub.kind == "command":
            sub.options["limits"] = rubric.limits_for(sub.asked_limits)
            copy, failure = stage_copy(sub, stack, options.build_timeout_s)
            failure = sub.error or failure
            if copy is not None:
                sub.options["base_dir"] = str(copy)
                if not failure and sub.build:
                    failure = run_build(sub, copy, student / "build.log",
                                        options.build_timeout_s,
                                        _target_options(sub, options).get("hide", []))
                    if failure:
                        log = (student / "build.log").read_text(errors="replace")[-4000:]
                failure = failure or _sealed(copy)
        # every case as the rubric judges it, whatever the case file or the submission says
        visible = _run_cases(sub, [rubric.judged(c) for c in cases], student / "report",
                             options, references, progress, failure, log)
        failure = failure or _unavailable(sub, visible.values())
        secret_results = _run_cases(sub, [rubric.judged(c) for c in hidden],
                                    secret / "report", options, references, progress,
                                    failure, log)
    results = {**visible, **secret_results}
    scores = score_results(rubric, [*cases, *hidden], results, hidden=[c.id for c in hidden],
                           declined=declined_cases(sub, [*cases, *hidden], results))
    for s in scores:
        page = Path("report") / "cases" / _case_page(s.case_id)
        if not s.hidden and (student / page).is_file():
            s.page = page.as_posix()
    result = SubmissionScore(sub.name, sub.kind, sum(s.points for s in scores),
                             sum(s.max_points for s in scores), scores, error=failure,
                             seconds=time.perf_counter() - t0, judging=judging)
    write_submission_outputs(result, student, rubric)
    return result


def _unavailable(sub: Submission, results: Iterable[Result]) -> str:
    """Why the submission's target could not run at all (shaders that do not compile, a
    program that is missing), when that is what every result says; else ""."""
    prefix = f"target {sub.target} unavailable: "
    reasons = {r.reason for r in results if r.verdict != "not-supported"}
    if len(reasons) == 1:
        (reason,) = reasons
        if reason.startswith(prefix):
            return reason.removeprefix(prefix)
    return ""


def _case_page(case_id: str) -> str:
    from renderconf.reports import case_filename

    return case_filename(case_id)


def write_submission_outputs(score: SubmissionScore, folder: Path, rubric: Rubric) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "score.json", score.to_json())
    write_json(folder / "results.json", gradescope(score, rubric))
    (folder / "score.html").write_text(score_sheet(score, rubric), encoding="utf-8")


# --------------------------------------------------------------------------------------
# Gradescope
# --------------------------------------------------------------------------------------

def gradescope(score: SubmissionScore, rubric: Rubric) -> dict[str, Any]:
    """Gradescope's autograder ``results.json``: one test per case (name, score, max_score,
    status, output, visibility, tags); hidden cases say only their verdict and have the
    rubric's ``hidden_visibility``."""
    tests = []
    for c in score.cases:
        test: dict[str, Any] = {
            "name": (f"[hidden] {c.case_id}: {c.title}" if c.hidden
                     else f"{c.case_id}: {c.title}"),
            "score": _round(c.points), "max_score": _round(c.max_points),
            "visibility": rubric.hidden_visibility if c.hidden else "visible",
            "tags": [c.stage] + (["hidden"] if c.hidden else []),
        }
        if not c.excluded:
            test["status"] = "passed" if c.points >= c.max_points else "failed"
        if c.hidden:
            test["output"] = f"verdict: {c.verdict} (a hidden case: no details)"
        else:
            lines = [f"verdict: {c.verdict}", c.credit, f"judged as {c.judged_as} "
                     f"(set by {_source(c.judged_by)})"]
            if c.reason and not c.failures:  # else the reason is the first failures
                lines.append(f"reason: {c.reason}")
            lines += [f"- {f}" for f in c.failures]
            if c.page:
                lines.append(f"details and images: {c.page}")
            test["output"] = "\n".join(lines)
        tests.append(test)
    counts = score.counts()
    summary = [f"{rubric.title}: {_round(score.score):g} / {_round(score.max_score):g}",
               ", ".join(f"{n} {v}" for v, n in counts.items() if n)]
    if score.error:
        summary.append(f"Your submission could not be graded: {score.error}")
    if score.grader_error:
        summary.append("The grader failed on this submission; your instructor has been "
                       "told (score 0 until it is regraded).")
    return {"score": _round(score.score), "max_score": _round(score.max_score),
            "output": "\n".join(summary), "visibility": "visible",
            "stdout_visibility": "hidden", "execution_time": round(score.seconds, 1),
            "tests": tests}


# --------------------------------------------------------------------------------------
# The score sheet
# --------------------------------------------------------------------------------------

_SHEET = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{{ name }}: {{ score }} / {{ max_score }} — {{ title }}</title>
<style>
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; vertical-align: top; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
.pass { background: #d9f2d9; } .warn { background: #fff2c2; } .fail { background: #f8d0d0; }
.error { background: #ecd3f2; } .not-supported { background: #eee; color: #666; }
.err { border: 2px solid #b00; padding: 0.5em 1em; background: #fee; }
ul { margin: 0; padding-left: 1.2em; } .small { color: #666; font-size: 90%; }
</style></head><body>
<h1>{{ title }}</h1>
<p><b>{{ name }}</b> ({{ kind or "ungraded" }}): <b>{{ score }} / {{ max_score }}</b>
points. {{ counts }}</p>
{% if error %}<p class="err">This submission could not be graded: {{ error }}</p>{% endif %}
{% if grader_error %}<p class="err">The grader failed on this submission (not your doing);
the score is 0 until it is regraded.</p>{% endif %}
{% if report %}<p><a href="report/index.html">The full report</a>: every case with the
reference, your image and the difference.</p>{% endif %}
<h2>Judging</h2>
<p id="judging">Each case is judged with the tolerance profile the rubric gives it (the
&ldquo;judged as&rdquo; column); a submission cannot choose it.
{% if precision %}The reference's coverage classes and tolerance intervals are those of
the rasterizer precision it is judged at (within the rubric's [precision]):
<b>{{ precision }}</b>.{% endif %}</p>
{% if claimed %}<p class="small" id="claimed">Your submission.toml claims: {{ claimed }}.
</p>{% endif %}
{% if isolation %}<p class="small" id="isolation">Your program ran in this sandbox:
{{ isolation }}.</p>{% endif %}
<h2>Stages</h2>
<table><tr><th>stage</th><th>points</th><th>of</th>
{% for v in verdicts %}<th>{{ v }}</th>{% endfor %}</tr>
{% for s, st in stages.items() %}<tr><td>{{ s }}</td><td class="n">{{ st.score }}</td>
<td class="n">{{ st.max_score }}</td>
{% for v in verdicts %}<td class="n">{{ st.counts[v] }}</td>{% endfor %}</tr>{% endfor %}
</table>
{% for s, rows in by_stage %}
<h2 id="stage-{{ s }}">{{ s }}</h2>
<table><tr><th>case</th><th>verdict</th><th>points</th><th>judged as</th><th>why</th></tr>
{% for c in rows %}<tr class="{{ c.verdict }}">
<td>{% if c.page %}<a href="{{ c.page }}">{{ c.case_id }}</a>{% else %}{{ c.case_id }}{% endif %}
<div class="small">{{ c.title }}</div></td>
<td>{{ c.verdict }}</td>
<td class="n">{{ "%g"|format(c.points|round(3)) }} / {{ "%g"|format(c.max_points|round(3)) }}</td>
<td>{% if not c.hidden %}{{ c.judged_as }}
<div class="small">set by {{ source(c.judged_by) }}</div>{% endif %}</td>
<td>{% if c.hidden %}<span class="small">a hidden case: no details</span>{% else %}
<div class="small">{{ c.credit }}</div>
{% if c.reason and not c.failures %}<div>{{ c.reason }}</div>{% endif %}
{% if c.failures %}<ul>{% for f in c.failures %}<li>{{ f }}</li>{% endfor %}</ul>{% endif %}
{% endif %}</td></tr>{% endfor %}
</table>{% endfor %}
<p class="small">Graded by renderconf; rubric {{ rubric_name }}. Partial credit: see
docs/grading.md.</p>
</body></html>
"""


def score_sheet(score: SubmissionScore, rubric: Rubric) -> str:
    """``score.html``: self-contained (no scripts, no external files), every text
    escaped."""
    import jinja2

    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    counts = score.counts()
    by_stage = [(s, [c for c in score.cases if c.stage == s]) for s in STAGES
                if any(c.stage == s for c in score.cases)]
    return env.from_string(_SHEET).render(
        precision=_precision_text(score.judging), claimed=_claims_text(score.judging),
        isolation=score.judging.get("isolation", ""),
        source=_source, name=score.name, kind=score.kind, title=rubric.title,
        score=f"{_round(score.score):g}", max_score=f"{_round(score.max_score):g}",
        counts=", ".join(f"{n} {v}" for v, n in counts.items() if n),
        error=score.error, grader_error=bool(score.grader_error),
        report=any(not c.hidden for c in score.cases), verdicts=VERDICTS,
        stages=score.stages(), by_stage=by_stage, rubric_name=Path(rubric.file).name)


def _source(judged_by: str) -> str:
    """What set a case's profile, for people: the case file, or the rubric's key."""
    return judged_by if judged_by == "the case file" or not judged_by \
        else f"the rubric ({judged_by})"


def _bits_text(bits: Any) -> str:
    return "unsnapped floating point" if bits == "float" else f"{bits} subpixel bits"


def _precision_text(judging: Mapping[str, Any]) -> str:
    if "subpixel_bits" not in judging:
        return ""
    return f"{_bits_text(judging['subpixel_bits'])}, tie rule {judging['tie_rule']}"


def _claims_text(judging: Mapping[str, Any]) -> str:
    """What a command submission's submission.toml claimed, for its score sheet."""
    claimed = judging.get("claimed")
    if not claimed:
        return ""
    bits, tie, features = (claimed.get(k) for k in ("subpixel_bits", "tie_rule",
                                                     "features"))
    return "; ".join([
        f"subpixel_bits = {bits!r}" if bits is not None else "no subpixel_bits",
        f"tie_rule = {tie!r}" if tie is not None else "no tie_rule",
        f"features: {', '.join(map(str, features))}" if features is not None
        else "every feature (no features list)"])


# --------------------------------------------------------------------------------------
# A whole class
# --------------------------------------------------------------------------------------

def gradebook_rows(scores: Sequence[SubmissionScore]) -> tuple[list[str], list[list[Any]]]:
    stages = [s for s in STAGES if any(c.stage == s for sc in scores for c in sc.cases)]
    header = ["submission", "kind", "score", "max_score", "percent"]
    for s in stages:
        header += [s, f"{s} max"]
    header += [*VERDICTS, "problem", "seconds"]
    rows = []
    for sc in scores:
        st = sc.stages()
        pct = 100.0 * sc.score / sc.max_score if sc.max_score > 0 else 0.0
        row: list[Any] = [sc.name, sc.kind, f"{_round(sc.score):g}",
                          f"{_round(sc.max_score):g}", f"{pct:.1f}"]
        for s in stages:
            row += [f"{st[s]['score']:g}", f"{st[s]['max_score']:g}"] if s in st else ["", ""]
        counts = sc.counts()
        error = "; ".join(filter(None, [
            f"grader error: {sc.grader_error.strip().splitlines()[-1]} (see "
            f"{HIDDEN_FOLDER}/{sc.name}/grader-error.txt)" if sc.grader_error else "",
            sc.error]))
        error = " | ".join(line.strip() for line in error.splitlines() if line.strip())
        row += [counts[v] for v in VERDICTS] + [error, f"{sc.seconds:.1f}"]
        rows.append(row)
    return header, rows


def write_gradebook(scores: Sequence[SubmissionScore], path: Path) -> None:
    header, rows = gradebook_rows(scores)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([[_cell(v) for v in row] for row in rows])


def _cell(value: Any) -> Any:
    """A gradebook cell as a spreadsheet and a terminal may show it: control characters
    escaped, and text that a spreadsheet would run as a formula (``=``, ``+``, ``-``,
    ``@`` first) quoted with a leading apostrophe. Numbers stay numbers."""
    from renderconf.text import printable

    if not isinstance(value, str):
        return value
    text = printable(value)
    return "'" + text if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text


def load_hidden_cases(folder: Path) -> list[Case]:
    """Every ``*.toml`` under ``folder`` (any depth), as cases; all problems at once."""
    from renderconf.model.library import LibraryError

    folder = Path(folder)
    if not folder.is_dir():
        raise UsageError(f"--hidden-cases {folder}: not a folder")
    errors: list[CaseError] = []
    cases: dict[str, tuple[Case, Path]] = {}
    for f in sorted(folder.rglob("*.toml")):
        try:
            case = load_case(f)
        except CaseError as exc:
            errors.append(exc)
            continue
        if case.id in cases:
            errors.append(CaseError(f, [("case.id", f"expected a unique id; {case.id!r} is "
                                         f"also the id of {cases[case.id][1]}")]))
            continue
        cases[case.id] = (case, f)
    if errors:
        raise LibraryError(errors)
    if not cases:
        raise UsageError(f"--hidden-cases {folder}: no case files (*.toml) in it")
    return [cases[k][0] for k in sorted(cases)]


def select_cases(rubric: Rubric, library: Sequence[Case], hidden: Sequence[Case],
                 patterns: Sequence[str] = ()) -> tuple[list[Case], list[Case]]:
    """The visible and hidden cases graded: the library cases that ``patterns`` (else the
    rubric's ``cases``, else all) name, and every hidden case. Checks the rubric's
    patterns against every case there is."""
    clash = sorted({c.id for c in library} & {c.id for c in hidden})
    if clash:
        raise UsageError(f"hidden case ids also in the library: {', '.join(clash)}")
    rubric.check_patterns([c.id for c in (*library, *hidden)], [c.id for c in library])
    for p in patterns:
        if not any(matches(p, c.id) for c in library):
            raise UsageError(f"--cases: no case id of the library matches {p!r}")
    chosen = list(patterns) or list(rubric.cases or ())
    if not chosen:
        return list(library), list(hidden)
    return [c for c in library if any(matches(p, c.id) for p in chosen)], list(hidden)


def _remove_stale(out: Path, names: set[str]) -> None:
    """Remove what an earlier grading wrote for submissions no longer graded (their score
    folders, marked by ``score.json``, and their hidden reports), so that the folder and
    its gradebook always say the same."""
    for folder in out.iterdir():
        if folder.is_dir() and folder.name not in names and (folder / "score.json").is_file():
            shutil.rmtree(folder)
    hidden = out / HIDDEN_FOLDER
    if hidden.is_dir():
        for folder in hidden.iterdir():
            if folder.is_dir() and folder.name not in names:
                shutil.rmtree(folder)


def grade_all(submissions: Sequence[Path], cases: Sequence[Case], hidden: Sequence[Case],
              rubric: Rubric, options: GradeOptions, progress: Progress | None = None,
              done: Callable[[SubmissionScore], None] | None = None,
              references: Any = None) -> list[SubmissionScore]:
    """Grade every submission folder, ``options.jobs`` at a time, sharing the reference
    frames; write ``gradebook.csv``. Scores in the order of ``submissions``."""
    from renderconf.running import runner
    if not cases and not hidden:
        raise UsageError("no case to grade")
    references = references if references is not None else runner.ReferenceCache()
    options.out.mkdir(parents=True, exist_ok=True)
    _remove_stale(options.out, {Path(f).name for f in submissions})
    lock = threading.Lock()
    hidden_ids = {c.id for c in hidden}

    folders = [Path(f) for f in submissions]

    def one(folder: Path) -> SubmissionScore:
        t0 = time.perf_counter()
        sub = load_submission(folder)
        mine = replace(options, hide=[*options.hide, *(f for f in folders if f != folder)])
        try:
            score = grade_submission(sub, cases, hidden, rubric, mine, references, progress)
        except Exception:  # the grader's failure on one submission; the others go on
            trace = traceback.format_exc()
            zero = score_results(rubric, [*cases, *hidden], {
                c.id: Result(c.id, sub.target, c.stage, c.case.title, "error",
                             reason="the grader failed") for c in (*cases, *hidden)},
                hidden=hidden_ids)
            score = SubmissionScore(sub.name, sub.kind, 0.0, sum(z.max_points for z in zero),
                                    zero, error=sub.error, grader_error=trace,
                                    seconds=time.perf_counter() - t0)
            with contextlib.suppress(Exception):
                write_submission_outputs(score, options.out / sub.name, rubric)
            secret = options.out / HIDDEN_FOLDER / sub.name
            with contextlib.suppress(Exception):
                secret.mkdir(parents=True, exist_ok=True)
                (secret / "grader-error.txt").write_text(trace, encoding="utf-8")
        if done is not None:
            with lock:
                done(score)
        return score

    with ThreadPoolExecutor(max_workers=max(1, options.jobs)) as pool:
        futures = [pool.submit(one, f) for f in folders]
        try:
            scores = [f.result() for f in futures]
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            raise
    write_gradebook(scores, options.out / GRADEBOOK)
    return scores
