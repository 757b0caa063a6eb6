"""What grading writes: each submission's ``score.json``, ``score.html`` and Gradescope
``results.json``, and the class's ``gradebook.csv`` (docs/grading.md, "Outputs").

The student's files name a hidden case only by id, title, stage, verdict and points: a
reason or a log can carry what the student's program printed, and the program is given
the whole case. The gradebook's cells are escaped for spreadsheets and terminals
(docs/security.md).

Each file carries the submission's likely causes (its run's findings, docs/diagnosis.md)
with the points each costs: score.json as ``findings``, Gradescope's results.json in its
summary and its ``extra_data``, the score sheet as a section of its own, the gradebook as
its "likely causes" column; a visible case says the mistake its frame matches.

Every point value is written as scoring rounded it (a multiple of the rubric's
``round_to``, :func:`points_text` for people); each file says why the maximum is what it
is (:meth:`SubmissionScore.maximum_text`) and which cases failed; the score sheet opens
with a summary of them in words, stage by stage: title, verdict, points lost, reason, the
case's ``why`` and its likely cause.
"""

from __future__ import annotations

import csv
import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from renderconf.model.case import STAGES
from renderconf.reports.causes import TOP, cause_lines, confidence_text
from renderconf.running.results import VERDICTS, write_json

from .rubric import Rubric, points_text
from .scoring import CaseScore, SubmissionScore, round_points

#: The folder of the hidden cases' reports, beside the submissions' folders.
HIDDEN_FOLDER = "_hidden"
GRADEBOOK = "gradebook.csv"
#: What grading writes into a submission's output folder (removed first when regraded).
SUBMISSION_OUTPUTS = ("score.json", "score.html", "results.json", "report", "build.log")
SCORE_SHEET_TEMPLATE = "score_sheet.html.j2"


def write_submission_outputs(score: SubmissionScore, folder: Path, rubric: Rubric) -> None:
    """``score.json``, Gradescope's ``results.json`` and ``score.html`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "score.json", score.to_json())
    write_json(folder / "results.json", gradescope(score, rubric))
    (folder / "score.html").write_text(score_sheet(score, rubric), encoding="utf-8")


# --- Gradescope ---------------------------------------------------------------------------

def gradescope(score: SubmissionScore, rubric: Rubric) -> dict[str, Any]:
    """Gradescope's autograder ``results.json``: one test per case (name, score, max_score,
    status, output, visibility, tags); hidden cases say only their verdict and have the
    rubric's ``hidden_visibility``."""
    tests = []
    for c in score.cases:
        test: dict[str, Any] = {
            "name": (f"[hidden] {c.case_id}: {c.title}" if c.hidden
                     else f"{c.case_id}: {c.title}"),
            "score": round_points(c.points, score.step),
            "max_score": round_points(c.max_points, score.step),
            "visibility": rubric.gradescope.hidden_visibility if c.hidden else "visible",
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
            if c.likely_cause:
                lines += cause_lines(c.likely_cause)
            if c.page:
                lines.append(f"details and images: {c.page}")
            test["output"] = "\n".join(lines)
        tests.append(test)
    return {"score": round_points(score.score, score.step),
            "max_score": round_points(score.max_score, score.step),
            "output": _gradescope_summary(score, rubric), "visibility": "visible",
            "stdout_visibility": "hidden", "execution_time": round(score.seconds, 1),
            "extra_data": {"findings": list(score.findings)}, "tests": tests}


def _gradescope_summary(score: SubmissionScore, rubric: Rubric) -> str:
    summary = [f"{rubric.title}: {points_text(score.score)} / "
               f"{points_text(score.max_score)}", _counts_text(score),
               _sentence(score.maximum_text())]
    failing = score.failing()
    if failing:
        summary.append(f"Failing ({len(failing)}): {', '.join(c.case_id for c in failing)}")
    if score.error:
        summary.append(f"Your submission could not be graded: {score.error}")
    if score.grader_error:
        summary.append("The grader failed on this submission; your instructor has been "
                       "told (score 0 until it is regraded).")
    if score.findings:
        summary.append("Likely causes (most likely first; fix the first and run again):")
        for f in score.findings:
            summary.append(f"{f['rank']}. {f['title']} ({_cost(f['points'])}; explains "
                           f"{len(f['explains'])} case{'s' if len(f['explains']) != 1 else ''})")
            summary += [f"   {line}" for line in _what_to_do(f)]
    return "\n".join(summary)


def _sentence(text: str) -> str:
    """``text`` with its first letter a capital, the rest as it is."""
    return text[:1].upper() + text[1:]


def _cost(points: float) -> str:
    """The points a likely cause costs, for people: ``−12.5 points``."""
    return f"{_signed(points)} points" if points > 0 else "no points lost"


def _what_to_do(finding: Mapping[str, Any]) -> list[str]:
    """A finding's explanation, and its fix and reading where the explanation does not
    say them already."""
    text = finding["explanation"]
    lines = [text] if text else []
    for label, key in (("what to change", "fix"), ("where to read", "reads")):
        if finding[key] and finding[key] not in text:
            lines.append(f"{label}: {finding[key]}")
    return lines


def _counts_text(score: SubmissionScore) -> str:
    """``3 pass, 1 warn``: the verdicts that occur, with their counts."""
    return ", ".join(f"{n} {v}" for v, n in score.counts().items() if n)


# --- the score sheet ----------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _score_sheet_template() -> Any:
    """The score sheet's template, compiled once a process (a class grades every
    submission with it); jinja2 is imported only when a sheet is written."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("renderconf.reports", "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined)
    return env.get_template(SCORE_SHEET_TEMPLATE)


def score_sheet(score: SubmissionScore, rubric: Rubric) -> str:
    """``score.html`` from reports/templates/score_sheet.html.j2: self-contained (no
    scripts, no external files), every text escaped."""
    return _score_sheet_template().render(
        precision=_precision_text(score.judging), claimed=_claims_text(score.judging),
        isolation=score.judging.get("isolation", ""),
        source=_source, name=score.name, kind=score.kind, title=rubric.title,
        score=points_text(score.score), max_score=points_text(score.max_score),
        counts=_counts_text(score), pts=points_text, step=score.step,
        maximum=_sentence(score.maximum_text(ids=False)), excluded=score.excluded(),
        failing=[(s, score.stages()[s], rows) for s, rows in _by_stage(score.failing())],
        error=score.error, grader_error=bool(score.grader_error),
        report=any(not c.hidden for c in score.cases), verdicts=VERDICTS,
        findings=[{**f, "cost": _cost(f["points"]), "what": _what_to_do(f),
                   "confidence_text": confidence_text(f["confidence"]),
                   "pages": {c.case_id: c.page for c in score.cases
                             if c.case_id in f["explains"]}} for f in score.findings],
        stages=score.stages(), by_stage=_by_stage(score.cases),
        rubric_name=Path(rubric.file).name)


def _by_stage(cases: Sequence[CaseScore]) -> list[tuple[str, list[CaseScore]]]:
    """``cases`` grouped by stage, in the pipeline's order; stages without one left out."""
    return [(s, mine) for s in STAGES if (mine := [c for c in cases if c.stage == s])]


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


# --- the gradebook ------------------------------------------------------------------------

def gradebook_rows(scores: Sequence[SubmissionScore]) -> tuple[list[str], list[list[Any]]]:
    """The gradebook's header and one row per submission: its score, maximum, the rubric's
    maximum and percent, points per stage, cases per verdict, the failing cases' ids
    (space-separated) overall and per stage, why the maximum is what it is, its likely
    causes, its problem and the seconds it took. Points as :func:`points_text` writes
    them."""
    stages = [s for s in STAGES if any(c.stage == s for sc in scores for c in sc.cases)]
    header = ["submission", "kind", "score", "max_score", "rubric max", "percent"]
    for s in stages:
        header += [s, f"{s} max", f"{s} failing"]
    header += [*VERDICTS, "failing cases", "maximum", "likely causes", "problem", "seconds"]
    rows = []
    for sc in scores:
        st = sc.stages()
        pct = 100.0 * sc.score / sc.max_score if sc.max_score > 0 else 0.0
        row: list[Any] = [sc.name, sc.kind, points_text(sc.score), points_text(sc.max_score),
                          points_text(sc.rubric_max), f"{pct:.1f}"]
        for s in stages:
            row += [points_text(st[s]["score"]), points_text(st[s]["max_score"]),
                    " ".join(st[s]["failing"])] if s in st else ["", "", ""]
        counts = sc.counts()
        row += [counts[v] for v in VERDICTS] + [
            " ".join(c.case_id for c in sc.failing()), sc.maximum_text(), _causes_cell(sc),
            _problem(sc), f"{round(sc.seconds, 3):.1f}"]  # as score.json has it
        rows.append(row)
    return header, rows


def _causes_cell(sc: SubmissionScore, top: int = TOP) -> str:
    """A submission's most likely causes on one line, each with the points it costs:
    ``Samples pixels at their corners (−12.5); …``."""
    return "; ".join(f"{f['title']} ({_signed(f['points'])})" for f in sc.findings[:top])


def _signed(points: float) -> str:
    return f"\u2212{points_text(points)}" if points > 0 else "0"


def _problem(sc: SubmissionScore) -> str:
    """A submission's problems on one line: the grader's failure (the last line of its
    trace; the trace itself is in the hidden folder) and the submission's own."""
    error = "; ".join(filter(None, [
        f"grader error: {sc.grader_error.strip().splitlines()[-1]} (see "
        f"{HIDDEN_FOLDER}/{sc.name}/grader-error.txt)" if sc.grader_error else "",
        sc.error]))
    return " | ".join(line.strip() for line in error.splitlines() if line.strip())


def write_gradebook(scores: Sequence[SubmissionScore], path: Path) -> None:
    """``gradebook.csv``: :func:`gradebook_rows`, each cell :func:`gradebook_cell`."""
    header, rows = gradebook_rows(scores)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([[gradebook_cell(v) for v in row] for row in rows])


def gradebook_cell(value: Any) -> Any:
    """A gradebook cell as a spreadsheet and a terminal may show it: control characters
    escaped, and text that a spreadsheet would run as a formula (``=``, ``+``, ``-``,
    ``@`` first) quoted with a leading apostrophe. Numbers stay numbers."""
    from renderconf.text import printable

    if not isinstance(value, str):
        return value
    text = printable(value)
    return "'" + text if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text
