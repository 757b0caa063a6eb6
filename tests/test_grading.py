"""``renderconf grade``: rubrics, partial credit, and a class of real shader submissions on
the moderngl target (a correct pair, one that does not compile, one without the specular
term, a folder without submission.toml, a malformed one) with a hidden case."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import threading
import time
import tomllib
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import gltargets
import numpy as np
import pytest
from click.testing import CliRunner
from test_report_browser import _open, context  # noqa: F401  (the browser fixture)

from renderconf import grading
from renderconf.cli import _Group, cli
from renderconf.errors import UsageError
from renderconf.grade_cli import grade_command
from renderconf.grading import exports, grade, scoring
from renderconf.judge import policy
from renderconf.model.case import CaseError, load_case
from renderconf.model.library import find_entries
from renderconf.running import runner, sandbox
from renderconf.running.results import Check, Result, Run

#: the module's tests on one xdist worker: its module-scoped ``graded`` (a run of
#: its own) is made once, not once per worker that draws one of them
pytestmark = pytest.mark.xdist_group("grading")

ROOT = Path(__file__).resolve().parents[1]
SHADERS = ROOT / "examples" / "shaders"
PHONG = [e.id for e in find_entries(["shade.phong.*"])]
#: a lit case that a specular-less Phong still passes (no specular in the material)
LAMBERT = "shade.lambert.cosine_law"
#: an unlit case: not supported by a shader submission (graded on lighting)
UNLIT = "raster.fill_rule.shared_diagonal"
SELECTION = [*PHONG, LAMBERT, UNLIT]
SECRET = "SECRET-7f3a-hidden-why"
HIDDEN_ID = "hidden.phong.secret_sphere"

RUBRIC = """
[rubric]
title = "Test class"
not_supported = "exclude"
[stages]
shading = 2
[[cases]]
match = "shade.phong.multiple_lights"
points = 5
"""


def _cases(ids: list[str]) -> list[Any]:
    return [e.case for e in find_entries(ids)]


def _case_files(ids: list[str]) -> list[tuple[str, str]]:
    """(id, the text of its file) for library cases."""
    return [(e.case.id, Path(e.source).read_text(encoding="utf-8")) for e in find_entries(ids)]


# --------------------------------------------------------------------------------------
# Rubric parsing
# --------------------------------------------------------------------------------------

def _problems(text: str) -> list[tuple[str, str]]:
    with pytest.raises(grading.RubricError) as info:
        grading.parse_rubric(__import__("tomllib").loads(text), "r.toml")
    return info.value.problems


@pytest.mark.parametrize(("text", "key"), [
    ("colour = 1", "colour"),
    ("[rubric]\nnot_supported = 'skip'", "rubric.not_supported"),
    ("[rubric]\nwarn = 'half'", "rubric.warn"),
    ("[rubric]\nwarn = 1.5", "rubric.warn"),
    ("[rubric]\nwarn_floor = -0.1", "rubric.warn_floor"),
    ("[rubric]\ncases = []", "rubric.cases"),
    ("[rubric]\ntitel = 'x'", "rubric.titel"),
    ("[stages]\nshadin = 2", "stages.shadin"),
    ("[stages]\nshading = -2", "stages.shading.points"),
    ("[stages]\nshading = {total = 'ten'}", "stages.shading.total"),
    ("[stages]\nshading = {each = 1}", "stages.shading.each"),
    ("[[cases]]\npoints = 2", "cases[0].match"),
    ("[[cases]]\nmatch = 'shade.*'", "cases[0].points"),
    ("[[cases]]\nmatch = 'shade.*'\npoints = 1\nweight = 2", "cases[0].weight"),
    ("[gradescope]\nhidden_visibility = 'never'", "gradescope.hidden_visibility"),
])
def test_bad_rubrics_name_the_key(text: str, key: str) -> None:
    assert key in [k for k, _ in _problems(text)]


def test_rubric_errors_are_case_errors_with_file_key_expected(tmp_path: Path) -> None:
    bad = tmp_path / "rubric.toml"
    bad.write_text("[stages]\nshadin = 2\n[rubric]\nwarn = 'half'\n")
    with pytest.raises(CaseError) as info:
        grading.load_rubric(bad)
    text = str(info.value)
    assert f"{bad}: stages.shadin: expected a stage" in text
    assert f"{bad}: rubric.warn: expected" in text
    bad.write_text("[rubric\n")
    with pytest.raises(grading.RubricError, match="not valid TOML"):
        grading.load_rubric(bad)


def test_every_problem_of_a_rubric_is_said_at_once() -> None:
    problems = dict(_problems("[stages]\nshadin = 2\ncolour = 1\nshading = {total = -1}\n"
                              "[[cases]]\npoints = 2\n[[cases]]\nmatch = 'x'\n"
                              "[precision]\ntie_rule = 'top'\n[gradescope]\nx = 1\n"))
    assert set(problems) == {"stages.shadin", "stages.colour", "stages.shading.total",
                             "cases[0].match", "cases[1].points", "precision.tie_rule",
                             "gradescope.x"}
    assert problems["stages.colour"].startswith("expected a stage: one of transform, ")
    assert problems["stages.shading.total"] == "expected a number ≥ 0, got -1"
    assert "left-bottom" in problems["precision.tie_rule"]


def test_the_score_sheet_is_its_template_with_every_text_escaped() -> None:
    sheet = ROOT / "reports" / "templates" / "score_sheet.html.j2"
    assert "<h2>Judging</h2>" in sheet.read_text()
    evil = "<script>alert(1)</script>"
    case = grading.CaseScore(LAMBERT, evil, "shading", "fail", 0.0, 1.0, reason=evil,
                             judged_as="strict", judged_by="the case file")
    score = grading.SubmissionScore(evil, "command", 0.0, 1.0, [case], error=evil)
    html = grading.score_sheet(score, grading.parse_rubric({"rubric": {"title": evil}}))
    assert html.startswith("<!DOCTYPE html>") and "<h2>Judging</h2>" in html
    assert "<script" not in html
    # the page title (name and rubric title), the heading, the name, the error, the case's
    # title and its reason, in the summary and in the stage's table
    assert html.count("&lt;script&gt;alert(1)&lt;/script&gt;") == 9


def test_rubric_patterns_that_name_no_case_are_refused() -> None:
    rubric = grading.parse_rubric({"cases": [{"match": "shade.phong.*", "points": 1},
                                             {"match": "shade.phnog.*", "points": 1}]}, "r")
    with pytest.raises(grading.RubricError) as info:
        rubric.check_patterns(PHONG)
    assert [k for k, _ in info.value.problems] == ["cases[1].match"]


def test_points_stage_then_cases_in_order_then_total() -> None:
    cases = _cases([*PHONG, LAMBERT])
    assert len(PHONG) == 4
    # every shading case 2; the phong ones 3; multiple_lights 6 (the later entry wins)
    rubric = grading.parse_rubric({
        "stages": {"shading": 2},
        "cases": [{"match": "shade.phong.*", "points": 3},
                  {"match": "shade.phong.multiple_lights", "points": 6}]}, "r")
    pts = rubric.points(cases)
    assert pts[LAMBERT] == 2
    assert pts["shade.phong.multiple_lights"] == 6
    assert pts["shade.phong.highlight_sphere"] == 3
    # a total of 30 shared in proportion; no stage points now, so the Lambert case keeps
    # its case file's 1: weights 3+3+6+3+1 = 16
    rubric = grading.parse_rubric({
        "stages": {"shading": {"total": 30}},
        "cases": [{"match": "shade.phong.*", "points": 3},
                  {"match": "shade.phong.multiple_lights", "points": 6}]}, "r")
    pts = rubric.points(cases)
    assert math.isclose(pts["shade.phong.multiple_lights"], 30 * 6 / 16)
    assert math.isclose(pts[LAMBERT], 30 * 1 / 16)
    assert math.isclose(sum(pts.values()), 30)
    # excluded cases take no share: 30 over 3+3+6+3 = 15
    pts = rubric.points(cases, excluded=[LAMBERT])
    assert pts[LAMBERT] == 0 and math.isclose(pts["shade.phong.multiple_lights"], 12)
    # no rubric entry: the case file's [grading] points (1 by default)
    assert grading.Rubric().points(cases) == dict.fromkeys([*PHONG, LAMBERT], 1.0)


# --------------------------------------------------------------------------------------
# Partial credit
# --------------------------------------------------------------------------------------

def _weak_limit(name: str, pixels: int) -> float:
    t = next(t for t in policy.THRESHOLDS["weak"] if t.name == name)
    return float(t.effective_limit(pixels))


def _strict_limit(name: str) -> float:
    return float(next(t for t in policy.THRESHOLDS["strict"] if t.name == name).limit)


def _warn(*checks: Check) -> Result:
    return Result("x.y", "t", "shading", "x", "warn", checks=list(checks))


def test_warn_ramp_against_hand_derived_numbers() -> None:
    # 64×64 image: the weak coverage limit is max(1, floor(0.001 × 4096)) = 4, strict 0
    assert _weak_limit("coverage.missed_must", 64 * 64) == 4
    assert _strict_limit("coverage.missed_must") == 0
    one_missed = [Check("coverage.missed_must", 1, 0, False, "strict", ""),
                  Check("coverage.missed_must", 1, 4, True, "weak", "")]
    rubric = grading.parse_rubric({"rubric": {"warn_floor": 0.5}})
    # t = (1 − 0)/(4 − 0) = 0.25 → credit = 1 − 0.5 × 0.25 = 0.875
    credit, note = rubric.credit(_warn(*one_missed))
    assert credit == pytest.approx(0.875)
    assert "t = 0.25" in note
    # ΔE p95 3.0 between the strict 2.0 and the weak 2 × 2.0 = 4.0: t = 0.5, the larger
    assert _strict_limit("deltae.p95") == 2.0 and _weak_limit("deltae.p95", 1) == 4.0
    de = [Check("deltae.p95", 3.0, 2.0, False, "strict", ""),
          Check("deltae.p95", 3.0, 4.0, True, "weak", "")]
    assert rubric.credit(_warn(*one_missed, *de))[0] == pytest.approx(0.75)
    # a band of no width (value.outside: 0 allowed by both tiers): t = 1, the floor
    flat = [Check("value.outside", 12, 0, False, "strict", ""),
            Check("value.outside", 0, 0, True, "weak", "")]
    assert rubric.credit(_warn(*flat))[0] == pytest.approx(0.5)
    low_floor = grading.parse_rubric({"rubric": {"warn_floor": 0.2}})
    assert low_floor.credit(_warn(*flat))[0] == pytest.approx(0.2)
    # beyond the weak limit on the strict comparison's scale: clamped at t = 1
    far = [Check("coverage.missed_must", 9, 0, False, "strict", ""),
           Check("coverage.missed_must", 3, 4, True, "weak", "")]
    assert rubric.credit(_warn(*far))[0] == pytest.approx(0.5)
    # perceptual profile: perceptual → perceptual-warn, FLIP 0.06 in [0.05, 0.10]: t = 0.2
    flip = [Check("flip.mean", 0.06, 0.05, False, "perceptual", ""),
            Check("flip.mean", 0.06, 0.10, True, "perceptual-warn", "")]
    assert rubric.credit(_warn(*flip))[0] == pytest.approx(1 - 0.5 * 0.2)


def test_credit_per_verdict_and_warn_modes() -> None:
    warn = _warn(Check("value.outside", 3, 0, False, "strict", ""),
                 Check("value.outside", 0, 0, True, "weak", ""))
    assert grading.parse_rubric({"rubric": {"warn": "full"}}).credit(warn)[0] == 1.0
    assert grading.parse_rubric({"rubric": {"warn": 0.3}}).credit(warn)[0] == 0.3
    for verdict, credit in (("pass", 1.0), ("fail", 0.0), ("error", 0.0),
                            ("not-supported", 0.0)):
        r = Result("x.y", "t", "shading", "x", verdict)
        assert grading.Rubric().credit(r)[0] == credit


def test_score_results_not_supported_zero_or_excluded() -> None:
    cases = _cases([LAMBERT, "shade.phong.highlight_sphere"])
    results = {LAMBERT: Result(LAMBERT, "t", "shading", "x", "not-supported"),
               "shade.phong.highlight_sphere": Result("shade.phong.highlight_sphere", "t",
                                                      "shading", "x", "pass")}
    zero = grading.score_results(grading.Rubric(), cases, results)
    assert [(s.points, s.max_points, s.excluded) for s in zero] == [(0, 1, False),
                                                                    (1, 1, False)]
    exclude = grading.parse_rubric({"rubric": {"not_supported": "exclude"}})
    out = grading.score_results(exclude, cases, results)
    assert [(s.points, s.max_points, s.excluded) for s in out] == [(0, 0, True),
                                                                   (1, 1, False)]
    # a case without a result is an error worth 0
    missing = grading.score_results(grading.Rubric(), cases, {})
    assert [s.verdict for s in missing] == ["error", "error"]


# --------------------------------------------------------------------------------------
# Submission folders
# --------------------------------------------------------------------------------------

def _shader_submission(folder: Path, edit: tuple[str, str] | None = None) -> Path:
    folder.mkdir(parents=True)
    for ext in ("vert", "frag"):
        shutil.copy(SHADERS / f"phong_per_fragment.{ext}", folder / f"phong.{ext}")
    if edit is not None:
        frag = folder / "phong.frag"
        text = frag.read_text()
        assert edit[0] in text
        frag.write_text(text.replace(edit[0], edit[1]))
    (folder / "submission.toml").write_text('shaders = ["phong.vert", "phong.frag"]\n')
    return folder


def test_submission_files_are_checked_never_raised(tmp_path: Path) -> None:
    none = tmp_path / "none"
    none.mkdir()
    assert "no submission.toml" in grading.load_submission(none).error
    for text, expected in [
        ("shaders = 'x'", "shaders: expected"),
        ("shaders = ['a.vert', 'a.frag']", "shaders[0]: expected a file"),
        ("shaders = ['../x.vert', 'a.frag']", "inside the submission folder"),
        ("command = 'x'\nshaders = ['a.vert', 'a.frag']", "(both are given)"),
        ("build = 'make'", "(neither is given)"),
        ("nonsense = 1", "nonsense: unknown key"),
        ("command = [", "not valid TOML"),
    ]:
        folder = tmp_path / f"s{abs(hash(text))}"
        folder.mkdir()
        (folder / "submission.toml").write_text(text)
        sub = grading.load_submission(folder)
        assert expected in sub.error, (text, sub.error)
        assert sub.kind == ""
        assert str(tmp_path) not in sub.error  # named as the student knows it
    good = grading.load_submission(_shader_submission(tmp_path / "good"))
    assert (good.kind, good.target, good.error) == ("shaders", "moderngl", "")
    assert good.options["shaders"] == [str((tmp_path / "good" / f"phong.{e}").resolve())
                                       for e in ("vert", "frag")]


def test_find_submissions_skips_files_and_underscore_folders(tmp_path: Path) -> None:
    for name in ("b", "a", "_notes", ".git"):
        (tmp_path / name).mkdir()
    (tmp_path / "README").write_text("x")
    assert [p.name for p in grading.find_submissions(tmp_path)] == ["a", "b"]
    with pytest.raises(UsageError):
        grading.find_submissions(tmp_path / "a")


# --------------------------------------------------------------------------------------
# A class of real shader submissions
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def moderngl_here() -> None:
    for _ in gltargets.start("moderngl"):
        pass


@pytest.fixture(scope="module")
def graded(tmp_path_factory: pytest.TempPathFactory, moderngl_here: None
           ) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("class")
    subs = base / "submissions"
    _shader_submission(subs / "good")
    # GLSL that does not compile: a missing semicolon
    _shader_submission(subs / "broken", ("vec3 n = normalize(normal);",
                                         "vec3 n = normalize(normal)"))
    # Phong without its specular term: loses the Phong cases, keeps the Lambert one
    _shader_submission(subs / "nospec", (" + u_specular_l[i] * S.rgb * phong", ""))
    (subs / "empty").mkdir()
    (subs / "malformed").mkdir()
    (subs / "malformed" / "submission.toml").write_text("shaders = 3\n")
    hidden = base / "hidden"
    hidden.mkdir()
    text = (ROOT / "cases/shading/phong_highlight_sphere.toml").read_text()
    text = text.replace('id = "shade.phong.highlight_sphere"', f'id = "{HIDDEN_ID}"', 1)
    text = text.replace('why = """', f'why = """{SECRET} ', 1)
    (hidden / "secret.toml").write_text(text)
    assert load_case(hidden / "secret.toml").id == HIDDEN_ID
    rubric = base / "rubric.toml"
    rubric.write_text(RUBRIC)
    out = base / "grades"
    t0 = time.perf_counter()
    res = CliRunner().invoke(grade_command, [
        str(subs), "--rubric", str(rubric), "--hidden-cases", str(hidden),
        "--cases", ",".join(SELECTION), "-o", str(out), "--jobs", "2"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    scores = {p.name: json.loads((p / "score.json").read_text())
              for p in out.iterdir() if (p / "score.json").is_file()}
    return {"out": out, "output": res.output, "scores": scores, "hidden": hidden,
            "seconds": time.perf_counter() - t0}


def _case(score: dict[str, Any], case_id: str) -> dict[str, Any]:
    return next(c for c in score["cases"] if c["case_id"] == case_id)


@pytest.mark.gl
def test_correct_submission_earns_every_point(graded: dict[str, Any]) -> None:
    good = graded["scores"]["good"]
    # shading cases 2 points each, multiple_lights 5; the unlit case is excluded:
    # 3 × 2 + 5 (phong) + 2 (lambert) + 2 (the hidden one, a shading case) = 15
    assert good["max_score"] == 15
    assert good["score"] == 15
    assert _case(good, UNLIT)["verdict"] == "not-supported"
    assert _case(good, UNLIT)["excluded"] is True
    assert good["stages"]["shading"]["score"] == 15
    assert good["stages"]["rasterization"]["max_score"] == 0


@pytest.mark.gl
def test_wrong_submission_loses_the_phong_points(graded: dict[str, Any]) -> None:
    nospec = graded["scores"]["nospec"]
    for case_id in PHONG:
        c = _case(nospec, case_id)
        assert c["verdict"] == "fail" and c["points"] == 0, c
        assert c["failures"]
    assert _case(nospec, LAMBERT)["verdict"] == "pass"
    assert _case(nospec, LAMBERT)["points"] == 2
    hidden = _case(nospec, HIDDEN_ID)
    assert hidden["verdict"] == "fail" and hidden["points"] == 0
    assert nospec["score"] == 2 and nospec["max_score"] == 15


@pytest.mark.gl
def test_broken_submission_is_errors_and_the_others_are_graded(graded: dict[str, Any]
                                                               ) -> None:
    broken = graded["scores"]["broken"]
    for case_id in [*PHONG, LAMBERT]:
        c = _case(broken, case_id)
        assert c["verdict"] == "error" and c["points"] == 0
        assert "compile" in c["reason"]
    assert broken["score"] == 0 and broken["max_score"] == 15
    assert graded["scores"]["good"]["score"] == 15
    for name, why in (("empty", "no submission.toml"), ("malformed", "shaders: expected")):
        s = graded["scores"][name]
        assert why in s["error"]
        assert s["score"] == 0
        assert {c["verdict"] for c in s["cases"]} == {"error"}
        assert (graded["out"] / name / "score.html").is_file()


@pytest.mark.gl
def test_gradebook_has_one_row_per_submission(graded: dict[str, Any]) -> None:
    with open(graded["out"] / "gradebook.csv", newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    assert sorted(rows) == ["broken", "empty", "good", "malformed", "nospec"]
    good = rows["good"]
    assert (good["score"], good["max_score"], good["percent"]) == ("15", "15", "100.0")
    assert (good["shading"], good["shading max"]) == ("15", "15")
    assert (good["rasterization"], good["rasterization max"]) == ("0", "0")
    # 4 phong + lambert + the hidden case pass; the unlit case is not supported
    assert (good["pass"], good["not-supported"], good["fail"], good["error"]) == \
        ("6", "1", "0", "0")
    assert good["problem"] == ""
    assert rows["nospec"]["fail"] == "5" and rows["nospec"]["score"] == "2"
    assert "no submission.toml" in rows["empty"]["problem"]
    # shaders that do not compile are the submission's problem, said once, with the log
    assert rows["broken"]["problem"].startswith("the shaders do not compile or link")
    assert rows["empty"]["error"] == str(len(SELECTION) + 1)


@pytest.mark.gl
def test_gradescope_results_shape(graded: dict[str, Any]) -> None:
    gs = json.loads((graded["out"] / "nospec" / "results.json").read_text())
    assert set(gs) >= {"score", "max_score", "tests", "output", "visibility"}
    assert gs["score"] == 2 and gs["max_score"] == 15
    assert len(gs["tests"]) == len(SELECTION) + 1
    for t in gs["tests"]:
        assert set(t) >= {"name", "score", "max_score", "output", "visibility"}
        assert isinstance(t["score"], float) and isinstance(t["max_score"], float)
    assert sum(t["score"] for t in gs["tests"]) == pytest.approx(gs["score"])
    assert sum(t["max_score"] for t in gs["tests"]) == pytest.approx(gs["max_score"])
    hidden = next(t for t in gs["tests"] if HIDDEN_ID in t["name"])
    assert hidden["visibility"] == "after_published"
    assert hidden["output"] == "verdict: fail (a hidden case: no details)"
    phong = next(t for t in gs["tests"] if t["name"].startswith(PHONG[0]))
    assert phong["status"] == "failed" and "verdict: fail" in phong["output"]
    assert "report/cases/" in phong["output"]
    # the run's own results.json is in report/, under its own name
    assert json.loads((graded["out"] / "nospec" / "report" / "results.json").read_text()
                      )["schema"] == "renderconf.results/1"


@pytest.mark.gl
def test_score_sheet_links_case_pages_and_escapes(graded: dict[str, Any]) -> None:
    folder = graded["out"] / "nospec"
    html = (folder / "score.html").read_text()
    for case_id in PHONG:
        page = f"report/cases/{case_id}.html"
        assert f'href="{page}"' in html
        assert (folder / page).is_file()
    assert "<script" not in html
    assert "the student&#39;s shaders" in html or "the student's" not in html
    assert (folder / "report" / "index.html").is_file()


@pytest.mark.gl
def test_reports_have_pages_only_for_the_cases_that_did_not_pass(graded: dict[str, Any]
                                                                 ) -> None:
    """grade's default --pages failing: a submission's report/ has a page for each case it
    did not pass and none for the cases it passed, which its score sheet names unlinked."""
    folder = graded["out"] / "nospec"
    verdicts = {c["case_id"]: c["verdict"] for c in graded["scores"]["nospec"]["cases"]
                if not c.get("hidden")}
    passed = {c for c, v in verdicts.items() if v == "pass"}
    looked_at = {c for c, v in verdicts.items() if v in ("warn", "fail", "error")}
    assert passed and looked_at
    html = (folder / "score.html").read_text()
    for case_id in passed:
        assert not (folder / "report" / "cases" / f"{case_id}.html").exists(), case_id
        assert f'href="report/cases/{case_id}.html"' not in html
    for case_id in looked_at:
        assert (folder / "report" / "cases" / f"{case_id}.html").is_file(), case_id


@pytest.mark.gl
def test_hidden_cases_never_reach_the_students_folders(graded: dict[str, Any]) -> None:
    out = graded["out"]
    for name in graded["scores"]:
        folder = out / name
        for f in folder.rglob("*"):
            assert f.suffix != ".toml", f
            if f.is_file():
                data = f.read_bytes()
                assert SECRET.encode() not in data, f
                # the hidden case's id appears only in the score files, never in the report
                if HIDDEN_ID.encode() in data:
                    assert f.name in ("score.json", "score.html", "results.json") and \
                        f.parent == folder, f
        hidden = _case(graded["scores"][name], HIDDEN_ID)
        assert set(hidden) == {"case_id", "title", "stage", "verdict", "points",
                               "max_points", "hidden", "excluded"}
    # the instructor's copy has the whole report of the hidden case
    secret = out / grading.HIDDEN_FOLDER / "good" / "report"
    assert SECRET in (secret / "results.json").read_text()


# --------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------

def test_bad_rubric_exits_2_with_file_and_key(tmp_path: Path) -> None:
    (tmp_path / "subs" / "a").mkdir(parents=True)
    rubric = tmp_path / "rubric.toml"
    rubric.write_text("[stages]\nshadin = 2\n")
    group = _Group()  # the class of the renderconf group, which registers grade
    group.add_command(grade_command, "grade")
    for invoke in (lambda a: CliRunner().invoke(grade_command, a),
                   lambda a: CliRunner().invoke(group, ["grade", *a])):
        res = invoke([str(tmp_path / "subs"), "--rubric", str(rubric),
                      "-o", str(tmp_path / "out")])
        assert res.exit_code == 2, res.output
        assert f"{rubric}: stages.shadin: expected a stage" in res.output
        assert "Traceback" not in res.output
    res = CliRunner().invoke(grade_command, [str(tmp_path / "subs"), "--rubric",
                                             str(tmp_path / "nope.toml")])
    assert res.exit_code == 2 and "Error: --rubric" in res.output
    rubric.write_text("[[cases]]\nmatch = 'shade.phnog.*'\npoints = 1\n")
    res = CliRunner().invoke(grade_command, [str(tmp_path / "subs"), "--rubric",
                                             str(rubric)])
    assert res.exit_code == 2 and "cases[0].match" in res.output
    rubric.write_text("")
    res = CliRunner().invoke(grade_command, [str(tmp_path / "subs"), "--rubric",
                                             str(rubric), "--cases", "nothing.*"])
    assert res.exit_code == 2 and "nothing.*" in res.output


def test_a_grader_crash_on_one_submission_does_not_stop_the_others(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("a", "b", "c"):
        (tmp_path / "subs" / name).mkdir(parents=True)  # no submission.toml: all errors
    real = grading.grade_submission

    def flaky(sub: grading.Submission, *args: Any, **kwargs: Any) -> grading.SubmissionScore:
        if sub.name == "b":
            raise RuntimeError("the grader broke")
        return real(sub, *args, **kwargs)

    monkeypatch.setattr(grade, "grade_submission", flaky)
    rubric = grading.Rubric()
    cases = _cases([UNLIT])
    # graded in this process (jobs 1), where the patched grade_submission is
    scores = grading.grade_all(grading.find_submissions(tmp_path / "subs"), cases, [],
                               rubric, grading.GradeOptions(out=tmp_path / "out", jobs=1))
    assert [s.name for s in scores] == ["a", "b", "c"]
    assert "the grader broke" in scores[1].grader_error and not scores[0].grader_error
    assert "no submission.toml" in scores[2].error
    assert (tmp_path / "out" / "b" / "score.json").is_file()
    assert "the grader broke" not in (tmp_path / "out" / "b" / "score.json").read_text()
    assert "the grader broke" in (tmp_path / "out" / grading.HIDDEN_FOLDER / "b" /
                                  "grader-error.txt").read_text()
    with open(tmp_path / "out" / "gradebook.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["submission"] for r in rows] == ["a", "b", "c"]
    assert "grader error" in rows[1]["problem"]


def test_a_task_lost_with_its_worker_scores_zero_and_says_why(tmp_path: Path) -> None:
    """A submission whose worker process died (more often than it is retried) scores 0,
    its trace is the instructor's, and the student's files do not carry it."""
    import concurrent.futures as cf

    from renderconf.running.distribute import WorkerLost

    folder = tmp_path / "subs" / "lost"
    folder.mkdir(parents=True)
    lost: cf.Future[Any] = cf.Future()
    lost.set_exception(WorkerLost("the worker process died"))
    options = grading.GradeOptions(out=tmp_path / "out")
    score = grade._score_of(lost, folder, _cases([UNLIT]), [], grading.Rubric(), options)
    assert (score.name, score.score) == ("lost", 0)
    assert "the worker process died" in score.grader_error
    assert [c.reason for c in score.cases] == ["the grader failed"]
    assert "the worker process died" in (tmp_path / "out" / grading.HIDDEN_FOLDER / "lost" /
                                         "grader-error.txt").read_text()
    assert "the worker process died" not in (tmp_path / "out" / "lost" /
                                             "score.json").read_text()


# --------------------------------------------------------------------------------------
# The shared reference cache (runner.RunOptions.references)
# --------------------------------------------------------------------------------------

def test_runs_share_one_reference_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                        ) -> None:
    from renderconf import expectation
    from renderconf.model.profiles import REFERENCE_PROFILES

    calls: list[tuple[str, tuple[str, ...]]] = []
    real = expectation.expected_frames

    def counting(case: Any, precision: Any, profiles: tuple[str, ...], **kw: Any) -> Any:
        calls.append((case.id, tuple(profiles)))
        return real(case, precision, profiles, **kw)

    monkeypatch.setattr(expectation, "expected_frames", counting)
    cache = runner.ReferenceCache()
    cases = _cases([UNLIT])
    for i in range(2):
        run = runner.run(cases, runner.RunOptions(
            targets=["reference"], out=tmp_path / f"r{i}", argv=["t"], references=cache))
        assert [r.verdict for r in run.results] == ["pass"]
    # the profiles the policy reads, rendered together by the first run only, and a frame
    # of each kept
    assert calls == [(UNLIT, tuple(REFERENCE_PROFILES))]
    assert len(cache) == len(REFERENCE_PROFILES)


def test_reference_cache_renders_a_frame_once_for_concurrent_callers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from renderconf import expectation
    from renderconf.model.capabilities import Capabilities

    calls: list[str] = []
    real = expectation.expected_frame

    def slow(case: Any, *args: Any, **kw: Any) -> Any:
        calls.append(case.id)
        time.sleep(0.2)  # widens the window in which the other threads ask for the frame
        return real(case, *args, **kw)

    monkeypatch.setattr(expectation, "expected_frame", slow)
    cache = runner.ReferenceCache()
    case = _cases([UNLIT])[0]
    frames: list[Any] = []
    threads = [threading.Thread(target=lambda: frames.append(
        cache.get(case, Capabilities(frozenset()), "strict"))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [UNLIT]
    assert len(frames) == 4 and all(f is frames[0] for f in frames)


# --------------------------------------------------------------------------------------
# Command submissions (the external target)
# --------------------------------------------------------------------------------------

def _command_submission(folder: Path, toml: str, files: dict[str, str] | None = None
                        ) -> Path:
    folder.mkdir(parents=True)
    (folder / "submission.toml").write_text(toml)
    for name, text in (files or {}).items():
        (folder / name).write_text(text)
    return folder


def test_command_submissions_exit_1_and_failed_build_are_errors(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    _command_submission(subs / "exits", 'command = "python3 render.py {job}"\n'
                                        'float_format = "exr"\n',  # EXR: the cases needing alpha
                        {"render.py": "import sys\nprint('no idea', file=sys.stderr)\n"
                                      "sys.exit(1)\n"})
    _command_submission(subs / "nobuild", 'build = "echo compiling; exit 3"\n'
                                          'command = "./renderer {job}"\n')
    _command_submission(subs / "badcaps", 'command = "x"\n[capabilities]\n'
                                          'features = ["teleport"]\n')
    cases = _cases([UNLIT, "raster.fill_rule.fan"])
    scores = grading.grade_all(grading.find_submissions(subs), cases, [], grading.Rubric(),
                               grading.GradeOptions(out=tmp_path / "out", jobs=2,
                                                    timeout_s=300))
    badcaps, exits, nobuild = scores  # sorted by name
    assert exits.kind == "command" and exits.error == ""
    assert [c.verdict for c in exits.cases] == ["error", "error"]
    assert all("status 1" in c.reason for c in exits.cases)
    assert (exits.score, exits.max_score) == (0, 2)
    assert "submission.toml: capabilities.features" in badcaps.error
    assert "teleport" in badcaps.error
    assert "build failed" in nobuild.error and "status 3" in nobuild.error
    assert [c.verdict for c in nobuild.cases] == ["error", "error"]
    assert all(c.reason == nobuild.error for c in nobuild.cases)
    assert "compiling" in (tmp_path / "out" / "nobuild" / "build.log").read_text()
    page = json.loads((tmp_path / "out" / "nobuild" / "report" / "results.json").read_text())
    assert {r["verdict"] for r in page["results"]} == {"error"}


def _can_build_minirast() -> bool:
    return shutil.which("cc") is not None and all(
        Path(p).exists() for p in ("/usr/include/cjson/cJSON.h", "/usr/include/png.h"))


@pytest.mark.skipif(not _can_build_minirast(), reason="needs cc, libcjson-dev, libpng-dev")
def test_a_built_command_submission_is_graded(tmp_path: Path) -> None:
    import tomllib

    example = ROOT / "examples" / "renderers"
    described = tomllib.loads((example / "renderer.toml").read_text())["renderers"]["minirast"]
    claims = described["capabilities"]
    folder = tmp_path / "subs" / "mini"
    folder.mkdir(parents=True)
    for name in ("minirast.c", "Makefile"):
        shutil.copy(example / name, folder / name)
    features = ", ".join(json.dumps(f) for f in claims["features"])
    (folder / "submission.toml").write_text(
        'build = "make build/minirast"\ncommand = "build/minirast {job}"\n'
        f'float_format = "exr"\nprotocol = {described["protocol"]}\n'
        f'[capabilities]\nfeatures = [{features}]\n')
    cases = _cases([UNLIT, "shade.phong.highlight_sphere"])
    [score] = grading.grade_all([folder], cases, [], grading.Rubric(),
                                grading.GradeOptions(out=tmp_path / "out", timeout_s=300))
    assert score.error == "", score.error
    assert [c.verdict for c in score.cases] == ["pass", "pass"], \
        [c.reason for c in score.cases]
    assert (score.score, score.max_score) == (2, 2)
    # it was built and run in a copy: the submission's own folder is never written
    assert not (folder / "build").exists()


def test_the_rubric_caps_and_defaults_a_submissions_limits() -> None:
    rubric = grading.parse_rubric({"limits": {"wall_s": 2, "memory_mb": 300, "processes": 8}})
    # what a submission asks is capped; what it does not ask is the rubric's
    greedy = rubric.limits_for({"wall_s": 3600, "memory_mb": 1_000_000, "output_mb": 16384,
                                "processes": 10_000})
    assert greedy == {"wall_s": 2, "cpu_s": 2, "memory_mb": 300, "output_mb": 64,
                      "processes": 8}
    modest = rubric.limits_for({"wall_s": 1, "memory_mb": 100})
    assert modest == {"wall_s": 1, "cpu_s": 2, "memory_mb": 100, "output_mb": 64,
                      "processes": 8}
    with pytest.raises(CaseError) as err:
        grading.parse_rubric({"limits": {"wall_s": -1, "memry_mb": 5}}, "r.toml")
    keys = dict(err.value.problems)
    assert "greater than 0" in keys["limits.wall_s"]
    assert "unknown key" in keys["limits.memry_mb"]


def test_a_greedy_submission_runs_with_the_rubrics_limits(tmp_path: Path) -> None:
    """The program prints its own CPU-time limit (the rubric's wall time, which CPU time
    defaults to); the target's info says the rest."""
    subs = tmp_path / "subs"
    _command_submission(subs / "greedy", 'command = "python3 render.py {job}"\n'
                        '[limits]\nwall_s = 3600\nmemory_mb = 1000000\n',
                        {"render.py": "import resource, sys\n"
                                      "print(resource.getrlimit(resource.RLIMIT_CPU)[0],"
                                      " file=sys.stderr)\nsys.exit(1)\n"})
    rubric = grading.parse_rubric({"limits": {"wall_s": 300, "memory_mb": 300}})
    (score,) = grading.grade_all(grading.find_submissions(subs), _cases([LAMBERT]), [],
                                 rubric, grading.GradeOptions(out=tmp_path / "out"))
    page = json.loads((tmp_path / "out" / "greedy" / "report" / "results.json").read_text())
    (result,) = page["results"]
    assert result["log"].strip().endswith("300"), result["log"]
    assert "wall 300 s" in result["target_info"]["limits"]
    assert "memory 300 MiB" in result["target_info"]["limits"]
    assert score.cases[0].verdict == "error"


def test_grading_again_into_the_same_folder_drops_submissions_no_longer_graded(
        tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    for name in ("ann", "bob"):
        _command_submission(subs / name, 'command = "python3 render.py {job}"\n',
                            {"render.py": "import sys\nsys.exit(1)\n"})
    out = tmp_path / "out"
    (out / "notes").mkdir(parents=True)  # the instructor's own folder: kept
    options = grading.GradeOptions(out=out)
    cases = _cases([LAMBERT])
    grading.grade_all(grading.find_submissions(subs), cases, [], grading.Rubric(), options)
    assert (out / "bob" / "score.json").is_file()
    shutil.rmtree(subs / "bob")
    grading.grade_all(grading.find_submissions(subs), cases, [], grading.Rubric(), options)
    assert not (out / "bob").exists()
    assert (out / "ann" / "score.json").is_file() and (out / "notes").is_dir()
    with open(out / "gradebook.csv", newline="") as f:
        assert [r["submission"] for r in csv.DictReader(f)] == ["ann"]


# --------------------------------------------------------------------------------------
# Judging is the grader's decision: real command submissions that send a fixed image
# --------------------------------------------------------------------------------------

#: a float32, linear, unlit case (no alpha: PFM will do) whose three patches are flat
XYZ = "color.xyz.linear_srgb_patches"
#: a second case of the stage that needs sRGB encoding
HALF_GREY = "color.srgb.half_grey"
#: a case that needs depth readback, which the job protocol cannot carry
DEPTH = "interp.depth.screen_linear"
#: Off by 0.002 in every channel: outside the strict interval (2^-12 arithmetic), inside
#: the weak one (2^-8): strict warns, weak passes.
SLIGHTLY = 0.002
#: Off by 0.006: outside the weak interval too (strict fails), but ΔE2000 p95, FLIP and SSIM
#: are within the perceptual limits (perceptual passes).
NOTICEABLY = 0.006

#: A renderer with only the standard library: it copies the image the test left in its
#: folder for the job's case, or says not-supported (exit 77) when there is none.
SEND_IMAGE = """\
import json, shutil, sys
from pathlib import Path
job = json.loads(Path(sys.argv[1]).read_text())
image = Path(__file__).parent / (job["case"]["id"] + ".pfm")
if not image.is_file():
    print("not-supported: no image for this case", file=sys.stderr)
    sys.exit(77)
shutil.copyfile(image, job["output"]["path"])
"""


def _reference_rgb(case_id: str) -> np.ndarray:
    from renderconf.reference_impl.pipeline import render

    (case,) = _cases([case_id])
    return np.asarray(render(case).frame.color[..., :3], np.float64)


def _off(rgb: np.ndarray, by: float) -> np.ndarray:
    """Every channel moved by ``by`` towards the middle (so none leaves [0, 1])."""
    return np.where(rgb < 0.5, rgb + by, rgb - by)


def _write_pfm(path: Path, rgb: np.ndarray) -> None:
    """Colour PFM by hand: 'PF', width height, scale -1 (little-endian), rows bottom-up."""
    h, w = rgb.shape[:2]
    path.write_bytes(f"PF\n{w} {h}\n-1.0\n".encode()
                     + np.ascontiguousarray(rgb[::-1], dtype="<f4").tobytes())


def _image_submission(folder: Path, images: dict[str, np.ndarray], toml: str = "") -> Path:
    from conftest import SYSTEM_PYTHON

    folder.mkdir(parents=True)
    (folder / "submission.toml").write_text(
        f'command = "{SYSTEM_PYTHON} render.py {{job}}"\n{toml}')
    (folder / "render.py").write_text(SEND_IMAGE)
    for case_id, rgb in images.items():
        _write_pfm(folder / f"{case_id}.pfm", rgb)
    return folder


def _grade_cli(subs: Path, rubric: str, cases: list[str], out: Path, jobs: int = 2
               ) -> dict[str, dict[str, Any]]:
    """``renderconf grade`` of ``subs``: in ``jobs`` worker processes, or in this process
    (``jobs`` 1: no pool to start, for a test of one submission)."""
    path = out.parent / f"{out.name}-rubric.toml"
    path.write_text(rubric)
    res = CliRunner().invoke(grade_command, [str(subs), "--rubric", str(path), "--cases",
                                             ",".join(cases), "-o", str(out), "--jobs",
                                             str(jobs)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return {p.name: json.loads((p / "score.json").read_text())
            for p in out.iterdir() if (p / "score.json").is_file()}


def test_the_images_are_what_the_profiles_say(tmp_path: Path) -> None:
    """The premise of the grading tests below, judged directly (no submission)."""
    from renderconf.model.capabilities import Capabilities
    from renderconf.model.features import FEATURES
    from renderconf.model.frame import Frame

    (case,) = _cases([XYZ])
    rgb = _reference_rgb(XYZ)
    caps = Capabilities(frozenset(FEATURES))
    cache = runner.ReferenceCache()

    def verdict(by: float, profile: str) -> str:
        rgba = np.concatenate([_off(rgb, by), np.ones((*rgb.shape[:2], 1))], axis=2)
        judged = case.model_copy(update={"tolerance": case.tolerance.model_copy(
            update={"profile": profile})})
        return runner.judged(judged, Frame(rgba.astype(np.float32)), caps, cache).verdict

    assert case.tolerance.profile == "strict"
    assert [verdict(SLIGHTLY, p) for p in ("strict", "weak")] == ["warn", "pass"]
    assert [verdict(NOTICEABLY, p) for p in ("strict", "weak", "perceptual")] == \
        ["fail", "fail", "pass"]


def test_a_submission_cannot_choose_how_it_is_judged(renderer_dir: Path,
                                                     tmp_path: Path) -> None:
    off = {XYZ: _off(_reference_rgb(XYZ), NOTICEABLY)}
    subs = renderer_dir / "subs"
    _image_submission(subs / "honest", off)
    _image_submission(subs / "asks", off, '[capabilities]\njudged_as = "perceptual"\n')
    _image_submission(subs / "informative", off, "[capabilities]\ninformative = true\n")
    _image_submission(subs / "coarse", off, "[capabilities]\nsubpixel_bits = 0\n")
    _image_submission(subs / "unsnapped", off, '[capabilities]\nsubpixel_bits = "float"\n')
    scores = _grade_cli(subs, "[rubric]\ntitle = 't'\n", [XYZ], tmp_path / "out")
    honest = _case(scores["honest"], XYZ)
    assert (honest["verdict"], honest["points"], honest["max_points"]) == ("fail", 0, 1)
    assert (honest["judged_as"], honest["judged_by"]) == ("strict", "the case file")
    for name, key in (("asks", "judged_as"), ("informative", "informative")):
        s = scores[name]
        assert f"submission.toml: capabilities.{key}: decided by the rubric, not the " \
               "submission" in s["error"], s["error"]
        assert [c["verdict"] for c in s["cases"]] == ["error"] and s["score"] == 0
        assert "decided by the rubric, not the submission" in \
            (tmp_path / "out" / name / "score.html").read_text()
    for name in ("coarse", "unsnapped"):
        assert "submission.toml: capabilities.subpixel_bits: the rubric allows 8" in \
            scores[name]["error"], scores[name]["error"]
        assert scores[name]["score"] == 0
    iso = sandbox.isolation()
    assert scores["honest"]["judging"] == {
        "subpixel_bits": 8, "tie_rule": "left-bottom",
        "claimed": {"subpixel_bits": None, "tie_rule": None, "features": None},
        "isolation": f"{iso.kind} ({iso.description})"}
    sheet = (tmp_path / "out" / "honest" / "score.html").read_text()
    assert "8 subpixel bits, tie rule left-bottom" in sheet
    assert "no subpixel_bits; no tie_rule; every feature" in sheet

    # the rubric may judge the same image perceptually, and allow unsnapped renderers
    # (graded in this process: the rubric decides there as in the worker processes above)
    scores = _grade_cli(subs, f'[[cases]]\nmatch = "{XYZ}"\njudged_as = "perceptual"\n'
                              '[precision]\nsubpixel_bits = [8, "float"]\n',
                        [XYZ], tmp_path / "out2", jobs=1)
    for name in ("honest", "unsnapped"):
        c = _case(scores[name], XYZ)
        assert (c["verdict"], c["points"]) == ("pass", 1), (name, c)
        assert (c["judged_as"], c["judged_by"]) == ("perceptual", "cases[0].judged_as")
    assert scores["unsnapped"]["judging"]["subpixel_bits"] == "float"
    assert "coarse" in scores and scores["coarse"]["score"] == 0
    sheet = (tmp_path / "out2" / "unsnapped" / "score.html").read_text()
    assert "the rubric (cases[0].judged_as)" in sheet
    assert "unsnapped floating point" in sheet and "subpixel_bits = &#39;float&#39;" in sheet


def test_the_rubrics_stage_profile_is_applied(renderer_dir: Path, tmp_path: Path) -> None:
    subs = renderer_dir / "subs"
    _image_submission(subs / "slight", {XYZ: _off(_reference_rgb(XYZ), SLIGHTLY)})
    strict = _case(_grade_cli(subs, "", [XYZ], tmp_path / "strict", jobs=1)["slight"], XYZ)
    # value.outside allows 0 pixels in both tiers, a warn band of no width: t = 1, so the
    # credit is the warn floor, 0.5
    assert (strict["verdict"], strict["points"]) == ("warn", 0.5)
    weak = _case(_grade_cli(subs, '[stages.color]\njudged_as = "weak"\n', [XYZ],
                            tmp_path / "weak", jobs=1)["slight"], XYZ)
    assert (weak["verdict"], weak["points"]) == ("pass", 1)
    assert (weak["judged_as"], weak["judged_by"]) == ("weak", "stages.color.judged_as")
    run = json.loads((tmp_path / "weak" / "slight" / "report" / "results.json").read_text())
    assert {c["policy"] for c in run["results"][0]["checks"]} == {"weak"}
    gs = json.loads((tmp_path / "weak" / "slight" / "results.json").read_text())
    assert "judged as weak (set by the rubric (stages.color.judged_as))" in \
        gs["tests"][0]["output"]


def test_cases_a_command_submission_declines_earn_nothing_under_exclude(
        renderer_dir: Path, tmp_path: Path) -> None:
    exact = {XYZ: _reference_rgb(XYZ)}
    subs = renderer_dir / "subs"
    # no image for HALF_GREY (nor DEPTH): its program answers not-supported (exit 77)
    _image_submission(subs / "declines", exact)
    # claims no sRGB encoding, so HALF_GREY is not supported by its claims
    _image_submission(subs / "unclaimed", exact, '[capabilities]\nfeatures = '
                      '["clip-space-input", "float-output", "unlit", "depth-test", '
                      '"xyz-colors"]\n')
    scores = _grade_cli(subs, '[rubric]\nnot_supported = "exclude"\n',
                        [XYZ, HALF_GREY, DEPTH], tmp_path / "out", jobs=1)
    for name in ("declines", "unclaimed"):
        s = scores[name]
        assert _case(s, XYZ)["verdict"] == "pass"
        # a colour-and-depth case runs without its depth check (protocol 1): the program
        # that answers not-supported declines it, like HALF_GREY
        for case_id in (HALF_GREY, DEPTH):
            c = _case(s, case_id)
            assert c["verdict"] == "not-supported"
            assert (c["points"], c["max_points"], c["excluded"]) == (0, 1, False), case_id
            assert "declined" in c["credit"]
        assert (s["score"], s["max_score"]) == (1, 3), name


def test_a_case_that_checks_depth_alone_is_beyond_protocol_1_only() -> None:
    """Declined or beyond the protocol: a not-supported case that checks depth alone cannot
    reach a protocol-1 program (it returns colour only), so it is not the submission's
    choice; under protocol 2 it is."""
    import tomllib

    from renderconf.grading.submission import Submission, declined_cases
    from renderconf.model.case import parse_case
    from renderconf.running.results import Result

    (_, text), = _case_files([DEPTH])
    data = tomllib.loads(text)
    data["case"]["id"], data["case"]["checks"] = "interp.depth.only", ["depth"]
    cases = [parse_case(data), *_cases([DEPTH])]
    results = {c.id: Result(case_id=c.id, target="t", stage=c.stage, title="",
                            verdict="not-supported", reason="declined") for c in cases}
    for protocol, declined in ((1, {DEPTH}), (2, {DEPTH, "interp.depth.only"})):
        sub = Submission(name="s", folder=Path("."), kind="command",
                         options={"protocol": protocol})
        assert declined_cases(sub, cases, results) == declined, protocol


def test_submission_files_are_strict(tmp_path: Path) -> None:
    for text, expected in [
        ('command = "x"\n[limits]\nwall_s = "5"\n', "limits.wall_s"),
        ('command = "x"\n[limits]\nwall_s = nan\n', "limits.wall_s: expected a finite number"),
        ('command = "x"\n[limits]\nmemory_mb = true\n', "limits.memory_mb"),
        ('command = "x"\n[capabilities]\nsubpixel_bits = inf\n',
         "capabilities.subpixel_bits: expected a finite number"),
        ('command = "x"\n[capabilities]\nsubpixel_bits = "8"\n', "capabilities.subpixel_bits"),
        ('command = "x"\n[capabilities]\njudged_as = "weak"\n',
         "capabilities.judged_as: decided by the rubric, not the submission"),
        ('shaders = ["a.vert", "a.frag"]\n[capabilities]\ninformative = false\n',
         "capabilities.informative: decided by the rubric, not the submission"),
    ]:
        folder = tmp_path / f"s{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / "submission.toml").write_text(text)
        sub = grading.load_submission(folder)
        assert sub.kind == "" and f"submission.toml: {expected}" in sub.error, (text, sub.error)


@pytest.mark.parametrize(("text", "expected"), [
    ('[[cases]]\nmatch = "shade.*"\npoints = "5"\n', "cases[0].points: expected a number ≥ 0"),
    ('[[cases]]\nmatch = "shade.*"\npoints = true\n', "cases[0].points: expected a number ≥ 0"),
    ('[[cases]]\nmatch = "shade.*"\npoints = nan\n', "cases[0].points: expected a finite number"),
    ("[rubric]\nwarn_floor = inf\n", "rubric.warn_floor: expected a finite number"),
    ('[stages]\nshading = {total = "30"}\n', "stages.shading.total: expected a number ≥ 0"),
    ("[stages]\nshading = -inf\n", "stages.shading: expected a finite number"),
    ('[limits]\nwall_s = "5"\n', "limits.wall_s"),
    ("[limits]\nwall_s = nan\n", "limits.wall_s: expected a finite number"),
    ('[rubric]\njudged_as = "lenient"\n', "rubric.judged_as: expected a profile"),
    ("[stages.shading]\njudged_as = 1\n", "stages.shading.judged_as: expected a profile"),
    ('[[cases]]\nmatch = "shade.*"\njudged_as = "statistical"\n',
     "cases[0].judged_as: expected a profile"),
    ("[precision]\nsubpixel_bits = true\n", "precision.subpixel_bits: expected"),
    ('[precision]\ntie_rule = ["left-bottom", "top"]\n', "precision.tie_rule: expected"),
])
def test_bad_rubric_values_exit_2(tmp_path: Path, text: str, expected: str) -> None:
    (tmp_path / "subs" / "a").mkdir(parents=True)
    rubric = tmp_path / "rubric.toml"
    rubric.write_text(text)
    res = CliRunner().invoke(grade_command, [str(tmp_path / "subs"), "--rubric", str(rubric),
                                             "-o", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert f"{rubric}: {expected}" in res.output
    assert "Traceback" not in res.output


def test_rubric_profiles_stage_then_cases_in_order() -> None:
    rubric = grading.parse_rubric({
        "rubric": {"judged_as": "weak"},
        "stages": {"shading": {"judged_as": "perceptual"}},
        "cases": [{"match": "shade.phong.*", "judged_as": "strict"},
                  {"match": "shade.phong.multiple_lights", "points": 3}]}, "r")
    by_id = {c.id: c for c in _cases([*PHONG, LAMBERT, UNLIT])}
    assert rubric.profile(by_id[UNLIT]) == ("weak", "rubric.judged_as")
    assert rubric.profile(by_id[LAMBERT]) == ("perceptual", "stages.shading.judged_as")
    # the entry with points only leaves the profile alone, and an entry with only a
    # profile leaves the points alone
    assert rubric.profile(by_id["shade.phong.multiple_lights"]) == \
        ("strict", "cases[0].judged_as")
    points = rubric.points(list(by_id.values()))
    assert points["shade.phong.multiple_lights"] == 3 and points[LAMBERT] == 1
    assert rubric.judged(by_id[LAMBERT]).tolerance.profile == "perceptual"
    assert grading.Rubric().profile(by_id[LAMBERT]) == ("strict", "the case file")


def test_the_report_shows_a_renderer_files_judged_as(renderer_dir: Path,
                                                     tmp_path: Path) -> None:
    from conftest import SYSTEM_PYTHON

    _write_pfm(renderer_dir / f"{XYZ}.pfm", _off(_reference_rgb(XYZ), NOTICEABLY))
    (renderer_dir / "render.py").write_text(SEND_IMAGE)
    config = renderer_dir / "renderers.toml"
    config.write_text(f'[renderers.mine]\ncommand = "{SYSTEM_PYTHON} render.py {{job}}"\n'
                      '[renderers.mine.capabilities]\njudged_as = "perceptual"\n')
    out = tmp_path / "report"
    res = CliRunner().invoke(cli, ["run", XYZ, "--config", str(config), "--targets",
                                   "mine,reference", "-o", str(out)])
    # strictly a fail; the renderer file asks for the perceptual profile, and gets it
    assert res.exit_code == 0, res.output + repr(res.exception)
    run = json.loads((out / "results.json").read_text())
    assert {r["target"]: r["verdict"] for r in run["results"]} == {"mine": "pass",
                                                                   "reference": "pass"}
    assert run["run"]["targets"]["mine"]["judged_as"] == "perceptual"
    assert "judged_as" not in run["run"]["targets"]["reference"]
    said = "judged as perceptual (set by the renderer file)"
    assert said in (out / "index.html").read_text()
    page = (out / "cases" / f"{XYZ}.html").read_text()
    assert page.count(said) == 1  # in the section of mine, not of the reference
    assert page.index(said) > page.index('id="t-mine"')


# --------------------------------------------------------------------------------------
# Likely causes (the run's findings) in the score files
# --------------------------------------------------------------------------------------

CORNER = {"target": "submission", "mistake": "pixel-corner-sampling",
          "title": "Samples each pixel at its corner, not its centre",
          "explanation": "Edges are half a pixel off.",
          "fix": "Test coverage at (x + 0.5, y + 0.5)",
          "reads": "Course: Standard Graphics Pipeline — Rasterization",
          "explains": ["c.one", "c.two", "c.hidden"], "contradicts": ["c.ok"],
          "confidence": 0.9, "rank": 1, "kind": "catalogue", "parts": []}
EVIL = {**CORNER, "mistake": "evil", "title": "=HYPERLINK(\"x\") <script>alert(1)</script>",
        "explains": ["c.two"], "contradicts": [], "confidence": 0.2, "rank": 2}
DIAGNOSIS = {"mistake": "pixel-corner-sampling", "title": CORNER["title"],
             "fix": CORNER["fix"], "reads": CORNER["reads"], "kind": "catalogue",
             "score": 0.9, "verdict": "pass"}


def _scored_with_causes() -> grading.SubmissionScore:
    """c.one fails (0 of 4), c.two warns (1.5 of 2), c.ok passes, c.hidden fails hidden;
    the corner finding explains c.one, c.two and the hidden case: it costs 4 + 0.5."""
    cases = [grading.CaseScore("c.one", "One", "rasterization", "fail", 0.0, 4.0,
                               likely_cause=DIAGNOSIS),
             grading.CaseScore("c.two", "Two", "rasterization", "warn", 1.5, 2.0,
                               likely_cause=DIAGNOSIS),
             grading.CaseScore("c.ok", "Ok", "rasterization", "pass", 1.0, 1.0),
             grading.CaseScore("c.hidden", "Hidden", "rasterization", "fail", 0.0, 3.0,
                               hidden=True, likely_cause=DIAGNOSIS)]
    findings = scoring.likely_causes([EVIL, CORNER, {"target": "other", **{
        k: v for k, v in CORNER.items() if k != "target"}}, "junk"], "submission", cases)
    return grading.SubmissionScore("alice", "command", 2.5, 10.0, cases, findings=findings)


def test_each_likely_cause_costs_the_points_lost_on_the_cases_it_explains() -> None:
    score = _scored_with_causes()
    assert [f["mistake"] for f in score.findings] == ["pixel-corner-sampling", "evil"]
    corner, evil = score.findings
    assert corner["points"] == 4.5 and evil["points"] == 0.5  # (4 − 0) + (2 − 1.5); 0.5
    assert corner["explains"] == ["c.one", "c.two"]  # the hidden case is not named
    assert corner["contradicts"] == ["c.ok"] and "target" not in corner
    data = score.to_json()
    assert data["findings"] == score.findings
    one, hidden = _case(data, "c.one"), _case(data, "c.hidden")
    assert one["likely_cause"]["title"] == CORNER["title"]
    assert "likely_cause" not in hidden


def test_the_score_sheet_has_a_likely_causes_section_and_says_each_cases_cause() -> None:
    score = _scored_with_causes()
    html = grading.score_sheet(score, grading.Rubric())
    section = html[html.index('id="likely-causes"'):html.index("<h2>Stages</h2>")]
    assert CORNER["title"] in section and "\u22124.5 points" in section
    assert "Edges are half a pixel off." in section and "high (90%)" in section
    assert "c.one, c.two" in section and "c.hidden" not in section
    assert "But 1 case you pass would fail with this mistake: c.ok." in section
    assert "<script" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in section
    rows = html[html.index('id="stage-rasterization"'):]
    assert rows.count(f"Likely cause: <b>{CORNER['title']}</b>") == 2  # not the hidden one
    # without findings the sheet is as it was
    plain = grading.score_sheet(grading.SubmissionScore("bob", "command", 1, 1, []),
                                grading.Rubric())
    assert "likely-causes" not in plain and "Likely cause" not in plain


def test_the_gradebook_and_gradescope_carry_the_likely_causes(tmp_path: Path) -> None:
    score = _scored_with_causes()
    path = tmp_path / "gradebook.csv"
    grading.write_gradebook([score, grading.SubmissionScore("bob", "command", 1, 1, [])],
                            path)
    with open(path, newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    assert rows["alice"]["likely causes"] == (
        f"{CORNER['title']} (\u22124.5); {EVIL['title']} (\u22120.5)")
    assert rows["bob"]["likely causes"] == ""
    first = grading.SubmissionScore("eve", "command", 0, 1, [], findings=[
        {**score.findings[1], "points": 1.0}])
    header, cells = exports.gradebook_rows([first])
    cell = cells[0][header.index("likely causes")]
    assert exports.gradebook_cell(cell).startswith("'=HYPERLINK")  # no formula
    gs = grading.gradescope(score, grading.Rubric())
    assert gs["extra_data"]["findings"] == score.findings
    assert "1. Samples each pixel at its corner, not its centre (\u22124.5 points; explains " \
           "2 cases)" in gs["output"]
    one = next(t for t in gs["tests"] if t["name"].startswith("c.one"))
    assert f"likely cause: {CORNER['title']}" in one["output"]
    assert f"what to change: {CORNER['fix']}" in one["output"]
    hidden = next(t for t in gs["tests"] if "c.hidden" in t["name"])
    assert "likely cause" not in hidden["output"]


def test_grading_reads_the_findings_of_the_submissions_run(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """grade_submission takes the findings from its run's results.json (one written
    before diagnosis has none)."""
    case = _cases([LAMBERT])[0]

    def fake_run(sub: Any, cases: Any, folder: Path, *args: Any) -> dict[str, Result]:
        if not cases:
            return {}
        r = Result(LAMBERT, "submission", "shading", "x", "fail", reason="value",
                   diagnosis=DIAGNOSIS)
        Run({}, [r], [{**CORNER, "explains": [LAMBERT]}]).save(folder / "results.json")
        return {LAMBERT: r}

    folder = tmp_path / "alice"
    folder.mkdir()
    (folder / "report").mkdir()
    monkeypatch.setattr(grade, "_run_cases", fake_run)
    sub = grading.Submission("alice", folder, kind="shaders", target="submission")
    score = grade.grade_submission(sub, [case], [], grading.Rubric(),
                                   grading.GradeOptions(out=tmp_path / "out"))
    assert [(f["mistake"], f["points"]) for f in score.findings] == [
        ("pixel-corner-sampling", 1.0)]
    saved = json.loads((tmp_path / "out" / "alice" / "score.json").read_text())
    assert saved["findings"][0]["title"] == CORNER["title"]
    assert saved["cases"][0]["likely_cause"]["fix"] == CORNER["fix"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"schema": "renderconf.results/1", "run": {}, "results": []}))
    assert grade.run_findings(old) == [] and grade.run_findings(tmp_path / "none") == []


# --------------------------------------------------------------------------------------
# What a teaching assistant reads: the summary, the gradebook's columns, rounding, and
# why the maximum is what it is
# --------------------------------------------------------------------------------------

class _Summary(HTMLParser):
    """The score sheet's ``#summary`` section: for each ``data-case`` element in it, its
    class, its whole text (``all``) and the text of each classed element inside it
    (``reason``, ``why``, …), whitespace collapsed."""

    def __init__(self) -> None:
        super().__init__()
        self.inside = False
        self.stack: list[tuple[str, int]] = []  # (class, where its text starts)
        self.cases: dict[str, dict[str, str]] = {}
        self.case = ""
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if a.get("id") == "summary":
            self.inside = True
        elif self.inside:
            if "data-case" in a:
                self.case, self.text = a["data-case"] or "", []
                self.cases[self.case] = {"class": a.get("class") or ""}
            self.stack.append((a.get("class") or "", len(self.text)))

    def handle_endtag(self, tag: str) -> None:
        if not self.stack:
            self.inside = self.inside and tag != "section"
            return
        cls, begin = self.stack.pop()
        if self.case and cls:
            self.cases[self.case][cls] = " ".join("".join(self.text[begin:]).split())
        if tag == "li" and self.case:
            self.cases[self.case]["all"] = " ".join("".join(self.text).split())
            self.case = ""

    def handle_data(self, data: str) -> None:
        if self.case:
            self.text.append(data)


def _summary(path: Path) -> dict[str, dict[str, str]]:
    parser = _Summary()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser.cases


def _why(case_id: str) -> str:
    """A library case's ``why``, read from its TOML file (not through the case model),
    whitespace collapsed as a browser shows it."""
    source = next(e.source for e in find_entries([case_id]))
    return " ".join(tomllib.loads(Path(source).read_text())["case"]["why"].split())


def _run_results(folder: Path) -> dict[str, dict[str, Any]]:
    """The submission's own run (report/results.json), by case id."""
    document = json.loads((folder / "report" / "results.json").read_text())
    return {r["case_id"]: r for r in document["results"]}


@pytest.mark.gl
def test_the_score_sheet_summary_lists_exactly_the_failing_cases_with_their_why(
        graded: dict[str, Any]) -> None:
    folder = graded["out"] / "nospec"
    run = _run_results(folder)
    failing = sorted(k for k, r in run.items() if r["verdict"] in ("fail", "error"))
    assert failing == sorted(PHONG)  # what the run itself says failed
    summary = _summary(folder / "score.html")
    lost = {k: v for k, v in summary.items() if v["class"] == "lost"}
    assert sorted(lost) == sorted([*PHONG, HIDDEN_ID])
    for case_id in PHONG:
        entry = lost[case_id]
        assert entry["why"] == f"What it tests: {_why(case_id)}"
        assert entry["reason"] == " ".join(run[case_id]["failures"][0].split())
        worth = 5 if case_id == "shade.phong.multiple_lights" else 2  # the rubric above
        assert f"fail, 0 of {worth} points." in " ".join(entry["all"].split())
    # the hidden case: named, never explained
    assert "why" not in lost[HIDDEN_ID] and "reason" not in lost[HIDDEN_ID]
    assert "A hidden case: no details." in lost[HIDDEN_ID]["all"]
    assert SECRET not in (folder / "score.html").read_text()
    # a submission that lost nothing says so; its summary names only the excluded case
    good = _summary(graded["out"] / "good" / "score.html")
    assert list(good) == [UNLIT] and good[UNLIT]["class"] == ""
    assert 'id="nothing-failed"' in (graded["out"] / "good" / "score.html").read_text()


@pytest.mark.gl
def test_the_maximum_is_explained_by_the_excluded_cases(graded: dict[str, Any]) -> None:
    # by hand: shading 3 × 2 + 5 (phong) + 2 (lambert) + 2 (hidden) = 15; the unlit
    # case's file sets no [grading] points, so 1: 16 with nothing excluded
    assert "points" not in tomllib.loads(Path(next(
        e.source for e in find_entries([UNLIT]))).read_text()).get("grading", {})
    folder = graded["out"] / "good"
    html = (folder / "score.html").read_text()
    sentence = html[html.index('<p id="maximum">'):]
    assert sentence.startswith('<p id="maximum">Maximum 15 of 16: 1 case excluded (not '
                               "supported by what the submission could render")
    reason = _run_results(folder)[UNLIT]["reason"]
    assert _run_results(folder)[UNLIT]["verdict"] == "not-supported" and reason
    assert _summary(folder / "score.html")[UNLIT]["all"].split() == (
        f"{UNLIT} ({_cases([UNLIT])[0].case.title}): {reason}").split()
    score = graded["scores"]["good"]
    assert (score["max_score"], score["rubric_max_score"], score["excluded"]) == \
        (15, 16, [UNLIT])
    assert score["maximum"].startswith("maximum 15 of 16: 1 case excluded (")
    assert score["maximum"].endswith(f"): {UNLIT}")
    assert graded["scores"]["empty"]["maximum"] == "maximum 16 (no case excluded)"


@pytest.mark.gl
def test_the_gradebook_names_the_failing_cases_per_stage_and_the_maximum(
        graded: dict[str, Any]) -> None:
    with open(graded["out"] / "gradebook.csv", newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    nospec, good = rows["nospec"], rows["good"]
    # the visible failures as the run says them, then the hidden case (graded apart)
    run = _run_results(graded["out"] / "nospec")
    visible = [k for k in SELECTION if run[k]["verdict"] == "fail"]
    assert nospec["failing cases"].split() == [*sorted(visible), HIDDEN_ID]
    assert nospec["shading failing"] == nospec["failing cases"]
    assert nospec["rasterization failing"] == ""
    assert (nospec["shading"], nospec["shading max"]) == ("2", "15")
    assert (nospec["max_score"], nospec["rubric max"]) == ("15", "16")
    assert nospec["maximum"] == graded["scores"]["nospec"]["maximum"]
    assert nospec["maximum"].startswith("maximum 15 of 16: 1 case excluded (")
    assert good["failing cases"] == "" and good["shading failing"] == ""
    # nothing excluded without a result: every case of an empty folder is an error
    assert rows["empty"]["maximum"] == "maximum 16 (no case excluded)"
    assert rows["empty"]["rasterization failing"] == UNLIT


@pytest.mark.gl
def test_the_summary_is_visible_at_the_top_of_the_sheet_in_a_browser(
        graded: dict[str, Any], context: Any) -> None:  # noqa: F811
    o = _open(context, graded["out"] / "nospec" / "score.html")
    summary = o.page.locator("#summary")
    assert summary.is_visible()
    box = summary.bounding_box()
    assert box is not None and box["y"] < 1000  # in the first screenful
    # before the detail: the Judging section and the stage tables come after it
    assert box["y"] < o.page.locator("#judging").bounding_box()["y"]
    lost = o.page.locator("#summary li.lost")
    assert lost.count() == len(PHONG) + 1
    assert all(lost.nth(i).is_visible() for i in range(lost.count()))
    first = o.page.locator(f'#summary li.lost[data-case="{PHONG[0]}"] .why')
    assert first.is_visible() and first.inner_text().startswith("What it tests: ")
    assert o.problems == [] and o.dialogs == []
    o.page.close()


def test_round_to_is_validated_like_the_other_keys() -> None:
    for text, got in (("0", "0"), ("'0.5'", "'0.5'"), ("1e-9", "1e-09"), ("true", "True")):
        problems = dict(_problems(f"[rubric]\nround_to = {text}"))
        assert problems == {"rubric.round_to": "expected a step > 0 such as 1, 0.5 or 0.01 "
                                               f"(at least 1e-06), got {got}"}
    assert grading.parse_rubric({"rubric": {"round_to": 0.5}}).step == 0.5
    assert grading.Rubric().step == 0.01  # two decimals unless the rubric says


def test_shares_of_a_total_add_up_after_rounding() -> None:
    # 30 points over 7 equal cases at 0.01: 30/7 = 4.2857…, so 428 hundredths each (2996)
    # and 4 hundredths left over, one each to the first four (equal remainders)
    assert grading.rubric.apportion([30 / 7] * 7) == [4.29] * 4 + [4.28] * 3
    # at 0.5: 10/3 = 6.67 halves each: 6 + 6 + 6 = 18 of 20, the first two get one more
    assert grading.rubric.apportion([10 / 3] * 3, 0.5) == [3.5, 3.5, 3.0]
    assert grading.rubric.apportion([]) == []  # a total none of whose cases is graded
    assert grading.round_points(10.1842, 0.5) == 10.0
    assert grading.round_points(10.25, 0.5) == 10.5  # halves away from zero
    assert grading.round_points(0.1 + 0.2, 0.1) == 0.3  # no binary residue
    assert grading.points_text(15.0) == "15" and grading.points_text(7.5) == "7.5"


def test_a_stage_total_without_graded_cases_gives_no_points_and_no_crash() -> None:
    """``grade --cases`` may leave a stage with a ``total`` none of its cases: the other
    cases keep their points, and a submission scored 0 (the grader's own failure) is
    scored too."""
    rubric = grading.parse_rubric({"stages": {"shading": {"total": 30}}}, "r.toml")
    cases = [c for c in _cases([UNLIT, LAMBERT]) if c.stage != "shading"]
    assert cases
    assert rubric.max_points(cases) == {c.id: 1.0 for c in cases}
    results = {c.id: Result(c.id, "t", c.stage, c.case.title, "error", reason="r")
               for c in cases}
    parts = grading.score_results(rubric, cases, results)
    assert [(s.points, s.max_points) for s in parts] == [(0.0, 1.0)] * len(cases)


def _numbers(data: Any, keys: set[str]) -> list[float]:
    """Every number under one of ``keys`` anywhere in a JSON document."""
    out: list[float] = []
    todo = [data]
    while todo:
        value = todo.pop()
        if isinstance(value, dict):
            out += [v for k, v in value.items() if k in keys and isinstance(v, (int, float))
                    and not isinstance(v, bool)]
            todo += list(value.values())
        elif isinstance(value, list):
            todo += value
    return out


def test_a_rubric_with_round_to_half_writes_only_halves(tmp_path: Path) -> None:
    """Three shading cases share a total of 10 and a rasterization case is worth 1, at
    ``round_to = 0.5``. By hand: the shares are 10/3 each, apportioned 3.5, 3.5, 3 (they
    add up to 10); the pass earns 3.5; the warn one missed must pixel of 4 allowed
    (t = 0.25, credit 1 − 0.5 · 0.25 = 0.875) earns 0.875 × 3.5 = 3.0625 → 3; the fail 0;
    the rasterization warn 0.875 × 1 → 1. Total 3.5 + 3 + 0 + 1 = 7.5 of 10 + 1 = 11."""
    rubric = grading.parse_rubric({"rubric": {"round_to": 0.5},
                                   "stages": {"shading": {"total": 10}}}, "r.toml")
    ids = [LAMBERT, PHONG[0], PHONG[1], UNLIT]
    cases = _cases(ids)
    missed = [Check("coverage.missed_must", 1, 0, False, "strict", ""),
              Check("coverage.missed_must", 1, 4, True, "weak", "")]
    verdicts = {LAMBERT: "pass", PHONG[0]: "warn", PHONG[1]: "fail", UNLIT: "warn"}
    results = {c.id: Result(c.id, "t", c.stage, c.case.title, verdicts[c.id],
                            reason="r", checks=missed if verdicts[c.id] == "warn" else [])
               for c in cases}
    parts = grading.score_results(rubric, cases, results)
    score = grading.submission_score(rubric, cases, parts, "ann", "command")
    by_id = {s.case_id: (s.points, s.max_points) for s in parts}
    shares = dict(zip([c.id for c in cases if c.stage == "shading"], [3.5, 3.5, 3.0],
                      strict=True))
    assert by_id[LAMBERT] == (3.5, shares[LAMBERT]) and by_id[UNLIT] == (1.0, 1.0)
    assert by_id[PHONG[0]] == (3.0, shares[PHONG[0]]) and by_id[PHONG[1]][0] == 0
    assert (score.score, score.max_score) == (7.5, 11.0)
    exports.write_submission_outputs(score, tmp_path / "ann", rubric)
    grading.write_gradebook([score], tmp_path / "gradebook.csv")
    values = _numbers(json.loads((tmp_path / "ann" / "score.json").read_text()),
                      {"points", "max_points", "score", "max_score", "rubric_max_score"})
    values += _numbers(json.loads((tmp_path / "ann" / "results.json").read_text()),
                       {"score", "max_score"})
    with open(tmp_path / "gradebook.csv", newline="") as f:
        row = next(csv.DictReader(f))
    values += [float(row[k]) for k in ("score", "max_score", "rubric max", "shading",
                                       "shading max", "rasterization", "rasterization max")]
    html = (tmp_path / "ann" / "score.html").read_text()
    cells = re.findall(r'<td class="n">([0-9.]+) / ([0-9.]+)', html)
    values += [float(x) for pair in cells for x in pair]
    values += [float(x) for x in re.findall(r"([0-9.]+) of [0-9.]+ points", html)]
    assert len(cells) == 4 and len(values) > 40
    assert all(v * 2 == int(v * 2) for v in values), sorted(set(values))
    # the totals are the sums of the parts the sheet shows
    assert (row["score"], row["shading"], row["rasterization"]) == ("7.5", "6.5", "1")
    assert "multiples of 0.5; each total is the sum" in html
