"""Reports of a run: the HTML report folder, JUnit XML and the JSON Schema of results.json.

- :func:`write_report` — ``index.html`` and ``cases/<case>.html`` of a run folder
  (self-contained pages that work from ``file://``; see :mod:`renderconf.reports.html`).
- :func:`write_junit` — JUnit XML, one test suite per target (failures that do not gate
  the run, :mod:`renderconf.reports.standing`, are skipped with a message).
- :func:`validate_results` / :func:`load_schema` — results.json against
  ``renderconf/schema/results-1.json``.
- :func:`write_all` — all of it for a run folder: the HTML pages and ``junit.xml``.
"""

from __future__ import annotations

from pathlib import Path

from renderconf.running.results import Run

from .html import case_filename, target_anchor, write_case_page, write_index, write_report
from .json_schema import load_schema, validate_results
from .junit import write_junit


def write_all(run_dir: Path, pages: str = "all", run: Run | None = None,
              jobs: int = 1) -> Path:
    """The HTML report and ``junit.xml`` of the run in ``run_dir`` (from its
    ``results.json``, or its journal where the run stopped before writing that:
    :func:`~renderconf.running.results.load_run`), with case pages for the cases ``pages``
    picks (:func:`~renderconf.reports.html.page_cases`); returns the path of
    ``index.html``. ``run``: the run when the caller holds it already (it is read from
    the folder otherwise); ``jobs``: processes writing the case pages."""
    from renderconf.running.results import load_run

    run_dir = Path(run_dir)
    the_run = run if run is not None else load_run(run_dir)
    write_junit(the_run, run_dir / "junit.xml")
    return write_report(run_dir, the_run, pages, jobs)

__all__ = [
    "case_filename",
    "load_schema",
    "target_anchor",
    "validate_results",
    "write_all",
    "write_case_page",
    "write_index",
    "write_junit",
    "write_report",
]
