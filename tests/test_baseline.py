"""Baselines of expected outcomes (``run --baseline``, ``renderconf baseline``) and the diff
of two runs (``renderconf diff``), docs/baselines.md.

The classification is checked against the table of docs/baselines.md, written out here by
hand; the end-to-end runs use ``tests/external_programs/behave.py clear``, which writes
the clear colour and so is right, by construction, exactly for a case that draws nothing
inside the view volume, and wrong for one that does (test_external.py).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import SYSTEM_PYTHON

from renderconf.diff_cli import baseline_command, diff_command
from renderconf.judge.verdict import Check
from renderconf.running.baseline import (
    Baseline,
    BaselineError,
    Expectation,
    apply_baseline,
    baseline_toml,
    classify,
    diff_runs,
    load_baseline,
)
from renderconf.running.results import JOURNAL, Journal, Result, Run

PROGRAM = Path(__file__).resolve().parent / "external_programs" / "behave.py"
VERDICTS = ("pass", "warn", "fail", "error", "not-supported")

#: The table of docs/baselines.md: (verdict, expected outcome or None) → Result.baseline.
TABLE = {
    ("pass", None): "", ("pass", "warn"): "fixed", ("pass", "fail"): "fixed",
    ("pass", "error"): "fixed", ("pass", "flaky"): "",
    ("warn", None): "", ("warn", "warn"): "known", ("warn", "fail"): "fixed",
    ("warn", "error"): "fixed", ("warn", "flaky"): "flaky",
    ("fail", None): "new", ("fail", "warn"): "new", ("fail", "fail"): "known",
    ("fail", "error"): "new", ("fail", "flaky"): "flaky",
    ("error", None): "new", ("error", "warn"): "new", ("error", "fail"): "new",
    ("error", "error"): "known", ("error", "flaky"): "flaky",
    ("not-supported", None): "", ("not-supported", "warn"): "",
    ("not-supported", "fail"): "", ("not-supported", "error"): "",
    ("not-supported", "flaky"): "",
}


def result(case_id: str, target: str, verdict: str, *, informative: bool = False,
           checks: list[Check] | None = None) -> Result:
    return Result(case_id, target, "rasterization", f"title of {case_id}", verdict,
                  reason=f"{verdict} reason", informative=informative, checks=checks or [])


def expect(case: str, outcome: str, target: str = "*") -> Expectation:
    return Expectation(case, target, outcome, "because")


# --- classification ----------------------------------------------------------------------


@pytest.mark.parametrize("verdict, outcome", sorted(TABLE, key=str))
def test_every_verdict_against_every_expected_outcome(verdict: str, outcome: str | None
                                                      ) -> None:
    entries = [] if outcome is None else [expect("raster.a", outcome)]
    run = Run({}, [result("raster.a", "t", verdict)])
    apply_baseline(run, Baseline("b.toml", "0", entries))
    assert run.results[0].baseline == TABLE[(verdict, outcome)]
    assert classify(verdict, entries[0] if entries else None) == TABLE[(verdict, outcome)]


def test_globs_on_cases_and_targets_and_which_entry_decides() -> None:
    results = [result("raster.fill.a", "gl", "fail"), result("raster.fill.b", "vk", "fail"),
               result("shade.x", "gl", "fail"), result("shade.y", "gl", "error"),
               result("clip.z", "gl", "fail")]
    entries = [expect("raster.fill.*", "fail", target="g?"),  # not vk
               expect("shade.*", "fail"),  # the first match decides shade.y: error ≠ fail
               expect("shade.y", "error"),
               expect("clip.*", "fail"), expect("clip.z", "flaky"),  # flaky wins
               expect("gone.*", "fail")]
    run = Run({}, results)
    report = apply_baseline(run, Baseline("b.toml", "abc", entries))
    assert [r.baseline for r in run.results] == ["known", "new", "known", "new", "flaky"]
    assert report.counts == {"known": 2, "flaky": 1, "new": 2, "fixed": 0}
    assert [(r.case_id, r.target) for r in report.new] == [("raster.fill.b", "vk"),
                                                           ("shade.y", "gl")]
    assert report.stale == [entries[-1]]  # shade.y's own entry matched, though not chosen
    meta = run.meta["baseline"]
    assert meta["path"] == "b.toml" and meta["sha256"] == "abc" and meta["entries"] == 6
    assert meta["counts"] == report.counts
    assert meta["stale"] == [{"case": "gone.*", "target": "*", "outcome": "fail"}]


def test_what_gates_a_run() -> None:
    run = Run({}, [result("a", "t", "fail"), result("b", "t", "pass"),
                   result("c", "info", "fail", informative=True), result("d", "t", "warn"),
                   result("e", "t", "fail")])
    report = apply_baseline(run, Baseline("b", "0", [expect("b", "fail"), expect("e", "fail")]))
    # a: new fail gates; c: informative; d: a warning; b: fixed, gating only on request
    assert [r.case_id for r in report.gating()] == ["a"]
    assert [r.case_id for r in report.gating(fail_on_fixed=True)] == ["a", "b"]
    clean = Run({}, [result("e", "t", "fail"), result("d", "t", "warn")])
    assert apply_baseline(clean, Baseline("b", "0", [expect("e", "fail")])).gating(True) == []


# --- the file format ---------------------------------------------------------------------


@pytest.mark.parametrize("text, message", [
    ('[[expect]]\ncase = "a"\noutcome = "fail"\n', "expect[0]: why: missing; expected a string"),
    ('[[expect]]\ncase = "a"\nwhy = "w"\noutcome = "fail"\n[[expect]]\ncase = "b"\n'
     'outcome = "broken"\nwhy = "w"\n',
     "expect[1]: outcome: expected one of fail, error, warn, flaky, got 'broken'"),
    ('[[expect]]\ncase = "a"\noutcome = "fail"\nwhy = "w"\nwhen = 3\n',
     "expect[0]: when: unknown key; expected one of case, outcome, why, target"),
    ('[[expect]]\ncase = 3\noutcome = "fail"\nwhy = "w"\n',
     "expect[0]: case: expected a non-empty string, got 3"),
    ('[[expect]]\ncase = "a"\noutcome = "fail"\nwhy = ""\n',
     "expect[0]: why: expected a non-empty string, got ''"),
    ('expect = 3\n', "expect: expected an array of tables ([[expect]])"),
    ('[baseline]\nname = "x"\n', "baseline: unknown key; expected [[expect]] entries"),
    ('[[expect]\n', "not a TOML file"),
])
def test_a_malformed_file_names_file_entry_key_and_expected(tmp_path: Path, text: str,
                                                            message: str) -> None:
    path = tmp_path / "b.toml"
    path.write_text(text)
    with pytest.raises(BaselineError) as info:
        load_baseline(path)
    assert f"{path}: {message}" in str(info.value)


def test_every_problem_of_a_file_at_once(tmp_path: Path) -> None:
    path = tmp_path / "b.toml"
    path.write_text('[[expect]]\ncase = "a"\n[[expect]]\ncase = "b"\noutcome = "x"\nwhy = "w"\n')
    with pytest.raises(BaselineError) as info:
        load_baseline(path)
    lines = str(info.value).splitlines()
    assert lines == [f"{path}: expect[0]: outcome: missing; expected a string",
                     f"{path}: expect[0]: why: missing; expected a string",
                     f"{path}: expect[1]: outcome: expected one of fail, error, warn, "
                     "flaky, got 'x'"]


def test_a_file_is_read_with_its_default_target_and_digest(tmp_path: Path) -> None:
    path = tmp_path / "b.toml"
    text = '[[expect]]\ncase = "raster.*"\noutcome = "flaky"\nwhy = "GPU timing"\n'
    path.write_text(text)
    b = load_baseline(path)
    assert b.expectations == [Expectation("raster.*", "*", "flaky", "GPU timing")]
    import hashlib
    assert b.sha256 == hashlib.sha256(text.encode()).hexdigest()


def test_a_previous_run_is_a_baseline_of_what_it_did_not_pass(tmp_path: Path) -> None:
    odd = 'odd [case] * "quoted"\x7f\nid'
    Run({}, [result("a", "t", "pass"), result("b", "t", "fail"), result("c", "u", "warn"),
             result("d", "t", "not-supported"), result(odd, "t?", "error")]).save(
        tmp_path / "results.json")
    for source in (tmp_path, tmp_path / "results.json"):
        b = load_baseline(source)
        assert [(e.outcome) for e in b.expectations] == ["fail", "warn", "error"]
    # the same through a written baseline file, read back as TOML 1.0 by tomllib
    written = tmp_path / "b.toml"
    written.write_text(baseline_toml(Run.load(tmp_path / "results.json"), "prev"))
    assert len(tomllib.loads(written.read_text())["expect"]) == 3
    later = Run({}, [result("b", "t", "fail"), result("c", "u", "warn"),
                     result(odd, "t?", "error"), result(odd.replace("[case]", "c"), "tx",
                                                        "error")])
    report = apply_baseline(later, load_baseline(written))
    # the odd id's glob characters match only themselves
    assert [r.baseline for r in later.results] == ["known", "known", "known", "new"]
    assert report.stale == []


def test_a_bad_baseline_file_exits_2_before_running(tmp_path: Path) -> None:
    (tmp_path / "b.toml").write_text('[[expect]]\ncase = "a"\noutcome = "nope"\nwhy = "w"\n')
    p = renderconf("run", "raster.fill_rule.fan", "--targets", "reference",
                   "--baseline", "b.toml", "-o", "out", cwd=tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "b.toml: expect[0]: outcome: expected one of" in p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "out" / "results.json").exists()


# --- run --baseline, end to end ----------------------------------------------------------

CASE_TOML = """
[case]
id = "test.baseline.{name}"
title = "A triangle {where}"
stage = "culling"
why = "Only what is inside the view volume shows."
checks = ["coverage", "color"]

[output]
width = 12
height = 8
clear_color = [0.25, 0.5, 0.75, 1.0]

[camera]
type = "clip"

[[mesh]]
positions = {positions}
colors = [[1, 0, 0], [1, 0, 0], [1, 0, 0]]
"""
OUTSIDE = [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]]
INSIDE = [[-0.8, -0.8, 0, 1], [0.8, -0.8, 0, 1], [0.0, 0.8, 0, 1]]


def renderconf(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("RENDERCONF_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "renderconf", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


@pytest.fixture
def cases(tmp_path: Path) -> Path:
    """Three cases — one the clear-colour program gets right, two it gets wrong — and a
    renderer file naming that program ``clearonly``."""
    for name, where, positions in (("outside", "outside the view volume", OUTSIDE),
                                   ("inside_a", "in the middle", INSIDE),
                                   ("inside_b", "in the middle, again", INSIDE)):
        (tmp_path / f"{name}.toml").write_text(CASE_TOML.format(
            name=name, where=where, positions=json.dumps(positions)))
    command = f"{SYSTEM_PYTHON} {PROGRAM} clear {{job}}"
    (tmp_path / "renderconf.toml").write_text(
        f"[renderers.clearonly]\ncommand = {json.dumps(command)}\n")
    return tmp_path


def run_cases(cwd: Path, out: str, names: list[str], *extra: str
              ) -> subprocess.CompletedProcess[str]:
    p = renderconf("run", *[f"{n}.toml" for n in names], "--targets", "reference,clearonly",
                   "--no-diagnose", "-o", out, *extra, cwd=cwd)
    assert "Traceback" not in p.stderr, p.stderr
    return p


def classes(run_dir: Path) -> dict[tuple[str, str], str]:
    return {(r.case_id.rsplit(".", 1)[1], r.target): r.baseline
            for r in Run.load(run_dir / "results.json").results}


def test_run_with_a_baseline_fails_only_for_new_failures(cases: Path) -> None:
    first = run_cases(cases, "r1", ["outside", "inside_a"])
    assert first.returncode == 1, first.stdout + first.stderr  # inside_a fails on clearonly
    assert Run.load(cases / "r1" / "results.json").results[3].verdict == "fail"
    code, out, err = cli(baseline_command, str(cases / "r1"), "-o", str(cases / "b.toml"))
    assert code == 0 and "1 entry" in out, err
    # a run whose only failure is known passes: test_fixed_and_stale_entries_are_reported
    new = run_cases(cases, "r3", ["outside", "inside_a", "inside_b"], "--baseline", "b.toml")
    assert new.returncode == 1, new.stdout + new.stderr
    assert "baseline b.toml: 1 known, 0 flaky, 1 new, 0 fixed" in new.stdout
    assert "NEW   test.baseline.inside_b @ clearonly: fail" in new.stdout
    meta = json.loads((cases / "r3" / "results.json").read_text())["run"]["baseline"]
    assert meta["path"] == "b.toml" and len(meta["sha256"]) == 64
    assert classes(cases / "r3") == {
        ("outside", "reference"): "", ("outside", "clearonly"): "",
        ("inside_a", "reference"): "", ("inside_a", "clearonly"): "known",
        ("inside_b", "reference"): "", ("inside_b", "clearonly"): "new"}


def test_fixed_and_stale_entries_are_reported(cases: Path) -> None:
    (cases / "b.toml").write_text(
        '[[expect]]\ncase = "test.baseline.outside"\ntarget = "clearonly"\noutcome = "fail"\n'
        'why = "it used to draw the wrong colour"\n'
        '[[expect]]\ncase = "test.baseline.inside_*"\noutcome = "fail"\nwhy = "no raster"\n'
        '[[expect]]\ncase = "no.such.*"\noutcome = "error"\nwhy = "long gone"\n')
    p = run_cases(cases, "r", ["outside", "inside_a"], "--baseline", "b.toml")
    assert p.returncode == 0, p.stdout + p.stderr  # fixed ones are reported, not failed
    assert "1 known, 0 flaky, 0 new, 2 fixed" in p.stdout
    assert "FIXED test.baseline.outside @ clearonly: pass" in p.stdout
    assert "FIXED test.baseline.inside_a @ reference: pass" in p.stdout
    assert "stale entry (matches no result): case 'no.such.*'" in p.stderr
    strict = run_cases(cases, "s", ["outside"], "--baseline", "b.toml", "--fail-on-fixed")
    assert strict.returncode == 1, strict.stdout + strict.stderr


# --- diff --------------------------------------------------------------------------------


def check(name: str, value: float, limit: float, policy: str = "strict") -> Check:
    return Check(name, value, limit, value <= limit, policy, "a limit")


def two_runs(tmp_path: Path) -> tuple[Path, Path]:
    """Two run folders with known changes between them (see test_diff_of_two_runs)."""
    a = Run({"started": "A"}, [
        result("c.worse", "gl", "pass"), result("c.better", "gl", "fail"),
        result("c.metric", "gl", "pass", checks=[check("deltae.p95", 1.0, 10.0),
                                                 check("coverage.missed", 0, 0)]),
        result("c.noise", "gl", "pass", checks=[check("deltae.p95", 1.0, 10.0)]),
        result("c.info", "pbr", "pass", informative=True), result("c.gone", "gl", "pass")],
        findings=[{"target": "gl", "mistake": "old-mistake", "title": "Old"}])
    b = Run({"started": "B"}, [
        result("c.worse", "gl", "error"), result("c.better", "gl", "pass"),
        result("c.metric", "gl", "pass", checks=[check("deltae.p95", 2.5, 10.0),
                                                 check("coverage.missed", 0, 0)]),
        result("c.noise", "gl", "pass", checks=[check("deltae.p95", 1.9, 10.0)]),
        result("c.info", "pbr", "fail", informative=True), result("c.new", "gl", "fail")],
        findings=[{"target": "gl", "mistake": "new-mistake", "title": "New"}])
    for name, run in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        run.save(tmp_path / name / "results.json")
    return tmp_path / "a", tmp_path / "b"


def test_diff_of_two_runs(tmp_path: Path) -> None:
    a_dir, b_dir = two_runs(tmp_path)
    diff = diff_runs(Run.load(a_dir / "results.json"), Run.load(b_dir / "results.json"))
    kinds = {(c.case_id, c.target): c.kind for c in diff.changes}
    # a change of 1.5 on a limit of 10 is beyond noise (> 1.0); 0.9 is not
    assert kinds == {("c.worse", "gl"): "worse", ("c.better", "gl"): "better",
                     ("c.metric", "gl"): "metrics", ("c.info", "pbr"): "worse",
                     ("c.new", "gl"): "added", ("c.gone", "gl"): "removed"}
    assert [(c.case_id, c.target) for c in diff.regressions] == [("c.worse", "gl")]
    metric = next(c for c in diff.changes if c.case_id == "c.metric")
    assert [(k.name, k.before, k.after, k.crossed, k.worse) for k in metric.checks] == [
        ("deltae.p95", 1.0, 2.5, False, True)]
    assert [(f.mistake, f.status) for f in diff.findings] == [("new-mistake", "new"),
                                                             ("old-mistake", "gone")]


def test_a_check_that_crosses_its_limit_or_moves_on_an_exact_one_is_beyond_noise() -> None:
    a = Run({}, [result("x", "t", "pass", checks=[check("value.outside", 9.9, 10.0),
                                                  check("coverage.missed", 0, 0)])])
    b = Run({}, [result("x", "t", "fail", checks=[check("value.outside", 10.1, 10.0),
                                                  check("coverage.missed", 1, 0)])])
    (change,) = diff_runs(a, b).changes
    assert [(k.name, k.crossed) for k in change.checks] == [("value.outside", True),
                                                            ("coverage.missed", True)]


def cli(command: object, *args: str) -> tuple[int, str, str]:
    from click.testing import CliRunner

    done = CliRunner().invoke(command, list(args))  # type: ignore[arg-type]
    return done.exit_code, done.stdout, done.stderr


def test_the_diff_command_exit_status_text_and_json(tmp_path: Path) -> None:
    a_dir, b_dir = two_runs(tmp_path)
    code, out, _ = cli(diff_command, str(a_dir), str(b_dir))
    assert code == 1, out
    lines = out.splitlines()
    assert lines[0].startswith(f"{a_dir} → {b_dir}: 1 regression (")
    assert lines[1] == "WORSE    c.worse @ gl: pass → error"
    assert "WORSE    c.info @ pbr (informative): pass → fail" in lines
    assert "           strict.deltae.p95: 1 → 2.5 (limit 10)" in lines
    assert "NEW      likely cause @ gl: new-mistake (New)" in lines
    code, out, _ = cli(diff_command, str(a_dir / "results.json"), str(a_dir), "--json")
    assert code == 0 and json.loads(out) == {"a": str(a_dir / "results.json"),
                                             "b": str(a_dir), "regressed": False,
                                             "changes": [], "findings": []}
    code, out, _ = cli(diff_command, str(b_dir), str(a_dir), "--json")
    back = json.loads(out)  # backwards, c.better regressed and c.worse got better
    assert code == 1 and back["regressed"] is True
    assert [(c["case_id"], c["kind"]) for c in back["changes"]
            if c["case_id"] in ("c.worse", "c.better")] == [("c.worse", "better"),
                                                             ("c.better", "worse")]
    code, _, err = cli(diff_command, str(a_dir), str(tmp_path / "nowhere"))
    assert code == 2 and "nowhere" in err and "cannot read the run" in err
    (tmp_path / "junk.json").write_text("{}")
    code, _, err = cli(diff_command, str(a_dir), str(tmp_path / "junk.json"))
    assert code == 2 and "expected a run's results.json" in err


def test_the_baseline_command_prints_or_writes(tmp_path: Path) -> None:
    a_dir, _ = two_runs(tmp_path)
    code, out, _ = cli(baseline_command, str(a_dir))
    assert code == 0
    assert tomllib.loads(out)["expect"] == [{"case": "c.better", "target": "gl",
                                            "outcome": "fail",
                                            "why": f"fail in {a_dir}: fail reason"}]
    code, _, err = cli(baseline_command, str(tmp_path / "nowhere"))
    assert code == 2 and "cannot read the run" in err


def test_a_run_killed_before_its_results_json_is_diffed_from_its_journal(tmp_path: Path
                                                                         ) -> None:
    a_dir, b_dir = two_runs(tmp_path)
    killed = tmp_path / "killed"
    killed.mkdir()
    b = Run.load(b_dir / "results.json")
    journal = Journal(killed / JOURNAL, b.meta, sorted({r.case_id for r in b.results}),
                      sorted({r.target for r in b.results}))
    for r in b.results:  # every result journalled, results.json never written
        journal.append(r)
    journal.close()
    code, out, _ = cli(diff_command, str(a_dir), str(killed), "--json")
    from_journal = json.loads(out)
    code_b, out_b, _ = cli(diff_command, str(a_dir), str(b_dir), "--json")
    def changes(document: dict) -> list:  # the journal holds them in the run's order
        return sorted(document["changes"], key=lambda c: (c["case_id"], c["target"]))

    assert (code, changes(from_journal)) == (code_b, changes(json.loads(out_b)))
    assert code == 1 and from_journal["changes"]
