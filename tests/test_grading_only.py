"""``renderconf grade --only NAME``: one submission regraded and merged into the class's
outputs, the others' rows as they were (docs/grading.md, "Regrading one submission")."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner, Result
from test_grading import HALF_GREY, XYZ, _image_submission, _off, _reference_rgb

from renderconf.grade_cli import grade_command

#: the module's tests on one xdist worker: its module-scoped ``regraded`` (a run of
#: its own) is made once, not once per worker that draws one of them
pytestmark = pytest.mark.xdist_group("grading-only")

RUBRIC = '[rubric]\ntitle = "t"\n[stages]\ncolor = 2\n'
#: Off by 0.05 in every channel: far outside every profile's interval (the strict one is
#: 2^-12 arithmetic, the weak 2^-8; test_grading.py's premise test shows 0.006 fails).
WRONG = 0.05


def _grade(subs: Path, out: Path, *extra: str) -> Result:
    rubric = out.parent / "rubric.toml"
    rubric.write_text(RUBRIC)
    return CliRunner().invoke(grade_command, [
        str(subs), "--rubric", str(rubric), "--cases", f"{XYZ},{HALF_GREY}", "-o", str(out),
        "--jobs", "2", *extra])


def _rows(out: Path) -> dict[str, bytes]:
    """The gradebook's lines as bytes, by submission name ("" for the header)."""
    lines = (out / "gradebook.csv").read_bytes().splitlines(keepends=True)
    return {"": lines[0], **{line.split(b",", 1)[0].decode(): line for line in lines[1:]}}


@pytest.fixture(scope="module")
def regraded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Three submissions that send the reference's own images, graded; then ``b`` sends
    a wrong image of one case and is regraded alone."""
    base = tmp_path_factory.mktemp("only")
    subs, out = base / "subs", base / "out"
    images = {c: _reference_rgb(c) for c in (XYZ, HALF_GREY)}
    for name in ("a", "b", "c"):
        _image_submission(subs / name, images)
    first = _grade(subs, out)
    assert first.exit_code == 0, first.output + repr(first.exception)
    before = _rows(out)
    kept = {n: (out / n / "report" / "results.json").stat().st_mtime_ns for n in "ac"}
    _image_submission(subs / "b2", {XYZ: _off(images[XYZ], WRONG),
                                    HALF_GREY: images[HALF_GREY]})
    (subs / "b" / f"{XYZ}.pfm").write_bytes((subs / "b2" / f"{XYZ}.pfm").read_bytes())
    shutil.rmtree(subs / "b2")
    again = _grade(subs, out, "--only", "b")
    return {"out": out, "subs": subs, "before": before, "after": _rows(out), "kept": kept,
            "result": again}


def test_the_regraded_submission_has_its_new_score(regraded: dict) -> None:
    res = regraded["result"]
    assert res.exit_code == 0, res.output + repr(res.exception)
    score = json.loads((regraded["out"] / "b" / "score.json").read_text())
    verdicts = {c["case_id"]: c["verdict"] for c in score["cases"]}
    assert verdicts == {XYZ: "fail", HALF_GREY: "pass"}
    assert (score["score"], score["max_score"]) == (2, 4)  # 2 points a case
    row = next(csv.reader([regraded["after"]["b"].decode()]))
    old = next(csv.reader([regraded["before"]["b"].decode()]))
    assert (row[0], row[2], row[3]) == ("b", "2", "4") and (old[2], old[3]) == ("4", "4")
    assert XYZ in row and XYZ not in old  # its failing cases


def test_the_others_rows_and_files_are_as_they_were(regraded: dict) -> None:
    before, after = regraded["before"], regraded["after"]
    assert after[""] == before[""]
    for name in ("a", "c"):
        assert after[name] == before[name]  # byte for byte
        mtime = (regraded["out"] / name / "report" / "results.json").stat().st_mtime_ns
        assert mtime == regraded["kept"][name]  # not regraded
    # the order a full grading writes them
    assert list(after) == ["", "a", "b", "c"]


def test_only_the_regraded_one_is_summarised(regraded: dict) -> None:
    output = regraded["result"].output
    assert "1 submission graded" in output


def test_the_references_are_kept_in_the_output_folder(regraded: dict) -> None:
    """By default in OUT/_cache/reference: a frame per case and profile the judge reads
    (strict, weak, perceptual, …), none left half-written."""
    store = regraded["out"] / "_cache" / "reference"
    assert len(list(store.rglob("*.npz"))) >= 2
    assert not list(store.rglob("*.tmp"))


def test_an_unknown_name_is_a_usage_error_naming_the_known_ones(regraded: dict) -> None:
    res = _grade(regraded["subs"], regraded["out"], "--only", "zed")
    assert res.exit_code == 2, res.output
    assert "--only zed: no such submission" in res.output
    assert "a, b, c" in res.output
    assert "Traceback" not in res.output


def test_a_submission_never_graded_cannot_be_kept(tmp_path: Path, regraded: dict) -> None:
    """--only in a fresh output folder: the others have no score.json to keep."""
    res = _grade(regraded["subs"], tmp_path / "fresh", "--only", "a")
    assert res.exit_code == 2, res.output
    assert "no score to keep" in res.output and "score.json" in res.output


def test_the_two_cache_options_together_are_a_usage_error(tmp_path: Path,
                                                          regraded: dict) -> None:
    res = _grade(regraded["subs"], tmp_path / "o", "--reference-cache", str(tmp_path / "c"),
                 "--no-reference-cache")
    assert res.exit_code == 2, res.output
    assert "--reference-cache and --no-reference-cache" in res.output
    assert not (tmp_path / "c").exists() and not (tmp_path / "o").exists()


def test_no_reference_cache_writes_none(tmp_path: Path, regraded: dict) -> None:
    res = _grade(regraded["subs"], tmp_path / "o", "--no-reference-cache", "--jobs", "1")
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert (tmp_path / "o" / "gradebook.csv").is_file()
    assert not (tmp_path / "o" / "_cache").exists()


@pytest.mark.parametrize("kind", ["bwrap", "unshare", "none"])
def test_the_store_is_used_only_where_bubblewrap_hides_it(monkeypatch: pytest.MonkeyPatch,
                                                           tmp_path: Path, kind: str) -> None:
    """Under a box weaker than bubblewrap a program can read the files of the grader's
    user: the store would show it the expected frames and take frames it planted, so
    grading keeps the references in memory instead."""
    from renderconf.grading import grade as grade_module
    from renderconf.running import sandbox

    weak = sandbox.Isolation(kind, "as probed", False, "rlimit", "rlimit")
    monkeypatch.setattr(sandbox, "isolation", lambda: weak)
    options = grade_module.GradeOptions(out=tmp_path, reference_cache=tmp_path / "store")
    kept = grade_module._store_if_hidden(options).reference_cache
    assert kept == (tmp_path / "store" if kind == "bwrap" else None)


@pytest.mark.parametrize("where", ["cache-in-submission", "cache-holds-submissions",
                                   "out-in-submissions", "cache-is-out",
                                   "cache-in-a-report-folder"])
def test_folders_among_the_submissions_are_refused_before_any_is_made(
        tmp_path: Path, where: str) -> None:
    """A reference cache inside a student's folder would give its program the frames it
    is judged against; one holding the submissions, or an output folder among them,
    would have its folders graded as submissions. Each is exit 2, naming the option,
    with nothing made."""
    subs = tmp_path / "subs"
    _image_submission(subs / "a", {c: _reference_rgb(c) for c in (XYZ, HALF_GREY)})
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    if where == "cache-in-submission":
        res = _grade(subs, tmp_path / "o", "--reference-cache", str(subs / "a" / "cache"))
        option = "--reference-cache"
    elif where == "cache-holds-submissions":
        res = _grade(subs, tmp_path / "o", "--reference-cache", str(tmp_path))
        option = "--reference-cache"
    elif where == "cache-is-out":
        res = _grade(subs, tmp_path / "o", "--reference-cache", str(tmp_path / "o"))
        option = "--reference-cache"
    elif where == "cache-in-a-report-folder":  # OUT/a is the report handed to student a
        res = _grade(subs, tmp_path / "o", "--reference-cache", str(tmp_path / "o" / "a"))
        option = "--reference-cache"
    else:
        res = _grade(subs, subs / "grades")
        option = "-o"
    assert res.exit_code == 2, res.output
    assert option in res.output and "may not be" in res.output
    assert "Traceback" not in res.output
    made = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")} - set(before)
    assert {p.name for p in made} <= {"rubric.toml"}, made  # the test's own rubric only
