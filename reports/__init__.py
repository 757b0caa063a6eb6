"""Reports of a run: the HTML report folder, JUnit XML and the JSON Schema of results.json.

- :func:`write_report` — ``index.html`` and ``cases/<case>.html`` of a run folder
  (self-contained pages that work from ``file://``; see :mod:`renderconf.reports.html`).
- :func:`write_junit` — JUnit XML, one test suite per target.
- :func:`validate_results` / :func:`load_schema` — results.json against
  ``renderconf/schema/results-1.json``.
"""

from __future__ import annotations

from .html import case_filename, target_anchor, write_case_page, write_index, write_report
from .json_schema import load_schema, validate_results
from .junit import write_junit

__all__ = [
    "case_filename",
    "load_schema",
    "target_anchor",
    "validate_results",
    "write_case_page",
    "write_index",
    "write_junit",
    "write_report",
]
