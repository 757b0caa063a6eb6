"""The rubric: what each case is worth, how it is judged, and partial credit (docs/grading.md).

A rubric is one TOML file, read into :class:`Rubric` like a case file into its model
(renderconf/model/case.py): strict tables, unknown keys refused, no coercion, no NaN or
infinity, every problem as ``file: key: what was expected`` (:class:`RubricError`)::

    [rubric]         title, cases (the library cases graded), not_supported, warn,
                     warn_floor, judged_as, round_to (the points' step)
    [stages]         STAGE = points per case, or {points, total, judged_as}
    [[cases]]        match (an id or a glob) with points, judged_as, or both
    [gradescope]     hidden_visibility
    [limits]         a command submission's limits per case (renderconf.running.renderers)
    [precision]      the subpixel bits and tie rules a command submission may claim

How a case is judged (its tolerance profile) and at which rasterizer precision is the
grader's decision, never the submission's.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Iterable, Mapping, Sequence
from decimal import ROUND_FLOOR, ROUND_HALF_UP, Decimal
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from renderconf.model.case import (
    LIST_AS_TUPLE,
    STAGES,
    Case,
    CaseError,
    read_toml,
    validation_problems,
)
from renderconf.model.precision import (
    DEFAULT_SUBPIXEL_BITS,
    DEFAULT_TIE_RULE,
    MAX_SUBPIXEL_BITS,
    TIE_RULES,
)
from renderconf.model.profiles import CASE_PROFILES, WARN_TIERS
from renderconf.running.renderers import Limits
from renderconf.running.results import Result

from .values import Strict, as_choices, choices, is_number, one_of, rule

RUBRIC_DOC = "the rubric format; see docs/grading.md"
#: The tolerance profiles a rubric may judge a case with (a case file's own profiles).
PROFILES = CASE_PROFILES
GRADESCOPE_VISIBILITY = ("visible", "hidden", "after_due_date", "after_published")
#: What a command submission may claim about its rasterizer when the rubric has no
#: ``[precision]``: the reference's own (8 subpixel bits, the left-bottom tie rule).
DEFAULT_SUBPIXEL_CHOICES: tuple[int | str, ...] = (DEFAULT_SUBPIXEL_BITS,)
DEFAULT_TIE_CHOICES: tuple[str, ...] = (DEFAULT_TIE_RULE,)
#: The step points are rounded to when the rubric has no ``round_to``: two decimals.
DEFAULT_STEP = 0.01
#: The finest step a rubric may set (points are written with at most 6 decimals).
FINEST_STEP = 1e-6


class RubricError(CaseError):
    """A rubric that cannot be used: ``file: key: what was expected`` per problem."""


# --- the values of a rubric ---------------------------------------------------------------

Points = Annotated[float, rule("expected a number ≥ 0",
                               lambda v: is_number(v) and v >= 0, float)]
Step = Annotated[float, rule(
    f"expected a step > 0 such as 1, 0.5 or 0.01 (at least {FINEST_STEP:g})",
    lambda v: is_number(v) and v >= FINEST_STEP, float)]
Fraction = Annotated[float, rule("expected a fraction in [0, 1]",
                                 lambda v: is_number(v) and 0 <= v <= 1, float)]
Profile = Annotated[str, one_of(f"expected a profile: one of {', '.join(PROFILES)}", PROFILES)]
StageName = Annotated[str, one_of(f"expected a stage: one of {', '.join(STAGES)}", STAGES)]
Pattern = Annotated[str, rule("expected a case id or a glob on ids (required)",
                              lambda v: isinstance(v, str) and bool(v))]
Title = Annotated[str, rule("expected a non-empty string",
                            lambda v: isinstance(v, str) and bool(v.strip()), str.strip)]
Selection = Annotated[tuple[str, ...], rule(
    "expected a non-empty list of case ids or globs",
    lambda v: isinstance(v, list) and bool(v) and all(isinstance(s, str) and s for s in v),
    tuple)]
Warn = Annotated[str | float, rule(
    "expected \"ramp\", \"full\" or a fraction in [0, 1]",
    lambda v: v in ("ramp", "full") or (is_number(v) and 0 <= v <= 1),
    lambda v: v if isinstance(v, str) else float(v))]
SubpixelChoices = Annotated[tuple[int | str, ...], rule(
    f"expected subpixel bits (an integer 0 to {MAX_SUBPIXEL_BITS}, or \"float\") or a "
    "non-empty list of them",
    choices(lambda v: v == "float" or (isinstance(v, int) and not isinstance(v, bool)
                                       and 0 <= v <= MAX_SUBPIXEL_BITS)), as_choices)]
TieChoices = Annotated[tuple[str, ...], rule(
    f"expected a tie rule (one of {', '.join(TIE_RULES)}) or a non-empty list of them",
    choices(lambda v: isinstance(v, str) and v in TIE_RULES), as_choices)]


# --- the tables ---------------------------------------------------------------------------

class Head(Strict):
    """``[rubric]``."""

    title: Title = "renderconf grading"
    #: the library cases graded (ids or globs); None: the whole library (hidden cases are
    #: always graded)
    cases: Selection | None = None
    #: "zero": a not-supported case earns 0 of its points; "exclude": it is left out of
    #: the total (its points count neither for nor against)
    not_supported: Annotated[str, one_of("expected \"zero\" or \"exclude\"",
                                         ("zero", "exclude"))] = "zero"
    #: "ramp" (see :meth:`Rubric.credit`), "full", or a fixed fraction of the points
    warn: Warn = "ramp"
    #: the ramp's credit at the end of the warn band
    warn_floor: Fraction = 0.5
    #: the profile every case is judged with unless a stage or case entry says otherwise;
    #: None: each case file's own
    judged_as: Profile | None = None
    #: every point value is a multiple of this (:func:`round_points`)
    round_to: Step = DEFAULT_STEP


class StageRule(Strict):
    """``[stages] STAGE``: ``points``: each case of the stage is worth this many; ``total``:
    the stage's cases share this many, in proportion to their points; ``judged_as``: the
    profile its cases are judged with. A bare number is its ``points``."""

    points: Points | None = None
    total: Points | None = None
    judged_as: Profile | None = None

    @model_validator(mode="before")
    @classmethod
    def _points_alone(cls, value: Any) -> Any:
        if isinstance(value, float) and not is_number(value):
            raise ValueError(f"expected a finite number, got {value!r}")
        if is_number(value):
            return {"points": value}
        if not isinstance(value, Mapping) or not value:
            raise ValueError("expected points per case, or a table with points, total "
                             "and/or judged_as")
        return value


class CaseRule(Strict):
    """``[[cases]]``: the cases ``match`` names (an id or an fnmatch glob on ids) are worth
    ``points`` and/or judged with ``judged_as``."""

    match: Pattern = Field(default=None, validate_default=True)
    points: Points | None = None  # None: the entry sets only the profile
    judged_as: Profile | None = None

    @model_validator(mode="before")
    @classmethod
    def _entry(cls, value: Any) -> Any:
        if not isinstance(value, Mapping):
            raise ValueError("expected a table with match and points or judged_as")
        return value

    @model_validator(mode="after")
    def _says_something(self) -> CaseRule:
        if self.points is None and self.judged_as is None:
            raise ValueError("points: expected a number ≥ 0 (required unless the entry has "
                             "a judged_as)")
        return self


class Gradescope(Strict):
    """``[gradescope]``: the Gradescope visibility of the hidden cases' tests."""

    hidden_visibility: Annotated[str, one_of(
        f"expected one of {', '.join(GRADESCOPE_VISIBILITY)}",
        GRADESCOPE_VISIBILITY)] = "after_published"


class PrecisionChoices(Strict):
    """``[precision]``: the rasterizer precision (renderconf/model/precision.py) a command
    submission may claim; the first of each is what it is judged at when its
    submission.toml claims nothing."""

    subpixel_bits: SubpixelChoices = DEFAULT_SUBPIXEL_CHOICES
    tie_rule: TieChoices = DEFAULT_TIE_CHOICES


def matches(pattern: str, case_id: str) -> bool:
    """Whether ``pattern`` (a case id, or an fnmatch glob on ids) names ``case_id``."""
    return pattern == case_id or fnmatch.fnmatchcase(case_id, pattern)


# --- rounding -----------------------------------------------------------------------------

def _units(x: float, step: float) -> Decimal:
    """``x / step`` exactly as the decimal numbers they are written as (``0.1`` is 1/10,
    not the binary double nearest it)."""
    return Decimal(repr(float(x))) / Decimal(repr(float(step)))


def _times(n: Decimal | int, step: float) -> float:
    """``n · step`` as a float with no binary residue (3 × 0.1 is 0.3)."""
    return float(Decimal(n) * Decimal(repr(float(step))))


def round_points(x: float, step: float = DEFAULT_STEP) -> float:
    """The one rounding of points: ``x`` to the nearest multiple of ``step``, halves away
    from zero (``round_to = 0.5``: 10.1842 → 10, 10.25 → 10.5)."""
    return _times(_units(x, step).quantize(Decimal(1), rounding=ROUND_HALF_UP), step)


def sum_points(values: Iterable[float], step: float = DEFAULT_STEP) -> float:
    """A total as the sheets show it: the sum of the rounded parts (each a multiple of
    ``step``, so the sum is one too: the rounding only drops binary residue)."""
    return round_points(math.fsum(round_points(v, step) for v in values), step)


def points_text(x: float) -> str:
    """Points for people: a rounded value without trailing zeros (``15``, ``7.5``,
    ``1.25``)."""
    text = f"{float(x):.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def apportion(shares: Sequence[float], step: float = DEFAULT_STEP) -> list[float]:
    """Shares rounded to multiples of ``step`` that add up to their rounded sum (Hamilton's
    largest-remainder method): each share is first rounded down; the steps left over
    go one each to the largest remainders (the earlier share first on a tie). A stage's
    ``total = 30`` shared by 7 cases at ``round_to = 0.01`` is 4.29 × 2 + 4.28 × 5 = 30,
    not 7 × 4.29 = 30.03."""
    units = [_units(s, step) for s in shares]
    floors = [int(u.to_integral_value(rounding=ROUND_FLOOR)) for u in units]
    # no shares (a stage with a total none of whose cases is graded) sum to Decimal 0
    left = int(sum(units, Decimal(0)).quantize(Decimal(1), rounding=ROUND_HALF_UP)) \
        - sum(floors)
    order = sorted(range(len(units)), key=lambda i: (-(units[i] - floors[i]), i))
    for i in order[:max(0, left)]:
        floors[i] += 1
    return [_times(n, step) for n in floors]


#: what a table of the rubric that is not a table should be
_TABLES = {
    "stages": "expected a table: stage = points, or stage = {points = …, total = …, "
              "judged_as = …}",
    "precision": "expected a table with subpixel_bits and/or tie_rule",
}


class Rubric(Strict):
    """A whole rubric file; ``Rubric()`` is the rubric of an empty file."""

    head: Head = Field(Head(), alias="rubric")
    stages: dict[StageName, StageRule] = Field(default_factory=dict)
    rules: Annotated[tuple[CaseRule, ...], LIST_AS_TUPLE] = Field((), alias="cases")
    gradescope: Gradescope = Gradescope()
    #: a command submission's limits per case: what it gets where its submission.toml says
    #: nothing, and the most it may ask for
    limits: Limits = Limits()
    precision: PrecisionChoices = PrecisionChoices()
    _file: str = PrivateAttr("<rubric>")

    @field_validator("head", "stages", "gradescope", "limits", "precision", mode="before")
    @classmethod
    def _table(cls, value: Any, info: ValidationInfo) -> Any:
        if not isinstance(value, Mapping):
            raise ValueError(_TABLES.get(info.field_name or "", "expected a table"))
        return value

    @field_validator("rules", mode="before")
    @classmethod
    def _entries(cls, value: Any) -> Any:
        if not isinstance(value, list):
            raise ValueError("expected [[cases]] entries, each with match and points or "
                             "judged_as")
        return value

    @property
    def file(self) -> str:
        """The file it was read from, for messages."""
        return self._file

    @property
    def title(self) -> str:
        return self.head.title

    @property
    def step(self) -> float:
        """What every point value is a multiple of: ``[rubric] round_to``."""
        return self.head.round_to

    def limits_for(self, asked: Mapping[str, Any]) -> dict[str, Any]:
        """The limits a submission that asks for ``asked`` runs with: each the smaller of
        what it asks and the rubric's (CPU time defaults to the wall time)."""
        caps = self.limits.model_dump()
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
            stage = self.stages.get(case.stage)
            if stage is not None and stage.points is not None:
                p = stage.points
            for r in self.rules:
                if r.points is not None and matches(r.match, case.id):
                    p = r.points
            out[case.id] = 0.0 if case.id in excluded else p
        for name, stage in self.stages.items():
            if stage.total is None:
                continue
            ids = [c.id for c in cases if c.stage == name]
            weight = sum(out[i] for i in ids)
            for i in ids:
                out[i] = stage.total * out[i] / weight if weight > 0 else 0.0
        return out

    def max_points(self, cases: Sequence[Case], excluded: Iterable[str] = ()
                   ) -> dict[str, float]:
        """:meth:`points` rounded to the rubric's step: each case on its own, except the
        cases of a stage with a ``total``, whose shares are :func:`apportion`-ed so that
        they still add up to the total."""
        raw = self.points(cases, excluded)
        out = {i: round_points(p, self.step) for i, p in raw.items()}
        for name, stage in self.stages.items():
            if stage.total is not None:
                ids = [c.id for c in cases if c.stage == name]
                out.update(zip(ids, apportion([raw[i] for i in ids], self.step),
                               strict=True))
        return out

    # --- judging --------------------------------------------------------------------

    def profile(self, case: Case) -> tuple[str, str]:
        """The tolerance profile ``case`` is judged with, and what set it: its case file's
        ``[tolerance] profile``, replaced by the rubric's ``judged_as``, then its stage's,
        then every ``[[cases]]`` entry with a ``judged_as`` that matches it (the last
        wins)."""
        profile, source = case.tolerance.profile, "the case file"
        if self.head.judged_as is not None:
            profile, source = self.head.judged_as, "rubric.judged_as"
        stage = self.stages.get(case.stage)
        if stage is not None and stage.judged_as is not None:
            profile, source = stage.judged_as, f"stages.{case.stage}.judged_as"
        for i, r in enumerate(self.rules):
            if r.judged_as is not None and matches(r.match, case.id):
                profile, source = r.judged_as, f"cases[{i}].judged_as"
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
        for key, allowed in (("subpixel_bits", self.precision.subpixel_bits),
                             ("tie_rule", self.precision.tie_rule)):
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
        would silently grade nothing); its ``[rubric] cases`` selection, one of
        ``library_ids`` when given (it selects library cases only)."""
        ids = list(ids)
        library_ids = list(library_ids)
        problems = []
        for i, pattern in enumerate(self.head.cases or ()):
            if not any(matches(pattern, x) for x in library_ids or ids):
                problems.append((f"rubric.cases[{i}]", f"expected a case id or glob that "
                                 f"names a case of the library; {pattern!r} names none"))
        for i, r in enumerate(self.rules):
            if not any(matches(r.match, x) for x in ids):
                problems.append((f"cases[{i}].match", f"expected a case id or glob that "
                                 f"names a case; {r.match!r} names none"))
        if problems:
            raise RubricError(self.file, problems)

    # --- partial credit ---------------------------------------------------------------

    def credit(self, result: Result) -> tuple[float, str]:
        """The fraction of a case's points a result earns, and how it was computed.

        ``pass`` 1; ``fail``, ``error`` and ``not-supported`` 0 (an excluded
        not-supported case has no points at all: see
        :func:`renderconf.grading.scoring.score_results`); ``warn`` follows ``[rubric]
        warn``. The ramp: for each check that fails the first tier of the case's policy
        (``strict``, or ``perceptual``) with value ``v`` over limit ``a``, the same check
        of the second tier (``weak``, ``perceptual-warn``) has limit ``b``; its position
        in the warn band is ``t = clamp((v − a)/(b − a), 0, 1)``, or 1 where ``b ≤ a`` (a
        band of no width on that scale: the tiers differ in their tolerance intervals,
        not in the count they allow). The credit is ``1 − (1 − warn_floor) · max t``:
        full points just past the strict limit, down to ``warn_floor`` at the weak limit.
        """
        v, warn, floor = result.verdict, self.head.warn, self.head.warn_floor
        if v == "pass":
            return 1.0, "pass: full points"
        if v != "warn":
            return 0.0, f"{v}: no points"
        if warn == "full":
            return 1.0, "warn: full points (rubric warn = \"full\")"
        if not isinstance(warn, str):
            return float(warn), f"warn: {float(warn):g} of the points " \
                                f"(rubric warn = {float(warn):g})"
        t, notes = warn_position(result)
        c = 1.0 - (1.0 - floor) * t
        return c, (f"warn: {c:.3g} of the points = 1 − (1 − {floor:g}) × "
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


def parse_rubric(data: Mapping[str, Any], file: str | Path = "<rubric>") -> Rubric:
    """Validate a rubric given as a mapping (the parsed TOML); raises :class:`RubricError`
    naming every problem."""
    try:
        rubric = Rubric.model_validate(dict(data))
    except ValidationError as exc:
        raise RubricError(file, validation_problems(exc, "", RUBRIC_DOC)) from None
    rubric._file = str(file)
    return rubric


def load_rubric(path: str | Path) -> Rubric:
    """Read and validate a rubric file; raises :class:`RubricError`."""
    path = Path(path)
    return parse_rubric(read_toml(path, RubricError), path)
