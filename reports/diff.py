"""The HTML page of a diff of two runs (``renderconf diff A B -o diff.html``).

One self-contained page (CSS inline, no script, no network): the regressions first, then
every other change — verdicts, checks beyond noise, cases and targets added or removed —
and the likely causes that came or went (docs/baselines.md). Each row links to the two
runs' case pages by a path relative to the page, where those pages exist.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from renderconf.running.baseline import Change, RunDiff, diff_counts
from renderconf.running.results import write_atomic

from .html import _env, _static, case_filename, fmt_num, target_anchor

#: The order rows are shown in: what needs attention first.
KIND_ORDER = {"worse": 0, "added": 1, "removed": 2, "changed": 3, "metrics": 4, "better": 5}


def _case_href(page_dir: Path, run_dir: Path | None, change: Change) -> str | None:
    """The path from the page's folder to the case page of ``change`` in ``run_dir``
    (at its target's section), or None where that page does not exist."""
    if run_dir is None:
        return None
    page = Path(run_dir) / "cases" / case_filename(change.case_id)
    if not page.is_file():
        return None
    rel = os.path.relpath(page.resolve(), page_dir.resolve())
    return Path(rel).as_posix() + "#" + target_anchor(change.target)


def _rows(diff: RunDiff, page_dir: Path, dirs: tuple[Path | None, Path | None]
          ) -> list[dict[str, Any]]:
    rows = []
    for c in sorted(diff.changes, key=lambda c: (not c.regressed, KIND_ORDER[c.kind])):
        rows.append({
            "case_id": c.case_id, "target": c.target, "kind": c.kind, "before": c.before,
            "after": c.after, "informative": c.informative, "regressed": c.regressed,
            "href_a": _case_href(page_dir, dirs[0], c) if c.before else None,
            "href_b": _case_href(page_dir, dirs[1], c) if c.after else None,
            "checks": [{"name": k.name, "policy": k.policy, "before": fmt_num(k.before),
                        "after": fmt_num(k.after), "limit": fmt_num(k.limit),
                        "crossed": k.crossed, "worse": k.worse} for k in c.checks]})
    return rows


def write_diff_page(diff: RunDiff, path: str | Path, run_a: Path | None = None,
                    run_b: Path | None = None) -> Path:
    """Write the page of ``diff`` to ``path``; ``run_a`` and ``run_b`` are the runs'
    folders, for the links to their case pages. Returns ``path``."""
    path = Path(path)
    rows = _rows(diff, path.parent, (run_a, run_b))
    html = _env().get_template("diff.html.j2").render(
        a=diff.a, b=diff.b, rows=rows, counts=diff_counts(diff),
        regressions=len(diff.regressions), findings=diff.findings,
        css=_static("report.css"))
    return write_atomic(path, lambda f: f.write(html.encode("utf-8")))
