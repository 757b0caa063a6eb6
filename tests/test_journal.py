"""The run's journal (docs/design.md §8.1): each result is a line of ``results.jsonl`` as it
comes, results.json is written once, at the end; a run killed outright is rebuilt from the
journal (``recover``), a line cut short by the kill ignored; and the targets' workers start
at the same time, not one after another.
"""

from __future__ import annotations

import json
import os
import signal
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import IO, Any

import badtargets
import numpy as np
import pytest
from test_runner import (  # the interrupted run's helpers, and badtargets importable
    CASE_IDS,
    TIMEOUT_S,
    _badtargets_importable,
    _renderconf_run,
    _wait,
    load_cases,
)

from renderconf import reports
from renderconf.judge.verdict import Check
from renderconf.running import results as results_module
from renderconf.running import runner
from renderconf.running.results import JOURNAL, Result, Run, load_run, recover

__all__ = ["_badtargets_importable"]  # an autouse fixture, used by being here

#: Cases before, at and after the one badtargets:Hang hangs on.
KILL_IDS = ["raster.fill_rule.shared_diagonal", "raster.fill_rule.other_diagonal",
            badtargets.VICTIM, "raster.line.axis_aligned"]
KILL_TARGETS = ["reference", "badtargets:Hang"]
RUN_IDS = CASE_IDS[:3]
RUN_TARGETS = ["reference", "badtargets:Shift"]


def journal_lines(run_dir: Path) -> list[dict[str, Any]]:
    """The journal's whole lines, parsed: the run's metadata, then one per result."""
    try:
        data = (run_dir / JOURNAL).read_bytes()
    except OSError:
        return []
    return [json.loads(line) for line in data.split(b"\n")[:-1]]


def valid(document: dict[str, Any]) -> None:
    """``document`` against renderconf/schema/results-1.json."""
    reports.validate_results(document)


@pytest.fixture(scope="module")
def normal_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run that ends normally, two jobs (results come out of case order), no diagnosis
    (it adds to the results after the cases: the journal records the cases' results)."""
    out = tmp_path_factory.mktemp("journal-run")
    runner.run(load_cases(RUN_IDS),
               runner.RunOptions(targets=RUN_TARGETS, out=out, jobs=2, timeout_s=TIMEOUT_S,
                                 argv=["test"], diagnose=False))
    return out


def test_results_json_after_a_normal_run_holds_what_the_journal_recorded(
        normal_run: Path) -> None:
    """Field by field the same results; results.json in case order × target order (the
    order the run was given), the journal's metadata within the run's."""
    head, *recorded = journal_lines(normal_run)
    document = json.loads((normal_run / "results.json").read_text(encoding="utf-8"))
    saved = document["results"]
    assert [(r["case_id"], r["target"]) for r in saved] == \
        [(c, t) for c in RUN_IDS for t in RUN_TARGETS]
    by_key = {(r["case_id"], r["target"]): r for r in recorded}
    assert len(by_key) == len(recorded) == len(saved)
    for r in saved:
        mine = by_key[(r["case_id"], r["target"])]
        assert sorted(mine) == sorted(r)
        for name, value in r.items():
            assert mine[name] == value, (r["case_id"], r["target"], name)
    assert head["schema"] == document["schema"]
    assert head["cases"] == RUN_IDS and head["targets"] == RUN_TARGETS
    assert {k: document["run"][k] for k in head["run"]} == head["run"]
    assert "finished" in document["run"] and "finished" not in head["run"]


def test_a_last_line_cut_short_is_ignored_with_a_note(normal_run: Path, tmp_path: Path
                                                      ) -> None:
    """A run killed while writing a line leaves part of it, without its newline: recover
    keeps every whole line and says which it left out."""
    data = (normal_run / JOURNAL).read_bytes()
    last = data[:-1].rsplit(b"\n", 1)[1]
    (tmp_path / JOURNAL).write_bytes(data + last[: len(last) // 2])
    recovered = recover(tmp_path)
    expected = Run.load(normal_run / "results.json")
    assert [r.to_json() for r in recovered.results] == [r.to_json() for r in expected.results]
    lines = data.count(b"\n")
    assert recovered.meta["recovered"]["ignored"].startswith(f"line {lines + 1} ")
    assert recovered.meta["interrupted"] is True
    valid(recovered.to_json())


def test_a_broken_line_inside_the_journal_is_an_error_naming_it(normal_run: Path,
                                                                tmp_path: Path) -> None:
    lines = (normal_run / JOURNAL).read_bytes().split(b"\n")
    lines[2] = b'{"case_id": "cut'
    (tmp_path / JOURNAL).write_bytes(b"\n".join(lines))
    with pytest.raises(ValueError, match=rf"{JOURNAL}:3: expected one JSON object"):
        recover(tmp_path)


def test_results_json_is_written_once_per_run(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Once at the end, diagnosis included (badtargets:Shift fails, so it runs), however
    many results came: counted at the one function that writes files atomically."""
    written: list[Path] = []
    write = results_module.write_atomic

    def counted(path: Path, how: Callable[[IO[bytes]], None]) -> Path:
        if path.name == "results.json":
            written.append(path)
        return write(path, how)

    monkeypatch.setattr(results_module, "write_atomic", counted)
    out = tmp_path / "out"
    the_run = runner.run(load_cases(RUN_IDS),
                         runner.RunOptions(targets=RUN_TARGETS, out=out,
                                           timeout_s=TIMEOUT_S, argv=["test"]))
    assert len(the_run.results) == len(RUN_IDS) * len(RUN_TARGETS)
    assert "diagnosis" in the_run.meta, the_run.meta.get("diagnosis_error")
    assert written == [out / "results.json"]
    assert len(journal_lines(out)) == 1 + len(the_run.results)


def test_a_killed_run_is_recovered_from_its_journal(tmp_path: Path) -> None:
    """SIGKILL to the whole run (no ``finally`` runs) while badtargets:Hang hangs on the
    third case: no results.json, and the journal gives exactly the five results that
    finished (the first two cases on both targets, the third on the reference), in run
    order, valid against the schema; the report is written from them."""
    out = tmp_path / "report"
    proc = _renderconf_run([*KILL_IDS, "--targets", ",".join(KILL_TARGETS), "--timeout",
                            "3600", "-o", str(out)], tmp_path)
    try:
        _wait("five results", lambda: len(journal_lines(out)) >= 6, proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "results.json").exists()
    recovered = load_run(out)
    done = [(c, t) for c in KILL_IDS[:2] for t in KILL_TARGETS] + [(KILL_IDS[2], "reference")]
    assert [(r.case_id, r.target) for r in recovered.results] == done
    assert all(r.verdict == "pass" for r in recovered.results), \
        [(r.case_id, r.target, r.verdict, r.reason) for r in recovered.results]
    assert recovered.meta["interrupted"] is True
    assert "ignored" not in recovered.meta["recovered"]
    valid(recovered.to_json())
    reports.write_all(out)
    cases = ET.parse(out / "junit.xml").getroot().iter("testcase")
    assert len(list(cases)) == len(done)


def test_the_targets_start_at_the_same_time(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Two targets whose start ends only once both are starting (badtargets.TogetherStart,
    a file barrier): both pass. Started one after another, the first waits alone until
    it gives up, and is unavailable."""
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    monkeypatch.setenv(badtargets.BARRIER_ENV, str(barrier))
    targets = ["badtargets:TogetherStart", "badtargets:TogetherStartToo"]
    the_run = runner.run(load_cases(CASE_IDS[:1]),
                         runner.RunOptions(targets=targets, out=tmp_path / "out",
                                           timeout_s=TIMEOUT_S, argv=["test"],
                                           diagnose=False))
    assert [(r.target, r.verdict) for r in the_run.results] == \
        [(t, "pass") for t in targets], [r.reason for r in the_run.results]
    assert list(the_run.meta["targets"]) == targets
    assert len(os.listdir(barrier)) == 2


def _odd_result() -> Result:
    """A result whose metrics hold what a comparison may leave in them: NumPy scalars and
    arrays, a tuple, a dataclass, non-ASCII text and a check."""
    return Result(case_id="c", target="t", stage="raster", title="ΔE é", verdict="fail",
                  checks=[Check("deltae.p95", 2.5, 2.0, False, "strict", "because")],
                  metrics={"deltae": {"p95": np.float32(2.5), "at": (3, 4),
                                      "map": np.arange(3, dtype=np.uint8)},
                           "check": Check("x", 1.0, 2.0, True, "weak", "why")},
                  seconds={"target": 0.25}, arrays={"target": "arrays/c/t/target.npz"})


def test_results_json_and_journal_hold_what_to_json_gives(tmp_path: Path) -> None:
    """results.json (each result on a line of its own) and a journal line parse to exactly
    ``Result.to_json`` (``dataclasses.asdict``, each check with its margin), the NumPy
    values as numbers and lists; every result is on one line of results.json."""
    result = _odd_result()
    the_run = Run({"started": "now", "targets": {"t": {"why": "é"}}}, [result, result],
                  [{"target": "t", "score": 0.5}])
    the_run.save(tmp_path / "results.json")
    expected = json.loads(json.dumps(the_run.to_json(), default=lambda v: v.tolist()
                                     if hasattr(v, "tolist") else asdict(v)))
    text = (tmp_path / "results.json").read_text(encoding="utf-8")
    assert json.loads(text) == expected
    assert expected["results"][0]["checks"][0]["margin"] == -0.5
    assert expected["results"][0]["metrics"]["check"]["passed"] is True
    assert sum(line.startswith('{"case_id":"c"') for line in text.splitlines()) == 2
    journal = results_module.Journal(tmp_path / JOURNAL, the_run.meta, ["c"], ["t"])
    journal.append(result)
    journal.close()
    assert journal_lines(tmp_path)[1] == expected["results"][0]


@pytest.mark.parametrize("array", [
    np.linspace(-1.0, 2.0, 60, dtype=np.float32).reshape(3, 5, 4),
    np.array([[True, False], [False, True]]),
    np.array([[np.nan, np.inf], [-0.0, 1e-38]], dtype=np.float32),
    np.arange(12, dtype=np.uint8).reshape(3, 4)[:, ::2],  # not contiguous
    np.zeros((0, 4), dtype=np.float64),
])
def test_a_saved_array_reads_back_as_numpy_reads_it(tmp_path: Path, array: np.ndarray
                                                    ) -> None:
    """An array saved by the run reads back bit for bit, by ``load_array`` and by
    ``numpy.load`` (one NPY, ``array``, in a zip); a plain NPY reads too."""
    path = results_module.save_array(tmp_path / "a" / "x.npz", array)
    with np.load(path) as z:
        assert z.files == ["array"]
        by_numpy = z["array"]
    mine = results_module.load_array(path)
    for got in (by_numpy, mine):
        assert got.dtype == array.dtype and got.shape == array.shape
        assert got.tobytes() == np.ascontiguousarray(array).tobytes()
    np.save(tmp_path / "plain.npy", array)
    assert results_module.load_array(tmp_path / "plain.npy").tobytes() == \
        np.ascontiguousarray(array).tobytes()
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["x.npz"]  # no temporary left


def test_a_results_arrays_are_one_file_that_numpy_reads_by_role(tmp_path: Path) -> None:
    """Several arrays saved together are one NPZ, a deflated NPY per role: ``numpy.load``
    gives each under its role, and so does ``load_array`` with the role; a role the file
    does not hold is refused, naming the file and what it holds."""
    target = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    mask = np.array([[True, False, True]])
    path = results_module.save_array_file(tmp_path / "r.npz", {"target": target,
                                                               "errors": mask})
    with np.load(path) as z:
        assert sorted(z.files) == ["errors", "target"]
        assert z["target"].tobytes() == target.tobytes() and z["errors"].dtype == bool
    assert results_module.load_array(path, "target").tobytes() == target.tobytes()
    assert results_module.load_array(path, "errors").tolist() == mask.tolist()
    with pytest.raises(ValueError, match=r"r\.npz: expected the array 'diff' or one array "
                                         r"named 'array\.npy', found \['errors', 'target'\]"):
        results_module.load_array(path, "diff")
    # a file of one array answers for any role (the reference's, shared by content)
    one = results_module.save_array(tmp_path / "one.npz", mask)
    assert results_module.load_array(one, "coverage").tolist() == mask.tolist()
    # and a file of one named array is that array when no role is asked (a diagnosis')
    named = results_module.save_array_file(tmp_path / "d.npz", {"mistaken_reference": mask})
    assert results_module.load_array(named).tolist() == mask.tolist()
    with pytest.raises(ValueError, match="expected the array 'target'"):
        results_module.load_array(named, "target")


def test_a_file_that_is_not_one_saved_array_is_refused(tmp_path: Path) -> None:
    np.savez(tmp_path / "two.npz", a=np.arange(2), b=np.arange(3))
    with pytest.raises(ValueError, match=r"expected one array named 'array.npy', found "
                                         r"\['a', 'b'\]"):
        results_module.load_array(tmp_path / "two.npz")
    (tmp_path / "text.npz").write_text("not an array")
    with pytest.raises(ValueError):
        results_module.load_array(tmp_path / "text.npz")
