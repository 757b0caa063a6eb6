"""The pytest plugin, in a pytest of its own (pytester): one test per case with the case id
as its id (also from a folder below the rootdir), prefixed stage markers, ini options, -k,
-m, -x, --junitxml with properties, pytest-xdist with one merged report; skips naming the
case, failures with the numbers and the report page; the renderconf_judge fixture; nothing
registered or imported beyond the plugin module without --renderconf-target. Misbehaving
targets are in badtargets.py."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import badtargets
import pytest

from renderconf.model.library import find_entries
from renderconf.running.results import JOURNAL, Run, load_run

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
                 "-m", "renderconf_rasterization", "--strict-markers", "-v")
    result.assert_outcomes(passed=len(FILL), deselected=len(find_entries(["interp.flat.*"])))
    result.stdout.no_fnmatch_line("*interp.flat*PASSED*")
    none = run(pytester, "reference", "raster.fill_rule.*", "-m", "renderconf_shading")
    none.assert_outcomes(deselected=len(FILL))
    assert none.ret == pytest.ExitCode.NO_TESTS_COLLECTED


def test_a_wrong_target_fails_with_the_numbers_the_likely_cause_and_the_report_page(
        pytester: pytest.Pytester) -> None:
    """A target whose image is shifted: the failure gives the numbers, diagnosis names the
    shift with what to change and where to read, the report keeps it with the reference
    rendered with it, and -x stops at the first of the three (all wrong)."""
    result = run(pytester, "badtargets:Shift", "raster.fill_rule.*", "-x")
    result.assert_outcomes(failed=1)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    first = FILL[0]
    page = Path(".renderconf-report") / "cases" / f"{first}.html"
    result.stdout.fnmatch_lines([
        f"fail: {first} on badtargets:Shift: coverage: * pixels must be covered "
        "but are not*first at (*, *)*",
        "  coverage.missed_must = * (limit 0, strict: *",
        "  likely cause: Your image is shifted by *",
        "    what to change: *pixel at its centre*",
        "    where to read: Course: *Rasterization*",
        f"  report page: {page}*",
        "*stopping after 1 failures*",
    ])
    if reports_ready():
        assert (pytester.path / page).is_file()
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
    result.stdout.fnmatch_lines([  # the line names the case, not the plugin's source
        f"SKIPPED [[]1] renderconf::{badtargets.VICTIM}: not supported by badtargets:Refuse: "
        f"{badtargets.NOT_SUPPORTED_REASON}"])
    cases = list(ET.parse(xml).getroot().iter("testcase"))
    assert [c.get("name") for c in cases] == FILL  # one testcase per case
    assert {c.get("classname") for c in cases} == {"renderconf"}
    skipped = [c for c in cases if c.find("skipped") is not None]
    assert [c.get("name") for c in skipped] == [badtargets.VICTIM]
    assert badtargets.NOT_SUPPORTED_REASON in (skipped[0].find("skipped").get("message") or "")
    # each testcase carries the result as properties: case, stage, target, verdict, checks
    props = {c.get("name"): {p.get("name"): p.get("value") for p in c.iter("property")}
             for c in cases}
    assert props[badtargets.VICTIM]["renderconf.verdict"] == "not-supported"
    assert props[badtargets.VICTIM]["renderconf.reason"] == badtargets.NOT_SUPPORTED_REASON
    passed = props[next(c for c in FILL if c != badtargets.VICTIM)]
    assert passed["renderconf.verdict"] == "pass"
    assert passed["renderconf.stage"] == "rasterization"
    assert passed["renderconf.target"] == "badtargets:Refuse"
    assert passed["renderconf.strict.coverage.missed_must"] == "0"
    assert passed["renderconf.strict.coverage.missed_must.limit"] == "0"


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


def test_xdist_runs_the_same_tests_into_one_report(pytester: pytest.Pytester) -> None:
    """Under -n 2 the controller merges the workers' folders into one report; what an
    earlier serial run and an earlier wider xdist run left there is gone."""
    pytest.importorskip("xdist")
    report = pytester.path / ".renderconf-report"
    run(pytester, "reference", "interp.flat.*").assert_outcomes(
        passed=len(find_entries(["interp.flat.*"])))
    (report / "gw7").mkdir()
    (report / "gw7" / "results.json").write_text((report / "results.json").read_text())
    result = run(pytester, "reference", "raster.fill_rule.*", "-n", "2", "-v")
    result.assert_outcomes(passed=len(FILL))
    assert result.ret == 0
    passed = sorted(line.split()[-1] for line in result.outlines
                    if "PASSED renderconf::" in line)
    assert passed == [f"renderconf::{c}" for c in FILL]
    # one report of this run: every case once, its arrays and pages beside it, no gw*/
    saved = Run.load(report / "results.json")
    assert sorted(r.case_id for r in saved.results) == FILL
    assert not [p.name for p in report.iterdir() if p.name.startswith("gw")]
    for r in saved.results:
        assert (report / r.arrays["target"]).is_file()
    assert {p.name for p in (report / "arrays").iterdir()} == set(FILL)
    if reports_ready():
        assert (report / "index.html").is_file()
        assert sorted(p.stem for p in (report / "cases").iterdir()) == FILL
        suites = ET.parse(report / "junit.xml").getroot().iter("testcase")
        assert sorted(c.get("name") for c in suites) == FILL


def test_a_crash_under_xdist_fails_with_the_targets_last_words(pytester: pytest.Pytester
                                                              ) -> None:
    pytest.importorskip("xdist")
    result = run(pytester, "badtargets:Crash", "raster.fill_rule.*", "-n", "2")
    result.assert_outcomes(passed=len(FILL) - 1, failed=1)
    result.stdout.fnmatch_lines([
        f"error: {badtargets.VICTIM} on badtargets:Crash: crash: *exit code 3*",
        f"*{badtargets.CRASH_MARK}*",
        f"*report page: .renderconf-report{os.sep}cases{os.sep}{badtargets.VICTIM}.html*",
    ])  # the merged report's page
    if reports_ready():
        page = pytester.path / ".renderconf-report" / "cases" / f"{badtargets.VICTIM}.html"
        assert page.is_file()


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
    # no markers of its own (pytest's --markers lists every registered one)
    markers = pytester.runpytest_subprocess(*BASE, "--markers")
    markers.stdout.no_fnmatch_line("*@pytest.mark.*renderconf*")
    markers.stdout.no_fnmatch_line("*@pytest.mark.rasterization*")
    assert not (pytester.path / ".renderconf-report").exists()


def test_without_a_target_nothing_heavy_is_imported(pytester: pytest.Pytester) -> None:
    """Inactive, the plugin costs its own module: no pydantic, numpy or case model."""
    heavy = ["pydantic", "numpy", "renderconf.model", "renderconf.running"]
    pytester.makeconftest(f"""
import sys

def pytest_unconfigure(config):
    loaded = [m for m in {heavy!r} if m in sys.modules]
    plugin = "renderconf.pytest_plugin" in sys.modules
    print(f"HEAVY {{sorted(loaded)}} PLUGIN {{plugin}}")
""")
    pytester.makepyfile(test_own="def test_own():\n    assert True\n")
    result = pytester.runpytest_subprocess(*BASE, "-s")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["*HEAVY [[][]] PLUGIN True*"])


def test_with_a_target_the_stage_markers_are_registered_with_the_prefix(
        pytester: pytest.Pytester) -> None:
    result = run(pytester, "reference", "raster.fill_rule.fan", "--markers")
    result.stdout.fnmatch_lines(["@pytest.mark.renderconf_rasterization: *",
                                 "@pytest.mark.renderconf_shading: *",
                                 "@pytest.mark.renderconf: *"])
    result.stdout.no_fnmatch_line("@pytest.mark.rasterization*")


INI = """[pytest]
renderconf_target = reference
renderconf_cases =
    raster.fill_rule.fan
renderconf_report = out/report
"""


def test_ini_options_and_ids_from_a_folder_below_the_rootdir(
        pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    """The ini options give what the flags would (paths relative to the ini file), a
    flag wins over its option, and the ids read renderconf::<case> from a subfolder."""
    pytester.makeini(INI)
    sub = pytester.mkdir("sub")
    monkeypatch.chdir(sub)
    result = pytester.runpytest_subprocess(*BASE, "-v", "-rA")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["renderconf::raster.fill_rule.fan PASSED*",
                                 "PASSED renderconf::raster.fill_rule.fan"])
    result.stdout.no_fnmatch_line("*../renderconf*")
    saved = Run.load(pytester.path / "out" / "report" / "results.json")
    assert [r.case_id for r in saved.results] == ["raster.fill_rule.fan"]
    flag = pytester.runpytest_subprocess(*BASE, "-v", "--renderconf-cases",
                                         "raster.fill_rule.other_diagonal")
    flag.assert_outcomes(passed=1)
    flag.stdout.fnmatch_lines(["renderconf::raster.fill_rule.other_diagonal PASSED*"])


def test_a_bad_ini_timeout_is_a_usage_error(pytester: pytest.Pytester) -> None:
    pytester.makeini(INI + "renderconf_timeout = soon\n")
    result = pytester.runpytest_subprocess(*BASE)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*renderconf_timeout: expected a number of seconds, "
                                 "got 'soon'*"])


#: A user's own tests of OUTSIDE_TOML (a triangle wholly outside the view volume): the
#: right frame is the clear colour (0.25, 0.5, 0.75, 1) everywhere, linear, 12×8; a frame
#: with a drawn block covers pixels that must stay clear.
OWN_TESTS = """
import numpy as np

CLEAR = np.broadcast_to(np.float32([0.25, 0.5, 0.75, 1.0]), (8, 12, 4)).copy()

def drawn():
    frame = CLEAR[..., :3].copy()
    frame[2:6, 3:9] = 1.0
    return frame

def test_right(renderconf_judge):
    assert renderconf_judge("outside.toml", CLEAR).verdict == "pass"

def test_wrong(renderconf_judge):
    renderconf_judge("outside.toml", drawn())

def test_wrong_kept(renderconf_judge):
    verdict = renderconf_judge("outside.toml", drawn(), fail=False, target="kept")
    assert verdict.verdict == "fail"

def test_wrong_size(renderconf_judge):
    renderconf_judge("outside.toml", CLEAR[:4], target="small")
"""


def test_the_judge_fixture_judges_a_users_own_frames(pytester: pytest.Pytester) -> None:
    from test_external import OUTSIDE_TOML

    pytester.path.joinpath("outside.toml").write_text(OUTSIDE_TOML)
    pytester.makepyfile(test_mine=OWN_TESTS)
    xml = pytester.path / "junit.xml"
    result = pytester.runpytest_subprocess(*BASE, f"--junitxml={xml}")
    result.assert_outcomes(passed=2, failed=2)
    page = Path(".renderconf-report") / "cases" / "test.external.cli.html"
    result.stdout.fnmatch_lines([
        "*fail: test.external.cli on test_wrong: coverage: * pixels must not be covered*",
        f"  report page: {page}*"])
    result.stdout.fnmatch_lines([
        "*error: test.external.cli on small: wrong size: expected 12×8 (width×height), "
        "got 12×4*"])
    saved = Run.load(pytester.path / ".renderconf-report" / "results.json")
    verdicts = {r.target: r.verdict for r in saved.results}
    assert verdicts == {"test_right": "pass", "test_wrong": "fail", "kept": "fail",
                        "small": "error"}
    if reports_ready():
        assert (pytester.path / page).is_file()
    props = {c.get("name"): {p.get("name"): p.get("value") for p in c.iter("property")}
             for c in ET.parse(xml).getroot().iter("testcase")}
    assert props["test_wrong"]["renderconf.verdict"] == "fail"
    assert props["test_right"]["renderconf.case"] == "test.external.cli"


def test_with_a_target_the_own_tests_still_run(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_own="def test_own():\n    assert True\n")
    result = run(pytester, "reference", "raster.fill_rule.fan", "-v")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*test_own.py::test_own PASSED*",
                                 "*renderconf::raster.fill_rule.fan PASSED*"])


COUNT_WRITES = '''
import os
from pathlib import Path

import renderconf.running.results as results

written = []
_write = results.write_atomic


def _counted(path, how):
    if path.name == "results.json":
        written.append(path)
    return _write(path, how)


results.write_atomic = _counted
STOP_AFTER = int(os.environ.get("STOP_AFTER", "0"))
done = []


def pytest_runtest_logfinish(nodeid, location):
    done.append(nodeid)
    if len(done) == STOP_AFTER:
        os._exit(9)  # killed: no sessionfinish, no finally


def pytest_unconfigure(config):
    Path("writes.txt").write_text(str(len(written)))
'''


def test_results_are_journalled_and_results_json_written_once(pytester: pytest.Pytester
                                                              ) -> None:
    """A session keeps each result as one line of the folder's journal and writes
    results.json once, at its end (counted where files are written atomically)."""
    pytester.makeconftest(COUNT_WRITES)
    run(pytester, "reference", "raster.fill_rule.*").assert_outcomes(passed=len(FILL))
    report = pytester.path / ".renderconf-report"
    assert (pytester.path / "writes.txt").read_text() == "1"
    lines = (report / JOURNAL).read_text(encoding="utf-8").splitlines()
    assert len(lines) == 1 + len(FILL)
    saved = Run.load(report / "results.json")
    assert [r.case_id for r in saved.results] == FILL
    assert [json.loads(line)["case_id"] for line in lines[1:]] == FILL
    assert "interrupted" not in saved.meta


def test_a_killed_session_is_read_back_from_its_journal(pytester: pytest.Pytester,
                                                       monkeypatch: pytest.MonkeyPatch
                                                       ) -> None:
    """Killed after its second case (os._exit: nothing at the session's end runs), a
    session leaves no results.json; its journal gives the two results it finished."""
    pytester.makeconftest(COUNT_WRITES)
    monkeypatch.setenv("STOP_AFTER", "2")
    run(pytester, "reference", "raster.fill_rule.*")
    report = pytester.path / ".renderconf-report"
    assert not (report / "results.json").exists()
    recovered = load_run(report)
    assert [r.case_id for r in recovered.results] == FILL[:2]
    assert recovered.meta["interrupted"] is True
