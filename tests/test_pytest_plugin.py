"""The pytest plugin, in a pytest of its own (pytester): one test per case with the case id
as its id, stage markers, -k, -m, -x, --junitxml, pytest-xdist; skips for not-supported,
failures with the numbers and the report page; nothing at all without --renderconf-target.
Misbehaving targets are in badtargets.py."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import badtargets
import pytest

from renderconf.model.library import find_entries
from renderconf.running.results import Run

pytest_plugins = ["pytester"]

TESTS = Path(__file__).resolve().parent
RASTER = [e.id for e in find_entries(["raster.*"])]
FILL = [e.id for e in find_entries(["raster.fill_rule.*"])]
BASE = ("-p", "no:cacheprovider", "-p", "no:randomly")


@pytest.fixture(autouse=True)
def _badtargets_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    """pytester's subprocess puts its own folder on PYTHONPATH, before what we set here."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])]))
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)


def run(pytester: pytest.Pytester, target: str, cases: str, *args: str
        ) -> pytest.RunResult:
    return pytester.runpytest_subprocess("--renderconf-target", target,
                                         "--renderconf-cases", cases, *BASE, *args)


def reports_ready() -> bool:
    try:
        from renderconf import reports
    except ImportError:
        return False
    return hasattr(reports, "write_all")


def test_one_passing_test_per_case_named_by_its_id(pytester: pytest.Pytester) -> None:
    result = run(pytester, "reference", "raster.*", "-v")
    result.assert_outcomes(passed=len(RASTER))
    assert result.ret == 0
    result.stdout.fnmatch_lines([f"*collected {len(RASTER)} items*"])
    passed = [line.split()[0] for line in result.outlines if " PASSED" in line]
    assert passed == [f"renderconf::{c}" for c in RASTER]
    # the results are kept, per case
    saved = Run.load(pytester.path / ".renderconf-report" / "results.json")
    assert [r.case_id for r in saved.results] == RASTER
    if reports_ready():
        assert (pytester.path / ".renderconf-report" / "index.html").is_file()


def test_k_selects_by_case_id(pytester: pytest.Pytester) -> None:
    result = run(pytester, "reference", "raster.*", "-k", "fill_rule", "-v")
    result.assert_outcomes(passed=len(FILL), deselected=len(RASTER) - len(FILL))
    assert len(FILL) >= 2
    for case_id in FILL:
        result.stdout.fnmatch_lines([f"renderconf::{case_id} PASSED*"])


def test_m_selects_by_stage(pytester: pytest.Pytester) -> None:
    result = run(pytester, "reference", "raster.fill_rule.*,interp.flat.*",
                 "-m", "rasterization", "--strict-markers", "-v")
    result.assert_outcomes(passed=len(FILL), deselected=len(find_entries(["interp.flat.*"])))
    result.stdout.no_fnmatch_line("*interp.flat*PASSED*")
    none = run(pytester, "reference", "raster.fill_rule.*", "-m", "shading")
    none.assert_outcomes(deselected=len(FILL))
    assert none.ret == pytest.ExitCode.NO_TESTS_COLLECTED


def test_a_wrong_target_fails_with_the_numbers_and_the_report_page_and_x_stops(
        pytester: pytest.Pytester) -> None:
    result = run(pytester, "badtargets:Shift", "raster.fill_rule.*", "-x")
    result.assert_outcomes(failed=1)  # of three, all wrong: -x stops at the first
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    first = FILL[0]
    page = Path(".renderconf-report") / "cases" / f"{first}.html"
    result.stdout.fnmatch_lines([
        f"fail: {first} on badtargets:Shift: coverage: * pixels must be covered "
        "but are not*first at (*, *)*",
        "  coverage.missed_must = * (limit 0, strict: *",
        f"  report page: {page}*",
        "*stopping after 1 failures*",
    ])
    if reports_ready():
        assert (pytester.path / page).is_file()


def test_a_failure_names_the_likely_cause(pytester: pytest.Pytester) -> None:
    """A target whose image is shifted: diagnosis names the shift, with what to change and
    where to read, and the report keeps it with the reference rendered with it."""
    result = run(pytester, "badtargets:Shift", "raster.fill_rule.*", "-x")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([
        f"fail: {FILL[0]} on badtargets:Shift: coverage: *",
        "  coverage.missed_must = * (limit 0, strict: *",
        "  likely cause: Your image is shifted by *",
        "    what to change: *pixel at its centre*",
        "    where to read: Course: *Rasterization*",
        "  report page: *",
    ])
    saved = Run.load(pytester.path / ".renderconf-report" / "results.json")
    (r,) = saved.results
    assert r.diagnosis is not None and r.diagnosis["title"].startswith("Your image is shifted")
    assert (pytester.path / ".renderconf-report" / r.arrays["mistaken_reference"]).is_file()


def test_not_supported_skips_with_the_reason_also_in_junitxml(pytester: pytest.Pytester
                                                             ) -> None:
    xml = pytester.path / "junit.xml"
    result = run(pytester, "badtargets:Refuse", "raster.fill_rule.*", "-rs",
                 f"--junitxml={xml}")
    result.assert_outcomes(passed=len(FILL) - 1, skipped=1)
    assert result.ret == 0
    result.stdout.fnmatch_lines([
        f"SKIPPED * not supported by badtargets:Refuse: {badtargets.NOT_SUPPORTED_REASON}"])
    cases = list(ET.parse(xml).getroot().iter("testcase"))
    assert [c.get("name") for c in cases] == FILL  # one testcase per case
    assert {c.get("classname") for c in cases} == {"renderconf"}
    skipped = [c for c in cases if c.find("skipped") is not None]
    assert [c.get("name") for c in skipped] == [badtargets.VICTIM]
    assert badtargets.NOT_SUPPORTED_REASON in (skipped[0].find("skipped").get("message") or "")


def test_warn_passes_with_a_warning(pytester: pytest.Pytester) -> None:
    result = run(pytester, "badtargets:Brighter", badtargets.VICTIM)
    result.assert_outcomes(passed=1, warnings=1)
    result.stdout.fnmatch_lines([f"*RenderconfWarning: {badtargets.VICTIM} on "
                                 "badtargets:Brighter: color: * pixels outside the strict "
                                 "tolerance*"])


def test_a_hang_times_out_after_renderconf_timeout(pytester: pytest.Pytester) -> None:
    result = run(pytester, "badtargets:Hang", "raster.fill_rule.*", "--renderconf-timeout",
                 "3", "-v")
    result.assert_outcomes(passed=len(FILL) - 1, failed=1)  # the others on a fresh worker
    result.stdout.fnmatch_lines([
        f"error: {badtargets.VICTIM} on badtargets:Hang: timeout: no frame after 3 s*"])


def test_xdist_runs_the_same_tests(pytester: pytest.Pytester) -> None:
    pytest.importorskip("xdist")
    result = run(pytester, "reference", "raster.fill_rule.*", "-n", "2", "-v")
    result.assert_outcomes(passed=len(FILL))
    assert result.ret == 0
    passed = sorted(line.split()[-1] for line in result.outlines
                    if "PASSED renderconf::" in line)
    assert passed == [f"renderconf::{c}" for c in FILL]
    # each worker its own target process and report folder, together every case once
    folders = sorted((pytester.path / ".renderconf-report").iterdir())
    assert folders and {f.name for f in folders} <= {"gw0", "gw1"}
    done = [r.case_id for f in folders for r in Run.load(f / "results.json").results]
    assert sorted(done) == FILL


def test_a_crash_under_xdist_fails_with_the_targets_last_words(pytester: pytest.Pytester
                                                              ) -> None:
    pytest.importorskip("xdist")
    result = run(pytester, "badtargets:Crash", "raster.fill_rule.*", "-n", "2")
    result.assert_outcomes(passed=len(FILL) - 1, failed=1)
    result.stdout.fnmatch_lines([
        f"error: {badtargets.VICTIM} on badtargets:Crash: crash: *exit code 3*",
        f"*{badtargets.CRASH_MARK}*",
        f"*report page: .renderconf-report{os.sep}gw?{os.sep}cases{os.sep}"
        f"{badtargets.VICTIM}.html*",
    ])


def test_an_unknown_target_is_a_usage_error(pytester: pytest.Pytester) -> None:
    result = run(pytester, "nosuch", "raster.fill_rule.fan")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--renderconf-target: unknown target(s) nosuch;*"])


def test_a_named_external_renderer_runs_from_a_config_file(pytester: pytest.Pytester
                                                           ) -> None:
    """A renderer of --renderconf-config (or ./renderconf.toml) is a target: here a program
    that writes only the clear colour, right for a case whose triangle is outside the view
    volume and wrong for one that draws."""
    import json
    import shlex

    from conftest import SYSTEM_PYTHON
    from test_external import OUTSIDE_TOML

    program = TESTS / "external_programs" / "behave.py"
    command = shlex.join([SYSTEM_PYTHON, str(program), "clear", "{job}"])
    pytester.path.joinpath("outside.toml").write_text(OUTSIDE_TOML)
    pytester.path.joinpath("r.toml").write_text(
        f"[renderers.clearonly]\ncommand = {json.dumps(command)}\n")
    result = run(pytester, "clearonly", "outside.toml,interp.smooth.tilted_gradient",
                 "--renderconf-config", "r.toml")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*fail: interp.smooth.tilted_gradient on clearonly*"])
    # without the file the name means nothing
    result = run(pytester, "clearonly", "outside.toml")
    assert result.ret == pytest.ExitCode.USAGE_ERROR


def test_without_a_target_the_plugin_adds_nothing(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_own="def test_own():\n    assert True\n")
    result = pytester.runpytest_subprocess(*BASE, "--collect-only", "-q")
    result.stdout.fnmatch_lines(["test_own.py::test_own", "1 test collected*"])
    result.stdout.no_fnmatch_line("*renderconf*")
    result = pytester.runpytest_subprocess(*BASE, "-m", "rasterization", "--strict-markers")
    result.assert_outcomes(deselected=1)  # the stage markers are known, and match nothing
    assert not (pytester.path / ".renderconf-report").exists()


def test_with_a_target_the_own_tests_still_run(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_own="def test_own():\n    assert True\n")
    result = run(pytester, "reference", "raster.fill_rule.fan", "-v")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*test_own.py::test_own PASSED*",
                                 "*renderconf::raster.fill_rule.fan PASSED*"])
