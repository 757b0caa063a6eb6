"""``renderconf run`` and ``renderconf doctor`` as a user runs them: a real process, its exit
status (0 all supported cases pass, 1 something fails or errors, 2 bad usage), the report
folder it writes and the summary it prints. Misbehaving targets are in badtargets.py."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import badtargets
import pytest
from click.testing import CliRunner
from doctor_probe import DoctorProbe, doctor_fixture

from renderconf.cli import cli
from renderconf.model.library import find_entries
from renderconf.running.results import Run

TESTS = Path(__file__).resolve().parent
RASTER = [e.id for e in find_entries(["raster.*"])]
TWO = ["raster.fill_rule.shared_diagonal", badtargets.VICTIM]


def reports_ready() -> bool:
    """Whether the report writers (index.html, junit.xml) are part of the package yet."""
    try:
        from renderconf import reports
    except ImportError:
        return False
    return hasattr(reports, "write_all")


def renderconf(*args: str, cwd: Path, timeout: float = 600
               ) -> subprocess.CompletedProcess[str]:
    """``renderconf ARGS`` in a process of its own, with badtargets importable. The time
    limit only stops a run that hangs: ``doctor`` starts every target, each in a process
    of its own, and on a busy machine that takes minutes."""
    path = [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path), "COLUMNS": "200"}
    env.pop("RENDERCONF_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "renderconf", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def table_row(stdout: str, target: str) -> list[str]:
    """The counts of ``target``'s row of the summary table (pass, warn, fail,
    not-supported, error)."""
    for line in stdout.splitlines():
        cells = [c.strip() for c in line.strip("│┃ ").split("│")]
        if cells and cells[0] == target:
            return cells[1:]
    raise AssertionError(f"no summary row for {target}:\n{stdout}")


# --- run ---------------------------------------------------------------------------------


def test_the_reference_passes_the_raster_cases(tmp_path: Path) -> None:
    out = tmp_path / "report"
    p = renderconf("run", "raster.*", "--targets", "reference", "-o", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    the_run = Run.load(out / "results.json")
    assert [r.case_id for r in the_run.results] == RASTER
    assert {r.verdict for r in the_run.results} == {"pass"}
    # the summary table: one row per target, a column per verdict
    assert f"{len(RASTER)} cases × 1 target" in p.stdout
    header = next(line for line in p.stdout.splitlines() if "not-supported" in line)
    assert [c.strip() for c in header.strip("┃ ").split("┃")] == \
        ["target", "pass", "warn", "fail", "not-supported", "error"]
    assert table_row(p.stdout, "reference") == [str(len(RASTER)), "0", "0", "0", "0"]
    if not reports_ready():
        assert f"report: {out / 'results.json'}" in p.stdout
        pytest.skip("the report writers (renderconf.reports.write_all) are not there yet")
    assert f"report: {out / 'index.html'}" in p.stdout
    assert (out / "index.html").is_file()
    cases = ET.parse(out / "junit.xml").getroot().iter("testcase")
    assert len(list(cases)) == len(RASTER)


def test_a_failing_target_exits_1_and_says_what_failed(tmp_path: Path) -> None:
    out = tmp_path / "report"
    p = renderconf("run", *TWO, "--targets", "reference,badtargets:Shift", "-o", str(out),
                   cwd=tmp_path)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert table_row(p.stdout, "reference") == ["2", "0", "0", "0", "0"]
    assert table_row(p.stdout, "badtargets:Shift") == ["0", "0", "2", "0", "0"]
    for case_id in TWO:
        line = next(ln for ln in p.stdout.splitlines()
                    if ln.startswith(f"FAIL  {case_id} @ badtargets:Shift: "))
        assert "pixels" in line and "first at (" in line  # pixels and numbers
    the_run = Run.load(out / "results.json")
    assert [(r.case_id, r.target, r.verdict) for r in the_run.results] == [
        (TWO[0], "reference", "pass"), (TWO[0], "badtargets:Shift", "fail"),
        (TWO[1], "reference", "pass"), (TWO[1], "badtargets:Shift", "fail")]
    # stderr is no terminal: a line per finished case × target, with the counts so far
    lines = progress_lines(p.stderr)
    assert [(k, n) for k, n, *_ in lines] == [("1", "4"), ("2", "4"), ("3", "4"), ("4", "4")]
    assert sorted((case, target, verdict) for *_, verdict, case, target, _ in lines) == \
        sorted((r.case_id, r.target, r.verdict) for r in the_run.results)
    assert lines[-1][-1] == "pass 2, fail 2"


#: ``[ k/n] verdict  case @ target  (counts)``: the line a run prints per result
PROGRESS_LINE = re.compile(r"^\[ *(\d+)/(\d+)\] (\S+) +(\S+) @ (\S+)  \((.*)\)$")


def progress_lines(stderr: str) -> list[tuple[str, ...]]:
    """The progress lines of ``stderr``: (k, n, verdict, case, target, counts) each."""
    return [m.groups() for m in map(PROGRESS_LINE.match, stderr.splitlines()) if m]


def test_quiet_and_verbose_progress(tmp_path: Path) -> None:
    """-q: no progress lines, the summary only; -v: each result's reason under its line."""
    quiet = renderconf("run", badtargets.VICTIM, "--targets", "badtargets:Shift", "-q", "-o",
                       str(tmp_path / "q"), cwd=tmp_path)
    assert quiet.returncode == 1, quiet.stdout + quiet.stderr
    assert progress_lines(quiet.stderr) == [] and "badtargets:Shift" not in quiet.stderr
    assert table_row(quiet.stdout, "badtargets:Shift") == ["0", "0", "1", "0", "0"]
    verbose = renderconf("run", badtargets.VICTIM, "--targets", "badtargets:Shift", "-v",
                         "-o", str(tmp_path / "v"), cwd=tmp_path)
    lines = verbose.stderr.splitlines()
    at = next(i for i, line in enumerate(lines) if PROGRESS_LINE.match(line))
    reason = Run.load(tmp_path / "v" / "results.json").results[0].reason
    assert progress_lines(lines[at])[0][2:5] == ("fail", badtargets.VICTIM, "badtargets:Shift")
    assert lines[at + 1] == f"    {reason}" and "pixels" in reason


def test_the_runner_says_when_each_case_starts(tmp_path: Path) -> None:
    """The ``started`` hook: called in this process before each case × target's result,
    and ``ready`` with the targets left once the unavailable ones are dropped."""
    from renderconf.running import runner

    events: list[tuple[str, ...]] = []
    cases = [e.case for e in find_entries(TWO)]
    options = runner.RunOptions(
        targets=["reference", "badtargets:Unavailable"], out=tmp_path / "r",
        only_available=True, diagnose=False,
        started=lambda case_id, target: events.append(("started", case_id, target)),
        ready=lambda targets: events.append(("ready", *targets)))
    runner.run(cases, options,
               progress=lambda r: events.append(("finished", r.case_id, r.target)))
    assert events == [("ready", "reference"),
                      ("started", TWO[0], "reference"), ("finished", TWO[0], "reference"),
                      ("started", TWO[1], "reference"), ("finished", TWO[1], "reference")]


def test_errors_exit_1(tmp_path: Path) -> None:
    """An exception in the target, and a target that cannot even be imported."""
    out = tmp_path / "r"
    p = renderconf("run", *TWO, "--targets", "badtargets:Raise,no_such_module:Adapter", "-o",
                   str(out), cwd=tmp_path)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert table_row(p.stdout, "badtargets:Raise") == ["1", "0", "0", "0", "1"]
    assert table_row(p.stdout, "no_such_module:Adapter") == ["0", "0", "0", "0", "2"]
    assert f"ERROR {badtargets.VICTIM} @ badtargets:Raise: ValueError: " \
           f"{badtargets.RAISE_MESSAGE}" in p.stdout
    unloadable = [r for r in Run.load(out / "results.json").results
                  if r.target == "no_such_module:Adapter"]
    assert all("unavailable" in r.reason and "no_such_module" in r.reason for r in unloadable)


def test_warnings_and_not_supported_do_not_fail_the_run(tmp_path: Path) -> None:
    p = renderconf("run", *TWO, "--targets", "badtargets:Refuse,badtargets:Brighter", "-o",
                   str(tmp_path / "r"), cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert table_row(p.stdout, "badtargets:Refuse") == ["1", "0", "0", "1", "0"]
    assert table_row(p.stdout, "badtargets:Brighter") == ["0", "2", "0", "0", "0"]


@pytest.mark.parametrize("args, message", [
    (["raster.fill_rule.fan", "--targets", "nosuch"], "unknown target"),
    (["raster.fill_rule.fan", "--targets", "reference,nosuch"], "nosuch"),
    (["raster.fill_rule.fan", "--targets", ","], "--targets"),
    (["no.such.case"], "no.such.case"),
    (["raster.fill_rule.fan", "--jobs", "0"], "--jobs"),
    (["raster.fill_rule.fan", "--stage", "nosuch"], "--stage"),
])
def test_bad_usage_exits_2(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "r"
    result = CliRunner().invoke(cli, ["run", *args, "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)  # not an uncaught exception
    assert message in result.stderr
    assert not (out / "results.json").exists()  # nothing ran


def test_bad_usage_in_a_real_process_has_no_traceback(tmp_path: Path) -> None:
    for args in (["no.such.case"], ["raster.fill_rule.fan", "--targets", "nosuch"]):
        p = renderconf("run", *args, "-o", str(tmp_path / "r"), cwd=tmp_path)
        assert p.returncode == 2, p.stdout + p.stderr
        assert "Traceback" not in p.stderr + p.stdout
        assert p.stderr.strip()


# --- doctor ------------------------------------------------------------------------------

doctor = doctor_fixture()


def test_doctor_lists_the_reference_as_available(doctor: DoctorProbe,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """--json is the session's doctor probe (a real process, shared with the GL targets'
    doctor tests: doctor starts every target); the table is the command printing the
    same rows in this process, each target's probe answered from the shared one."""
    rows = doctor.rows
    monkeypatch.setattr("renderconf.cli._probe", lambda name, options, starting: rows[name])
    table = CliRunner().invoke(cli, ["doctor"], env={"COLUMNS": "200"})
    assert table.exit_code == 0, table.output + table.stderr
    # each target as it is probed: a line per target on stderr (no terminal), as each
    # answers (a few are probed at once); the rows in the targets' order
    from renderconf import adapters

    names = list(rows)[:-1]  # not external:COMMAND
    assert names == adapters.target_names(), names
    for stderr in (table.stderr, doctor.stderr):
        probed = [re.match(r"^\[ *\d+/\d+\] (?:available|unavailable) +(.+?): ", line)
                  for line in stderr.splitlines()]
        assert sorted(m.group(1) for m in probed if m) == sorted(names), stderr
        ref_line = next(line for line in stderr.splitlines() if "] available" in line
                        and " reference: " in line)
        assert re.match(rf"^\[ *\d+/{len(names)}\]", ref_line), ref_line
    row = next(line for line in table.stdout.splitlines()
               if line.strip("│ ").startswith("reference"))
    assert "yes" in row
    assert "renderconf reference pipeline" in table.stdout

    ref = rows["reference"]
    assert ref["available"] is True
    assert ref["why"]
    assert ref["info"]["renderer"] == "renderconf reference pipeline"
    assert ref["subpixel_bits"] == 8 and ref["tie_rule"] == "left-bottom"
    assert ref["output"] == "float32" and ref["features"] > 10
    assert ref["stochastic"] is False
    # the sandbox external renderers get here, each weaker mechanism named
    from renderconf.running.sandbox import isolation

    iso = isolation()
    assert rows["external:COMMAND"]["info"]["isolation"] == f"{iso.kind} ({iso.description})"
    assert f"isolation: {iso.kind} (" in table.stdout
    if rows["mitsuba-path"]["available"]:  # a path tracer's frames are noisy, and it says so
        assert rows["mitsuba-path"]["stochastic"] is True
    for r in rows.values():  # every other target says whether it works here, and why
        assert isinstance(r["available"], bool) and r["why"], r


def test_the_summary_puts_what_fails_the_run_first_and_words_the_rest_apart(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A gating fail, an informative target's fail and a fail the baseline knows: the
    table marks the informative target, the gating failure is listed first, the others
    say why they do not count, and the last line counts only the case that gates."""
    from renderconf.cli import _run_summary
    from renderconf.running.results import Result

    def result(case: str, target: str, **kw: object) -> Result:
        return Result(case_id=case, target=target, stage="shading", title=case,
                      verdict="fail", reason=f"{case} wrong", **kw)  # type: ignore[arg-type]

    the_run = Run({}, [result("b.informative", "pbr", informative=True),
                       result("c.known", "gl", baseline="known"),
                       result("a.gating", "gl")])
    _run_summary(the_run, ["gl", "pbr"], tmp_path)
    out = capsys.readouterr().out
    assert "pbr (informative)" in out and "gl (informative)" not in out
    lines = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert lines == ["FAIL  a.gating @ gl: a.gating wrong",
                     "FAIL  b.informative @ pbr (informative): b.informative wrong",
                     "FAIL  c.known @ gl (known: expected by the baseline): c.known wrong"]
    assert "1 case fails the run; 2 failures that do not count" in out


def test_opt_in_targets_run_only_when_named(doctor: DoctorProbe) -> None:
    """The targets whose cases take seconds each (adapters.OPT_IN: the Blender ones) are
    left out of a run that names no targets, kept when named, and listed by doctor,
    marked (its probe covers every target)."""
    from renderconf import adapters
    from renderconf.running.renderers import resolve_targets

    opt_in = set(adapters.OPT_IN)
    assert opt_in == {"blender-cycles", "blender-eevee"}
    assert opt_in <= set(adapters.TARGETS)
    default, _ = resolve_targets(None)
    assert not adapters.OPT_IN & set(default)
    assert set(default) == set(adapters.TARGETS) - adapters.OPT_IN
    named, _ = resolve_targets(["blender-cycles", "reference"])
    assert named == ["blender-cycles", "reference"]
    rows = doctor.rows
    assert set(adapters.TARGETS) <= set(rows)
    assert {t for t, r in rows.items() if r["opt_in"]} == adapters.OPT_IN
