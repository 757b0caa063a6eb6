"""The report folder (index and case pages), JUnit XML and the results.json schema.

:func:`build_run_folder` makes a realistic run folder: library cases rendered with the
reference, a "target" made by perturbing each reference (so some pixels fail), the
comparison maps a runner would save, and results of every verdict — including a case whose
title is markup. The browser tests (test_report_browser.py) use it too.
"""

from __future__ import annotations

import base64
import copy
import io
import json
import re
import shutil
import xml.etree.ElementTree as ET
import zlib
from dataclasses import fields
from html import escape as html_escape
from html import unescape as html_unescape
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import markupsafe
import numpy as np
import pytest

from renderconf.diagnosis.model import Finding
from renderconf.expectation import expected_frame
from renderconf.model.frame import MAY, MUST, MUST_NOT
from renderconf.model.library import find_cases
from renderconf.model.precision import GL
from renderconf.reports import (
    case_filename,
    images,
    load_schema,
    target_anchor,
    validate_results,
    write_junit,
    write_report,
)
from renderconf.reports.describe import fmt_seconds
from renderconf.reports.html import FLOAT_PIXELS, fmt_num, paragraphs, safe_name
from renderconf.running.results import VERDICTS, Check, Result, Run

XSS_TITLE = '<script>alert(1)</script> & "friends" <b>bold</b>'
XSS_CASE = "report.markup.title_is_text"
#: A reference pixel with a known value: (x, y) from the top-left, and its RGBA.
KNOWN_CASE = "raster.fill_rule.fan"
KNOWN_XY = (3, 2)
KNOWN_RGBA = (0.7354, 0.25, 0.5, 1.0)
KNOWN_TARGET_RGBA = (0.6125, 0.25, 0.5, 1.0)
CASES = ("raster.fill_rule.fan", "shade.phong.highlight_sphere", "color.srgb.half_grey",
         "interp.smooth.tilted_gradient")
TARGETS = ("copy", "mutant", "nosupport")
BIG_CASE = "report.size.large_image"
#: Results that stand apart from their verdict: case id → (target, verdict, informative,
#: baseline), and the word each shows in the index and on its case page.
STANDINGS: dict[str, tuple[str, str, bool, str]] = {
    "report.standing.informative_fail": ("mutant", "fail", True, ""),
    "report.standing.informative_error": ("nosupport", "error", True, ""),
    "report.standing.known_fail": ("mutant", "fail", False, "known"),
    "report.standing.flaky_fail": ("mutant", "fail", False, "flaky"),
    "report.standing.new_fail": ("mutant", "fail", False, "new"),
    "report.standing.fixed_pass": ("copy", "pass", False, "fixed"),
}
STANDING_WORDS = {
    "report.standing.informative_fail": "fail (informative)",
    "report.standing.informative_error": "error (informative)",
    "report.standing.known_fail": "known fail",
    "report.standing.flaky_fail": "flaky",
    "report.standing.new_fail": "fail (new)",
    "report.standing.fixed_pass": "pass (fixed)",
}
LOG = ("Traceback (most recent call last):\n  <module> & friends\n"
       "\x1b[31mSegmentation fault\x1b[0m\x00")
#: The likely cause planted on the mutant (a one-column shift is what it does), the cases
#: its frames match it on, and a second, less likely finding whose text is markup.
CAUSE_TITLE = "Samples each pixel at its corner, not its centre"
CAUSE_FIX = "Test coverage at (x + 0.5, y + 0.5), the pixel's centre"
CAUSE_READS = "Course: Standard Graphics Pipeline — Rasterization; OpenGL 4.6 §14.6"
CAUSE_CASES = (KNOWN_CASE, XSS_CASE)
CONTRADICTED = "color.srgb.half_grey"
SECOND_TITLE = "Writes linear values <i>unencoded</i> & swaps red and blue"
ABSENT_CASE = "cases.not.in.this.run"
FINDINGS = [
    Finding("mutant", "pixel-corner-sampling", CAUSE_TITLE,
            "Edges are half a pixel off, so pixels along them are drawn or missed. "
            "What to change: the sample point. Where to read: the rasterization slides.",
            CAUSE_FIX, CAUSE_READS, list(CAUSE_CASES), [CONTRADICTED], 0.9, rank=1),
    Finding("mutant", "no-srgb-encoding+swapped-channels", SECOND_TITLE,
            "Colours are too dark and red is where blue should be.",
            "Encode with the sRGB curve and write RGBA in order", "OpenGL 4.6 §17.3.7",
            ["shade.phong.highlight_sphere", ABSENT_CASE], [], 0.3, rank=2, kind="pair",
            parts=["no-srgb-encoding", "swapped-channels"]),
]


def cause_of(result: Result) -> dict[str, Any]:
    """The diagnosis the runner gives a frame that matches the planted cause."""
    return {"mistake": "pixel-corner-sampling", "title": CAUSE_TITLE, "fix": CAUSE_FIX,
            "reads": CAUSE_READS, "kind": "catalogue", "score": 0.95, "verdict": "pass"}


def shifted(ref: np.ndarray) -> np.ndarray:
    """The reference rendered with the planted cause: one column to the right."""
    out = ref.copy()
    out[:, 1:] = ref[:, :-1]
    return out


def _plant_the_cause(run_dir: Path, results: list[Result]) -> None:
    """The mutant's results of :data:`CAUSE_CASES` match the planted cause: each gets its
    diagnosis and the reference rendered with it (the array role mistaken_reference)."""
    for r in results:
        if r.target == "mutant" and r.case_id in CAUSE_CASES:
            ref = np.load(run_dir / r.arrays["reference"])
            r.arrays.update(_save(run_dir, r.case_id, r.target,
                                  {"mistaken_reference": shifted(ref)}))
            r.diagnosis = cause_of(r)


def _maps(ref: np.ndarray, tgt: np.ndarray, coverage: np.ndarray, lo: np.ndarray,
          hi: np.ndarray, value_mask: np.ndarray, clear: np.ndarray) -> dict[str, np.ndarray]:
    """What the comparison would save (stand-ins for ΔE, SSIM and FLIP, shaped like them)."""
    diff = np.abs(tgt[..., :3] - ref[..., :3]).astype(np.float32)
    covered = np.any(np.abs(tgt - clear) > 0.5 / 255, axis=2)
    errors = np.zeros(coverage.shape, np.uint8)
    errors[(coverage == MUST) & ~covered] = 1
    errors[(coverage == MUST_NOT) & covered] = 2
    errors[(coverage == MAY) & covered] = 3
    errors[(coverage == MAY) & ~covered] = 4
    outside = np.any((tgt < lo) | (tgt > hi), axis=2) & value_mask
    return {
        "diff": diff,
        "deltae": (40.0 * diff.max(axis=2)).astype(np.float32),
        "ssim": np.clip(1.0 - 4.0 * diff.mean(axis=2), -1, 1).astype(np.float32),
        "flip": np.clip(2.0 * diff.max(axis=2), 0, 1).astype(np.float32),
        "coverage_errors": errors,
        "value_errors": outside,
    }


def _save(run_dir: Path, case_id: str, target: str, arrays: dict[str, np.ndarray]
          ) -> dict[str, str]:
    out = {}
    for role, arr in arrays.items():
        rel = f"arrays/{case_id}/{target}/{role}.npy"
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        np.save(run_dir / rel, arr, allow_pickle=False)
        out[role] = rel
    return out


def _checks(maps: dict[str, np.ndarray]) -> list[Check]:
    missed = int(np.count_nonzero(maps["coverage_errors"] == 1))
    extra = int(np.count_nonzero(maps["coverage_errors"] == 2))
    outside = int(np.count_nonzero(maps["value_errors"]))
    p95 = float(np.percentile(maps["deltae"], 95))
    return [
        Check("coverage.missed_must", missed, 0, missed <= 0, "strict",
              "every pixel whose centre is inside by more than the precision must be drawn"),
        Check("coverage.extra_must_not", extra, 0, extra <= 0, "strict",
              "no pixel whose centre is outside by more than the precision may be drawn"),
        Check("value.outside", outside, 0, outside <= 0, "strict",
              "values must lie in the tolerance interval"),
        Check("deltae.p95", p95, 2.0, p95 <= 2.0, "strict", "ΔE 2 is about one JND"),
    ]


def _result(case_id: str, target: str, stage: str, title: str, why: str, run_dir: Path,
            ref: np.ndarray, tgt: np.ndarray | None, frame: Any) -> Result:
    arrays: dict[str, np.ndarray] = {"reference": ref}
    info = {"why": why, "checks": ["coverage", "color"]}
    if tgt is None:
        return Result(case_id, target, stage, title, "not-supported",
                      reason="needs capability 'additive-blend'",
                      metrics={"case": info}, target_info={"renderer": "none"},
                      arrays=_save(run_dir, case_id, target, arrays))
    clear = np.asarray(frame.meta.get("clear", (0, 0, 0, 1)), np.float32)
    maps = _maps(ref, tgt, frame.coverage, frame.lo, frame.hi, frame.value_mask,
                 np.broadcast_to(np.asarray(ref[-1, -1]) * 0 + clear, ref.shape))
    arrays.update({"target": tgt, "lo": frame.lo, "hi": frame.hi, "coverage": frame.coverage,
                   "value_mask": frame.value_mask, **maps})
    checks = _checks(maps)
    failed = [c for c in checks if not c.passed]
    verdict = "fail" if failed else "pass"
    failures = [f"{c.name} = {fmt_num(c.value)} > {fmt_num(c.limit)}" for c in failed]
    if verdict == "fail" and maps["value_errors"].any():
        ys, xs = np.nonzero(maps["value_errors"])
        failures.append(f"pixel ({xs[0]}, {ys[0]}) is outside its interval")
    metrics = {"case": info,
               "coverage": {"missed_must": checks[0].value, "extra_must_not": checks[1].value},
               "value": {"outside": checks[2].value,
                         "max_abs": float(np.abs(tgt - ref).max())},
               "deltae": {"p95": checks[3].value, "max": float(maps["deltae"].max())},
               "ssim": {"mean": float(maps["ssim"].mean())},
               "flip": {"mean": float(maps["flip"].mean())}}
    return Result(case_id, target, stage, title, verdict,
                  reason=", ".join(c.name for c in failed), failures=failures, checks=checks,
                  metrics=metrics, seconds={"reference": 0.01, "target": 0.02, "compare": 0.03},
                  target_info={"renderer": f"{target} renderer 1.0"},
                  arrays=_save(run_dir, case_id, target, arrays))


def _standing_results(results: list[Result]) -> list[Result]:
    """Results of :data:`STANDINGS`: copies of the fan's mutant (failing) or copy (passing)
    result under other case ids, informative or under a baseline, without a diagnosis."""
    out = []
    for case_id, (target, verdict, informative, baseline) in STANDINGS.items():
        source = "copy" if verdict == "pass" else "mutant"
        r = copy.deepcopy(next(r for r in results
                               if r.case_id == KNOWN_CASE and r.target == source))
        r.case_id, r.target, r.verdict = case_id, target, verdict
        r.informative, r.baseline, r.diagnosis = informative, baseline, None
        out.append(r)
    return out


def gates(r: Result) -> bool:
    """Whether a result fails the run: a fail or error on a target that is not
    informative, which no baseline expects (known) or marks flaky — the rule of ``run``'s
    exit status (docs/design.md §7)."""
    return (r.verdict in ("fail", "error") and not r.informative
            and r.baseline not in ("known", "flaky"))


def build_run_folder(run_dir: Path) -> Run:
    """A run folder as the runner writes it (results.json and the arrays); returns the Run."""
    run_dir.mkdir(parents=True, exist_ok=True)
    results: list[Result] = []
    rng = np.random.default_rng(7)
    for case in find_cases(CASES):
        frame = expected_frame(case, GL, case.tolerance.profile)
        ref = frame.color.copy()
        clear = np.asarray(case.output.clear_color, np.float32)
        frame.meta["clear"] = clear
        if case.case.id == KNOWN_CASE:
            x, y = KNOWN_XY
            ref[y, x] = KNOWN_RGBA
        good = ref.copy()
        bad = ref.copy()
        # the mutant: a shifted copy with noise, so coverage and values fail somewhere
        bad[:, 1:] = ref[:, :-1]
        bad = np.clip(bad + rng.normal(0, 0.01, bad.shape).astype(np.float32), 0, 1)
        bad[..., 3] = ref[..., 3]
        if case.case.id == KNOWN_CASE:
            bad[KNOWN_XY[1], KNOWN_XY[0]] = KNOWN_TARGET_RGBA
        for target, tgt in (("copy", good), ("mutant", bad), ("nosupport", None)):
            results.append(_result(case.case.id, target, case.case.stage, case.case.title,
                                   case.case.why, run_dir, ref, tgt, frame))
    # a case whose title is markup, failing on the mutant and erroring on another target
    fan = find_cases([KNOWN_CASE])[0]
    frame = expected_frame(fan, GL, fan.tolerance.profile)
    frame.meta["clear"] = np.asarray(fan.output.clear_color, np.float32)
    ref = frame.color
    bad = ref.copy()
    bad[4:8, 4:8] = 0.0
    why = "Markup in a case's text <em>must</em> show as text & never run: <script>x()</script>."
    results.append(_result(XSS_CASE, "copy", "rasterization", XSS_TITLE, why, run_dir,
                           ref, ref.copy(), frame))
    results.append(_result(XSS_CASE, "mutant", "rasterization", XSS_TITLE, why, run_dir,
                           ref, bad, frame))
    _plant_the_cause(run_dir, results)
    results.append(Result(XSS_CASE, "nosupport", "rasterization", XSS_TITLE, "error",
                          reason="the target crashed (exit code -11) <b>!</b>",
                          failures=["no output"], log=LOG,
                          arrays=_save(run_dir, XSS_CASE, "nosupport", {"reference": ref})))
    # a warn, a result whose arrays are missing, and an image larger than 256×256
    warn = copy.deepcopy(results[0])
    warn.case_id, warn.verdict, warn.reason = "report.verdict.warn_only", "warn", "ssim.mean"
    warn.failures = ["ssim.mean = 0.97 < 0.98 (a warning)"]
    results.append(warn)
    results.append(Result("report.arrays.missing", "copy", "transform", "Arrays gone", "error",
                          reason="no output", arrays={"reference": "arrays/none/reference.npy"}))
    h = w = 300
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    big = np.stack([xx / w, yy / h, np.full_like(xx, 0.25), np.ones_like(xx)], axis=2)
    big_t = big.copy()
    big_t[100:120, 100:120, :3] = 1.0
    results.append(Result(BIG_CASE, "copy", "color", "A 300×300 gradient", "fail",
                          reason="value.outside", failures=["400 pixels outside"],
                          arrays=_save(run_dir, BIG_CASE, "copy",
                                       {"reference": big, "target": big_t,
                                        "diff": np.abs(big_t - big)[..., :3]})))
    results.extend(_standing_results(results))
    meta = {"time": "2025-01-02T03:04:05Z", "git_commit": "0123456789abcdef",
            "command": ["renderconf", "run", "--targets", "copy,mutant,nosupport"],
            "machine": {"os": "Debian 12", "cpu": "x86_64 × 2", "python": "3.11"},
            "versions": {"renderconf": "0.1.0", "numpy": np.__version__},
            "renderers": {"copy": "the reference, copied", "mutant": "a perturbed reference",
                          "nosupport": "a renderer without blending"}}
    run = Run(meta, results, [f.as_dict() for f in FINDINGS])
    run.save(run_dir / "results.json")
    return run


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Run]:
    run_dir = tmp_path_factory.mktemp("run")
    run = build_run_folder(run_dir)
    write_report(run_dir)
    return run_dir, run


class _Cells(HTMLParser):
    """Collects the matrix rows (data-case) and cells (data-target, data-verdict)."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[str] = []
        self.cells: list[tuple[str, str, str]] = []
        self.srcs: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "tr" and a.get("data-case"):
            self.rows.append(a["data-case"] or "")
        if tag == "td" and a.get("data-target") and self.rows:
            self.cells.append((self.rows[-1], a["data-target"] or "", a.get("data-verdict") or ""))
        for key in ("src", "href"):
            if a.get(key):
                self.srcs.append(a[key] or "")
        if tag in ("link", "iframe", "object", "embed"):
            self.srcs.append(f"<{tag}>")

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(path: Path) -> _Cells:
    p = _Cells()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def test_index_has_a_cell_for_every_case_and_target_worst_first(report: tuple[Path, Run]
                                                                 ) -> None:
    run_dir, run = report
    index = _parse(run_dir / "index.html")
    case_ids = list(dict.fromkeys(r.case_id for r in run.results))
    assert sorted(index.rows) == sorted(case_ids)
    cells = {(c, t) for c, t, _ in index.cells}
    assert cells == {(c, t) for c in case_ids for t in TARGETS}
    verdict = {(r.case_id, r.target): r.verdict for r in run.results}
    for c, t, v in index.cells:
        assert v == verdict.get((c, t), "none")
    # worst first; a fail or error that does not gate the run sorts with the warnings
    order = {"error": 0, "fail": 1, "warn": 2, "not-supported": 3, "pass": 4}
    rank = {(r.case_id, r.target): order["warn"] if r.verdict in ("fail", "error")
            and not gates(r) else order[r.verdict] for r in run.results}
    worst = [min((rank[(c, t)] for c, t, v in index.cells if c == row and v != "none"))
             for row in index.rows]
    assert worst == sorted(worst)
    assert index.rows[0] in (XSS_CASE, "report.arrays.missing")


def test_index_shows_counts_and_run_metadata(report: tuple[Path, Run]) -> None:
    run_dir, run = report
    html = (run_dir / "index.html").read_text(encoding="utf-8")
    for needle in ("0123456789abcdef", "2025-01-02T03:04:05Z", "Debian 12", "a perturbed reference",
                   "renderconf run --targets copy,mutant,nosupport", np.__version__):
        assert needle in html
    mutant_fails = sum(r.verdict == "fail" for r in run.results if r.target == "mutant")
    m = re.search(r'<tr data-target="mutant">.*?data-verdict="fail">(\d+)<', html, re.S)
    assert m and int(m.group(1)) == mutant_fails


def test_every_case_has_a_page_and_cells_link_to_it(report: tuple[Path, Run]) -> None:
    run_dir, run = report
    index = _parse(run_dir / "index.html")
    for r in run.results:
        page = run_dir / "cases" / case_filename(r.case_id)
        assert page.is_file()
        assert f"cases/{case_filename(r.case_id)}#{target_anchor(r.target)}" in index.srcs
        assert f'id="{target_anchor(r.target)}"' in page.read_text(encoding="utf-8")


def test_pages_failing_writes_only_the_pages_a_person_looks_at(tmp_path: Path) -> None:
    """``pages="failing"``: a page for each case with a warn, fail or error result (with all
    its targets), none for the rest, whose index rows and cells are unlinked; every link
    of the index leads to a file, and a page an earlier full report wrote is removed."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    run = build_run_folder(run_dir)
    write_report(run_dir, run)  # all pages first: the failing report must drop the others
    write_report(run_dir, run, pages="failing")
    looked_at = {r.case_id for r in run.results if r.verdict in ("warn", "fail", "error")}
    everything = {r.case_id for r in run.results}
    assert looked_at and everything - looked_at  # the fixture has both kinds
    pages = {p.name for p in (run_dir / "cases").glob("*.html")}
    assert pages == {case_filename(c) for c in looked_at}
    index = _parse(run_dir / "index.html")
    links = [s.split("#")[0] for s in index.srcs if s.startswith("cases/")]
    assert {link.removeprefix("cases/") for link in links} == pages
    assert all((run_dir / link).is_file() for link in links)
    assert set(index.rows) == everything  # every case is still listed
    with pytest.raises(ValueError, match="pages: expected one of all, failing"):
        write_report(run_dir, run, pages="some")


def test_case_text_is_escaped_everywhere(report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    for path in [run_dir / "index.html", *sorted((run_dir / "cases").glob("*.html"))]:
        html = path.read_text(encoding="utf-8")
        assert "<script>alert" not in html and "<script>x()" not in html, path
        assert "<b>bold</b>" not in html and "<em>must</em>" not in html
        assert "<b>!</b>" not in html and "<i>unencoded</i>" not in html
        # the index's script; a case page's script, its arrays and each section's data
        assert len(re.findall(r"<script\b", html)) == (1 if path.name == "index.html"
                                                       else 2 + html.count('class="section-data"'))
    page = _parse(run_dir / "cases" / case_filename(XSS_CASE))
    text = "".join(page.text)
    assert XSS_TITLE in text  # decoded: the markup is there as text
    assert "<script>x()</script>" in text
    html = (run_dir / "cases" / case_filename(XSS_CASE)).read_text(encoding="utf-8")
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &#34;friends&#34;" in html


def test_pages_are_self_contained(report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    for path in [run_dir / "index.html", *sorted((run_dir / "cases").glob("*.html"))]:
        page = _parse(path)
        for ref in page.srcs:
            assert not ref.startswith("<"), (path, ref)
            assert re.match(r"^(data:image/png;base64,|#|cases/|\.\./index\.html(#[\w.-]+)?$)",
                            ref), ref
        html = path.read_text(encoding="utf-8")
        assert "http://" not in html and "https://" not in html
        assert "@import" not in html and "url(" not in html


def test_case_page_content(report: tuple[Path, Run]) -> None:
    run_dir, run = report
    r = next(r for r in run.results if r.case_id == KNOWN_CASE and r.target == "mutant")
    html = (run_dir / "cases" / case_filename(KNOWN_CASE)).read_text(encoding="utf-8")
    why = paragraphs(r.metrics["case"]["why"])[0]
    assert why[:60] in html
    for check in r.checks:
        assert f"<code>{check.name}</code>" in html
    assert "every pixel whose centre is inside" in html
    for f in r.failures:
        assert html_escape(f, quote=False) in html
    for key in ("reference", "target", "diff", "deltae", "ssim", "flip", "coverage",
                "coverage_errors", "value_errors"):
        assert f'data-key="{key}"' in html
    assert "image-rendering: pixelated" in html
    assert "× " in html and "→ white" in html  # the difference's scale is stated
    assert 'class="flip-btn"' in html


def _section_data(html: str) -> list[dict[str, Any]]:
    blocks = re.findall(r'<script type="application/json" class="section-data">(.*?)</script>',
                        html, re.S)
    return [json.loads(b) for b in blocks]


def _page_array(html: str, key: str) -> np.ndarray:
    """One of a case page's embedded arrays, unpacked: zlib, then the byte planes put back
    together by hand (not by the module's own inverse), as little-endian float32 or uint8."""
    store = json.loads(re.search(r'<script type="application/json" id="page-arrays">(.*?)'
                                 r'</script>', html, re.S).group(1))  # type: ignore[union-attr]
    entry = store[key]
    planes = zlib.decompress(base64.b64decode(entry["z"]))
    size = 4 if entry["kind"] == "f32" else 1
    n = len(planes) // size
    raw = bytes(planes[b * n + i] for i in range(n) for b in range(size))
    return np.frombuffer(raw, "<f4" if size == 4 else np.uint8)


def test_float_values_are_embedded_exactly(report: tuple[Path, Run]) -> None:
    run_dir, run = report
    html = (run_dir / "cases" / case_filename(KNOWN_CASE)).read_text(encoding="utf-8")
    sections = _section_data(html)
    results = [r for r in run.results if r.case_id == KNOWN_CASE]
    assert len(sections) == len(results)
    for r, data in zip(results, sections, strict=True):
        assert data["floats"] is True
        for role in ("reference", "target", "lo", "hi"):
            if role not in r.arrays:
                assert role not in data["arrays"]
                continue
            want = np.load(run_dir / r.arrays[role])
            got = _page_array(html, data["arrays"][role])
            np.testing.assert_array_equal(got.reshape(want.shape), want)
    ref = _page_array(html, sections[0]["arrays"]["reference"])
    x, y = KNOWN_XY
    np.testing.assert_allclose(ref.reshape(16, 16, 4)[y, x], KNOWN_RGBA, rtol=1e-6)
    # the targets share one reference (the same array: the same hash), stored once
    named = [d["arrays"]["reference"] for d in sections if "reference" in d["arrays"]]
    assert len(named) == 3 and len(set(named)) == 1
    assert html.count(f'"{named[0]}": {{') == 1  # one entry in the page's store


def test_large_images_use_8_bit_values_and_say_so(report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    html = (run_dir / "cases" / case_filename(BIG_CASE)).read_text(encoding="utf-8")
    (data,) = _section_data(html)
    assert data["w"] * data["h"] > FLOAT_PIXELS
    assert data["floats"] is False and "reference" not in data["arrays"]
    assert "8-bit values read from the PNGs" in html
    assert data["zoom"] < 1  # fits on screen at first


def test_error_results_show_the_log_escaped_and_missing_arrays_are_noted(
        report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    html = (run_dir / "cases" / case_filename(XSS_CASE)).read_text(encoding="utf-8")
    log = "Traceback (most recent call last):\n  &lt;module&gt; &amp; friends"
    assert f'<pre class="log">{log}\nSegmentation fault\\x00</pre>' in html
    assert "the target crashed (exit code -11) &lt;b&gt;!&lt;/b&gt;" in html
    missing = (run_dir / "cases" / case_filename("report.arrays.missing")).read_text("utf-8")
    assert "reference: cannot read arrays/none/reference.npy" in missing
    assert "No images for this result." in missing


def test_write_report_reads_results_json_and_is_repeatable(tmp_path: Path) -> None:
    run = Run({"time": "now"}, [Result("a.b", "t", "color", "T", "pass")])
    run.save(tmp_path / "results.json")
    index = write_report(tmp_path)
    first = index.read_text(encoding="utf-8")
    assert write_report(tmp_path, run) == index
    assert index.read_text(encoding="utf-8") == first
    assert (tmp_path / "cases" / "a.b.html").is_file()
    assert not list(tmp_path.rglob(".*.tmp"))


def test_results_of_emulated_features_are_shown_apart_and_not_counted(tmp_path: Path
                                                                       ) -> None:
    """A result that needs a feature the adapter emulates judges the adapter: the summary
    counts the target's verdicts without it and shows it as emulated, and its cell says
    so; the schema accepts it."""
    run = Run({"time": "now"}, [
        Result("a.own", "t", "color", "A", "pass"),
        Result("a.enc", "t", "color", "B", "fail", reason="colour: 3 pixels",
               emulated=["srgb-encoding"]),
    ])
    run.save(tmp_path / "results.json")
    validate_results(json.loads((tmp_path / "results.json").read_text(encoding="utf-8")))
    html = write_report(tmp_path).read_text(encoding="utf-8")
    row = re.search(r'<tr data-target="t">(.*?)</tr>', html, re.S)
    assert row is not None
    numbers = re.findall(r'<td class="num[^"]*"[^>]*>(\d+)</td>', row.group(1))
    # pass warn fail not-supported error, total, emulated
    assert numbers == ["1", "0", "0", "0", "0", "1", "1"]
    assert "1 emulated by the adapter (not counted)" in html
    assert "emulated by the adapter: srgb-encoding" in html
    assert Result.from_json(run.to_json()["results"][1]).emulated == ["srgb-encoding"]


# --- pieces ------------------------------------------------------------------------------


def test_safe_names() -> None:
    assert case_filename("raster.fill_rule.fan") == "raster.fill_rule.fan.html"
    for nasty in ("../../etc/passwd", "a/b", "<x>", ".hidden", "a b", "é"):
        name = case_filename(nasty)
        assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]*\.html", name), name
    assert case_filename("a/b") != case_filename("a_b")
    assert safe_name("x" * 500).__len__() < 140


def test_images() -> None:
    d = images.difference(np.array([[[0.0, 0.1, 0.2]], [[0.05, np.nan, 0.0]]]))
    assert d.maximum == pytest.approx(0.2) and d.scale == pytest.approx(5.0)
    assert d.rgb8[0, 0].tolist() == [0, 128, 255] and d.rgb8[1, 0, 1] == 255
    zero = images.difference(np.zeros((2, 2, 3)))
    assert zero.maximum == 0 and not zero.rgb8.any()
    r = images.ramp(np.array([[0.0, 1.0, 2.0, np.nan]]))
    assert r[0, 0].tolist() == list(images.RAMP_STOPS[0][1])
    top = list(images.RAMP_STOPS[-1][1])
    assert r[0, 1].tolist() == r[0, 2].tolist() == r[0, 3].tolist() == top
    cls = images.classes_rgb8(np.array([[0, 1, 2, 9]]), images.COVERAGE_CLASSES)
    assert cls[0, 2].tolist() == [0xf2, 0xf2, 0xf2] and cls[0, 3].tolist() == [128] * 3
    rgb = images.frame_rgb8(np.array([[[1.5, -1.0, 0.5, 0.0]]], np.float32))
    assert rgb.tolist() == [[[255, 0, 128]]]
    assert images.png_data_uri(rgb).startswith("data:image/png;base64,iVBOR")
    assert images.ramp_css().startswith("linear-gradient(to right, rgb(0,0,4) 0%")


def test_fmt_num() -> None:
    assert fmt_num(3) == "3" and fmt_num(0.0) == "0" and fmt_num(True) == "yes"
    assert fmt_num(0.123456) == "0.1235" and fmt_num(12.3456) == "12.346"
    assert fmt_num(1e-7) == "1.000e-07" and fmt_num([1, 0.5]) == "[1, 0.5]"
    assert paragraphs("a\nb\n\n c ") == ["a b", "c"]


# --- JUnit -------------------------------------------------------------------------------


def test_junit(report: tuple[Path, Run], tmp_path: Path) -> None:
    _, run = report
    path = write_junit(run, tmp_path / "out" / "junit.xml")
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert set(suites) == set(TARGETS)
    by = {(r.target, r.case_id): r for r in run.results}
    total = 0
    for target, suite in suites.items():
        cases = suite.findall("testcase")
        results = [r for r in run.results if r.target == target]
        assert int(suite.get("tests", "-1")) == len(cases) == len(results)
        total += len(cases)
        assert int(suite.get("failures", "-1")) == sum(
            r.verdict == "fail" and gates(r) for r in results)
        assert int(suite.get("errors", "-1")) == sum(
            r.verdict == "error" and gates(r) for r in results)
        assert int(suite.get("skipped", "-1")) == sum(
            r.verdict == "not-supported" or (r.verdict in ("fail", "error") and not gates(r))
            for r in results)
        for tc in cases:
            r = by[(target, tc.get("name"))]
            assert tc.get("classname") == r.stage
            props = {p.get("name"): p.get("value") for p in tc.iter("property")}
            assert props["title"] == r.title and props["verdict"] == r.verdict
            outcome = [c.tag for c in tc if c.tag in ("failure", "error", "skipped")]
            expected = {"fail": ["failure"], "error": ["error"], "not-supported": ["skipped"]}
            assert outcome == (expected.get(r.verdict, []) if gates(r) or r.verdict not in
                               ("fail", "error") else ["skipped"])
            if r.case_id in STANDINGS:
                continue  # test_junit_results_that_do_not_gate
            if r.verdict == "fail":
                f = tc.find("failure")
                cause = (f"; likely cause: {CAUSE_TITLE} — {CAUSE_FIX}" if r.diagnosis
                         else "")
                assert f is not None and f.get("message") == r.reason + cause
                assert (f.text or "") == "\n".join(r.failures)
            if r.verdict == "not-supported":
                s = tc.find("skipped")
                assert s is not None and s.get("message") == r.reason
            if r.verdict == "warn":
                out = tc.find("system-out")
                assert out is not None and (out.text or "").startswith("warn: ssim.mean")
    assert int(root.get("tests", "-1")) == total == len(run.results)
    raw = path.read_text(encoding="utf-8")
    assert "<script>" not in raw and "&lt;script&gt;alert(1)&lt;/script&gt;" in raw
    err = next(tc for tc in root.iter("testcase") if tc.get("name") == XSS_CASE
               and tc.find("error") is not None)
    text = err.find("error").text or ""  # type: ignore[union-attr]
    assert "\\x1b[31mSegmentation fault" in text and "\\x00" in text


def test_junit_carries_the_likely_cause(report: tuple[Path, Run], tmp_path: Path) -> None:
    _, run = report
    root = ET.parse(write_junit(run, tmp_path / "junit.xml")).getroot()
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    # the suite names its most likely causes, before its test cases
    mutant = suites["mutant"]
    assert mutant[0].tag == "properties"
    (top,) = mutant[0].findall("property")
    assert top.get("name") == "likely_causes"
    assert top.get("value") == (f"1. {CAUSE_TITLE} (explains 2 cases, confidence high (90%)); "
                                f"2. {SECOND_TITLE} (explains 2 cases, confidence low (30%))")
    for name in ("copy", "nosupport"):  # no findings, not informative: no suite properties
        assert suites[name].find("properties") is None
    for tc in mutant.findall("testcase"):
        props = {p.get("name"): p.get("value") for p in tc.iter("property")}
        failure = tc.find("failure")
        if tc.get("name") in STANDINGS:
            assert not any(k.startswith("likely_cause") for k in props)
            continue
        if tc.get("name") in CAUSE_CASES:
            assert props["likely_cause"] == "pixel-corner-sampling"
            assert props["likely_cause_title"] == CAUSE_TITLE
            assert props["likely_cause_fix"] == CAUSE_FIX
            assert props["likely_cause_reads"] == CAUSE_READS
            assert failure is not None
            assert (failure.get("message") or "").endswith(
                f"; likely cause: {CAUSE_TITLE} — {CAUSE_FIX}")
        else:
            assert not any(k.startswith("likely_cause") for k in props)
            if failure is not None:
                assert "likely cause" not in (failure.get("message") or "")


# --- likely causes -------------------------------------------------------------------------


def _esc(text: str) -> str:
    """``text`` as the pages' autoescaping writes it."""
    return str(markupsafe.escape(text))


def _between(html: str, start: str, end: str) -> str:
    i = html.index(start)
    return html[i:html.index(end, i)]


def test_index_shows_each_targets_findings_above_the_matrix(report: tuple[Path, Run]) -> None:
    run_dir, _ = report
    html = (run_dir / "index.html").read_text(encoding="utf-8")
    assert html.index('id="findings-mutant"') < html.index('id="matrix"')
    assert 'id="findings-copy"' not in html and 'id="findings-nosupport"' not in html
    block = _between(html, 'id="findings-mutant"', 'id="matrix"')
    first, second = block.split('<li class="finding"')[1:]
    assert 'data-rank="1"' in first and _esc(CAUSE_TITLE) in first
    assert "Edges are half a pixel off" in first and "confidence high (90%)" in first
    # what to change and where to read, since the explanation does not say them itself
    assert _esc(CAUSE_FIX) in first and _esc(CAUSE_READS) in first
    assert "Explains 2 cases" in first
    for case_id in CAUSE_CASES:  # each explained case links to the mutant's section
        assert f'href="cases/{case_filename(case_id)}#{target_anchor("mutant")}"' in first
    assert "But 1 case that this mistake would break passes" in first
    assert f'href="cases/{case_filename(CONTRADICTED)}#t-mutant"' in first
    # the pair: its parts, its markup as text, and a case the run does not hold unlinked
    assert "Two mistakes at once: no-srgb-encoding and swapped-channels" in second
    assert _esc(SECOND_TITLE) in second
    assert f"<code>{ABSENT_CASE}</code>" in second and f"{ABSENT_CASE}.html" not in second
    assert "confidence low (30%)" in second
    # a cell whose frame matches names it in its tooltip
    assert f"likely cause: {_esc(CAUSE_TITLE)}" in html


def test_case_page_shows_the_matched_mistake_beside_the_target(report: tuple[Path, Run]
                                                                ) -> None:
    run_dir, _ = report
    html = (run_dir / "cases" / case_filename(KNOWN_CASE)).read_text(encoding="utf-8")
    mutant = _between(html, 'id="t-mutant"', "</section>")
    assert f"Matches: {_esc(CAUSE_TITLE)}" in mutant
    assert _esc(CAUSE_FIX) in mutant and _esc(CAUSE_READS) in mutant
    assert 'href="../index.html#findings-mutant"' in mutant
    keys = re.findall(r'<div class="panels">.*', mutant, re.S)[0]
    order = re.findall(r'data-key="([a-z_]+)"', keys)
    assert order[:3] == ["reference", "target", "mistaken_reference"]  # beside the target
    assert "Reference with this mistake" in mutant
    ref = np.load(run_dir / f"arrays/{KNOWN_CASE}/mutant/reference.npy")
    assert images.png_data_uri(images.frame_rgb8(shifted(ref))) in mutant
    copy_section = _between(html, 'id="t-copy"', "</section>")
    assert "Matches:" not in copy_section and "mistaken_reference" not in copy_section


def test_results_without_findings_render_as_before(report: tuple[Path, Run], tmp_path: Path
                                                   ) -> None:
    """A results.json written before diagnosis (no findings, no diagnosis) renders, with
    nothing about likely causes anywhere."""
    run_dir, _ = report
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    document = json.loads((old / "results.json").read_text(encoding="utf-8"))
    document.pop("findings")
    for r in document["results"]:
        r.pop("diagnosis")
        r["arrays"].pop("mistaken_reference", None)
    (old / "results.json").write_text(json.dumps(document), encoding="utf-8")
    for page in [old / "index.html", *(old / "cases").glob("*.html")]:
        page.unlink()
    write_report(old)
    for page in [old / "index.html", *(old / "cases").glob("*.html")]:
        html = page.read_text(encoding="utf-8")
        assert ">Likely causes<" not in html and "likely cause:" not in html
        assert 'id="findings' not in html and 'class="likely-cause' not in html
        assert "Matches:" not in html and "mistaken_reference" not in html
    the_run = Run.load(old / "results.json")
    xml = write_junit(the_run, old / "junit.xml").read_text(encoding="utf-8")
    assert "likely_cause" not in xml


def test_malformed_findings_are_left_out_not_raised(tmp_path: Path) -> None:
    ref = np.zeros((4, 4, 4), np.float32)
    arrays = _save(tmp_path, "a.b", "t", {"reference": ref, "target": ref,
                                          "mistaken_reference": np.zeros((2, 2, 4),
                                                                         np.float32)})
    findings: list[Any] = [
        "not a finding", {"title": "no mistake id"},
        {"target": "t", "mistake": "y-flip", "confidence": "sure", "rank": "first",
         "explains": "a.b"},
    ]
    run = Run({}, [Result("a.b", "t", "transform", "T", "fail", reason="r", arrays=arrays,
                          diagnosis={"title": "no id"})], findings)
    write_report(tmp_path, run)
    index = (tmp_path / "index.html").read_text(encoding="utf-8")
    block = _between(index, 'id="findings-t"', 'id="matrix"')
    # the one usable entry, its id standing in for its title; nothing of the others
    assert block.count('<li class="finding"') == 1 and "y-flip" in block
    assert "confidence low (0%)" in block and "Explains 0 cases" in block
    assert "no mistake id" not in index
    page = (tmp_path / "cases" / "a.b.html").read_text(encoding="utf-8")
    assert "Matches:" not in page
    assert "mistaken_reference: shape (2, 2, 4) does not match the image (4×4)" in page
    xml = write_junit(run, tmp_path / "junit.xml").read_text(encoding="utf-8")
    assert "likely_cause\"" not in xml and "1. y-flip (explains 0 cases" in xml


# --- JSON Schema -------------------------------------------------------------------------


def test_results_json_follows_the_schema(report: tuple[Path, Run]) -> None:
    pytest.importorskip("jsonschema")
    run_dir, _ = report
    document = json.loads((run_dir / "results.json").read_text(encoding="utf-8"))
    validate_results(document)


def test_schema_matches_the_data_model() -> None:
    schema = load_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema"]["const"] == "renderconf.results/1"
    assert tuple(schema["$defs"]["verdict"]["enum"]) == VERDICTS
    result = schema["$defs"]["result"]
    assert set(result["properties"]) == {f.name for f in fields(Result)}
    # fields added within version 1 are optional: files written before them stay valid
    assert set(result["properties"]) - set(result["required"]) == {"emulated", "diagnosis",
                                                                   "baseline"}
    assert set(schema["properties"]) - set(schema["required"]) == {"findings"}
    finding = schema["$defs"]["finding"]
    assert set(finding["required"]) == set(finding["properties"]) == {
        f.name for f in fields(Finding)}
    check = schema["$defs"]["check"]
    assert set(check["required"]) == {f.name for f in fields(Check)} | {"margin"}


@pytest.mark.parametrize("break_it", [
    lambda d: d.update(schema="renderconf.results/0"),
    lambda d: d.pop("run"),
    lambda d: d["results"][0].update(verdict="passed"),
    lambda d: d["results"][0].pop("failures"),
    lambda d: d["results"][0].update(extra=1),
    lambda d: d["results"][0]["checks"][0].update(value="12"),
    lambda d: d["results"][0]["checks"][0].pop("margin"),
    lambda d: d["results"][0]["arrays"].update(reference="/abs/path.npy"),
    lambda d: d["results"][0]["seconds"].update(target=-1.0),
], ids=["schema", "run", "verdict", "failures", "extra", "value", "margin", "abs-path",
        "seconds"])
def test_invalid_results_json_fails(report: tuple[Path, Run], break_it: Any) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    run_dir, _ = report
    document = json.loads((run_dir / "results.json").read_text(encoding="utf-8"))
    r0 = document["results"][0]
    assert r0["checks"] and r0["seconds"], "the first result needs checks and timings"
    break_it(document)
    with pytest.raises(jsonschema.ValidationError):
        validate_results(document)


def test_depth_errors_and_odd_shapes(tmp_path: Path) -> None:
    ref = np.zeros((4, 6, 4), np.float32)
    ref[..., 3] = 0.5  # alpha that is not 1: said to be not shown
    arrays = _save(tmp_path, "a.b", "t", {
        "reference": ref, "target": np.zeros((5, 6, 4), np.float32),
        "depth_errors": np.eye(4, 6, dtype=bool), "ssim": np.zeros((3, 3), np.float32)})
    run = Run({}, [Result("a.b", "t", "visibility", "T", "error", reason="wrong size",
                          arrays=arrays)])
    write_report(tmp_path, run)
    html = (tmp_path / "cases" / "a.b.html").read_text(encoding="utf-8")
    assert 'data-key="depth_errors"' in html and "outside the interval: 4" in html
    assert "the target is 6×5, the reference 6×4: no flip" in html
    assert "ssim: shape (3, 3) does not match the image (6×4)" in html
    assert 'class="flip-btn"' not in html and "alpha not shown" in html


# --- results that do not gate the run ------------------------------------------------------


def test_junit_results_that_do_not_gate(report: tuple[Path, Run], tmp_path: Path) -> None:
    """An informative fail or error, and a fail a baseline expects or marks flaky, are
    ``<skipped>`` with a message that says why they do not count, never a ``<failure>`` or
    ``<error>``; a baseline's new fail is a failure; a fixed case passes and says so. Each
    test case carries its verdict, stage, informative and key metrics as properties."""
    _, run = report
    root = ET.parse(write_junit(run, tmp_path / "junit.xml")).getroot()
    by = {(s.get("name"), tc.get("name")): tc for s in root.findall("testsuite")
          for tc in s.findall("testcase")}
    messages = {"report.standing.informative_fail": "informative: fail: ",
                "report.standing.informative_error": "informative: error: ",
                "report.standing.known_fail": "known failure (baseline): fail: ",
                "report.standing.flaky_fail": "flaky (baseline): fail: "}
    source = next(r for r in run.results if r.case_id == KNOWN_CASE and r.target == "mutant")
    for case_id, (target, verdict, informative, baseline) in STANDINGS.items():
        tc = by[(target, case_id)]
        children = [c.tag for c in tc]
        props = {p.get("name"): p.get("value") for p in tc.findall("properties/property")}
        assert props["verdict"] == verdict and props["stage"] == source.stage
        assert props["informative"] == ("true" if informative else "false")
        assert props.get("baseline", "") == baseline
        assert props["standing"] == STANDING_WORDS[case_id]
        if case_id in messages:
            assert children == ["properties", "skipped"], (case_id, children)
            skipped = tc.find("skipped")
            assert skipped is not None
            assert skipped.get("message") == messages[case_id] + source.reason
            assert (skipped.text or "") == "\n".join(source.failures)
        elif case_id == "report.standing.new_fail":
            assert children == ["properties", "failure"]
        else:  # fixed: a pass that says so
            assert children == ["properties", "system-out"]
            assert (tc.findtext("system-out") or "").startswith("pass (fixed)")
        if verdict != "pass":  # the key metrics of the planted results, to 6 digits
            assert float(props["deltae_p95"]) == pytest.approx(
                source.metrics["deltae"]["p95"], rel=1e-5)
            assert float(props["ssim_mean"]) == pytest.approx(
                source.metrics["ssim"]["mean"], rel=1e-5)
            assert float(props["flip_mean"]) == pytest.approx(
                source.metrics["flip"]["mean"], rel=1e-5)
            assert props["value_outside"] == str(source.metrics["value"]["outside"])
    # the totals count only what fails the run
    failing = [r for r in run.results if gates(r)]
    assert int(root.get("failures", "-1")) == sum(r.verdict == "fail" for r in failing)
    assert int(root.get("errors", "-1")) == sum(r.verdict == "error" for r in failing)


def test_junit_suite_of_an_informative_target_never_fails(tmp_path: Path) -> None:
    """An informative target (its judged results informative; a not-supported one is
    decided before the target marks its verdicts) is marked so in JUnit and in the
    index's summary, and its fail and error are skipped."""
    run = Run({}, [Result("a.one", "pbr", "shading", "One", "fail", reason="deltae.p95",
                          informative=True, metrics={"deltae": {"p95": 3.25}}),
                   Result("a.two", "pbr", "shading", "Two", "error", reason="crashed",
                          informative=True),
                   Result("a.three", "pbr", "shading", "Three", "not-supported")])
    root = ET.parse(write_junit(run, tmp_path / "junit.xml")).getroot()
    (suite,) = root.findall("testsuite")
    assert [(p.get("name"), p.get("value")) for p in suite.findall("properties/property")] \
        == [("informative", "true")]
    assert (suite.get("failures"), suite.get("errors"), suite.get("skipped")) == ("0", "0", "3")
    html = write_report(tmp_path, run).read_text(encoding="utf-8")
    row = re.search(r'<tr data-target="pbr">(.*?)</tr>', html, re.S)
    assert row and '<span class="badge v-informative"' in row.group(1)
    assert "renderconf report — 0 failing of 3 cases" in html
    assert (root.get("failures"), root.get("errors")) == ("0", "0")
    assert root.find(".//failure") is None and root.find(".//error") is None
    one = suite.find("testcase[@name='a.one']")
    assert one is not None and one.find("skipped").get("message") == \
        "informative: fail: deltae.p95"  # type: ignore[union-attr]
    assert one.find("properties/property[@name='deltae_p95']").get("value") == "3.25"  # type: ignore[union-attr]


def test_index_counts_failing_cases_and_words_results_apart(report: tuple[Path, Run]) -> None:
    """The title and the summary count the cases with a result that fails the run, not the
    results; every cell and case page badge says how its result stands."""
    run_dir, run = report
    html = (run_dir / "index.html").read_text(encoding="utf-8")
    cases = list(dict.fromkeys(r.case_id for r in run.results))
    failing = {r.case_id for r in run.results if gates(r)}
    failing_results = sum(gates(r) for r in run.results)
    assert len(failing) < failing_results  # cases, not results, are counted
    title = re.search(r"<title>(.*?)</title>", html)
    assert title and title.group(1) == (f"renderconf report — {len(failing)} failing of "
                                        f"{len(cases)} cases")
    assert f'<b class="failing-cases">{len(failing)} cases failing</b> of {len(cases)}' in html
    assert "2 informative results failing, not counted" in html
    assert "2 expected by the baseline (known or flaky), not counted" in html
    for case_id, word in STANDING_WORDS.items():
        target = STANDINGS[case_id][0]
        cell = re.search(rf'<tr data-case="{re.escape(case_id)}".*?data-target="{target}" '
                         rf'data-verdict="\w+" data-standing="([\w-]+)"><a class="badge '
                         rf'v-([\w-]+)"[^>]*>([^<]*)</a>', html, re.S)
        assert cell and cell.group(3) == word, (case_id, cell and cell.groups())
        assert cell.group(1) == cell.group(2)
        page = (run_dir / "cases" / case_filename(case_id)).read_text(encoding="utf-8")
        assert f'{target}: {word}</a>' in page and f'">{word}</span> <code>{target}' in page
        if "informative" in word:
            assert "This target is informative" in page
            assert page.startswith("<!DOCTYPE html>") and f"<title>{word} — " in page


#: Target metadata as the adapters write it (run.meta["targets"]) and the words for it.
TARGET_META: dict[str, tuple[dict[str, str], str]] = {
    "moderngl": ({"available": True, "why": "moderngl 5.13.0 on llvmpipe",  # type: ignore[dict-item]
                  "GL_VENDOR": "Mesa/X.org", "GL_RENDERER": "llvmpipe (LLVM 15.0.6, 256 bits)",
                  "GL_VERSION": "4.5 (Core Profile) Mesa 22.3.6", "moderngl": "5.13.0"},
                 "Mesa llvmpipe (LLVM 15.0.6, 256 bits), OpenGL 4.5 core, Mesa 22.3.6, "
                 "moderngl 5.13.0"),
    "gl-fixed-function": ({"GL_RENDERER": "llvmpipe (LLVM 19.1.7, 256 bits)",
                           "GL_VERSION": "2.1 Mesa 24.2.8", "PyOpenGL": "3.1.10",
                           "platform": "egl"},
                          "Mesa llvmpipe (LLVM 19.1.7, 256 bits), OpenGL 2.1, Mesa 24.2.8, "
                          "PyOpenGL 3.1.10"),
    "nvidia": ({"GL_RENDERER": "NVIDIA GeForce RTX 3060/PCIe/SSE2",
                "GL_VERSION": "3.3.0 NVIDIA 550.54.14", "moderngl": "5.12.0"},
               "NVIDIA GeForce RTX 3060/PCIe/SSE2, OpenGL 3.3, NVIDIA 550.54.14, "
               "moderngl 5.12.0"),
    "mitsuba": ({"renderer": "Mitsuba 3 (mitsuba)", "mitsuba": "3.9.1", "drjit": "1.5.0",
                 "variant": "llvm_ad_rgb"},
                "Mitsuba 3 (mitsuba) 3.9.1 (llvm_ad_rgb), Dr.Jit 1.5.0"),
    "reference": ({"renderer": "renderconf reference pipeline", "version": "0.1.0",
                   "numpy": "2.4.6"}, "renderconf reference pipeline 0.1.0"),
    "pyrender": ({"renderer": "pyrender (course GLSL)", "pyrender": "0.1.45",
                  "GL_RENDERER": "llvmpipe (LLVM 15.0.6, 256 bits)",
                  "GL_VERSION": "4.5 (Core Profile) Mesa 22.3.6", "PyOpenGL": "3.1.10"},
                 "pyrender (course GLSL) 0.1.45, Mesa llvmpipe (LLVM 15.0.6, 256 bits), "
                 "OpenGL 4.5 core, Mesa 22.3.6, PyOpenGL 3.1.10"),
    "odd": ({"available": True, "why": "a program that reads jobs", "frames": "2"},
            "a program that reads jobs"),
}


def test_renderer_column_names_the_renderer_in_words(tmp_path: Path) -> None:
    meta = {"targets": {t: m for t, (m, _) in TARGET_META.items()}}
    results = [Result("a.b", t, "color", "T", "pass") for t in TARGET_META]
    # a target the run's metadata does not describe: its result's target_info
    results.append(Result("a.b", "external", "color", "T", "pass",
                          target_info={"renderer": "external: ./mine {job}"}))
    html = write_report(tmp_path, Run(meta, results)).read_text(encoding="utf-8")
    cells = dict(re.findall(r'<tr data-target="([\w-]+)"><td>.*?<td class="renderer">(.*?)</td>',
                            html, re.S))
    want = {t: words for t, (_, words) in TARGET_META.items()}
    want["external"] = "external: ./mine {job}"
    assert {t: html_unescape(c) for t, c in cells.items()} == want
    assert not any("{" in c for t, c in cells.items() if t != "external")  # no JSON


def test_failing_cells_have_thumbnails(report: tuple[Path, Run]) -> None:
    """Each fail, error or warn cell with both frames has a reference, a target and a
    difference thumbnail, at most 64 pixels on a side; the difference is max-pooled, so
    the big case's 20×20 square of changed pixels shows where it is. (Their size is
    measured on smooth frames in test_report_size_of_a_run: these targets are noise.)"""
    from PIL import Image

    run_dir, run = report
    html = (run_dir / "index.html").read_text(encoding="utf-8")
    for r in run.results:
        cell = re.search(rf'<tr data-case="{re.escape(r.case_id)}".*?data-target="{r.target}"'
                         r'[^>]*>(.*?)</td>', html, re.S)
        assert cell is not None
        thumbs = re.findall(r'<img class="thumb" data-role="(\w+)"[^>]*src="data:image/png;'
                            r'base64,([^"]+)"', cell.group(1))
        framed = {"reference", "target"} <= set(r.arrays)
        if r.verdict not in ("fail", "error", "warn") or not framed:
            assert thumbs == [], (r.case_id, r.target)
            continue
        assert [role for role, _ in thumbs] == ["reference", "target", "difference"]
        pictures = {role: np.asarray(Image.open(io.BytesIO(base64.b64decode(b))))
                    for role, b in thumbs}
        h, w = np.load(run_dir / r.arrays["reference"]).shape[:2]
        k = -(-max(h, w) // 64)  # 300 → blocks of 5: 60 × 60
        assert all(p.shape[:2] == (-(-h // k), -(-w // k)) for p in pictures.values())
        if r.case_id == BIG_CASE:
            diff = pictures["difference"][..., :3].max(axis=2)
            square = np.zeros(diff.shape, bool)
            square[100 // k:120 // k, 100 // k:120 // k] = True
            assert (diff[square] > 0).all() and (diff[~square] == 0).all()


def test_one_differing_pixel_survives_the_thumbnail() -> None:
    """Max-pooling: a 200×200 difference with one non-zero pixel at (x 123, y 57) is, in
    blocks of ceil(200 / 64) = 4, one non-zero pixel at (30, 14); a box filter would dim it
    16 times."""
    d = np.zeros((200, 200, 3))
    d[57, 123] = 0.25
    small = images.shrink_max(d)
    assert small.shape == (50, 50, 3)
    assert np.argwhere(small[..., 0] > 0).tolist() == [[14, 30]]
    assert small[14, 30, 0] == 0.25
    assert images.shrink_mean(d)[14, 30, 0] == pytest.approx(0.25 / 16)


def test_timings_are_rounded(report: tuple[Path, Run]) -> None:
    assert [fmt_seconds(s) for s in (0.0123456, 0.123456, 1.23456, 12.3456, 123.456, 0.0001,
                                     0)] == ["0.012 s", "0.123 s", "1.23 s", "12.3 s",
                                             "123 s", "< 0.001 s", "0.000 s"]
    run_dir, _ = report
    page = (run_dir / "cases" / case_filename(KNOWN_CASE)).read_text(encoding="utf-8")
    assert "<th>seconds: target</th><td class=\"num\">0.020 s</td>" in page


def test_report_size_of_a_run(tmp_path: Path) -> None:
    """A case page for seven targets of a 64×64 shading case fits the budget of a report of
    21 cases × 7 targets in 15 MB: 15 MB / 147 results ≈ 100 KB a result."""
    case = find_cases(["shade.phong.highlight_sphere"])[0]
    frame = expected_frame(case, GL, case.tolerance.profile)
    ref = frame.color
    frame.meta["clear"] = np.asarray(case.output.clear_color, np.float32)
    rows = np.linspace(0.0, 1.0, ref.shape[0], dtype=np.float32)[:, None, None]
    results = []
    for n in range(7):  # targets that differ from the reference smoothly, as renderers do
        tgt = ref.copy()
        tgt[..., :3] = np.clip(ref[..., :3] * (1 + 0.01 * n * rows), 0, 1)
        results.append(_result(case.case.id, f"t{n}", case.case.stage, case.case.title,
                               case.case.why, tmp_path, ref, tgt, frame))
    write_report(tmp_path, Run({}, results))
    page = (tmp_path / "cases" / case_filename(case.case.id)).stat().st_size
    html = (tmp_path / "index.html").read_text(encoding="utf-8")
    assert page + len(html) < 7 * 100_000, (page, len(html))
    strips = re.findall(r'<a class="thumbs".*?</a>', html)
    assert len(strips) == sum(r.verdict == "fail" for r in results) >= 5
    assert all(len(s) < 8000 for s in strips)  # a few KB a failing cell


def _box_rgb8(image: np.ndarray, side: int = 64) -> np.ndarray:
    """``image``'s colour box-filtered to at most ``side`` pixels a side (blocks of
    k = ceil(max(H, W) / side), edges repeated), clipped to [0, 1], ``floor(255·v + ½)``."""
    a = np.asarray(image, np.float64)[..., :3]
    k = -(-max(a.shape[:2]) // side)
    a = np.pad(a, ((0, -a.shape[0] % k), (0, -a.shape[1] % k), (0, 0)), mode="edge")
    a = a.reshape(a.shape[0] // k, k, a.shape[1] // k, k, 3).mean(axis=(1, 3))
    return np.floor(255.0 * np.clip(a, 0.0, 1.0) + 0.5)


def _max_rgb8(diff: np.ndarray, side: int = 64) -> np.ndarray:
    """A difference max-pooled in the same blocks and scaled so that its maximum is 255."""
    d = np.asarray(diff, np.float64)[..., :3]
    k = -(-max(d.shape[:2]) // side)
    d = np.pad(d, ((0, -d.shape[0] % k), (0, -d.shape[1] % k), (0, 0)), mode="edge")
    d = d.reshape(d.shape[0] // k, k, d.shape[1] // k, k, 3).max(axis=(1, 3))
    return np.floor(255.0 * d / d.max() + 0.5) if d.max() > 0 else d


def test_each_cells_thumbnails_are_its_own_results_frames(report: tuple[Path, Run]) -> None:
    """The index's thumbnails, made with the case pages, show each cell's own frames:
    the reference and the target box-filtered, the difference |target − reference|
    max-pooled and scaled to white (computed here from the saved frames), within one 8-bit
    step (the stored difference is float32). The mutant's target differs from the
    reference by a shifted column and noise, so a thumbnail of another result (another
    target's, or the reference's) does not pass for it."""
    from PIL import Image

    run_dir, run = report
    html = (run_dir / "index.html").read_text(encoding="utf-8")
    checked = 0
    for r in run.results:
        if r.verdict not in ("fail", "error", "warn") or not {"reference", "target"} <= set(
                r.arrays):
            continue
        cell = re.search(rf'<tr data-case="{re.escape(r.case_id)}".*?data-target="{r.target}"'
                         r'[^>]*>(.*?)</td>', html, re.S)
        assert cell is not None
        shown = {role: np.asarray(Image.open(io.BytesIO(base64.b64decode(b))))[..., :3]
                 .astype(np.float64)
                 for role, b in re.findall(r'<img class="thumb" data-role="(\w+)"[^>]*'
                                           r'src="data:image/png;base64,([^"]+)"',
                                           cell.group(1))}
        ref = np.load(run_dir / r.arrays["reference"])
        tgt = np.load(run_dir / r.arrays["target"])
        want = {"reference": _box_rgb8(ref), "target": _box_rgb8(tgt),
                "difference": _max_rgb8(np.abs(tgt.astype(np.float64) - ref))}
        for role, picture in want.items():
            assert np.abs(shown[role] - picture).max() <= 1, (r.case_id, r.target, role)
        if not np.array_equal(want["target"], want["reference"]):
            assert np.abs(shown["target"] - want["reference"]).max() > 1
        checked += 1
    assert checked >= 5


def test_pages_written_by_several_processes_are_those_one_writes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``write_report(..., jobs=3)`` deals the case pages to three processes (two of them
    spawned); every page and the index are those of ``jobs=1`` (up to the folder names)."""
    from renderconf.reports import html as html_module

    one, three = tmp_path / "one", tmp_path / "three"
    run = build_run_folder(one)
    shutil.copytree(one, three)
    write_report(one, run)
    monkeypatch.setattr(html_module, "PAGES_PER_PROCESS", 1)
    assert len(html_module.page_cases(run)) >= 3
    write_report(three, run, jobs=3)
    pages = sorted(p.relative_to(one) for p in one.rglob("*.html"))
    assert pages == sorted(p.relative_to(three) for p in three.rglob("*.html"))
    assert len(pages) > 3
    for page in pages:  # a missing array's message names its folder
        assert (one / page).read_text().replace(str(one), "RUN") == (
            three / page).read_text().replace(str(three), "RUN"), page
