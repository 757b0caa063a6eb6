"""The HTML page of ``renderconf diff`` in a real browser (Chromium, headless, through
Playwright, as tests/test_report_browser.py sets it up; skipped without it unless ``CI``
is set): the changed rows, the regression first and marked, the checks beyond noise, and
links that open the two runs' case pages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from test_baseline import two_runs
from test_report_browser import _open, context  # noqa: F401  (the browser fixture)

from renderconf.diff_cli import diff_command
from renderconf.reports import write_report


def test_the_diff_page_shows_the_changed_rows_and_links_to_both_runs(
        context: Any, tmp_path: Path) -> None:  # noqa: F811
    from click.testing import CliRunner

    a_dir, b_dir = two_runs(tmp_path)
    write_report(a_dir)
    write_report(b_dir)
    page_path = tmp_path / "pages" / "diff.html"
    done = CliRunner().invoke(diff_command, [str(a_dir), str(b_dir), "-o", str(page_path)])
    assert done.exit_code == 1, done.output

    o = _open(context, page_path)
    page = o.page
    rows = page.eval_on_selector_all(
        "#changes tbody tr", "rows => rows.map(r => [r.dataset.case, r.dataset.target, "
        "r.dataset.kind, r.classList.contains('regressed'), r.checkVisibility()])")
    assert rows[0] == ["c.worse", "gl", "worse", True, True]  # the regression first
    assert sorted(r[:4] for r in rows[1:]) == [
        ["c.better", "gl", "better", False], ["c.gone", "gl", "removed", False],
        ["c.info", "pbr", "worse", False], ["c.metric", "gl", "metrics", False],
        ["c.new", "gl", "added", False]]
    assert all(r[4] for r in rows)
    assert page.inner_text("#verdict-line").startswith("1 regression")
    metric = page.locator('tr[data-case="c.metric"] .check')
    assert metric.count() == 1
    assert metric.inner_text() == "strict.deltae.p95 1 → 2.5 (limit 10)"
    assert page.locator('#findings tr[data-status="new"]').inner_text().split("\t")[:2] == \
        ["gl", "new-mistake"]
    # no link where a run lacks the case: c.new has none into A
    assert page.locator('tr[data-case="c.new"] td.before a').count() == 0

    page.click('tr[data-case="c.worse"] td.after a')
    page.wait_for_load_state("load")
    assert page.url == (b_dir / "cases" / "c.worse.html").as_uri() + "#t-gl"
    assert page.inner_text("h1") == "c.worse"
    page.go_back()
    page.click('tr[data-case="c.worse"] td.before a')
    page.wait_for_load_state("load")
    assert page.url == (a_dir / "cases" / "c.worse.html").as_uri() + "#t-gl"
    assert o.problems == [] and o.dialogs == []
