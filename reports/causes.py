"""Likely causes in words for people: a run's findings (``Run.findings``) and a result's
diagnosis (``Result.diagnosis``), as the HTML report, JUnit, the pytest plugin and the
score sheets show them (docs/diagnosis.md).

Both are read as data: a results.json written before diagnosis has neither, and an entry
that is not what the schema says (a hand-edited file) is left out rather than shown half,
so that no page or message fails on it. Each finding is shown as a student reads it: what
is wrong (its title and explanation), what to change (its fix), where to read (its course
slide or specification section), the cases it explains and those it contradicts, and how
sure the diagnosis is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

#: Confidence from these values up is called high, medium; below, low.
HIGH_CONFIDENCE = 0.75
MEDIUM_CONFIDENCE = 0.4
#: How many findings of a target a one-line summary names.
TOP = 3


def _text(value: Any) -> str:
    return value.strip() if isinstance(value, str) else ""


def _ids(value: Any) -> list[str]:
    if not isinstance(value, list | tuple):
        return []
    return [v for v in value if isinstance(v, str) and v]


def _unit(value: Any) -> float:
    """A number in [0, 1] (anything else: 0)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return 0.0
    return min(1.0, max(0.0, float(value)))


def finding_view(entry: Any, position: int = 1) -> dict[str, Any] | None:
    """One entry of ``Run.findings`` with every field present and typed (a missing title
    falls back to the mistake's id, a missing rank to ``position``); None for an entry that
    names no mistake."""
    if not isinstance(entry, Mapping):
        return None
    mistake = _text(entry.get("mistake"))
    if not mistake:
        return None
    rank = entry.get("rank")
    confidence = _unit(entry.get("confidence"))
    return {"target": _text(entry.get("target")), "mistake": mistake,
            "title": _text(entry.get("title")) or mistake,
            "explanation": _text(entry.get("explanation")), "fix": _text(entry.get("fix")),
            "reads": _text(entry.get("reads")), "explains": _ids(entry.get("explains")),
            "contradicts": _ids(entry.get("contradicts")), "confidence": confidence,
            "confidence_text": confidence_text(confidence),
            "rank": rank if isinstance(rank, int) and not isinstance(rank, bool) and rank > 0
            else position,
            "kind": _text(entry.get("kind")) or "catalogue", "parts": _ids(entry.get("parts"))}


def target_findings(findings: Iterable[Any], target: str) -> list[dict[str, Any]]:
    """The findings of ``target`` (:func:`finding_view`), most likely first."""
    out = []
    for entry in findings or ():
        view = finding_view(entry, len(out) + 1)
        if view is not None and view["target"] == target:
            out.append(view)
    return sorted(out, key=lambda f: f["rank"])


def confidence_text(confidence: float) -> str:
    """``high (87%)``, ``medium (50%)``, ``low (12%)``."""
    word = ("high" if confidence >= HIGH_CONFIDENCE else
            "medium" if confidence >= MEDIUM_CONFIDENCE else "low")
    return f"{word} ({round(100 * confidence)}%)"


def diagnosis_view(diagnosis: Any) -> dict[str, Any] | None:
    """``Result.diagnosis`` with its fields present and typed; None when there is none or
    it names no mistake."""
    if not isinstance(diagnosis, Mapping):
        return None
    mistake = _text(diagnosis.get("mistake"))
    if not mistake:
        return None
    verdict = diagnosis.get("verdict")
    return {"mistake": mistake, "title": _text(diagnosis.get("title")) or mistake,
            "fix": _text(diagnosis.get("fix")), "reads": _text(diagnosis.get("reads")),
            "kind": _text(diagnosis.get("kind")) or "catalogue",
            "score": _unit(diagnosis.get("score")),
            "verdict": verdict if isinstance(verdict, str) else ""}


def cause_line(diagnosis: Any) -> str:
    """``<title> — <fix>`` (the title alone without a fix); "" without a diagnosis."""
    view = diagnosis_view(diagnosis)
    if view is None:
        return ""
    return f"{view['title']} — {view['fix']}" if view["fix"] else view["title"]


def cause_lines(diagnosis: Any, indent: str = "") -> list[str]:
    """The likely cause for a failure message: what is wrong, what to change, where to
    read, one a line; [] without a diagnosis."""
    view = diagnosis_view(diagnosis)
    if view is None:
        return []
    lines = [f"{indent}likely cause: {view['title']}"]
    if view["fix"]:
        lines.append(f"{indent}  what to change: {view['fix']}")
    if view["reads"]:
        lines.append(f"{indent}  where to read: {view['reads']}")
    return lines


def summary(findings: Iterable[dict[str, Any]], top: int = TOP) -> str:
    """The first ``top`` findings (views) on one line: ``1. <title> (explains 3 cases,
    confidence high (90%)); 2. …``."""
    parts = []
    for f in list(findings)[:top]:
        n = len(f["explains"])
        parts.append(f"{f['rank']}. {f['title']} (explains {n} case{'s' if n != 1 else ''}, "
                     f"confidence {f['confidence_text']})")
    return "; ".join(parts)
