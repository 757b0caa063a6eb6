"""The report's templates are compiled once a process, not once a page (design §8)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import jinja2
import pytest

from renderconf import grading
from renderconf.grading import exports
from renderconf.reports import html, write_report
from renderconf.running.results import Result, Run


@pytest.fixture
def compiled(monkeypatch: pytest.MonkeyPatch) -> Counter[str]:
    """How often jinja2 compiles each template (``Environment.compile`` is what a loader
    calls on a template's source), counted from fresh caches."""
    counts: Counter[str] = Counter()
    original = jinja2.Environment.compile

    def counting(self: jinja2.Environment, source: Any, name: str | None = None,
                 *args: Any, **kwargs: Any) -> Any:
        counts[str(name)] += 1
        return original(self, source, name, *args, **kwargs)

    html._env.cache_clear()
    exports._score_sheet_template.cache_clear()
    monkeypatch.setattr(jinja2.Environment, "compile", counting)
    return counts


def test_a_report_compiles_each_template_once(tmp_path: Path,
                                              compiled: Counter[str]) -> None:
    run = Run({"time": "now"}, [Result(f"c.case{i}", "t", "color", "T", "pass")
                                for i in range(4)])
    write_report(tmp_path / "one", run)
    write_report(tmp_path / "two", run)
    assert len(list((tmp_path / "one" / "cases").glob("*.html"))) == 4
    assert compiled["case.html.j2"] == 1 and compiled["index.html.j2"] == 1
    assert max(compiled.values()) == 1, compiled
    assert html._env() is html._env()


def test_score_sheets_compile_their_template_once(compiled: Counter[str]) -> None:
    for name in ("ann", "bob", "cy"):
        sheet = grading.score_sheet(grading.SubmissionScore(name, "command", 1, 1, []),
                                    grading.Rubric())
        assert name in sheet
    assert compiled[exports.SCORE_SHEET_TEMPLATE] == 1
    assert max(compiled.values()) == 1, compiled
