"""The HTML report in a real browser: Debian's Chromium, headless, driven by Playwright.

Playwright never downloads a browser here: it launches ``/usr/bin/chromium``
(``apt-get install chromium``; ``make test`` installs it). Without Chromium or Playwright
these tests skip — except when the environment variable ``CI`` is set, where they fail, so
that CI cannot pass by skipping them.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from test_reports import (
    BIG_CASE,
    CAUSE_CASES,
    CAUSE_FIX,
    CAUSE_TITLE,
    KNOWN_CASE,
    KNOWN_RGBA,
    KNOWN_TARGET_RGBA,
    KNOWN_XY,
    STANDING_WORDS,
    STANDINGS,
    TARGETS,
    XSS_CASE,
    XSS_TITLE,
    build_run_folder,
    gates,
)

from renderconf.reports import case_filename, write_report
from renderconf.running.results import Run

CHROMIUM = os.environ.get("RENDERCONF_CHROMIUM", "/usr/bin/chromium")
#: The flags that work headless on this platform (docs: PLATFORM, WebGL 2 target).
FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--use-gl=angle",
         "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
         "--disable-dev-shm-usage"]


def _unavailable(why: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{why} (CI is set, so the browser tests must run)")
    pytest.skip(why)


@pytest.fixture(scope="module")
def context(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """One headless Chromium with a fresh profile for the module's tests."""
    if not (Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK)) and not shutil.which(
            CHROMIUM):
        _unavailable(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("Playwright for Python is not installed (pip install playwright)")
    home = tmp_path_factory.mktemp("chromium")
    runtime = home / "runtime"
    runtime.mkdir(mode=0o700)
    with pytest.MonkeyPatch.context() as mp:
        # never fetch a browser: an empty private browsers folder, downloads off
        mp.setenv("PLAYWRIGHT_BROWSERS_PATH", str(home / "no-downloaded-browsers"))
        mp.setenv("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
        env = {**os.environ, "XDG_CACHE_HOME": str(home / "cache"),
               "XDG_CONFIG_HOME": str(home / "config"), "XDG_RUNTIME_DIR": str(runtime),
               "HOME": str(home)}
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                str(home / "profile"), executable_path=CHROMIUM, headless=True, args=FLAGS,
                env=env, viewport={"width": 1400, "height": 1000}, offline=True)
            try:
                yield ctx
            finally:
                ctx.close()


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Run]:
    run_dir = tmp_path_factory.mktemp("run")
    run = build_run_folder(run_dir)
    write_report(run_dir)
    return run_dir, run


@dataclass
class Opened:
    page: Any
    problems: list[str] = field(default_factory=list)  # console errors, page errors, failures
    dialogs: list[str] = field(default_factory=list)


def _open(context: Any, path: Path) -> Opened:
    page = context.new_page()
    opened = Opened(page)
    page.on("console", lambda m: m.type in ("error", "warning") and opened.problems.append(
        f"console {m.type}: {m.text}"))
    page.on("pageerror", lambda e: opened.problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: opened.problems.append(
        f"request failed: {r.url[:80]} {r.failure}"))
    page.on("request", lambda r: r.url.startswith(("file:", "data:")) or opened.problems.append(
        f"network request: {r.url}"))

    def dialog(d: Any) -> None:
        opened.dialogs.append(d.message)
        d.dismiss()

    page.on("dialog", dialog)
    page.goto(path.as_uri(), wait_until="load")
    return opened


def test_index_loads_with_a_cell_for_every_case_and_target(context: Any,
                                                            report: tuple[Path, Run]) -> None:
    run_dir, run = report
    o = _open(context, run_dir / "index.html")
    cells = o.page.eval_on_selector_all(
        "#matrix tbody tr", "rows => rows.map(r => [r.dataset.case, "
        "Array.from(r.querySelectorAll('td.cell')).map(c => c.dataset.target)])")
    case_ids = set(r.case_id for r in run.results)
    assert {c for c, _ in cells} == case_ids and len(cells) == len(case_ids)
    for _, targets in cells:
        assert targets == list(TARGETS)
    assert o.page.locator("#matrix tbody tr:visible").count() == len(case_ids)
    o.page.screenshot(path=str(run_dir / "index.png"))
    assert o.problems == [] and o.dialogs == []


def test_index_filters(context: Any, report: tuple[Path, Run]) -> None:
    run_dir, run = report
    page = _open(context, run_dir / "index.html").page
    visible = lambda: page.eval_on_selector_all(  # noqa: E731
        "#matrix tbody tr", "rows => rows.filter(r => !r.hidden).map(r => r.dataset.case)")
    page.fill("#filter-text", "fill_rule")
    assert visible() == [KNOWN_CASE]
    assert page.inner_text("#shown-count") == "1"
    page.fill("#filter-text", "ALERT(1)")  # titles too, any case
    assert visible() == [XSS_CASE]
    page.fill("#filter-text", "")
    page.select_option("#filter-stage", "shading")
    assert visible() == ["shade.phong.highlight_sphere"]
    page.select_option("#filter-stage", "")
    page.select_option("#filter-verdict", "error")
    want = {r.case_id for r in run.results if r.verdict == "error"}
    assert set(visible()) == want and len(want) == 3  # an informative error among them
    page.select_option("#filter-verdict", "")
    assert len(visible()) == len({r.case_id for r in run.results})


def test_case_page_flip_zoom_and_values_under_the_cursor(context: Any,
                                                         report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    o = _open(context, run_dir / "cases" / case_filename(KNOWN_CASE))
    page = o.page
    sec = page.locator("section#t-mutant")
    flip = sec.locator("img.flip")
    ref_src = sec.locator('.panels img[data-key="reference"]').get_attribute("src")
    tgt_src = sec.locator('.panels img[data-key="target"]').get_attribute("src")
    assert ref_src != tgt_src
    assert flip.get_attribute("src") == ref_src
    assert flip.get_attribute("data-showing") == "reference"
    sec.locator(".flip-btn").click()
    assert flip.get_attribute("src") == tgt_src and flip.get_attribute("data-showing") == "target"
    assert "target" in sec.locator(".flip-label").inner_text()
    page.keyboard.press("f")  # the key flips back
    assert flip.get_attribute("src") == ref_src

    before = flip.bounding_box()
    assert before is not None
    sec.locator(".zoom-in").click()
    after = flip.bounding_box()
    assert after is not None and after["width"] > before["width"]
    assert after["width"] / 16 == 2 * float(sec.get_attribute("data-zoom") or 0)  # main view
    for img in sec.locator("img.px").all():
        assert img.evaluate("e => getComputedStyle(e).imageRendering") == "pixelated"
    flip.scroll_into_view_if_needed()
    at = flip.bounding_box()
    assert at is not None
    zoom = sec.get_attribute("data-zoom")
    page.mouse.move(at["x"] + 10, at["y"] + 10)
    page.mouse.wheel(0, 200)  # wheel down: zoom out
    page.wait_for_function("z => document.querySelector('section#t-mutant').dataset.zoom != z",
                           arg=zoom, timeout=3000)
    wheel = flip.bounding_box()
    assert wheel is not None and wheel["width"] < after["width"]

    # the arrays are decoded (DecompressionStream) before the readout shows floats
    page.wait_for_selector('section#t-mutant[data-ready="yes"]', timeout=10000)
    panel = sec.locator('.panels img[data-key="reference"]')
    box = panel.bounding_box()
    assert box is not None
    x, y = KNOWN_XY
    page.mouse.move(box["x"] + (x + 0.5) * box["width"] / 16,
                    box["y"] + (y + 0.5) * box["height"] / 16)
    assert sec.locator(".ro-pixel").inner_text() == f"x {x}, y {y}"
    assert sec.locator(".ro-reference").inner_text().split() == [
        f"{v:.6f}" for v in KNOWN_RGBA]
    assert sec.locator(".ro-target").inner_text().split()[0] == f"{KNOWN_TARGET_RGBA[0]:.6f}"
    assert "0.7354" in sec.locator(".readout").inner_text()
    assert sec.locator(".ro-coverage").inner_text() in ("must", "may", "must-not")
    marker = sec.locator(".marker").first
    assert marker.evaluate("e => getComputedStyle(e).display") == "block"
    page.screenshot(path=str(run_dir / "case.png"))
    assert o.problems == [] and o.dialogs == []


def test_markup_in_a_title_shows_as_text(context: Any, report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    for path in (run_dir / "cases" / case_filename(XSS_CASE), run_dir / "index.html"):
        o = _open(context, path)
        page = o.page
        page.wait_for_timeout(50)  # time for anything that would run
        case_page = path.name != "index.html"
        where = "#case-title" if case_page else f'tr[data-case="{XSS_CASE}"] td.title'
        title = page.locator(where)
        assert title.is_visible()
        assert title.inner_text() == XSS_TITLE
        assert "<script>alert(1)</script>" in title.inner_text()
        assert title.locator("script, b").count() == 0  # no elements made from the text
        if case_page:
            assert "<script>alert(1)</script>" in page.title()
            assert "<em>must</em>" in page.locator("#why").inner_text()
            assert page.locator("#why em").count() == 0
        assert o.dialogs == [], o.dialogs
        assert o.problems == [], o.problems


def test_large_image_values_come_from_the_png(context: Any, report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    o = _open(context, run_dir / "cases" / case_filename(BIG_CASE))
    sec = o.page.locator("section#t-copy")
    assert sec.get_attribute("data-zoom") == "0.5"  # all of it on screen at first
    for _ in range(2):
        sec.locator(".zoom-in").click()
    assert sec.get_attribute("data-zoom") == "2"
    panel = sec.locator('.panels img[data-key="target"]')
    panel.scroll_into_view_if_needed()
    box = panel.bounding_box()
    assert box is not None
    o.page.mouse.move(box["x"] + 2 * 110.5, box["y"] + 2 * 10.5)  # scrolled together: (0, 0)
    assert sec.locator(".ro-pixel").inner_text() == "x 110, y 10"
    text = sec.locator(".ro-target").inner_text()
    # red = 110/300 → 94/255, green = 10/300 → 9/255
    assert text.split()[0::2] == ["94/255", "9/255", "64/255"], text
    assert "8-bit values" in sec.locator(".ro-note").inner_text()
    assert o.problems == []


def test_index_shows_the_findings_above_the_matrix(context: Any, report: tuple[Path, Run]
                                                    ) -> None:
    run_dir, _ = report
    o = _open(context, run_dir / "index.html")
    page = o.page
    block = page.locator("#findings-mutant")
    assert block.is_visible()
    first = block.locator("li.finding").first
    assert first.locator(".finding-title").inner_text() == CAUSE_TITLE
    assert first.locator(".finding-title").is_visible()
    assert CAUSE_FIX in first.inner_text() and "confidence high (90%)" in first.inner_text()
    assert "<i>unencoded</i>" in block.locator("li.finding").nth(1).inner_text()
    assert block.locator("li.finding i").count() == 0  # markup shown as text
    above, matrix = block.bounding_box(), page.locator("#matrix").bounding_box()
    assert above is not None and matrix is not None
    assert above["y"] + above["height"] <= matrix["y"]  # above the matrix
    # an explained case's link opens its page at the mutant's section
    first.locator("p.explains a", has_text=CAUSE_CASES[0]).click()
    page.wait_for_url(f"**/cases/{case_filename(CAUSE_CASES[0])}#t-mutant")
    assert page.locator("section#t-mutant .likely-cause").is_visible()
    assert o.problems == [] and o.dialogs == []


def test_case_page_shows_the_mistaken_reference_beside_the_target(
        context: Any, report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    o = _open(context, run_dir / "cases" / case_filename(KNOWN_CASE))
    sec = o.page.locator("section#t-mutant")
    cause = sec.locator(".likely-cause")
    assert cause.is_visible()
    assert cause.locator(".matches").inner_text() == f"Matches: {CAUSE_TITLE}"
    assert CAUSE_FIX in cause.inner_text()
    mistaken = sec.locator('.panels img[data-key="mistaken_reference"]')
    target = sec.locator('.panels img[data-key="target"]')
    mistaken.scroll_into_view_if_needed()
    assert mistaken.is_visible()
    assert mistaken.evaluate("e => e.complete && e.naturalWidth") == 16
    assert mistaken.get_attribute("src") != target.get_attribute("src")
    figure = mistaken.locator("xpath=ancestor::figure[1]")
    assert "Reference with this mistake" in figure.inner_text()
    # the panel right after the target's, on the same row
    before = figure.locator("xpath=preceding-sibling::figure[1]//img").get_attribute("data-key")
    assert before == "target"
    a, b = target.bounding_box(), mistaken.bounding_box()
    assert a is not None and b is not None and abs(a["y"] - b["y"]) < 1 and b["x"] > a["x"]
    assert o.page.locator("section#t-copy .likely-cause").count() == 0
    assert o.problems == [] and o.dialogs == []


def test_index_words_results_that_do_not_gate_and_counts_cases(
        context: Any, report: tuple[Path, Run]) -> None:
    """An informative fail shows its own outlined badge with the word "informative"; the
    tab title counts the cases that fail the run."""
    run_dir, run = report
    o = _open(context, run_dir / "index.html")
    page = o.page
    cases = {r.case_id for r in run.results}
    failing = {r.case_id for r in run.results if gates(r)}
    assert page.title() == f"renderconf report — {len(failing)} failing of {len(cases)} cases"
    for case_id, word in STANDING_WORDS.items():
        badge = page.locator(f'tr[data-case="{case_id}"] td[data-target="{STANDINGS[case_id][0]}"]'
                             " a.badge")
        assert badge.is_visible() and badge.inner_text() == word
    informative = page.locator('tr[data-case="report.standing.informative_fail"] a.badge')
    plain_fail = page.locator(f'tr[data-case="{KNOWN_CASE}"] td[data-target="mutant"] a.badge')
    assert plain_fail.inner_text() == "fail"
    style = "e => getComputedStyle(e).backgroundColor"
    assert informative.evaluate(style) != plain_fail.evaluate(style)
    assert o.problems == [] and o.dialogs == []


def test_index_thumbnails_load(context: Any, report: tuple[Path, Run]) -> None:
    run_dir, run = report
    o = _open(context, run_dir / "index.html")
    thumbs = o.page.locator("img.thumb")
    framed = [r for r in run.results if r.verdict in ("fail", "error", "warn")
              and {"reference", "target"} <= set(r.arrays)]
    assert thumbs.count() == 3 * len(framed) > 0
    sizes = thumbs.evaluate_all("ims => ims.map(i => [i.complete, i.naturalWidth, i.width])")
    assert all(done and natural > 0 and shown > 0 for done, natural, shown in sizes), sizes
    cell = o.page.locator(f'tr[data-case="{KNOWN_CASE}"] td[data-target="mutant"]')
    assert [cell.locator("img.thumb").nth(i).get_attribute("data-role") for i in range(3)] \
        == ["reference", "target", "difference"]
    assert all(cell.locator("img.thumb").nth(i).is_visible() for i in range(3))
    assert o.problems == [] and o.dialogs == []


def test_shared_images_and_arrays_are_filled_in(context: Any, report: tuple[Path, Run]) -> None:
    """The reference is on the page once: the mutant's reference panel, empty in the file,
    shows the copy's image, and its values under the cursor are the reference's floats."""
    run_dir, _ = report
    path = run_dir / "cases" / case_filename(KNOWN_CASE)
    html = path.read_text(encoding="utf-8")
    mutant = html[html.index('id="t-mutant"'):html.index('id="t-nosupport"')]
    tag = re.search(r'<img class="px" alt="Reference" data-key="reference"[^>]*>', mutant)
    assert tag is not None and " src=" not in tag.group(0)  # empty in the file
    o = _open(context, path)
    page = o.page
    copy_ref = page.locator('section#t-copy .panels img[data-key="reference"]')
    mutant_ref = page.locator('section#t-mutant .panels img[data-key="reference"]')
    assert mutant_ref.get_attribute("src") == copy_ref.get_attribute("src")
    assert mutant_ref.evaluate("e => e.complete && e.naturalWidth") == 16
    page.wait_for_selector('section#t-copy[data-ready="yes"]', timeout=10000)
    sec = page.locator("section#t-copy")
    copy_ref.scroll_into_view_if_needed()
    box = copy_ref.bounding_box()
    assert box is not None
    x, y = KNOWN_XY
    page.mouse.move(box["x"] + (x + 0.5) * box["width"] / 16,
                    box["y"] + (y + 0.5) * box["height"] / 16)
    assert sec.locator(".ro-reference").inner_text().split() == [f"{v:.6f}" for v in KNOWN_RGBA]
    assert o.problems == [] and o.dialogs == []
