"""Baselines of expected outcomes, and what changed between two runs (docs/baselines.md).

A **baseline** says which results a run is expected to have that are not passes: a known
failure does not fail CI, a new one does, a fixed one is reported (docs/design.md §7). It
is a TOML file of ``[[expect]]`` entries, or a previous run (its folder or its
``results.json``), whose results that did not pass become the expected ones.

Classification of one result with verdict *a* against the first entry whose ``case`` and
``target`` globs match it, expecting outcome *e* (no entry: *e* = pass):

=========================  ==============================================================
entry ``flaky``            *a* ∈ {warn, fail, error} → ``flaky``; otherwise ``""``
*a* = pass                 *e* ∈ {warn, fail, error} → ``fixed``; otherwise ``""``
*a* = warn                 *e* = warn → ``known``; *e* ∈ {fail, error} → ``fixed``;
                           otherwise ``""`` (a warning never needs a baseline entry)
*a* ∈ {fail, error}        *e* = *a* → ``known``; otherwise ``new`` (an expected fail that
                           now errors is not the failure the baseline knows)
*a* = not-supported        ``""``
=========================  ==============================================================

A flaky entry wins over the others that match. An entry that matches no result is *stale*.

The **diff** of two runs compares each case × target present in both: the verdicts (worse
is a higher :data:`SEVERITY`), each check's value beyond noise (:func:`check_changes`), and
each target's likely causes (``Run.findings``).
"""

from __future__ import annotations

import fnmatch
import glob
import hashlib
import json
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from renderconf.errors import UsageError
from renderconf.judge.verdict import Check
from renderconf.running.results import Result, Run, load_run

#: The outcomes a baseline entry may expect.
OUTCOMES = ("fail", "error", "warn", "flaky")
#: The keys of an ``[[expect]]`` entry: required ones, and optional ones with defaults.
REQUIRED_KEYS = ("case", "outcome", "why")
OPTIONAL_KEYS = {"target": "*"}
#: How bad a verdict is, for "got worse": a verdict that stops running (not-supported) is
#: as bad as a warning; a crash is worse than a failure.
SEVERITY = {"pass": 0, "warn": 1, "not-supported": 1, "fail": 2, "error": 3}
#: A check's value has changed beyond noise when it moved by more than this fraction of
#: the check's limit (or crossed the limit).
NOISE_FRACTION = 0.1
#: The classes of :attr:`Result.baseline`, in the order a summary counts them.
CLASSES = ("known", "flaky", "new", "fixed")
_FAILING = ("warn", "fail", "error")


class BaselineError(UsageError):
    """A baseline file that cannot be read or is malformed: ``file: entry: key: expected``."""


@dataclass(frozen=True)
class Expectation:
    """One ``[[expect]]`` entry: the results it covers (fnmatch globs on the case id and
    the target's name), the outcome expected of them and why."""

    case: str
    target: str
    outcome: str
    why: str

    def matches(self, r: Result) -> bool:
        return fnmatch.fnmatchcase(r.case_id, self.case) and \
            fnmatch.fnmatchcase(r.target, self.target)


@dataclass
class Baseline:
    """The entries of a baseline, where they came from and the SHA-256 of that file."""

    path: str
    sha256: str
    expectations: list[Expectation]

    def expected(self, r: Result) -> Expectation | None:
        """The entry that decides ``r``: a matching flaky one, else the first matching."""
        hits = [e for e in self.expectations if e.matches(r)]
        return next((e for e in hits if e.outcome == "flaky"), hits[0] if hits else None)


@dataclass
class BaselineReport:
    """A run against a baseline: the results of each class and the stale entries."""

    counts: dict[str, int]
    new: list[Result] = field(default_factory=list)
    fixed: list[Result] = field(default_factory=list)
    stale: list[Expectation] = field(default_factory=list)

    def gating(self, fail_on_fixed: bool = False) -> list[Result]:
        """The results that fail the run: new fails and errors (and, with
        ``fail_on_fixed``, fixed ones), informative targets' apart."""
        bad = [r for r in self.new if r.gates]
        return bad + [r for r in self.fixed if fail_on_fixed and not r.informative]


# --- reading -----------------------------------------------------------------------------


def load_baseline(path: str | Path) -> Baseline:
    """The baseline in ``path``: a TOML file of ``[[expect]]`` entries, a run folder or a
    run's ``results.json``. Raises :class:`BaselineError` naming what is wrong."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BaselineError(f"{path}: cannot read the baseline ({exc.strerror})") from None
    digest = hashlib.sha256(data).hexdigest()
    if path.suffix == ".json":
        return Baseline(str(path), digest, _run_expectations(_load_run(path, data), path))
    return Baseline(str(path), digest, _toml_expectations(path, data))


def _load_run(path: Path, data: bytes, error: type[UsageError] = BaselineError) -> Run:
    """The run whose results.json ``path`` holds ``data``; ``error`` when it is not one."""
    try:
        return Run.from_json(json.loads(data))
    except (ValueError, KeyError, TypeError) as exc:
        raise error(f"{path}: expected a run's results.json ({exc})") from None


def _run_expectations(run: Run, path: Path | str) -> list[Expectation]:
    """A run's results that did not pass, each as an exact entry expecting its verdict
    (``flaky`` for one that run's own baseline called flaky)."""
    out = []
    for r in run.results:
        if r.verdict not in _FAILING:
            continue
        outcome = "flaky" if r.baseline == "flaky" else r.verdict
        out.append(Expectation(glob.escape(r.case_id), glob.escape(r.target), outcome,
                               f"{r.verdict} in {path}: {r.reason}".strip()))
    return out


def _toml_expectations(path: Path, data: bytes) -> list[Expectation]:
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BaselineError(f"{path}: not a TOML file: {exc}") from None
    extra = sorted(set(doc) - {"expect"})
    if extra:
        raise BaselineError(f"{path}: {extra[0]}: unknown key; expected [[expect]] entries")
    entries = doc.get("expect", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise BaselineError(f"{path}: expect: expected an array of tables ([[expect]])")
    problems = [p for i, e in enumerate(entries) for p in _entry_problems(path, i, e)]
    if problems:
        raise BaselineError("\n".join(problems))
    return [Expectation(e["case"], e.get("target", OPTIONAL_KEYS["target"]), e["outcome"],
                        e["why"]) for e in entries]


def _entry_problems(path: Path, index: int, entry: dict[str, Any]) -> list[str]:
    """What is wrong with ``[[expect]]`` entry ``index`` (0-based), one line each."""
    where = f"{path}: expect[{index}]"
    out = [f"{where}: {k}: unknown key; expected one of "
           f"{', '.join((*REQUIRED_KEYS, *OPTIONAL_KEYS))}"
           for k in entry if k not in (*REQUIRED_KEYS, *OPTIONAL_KEYS)]
    out += [f"{where}: {k}: missing; expected a string" for k in REQUIRED_KEYS
            if k not in entry]
    for key, value in entry.items():
        if key in (*REQUIRED_KEYS, *OPTIONAL_KEYS) and not (isinstance(value, str)
                                                            and value.strip()):
            out.append(f"{where}: {key}: expected a non-empty string, got {value!r}")
    if isinstance(entry.get("outcome"), str) and entry["outcome"].strip() and \
            entry["outcome"] not in OUTCOMES:
        out.append(f"{where}: outcome: expected one of {', '.join(OUTCOMES)}, "
                   f"got {entry['outcome']!r}")
    return out


# --- classifying -------------------------------------------------------------------------


def classify(verdict: str, expected: Expectation | None) -> str:
    """:attr:`Result.baseline` for a verdict and the entry that decides it (the table of
    the module's docstring)."""
    e = expected.outcome if expected else "pass"
    if e == "flaky":
        return "flaky" if verdict in _FAILING else ""
    if verdict == "pass":
        return "fixed" if e in _FAILING else ""
    if verdict == "warn":
        return {"warn": "known", "fail": "fixed", "error": "fixed"}.get(e, "")
    if verdict in ("fail", "error"):
        return "known" if e == verdict else "new"
    return ""


def apply_baseline(run: Run, baseline: Baseline) -> BaselineReport:
    """Set :attr:`Result.baseline` of every result of ``run``; record the baseline (path,
    SHA-256, counts, stale entries) in ``run.meta["baseline"]``."""
    used: set[Expectation] = set()
    report = BaselineReport(counts=dict.fromkeys(CLASSES, 0))
    for r in run.results:
        used.update(e for e in baseline.expectations if e.matches(r))
        r.baseline = classify(r.verdict, baseline.expected(r))
        if r.baseline:
            report.counts[r.baseline] += 1
        if r.baseline == "new":
            report.new.append(r)
        elif r.baseline == "fixed":
            report.fixed.append(r)
    report.stale = [e for e in baseline.expectations if e not in used]
    run.meta["baseline"] = {
        "path": baseline.path, "sha256": baseline.sha256, "entries": len(baseline.expectations),
        "counts": dict(report.counts),
        "stale": [{"case": e.case, "target": e.target, "outcome": e.outcome}
                  for e in report.stale]}
    return report


def summary_lines(report: BaselineReport, path: str, top: int = 20) -> list[str]:
    """The baseline's part of a run's summary: the counts, the new and the fixed results."""
    counts = ", ".join(f"{report.counts[c]} {c}" for c in CLASSES)
    lines = [f"baseline {path}: {counts}"]
    for word, results in (("NEW", report.new), ("FIXED", report.fixed)):
        for r in results[:top]:
            note = " (informative)" if r.informative else ""
            lines.append(f"{word:5} {r.case_id} @ {r.target}{note}: {r.verdict}"
                         + (f": {r.reason}" if r.reason and word == "NEW" else ""))
        if len(results) > top:
            lines.append(f"... and {len(results) - top} more {word.lower()}")
    return lines


def stale_lines(report: BaselineReport, path: str, top: int = 10) -> list[str]:
    """Warnings for the baseline entries that matched no result of the run."""
    lines = [f"warning: {path}: stale entry (matches no result): case {e.case!r}, "
             f"target {e.target!r}, outcome {e.outcome}" for e in report.stale[:top]]
    if len(report.stale) > top:
        lines.append(f"warning: {path}: ... and {len(report.stale) - top} more stale entries")
    return lines


# --- writing -----------------------------------------------------------------------------


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, and DEL, which JSON leaves, is
    escaped too (TOML 1.0, "String")."""
    return json.dumps(text).replace("\x7f", "\\u007f")


def baseline_toml(run: Run, source: str) -> str:
    """A baseline file expecting what ``run`` (read from ``source``) did not pass."""
    lines = [f"# Expected outcomes from {source}: every result that did not pass.",
             "# Edit each `why`, widen `case` and `target` with globs, mark flakes \"flaky\".",
             ""]
    for e in _run_expectations(run, source):
        lines += ["[[expect]]", f"case = {_toml_string(e.case)}",
                  f"target = {_toml_string(e.target)}", f"outcome = {_toml_string(e.outcome)}",
                  f"why = {_toml_string(e.why)}", ""]
    return "\n".join(lines)


# --- the diff of two runs ----------------------------------------------------------------


def read_run(path: str | Path) -> tuple[Run, Path]:
    """The run a user named, and its folder: a run folder (what
    :func:`~renderconf.running.results.load_run` reads: its results.json, or the journal
    of a run killed before it wrote one) or a ``results.json`` file. What cannot be read
    is a :class:`UsageError` naming the file."""
    path = Path(path)
    file = path / "results.json" if path.is_dir() else path
    try:
        if path.is_dir():
            return load_run(path), path
        return _load_run(file, file.read_bytes(), UsageError), file.parent
    except OSError as exc:
        raise UsageError(f"{exc.filename or file}: cannot read the run "
                         f"({exc.strerror or exc})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{file}: expected a run's results.json ({exc})") from None


@dataclass
class CheckChange:
    """A check whose value moved beyond noise between two runs."""

    name: str
    policy: str
    before: float
    after: float
    limit: float
    crossed: bool  # passed in one run and not in the other

    @property
    def worse(self) -> bool:
        return self.after > self.before


@dataclass
class Change:
    """One case × target in either run: its verdicts (None where the run lacks it) and
    the checks that moved beyond noise."""

    case_id: str
    target: str
    before: str | None
    after: str | None
    informative: bool = False
    checks: list[CheckChange] = field(default_factory=list)

    @property
    def kind(self) -> str:
        """added, removed, worse, better, changed (same severity) or metrics."""
        if self.before is None:
            return "added"
        if self.after is None:
            return "removed"
        if self.before == self.after:
            return "metrics"
        step = SEVERITY.get(self.after, 0) - SEVERITY.get(self.before, 0)
        return "worse" if step > 0 else "better" if step < 0 else "changed"

    @property
    def regressed(self) -> bool:
        """A verdict that got worse on a target whose verdicts gate."""
        return self.kind == "worse" and not self.informative


@dataclass
class FindingChange:
    """A likely cause that one run names for a target and the other does not."""

    target: str
    mistake: str
    title: str
    status: str  # "new" or "gone"


@dataclass
class RunDiff:
    """What changed from run A to run B."""

    a: str
    b: str
    changes: list[Change]
    findings: list[FindingChange]

    @property
    def regressions(self) -> list[Change]:
        return [c for c in self.changes if c.regressed]

    def to_json(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "regressed": bool(self.regressions),
                "changes": [{"case_id": c.case_id, "target": c.target, "kind": c.kind,
                             "before": c.before, "after": c.after,
                             "informative": c.informative,
                             "checks": [{**vars(k), "worse": k.worse} for k in c.checks]}
                            for c in self.changes],
                "findings": [vars(f) for f in self.findings]}


def check_changes(before: list[Check], after: list[Check],
                  fraction: float = NOISE_FRACTION) -> list[CheckChange]:
    """The checks (by tier and name, present in both) whose value moved beyond noise:
    ``|v_B − v_A| > fraction · max(limit_A, limit_B)``, or that passed in one run and not
    the other. A limit of 0 (an exact check) makes any change count."""
    old = {(c.policy, c.name): c for c in before}
    out = []
    for c in after:
        a = old.get((c.policy, c.name))
        if a is None:
            continue
        limit = max(a.limit, c.limit)
        crossed = a.passed != c.passed
        if crossed or abs(c.value - a.value) > fraction * limit:
            out.append(CheckChange(c.name, c.policy, a.value, c.value, c.limit, crossed))
    return out


def diff_runs(a: Run, b: Run, a_name: str = "A", b_name: str = "B") -> RunDiff:
    """Every case × target whose verdict or checks changed, or that only one run has
    (B's order, then A's removed ones), and the findings that came or went."""
    old = {(r.case_id, r.target): r for r in a.results}
    new = {(r.case_id, r.target): r for r in b.results}
    changes = []
    for key in dict.fromkeys([*new, *old]):
        ra, rb = old.get(key), new.get(key)
        checks = check_changes(ra.checks, rb.checks) if ra and rb else []
        change = Change(*key, ra.verdict if ra else None, rb.verdict if rb else None,
                        any(r.informative for r in (ra, rb) if r), checks)
        if change.kind != "metrics" or checks:
            changes.append(change)
    return RunDiff(a_name, b_name, changes, _finding_changes(a, b))


def _finding_changes(a: Run, b: Run) -> list[FindingChange]:
    def keyed(run: Run) -> dict[tuple[str, str], str]:
        return {(f["target"], f["mistake"]): f.get("title", "") for f in run.findings}

    old, new = keyed(a), keyed(b)
    return ([FindingChange(t, m, title, "new") for (t, m), title in new.items()
             if (t, m) not in old]
            + [FindingChange(t, m, title, "gone") for (t, m), title in old.items()
               if (t, m) not in new])


def diff_counts(diff: RunDiff) -> dict[str, int]:
    """How many changes of each kind."""
    return dict(Counter(c.kind for c in diff.changes))


def apply_and_save(run: Run, baseline: Baseline, results_json: Path) -> BaselineReport:
    """:func:`apply_baseline`, then save ``run`` to ``results_json`` so that the reports
    written from it afterwards see each result's class."""
    report = apply_baseline(run, baseline)
    run.save(results_json)
    return report
