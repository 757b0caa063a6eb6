"""The runner with real misbehaving targets (tests/badtargets.py): a crash, a hang, an
exception, a wrong size, NaN, not-supported, unavailable — each becomes that case's result
while the other cases and targets go on; results.json is valid and complete, in case order;
an interrupted run keeps what it did; ``--jobs 2`` judges like ``--jobs 1``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import badtargets
import numpy as np
import pytest
from foreground import foreground

from renderconf.model.case import Case
from renderconf.model.library import find_entries
from renderconf.running import runner
from renderconf.running.results import VERDICTS, Result, Run

#: the module's tests on one xdist worker: its module-scoped ``bad_run`` (a run of
#: its own) is made once, not once per worker that draws one of them
pytestmark = pytest.mark.xdist_group("runner")

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
#: Before, at and after the victim case, and a case with lines (for NoLines).
CASE_IDS = ["raster.fill_rule.shared_diagonal", badtargets.VICTIM,
            "raster.fill_rule.other_diagonal", "raster.line.axis_aligned"]
BAD = ["Crash", "Abort", "Hang", "Raise", "WrongSize", "NaN", "Refuse", "Shift", "Brighter",
       "Unavailable", "BrokenInit", "ExitAtStart", "NoLines"]
TARGETS = ["reference", *[f"badtargets:{n}" for n in BAD]]
#: The time a target may take for one case: the hang costs this once. The cases are 16×16
#: and a worker's start has its own limit (runner.STARTUP_TIMEOUT_S), so no right answer
#: comes near it, however busy the machine is.
TIMEOUT_S = 15.0


def load_cases(ids: list[str]) -> list[Case]:
    by_id = {e.id: e.case for e in find_entries(ids)}
    assert sorted(by_id) == sorted(ids)
    return [by_id[i] for i in ids]


@pytest.fixture(autouse=True, scope="module")
def _badtargets_importable() -> Iterator[None]:
    """The spawned workers inherit sys.path: make sure it holds this folder."""
    added = str(TESTS) not in sys.path
    if added:
        sys.path.insert(0, str(TESTS))
    yield
    if added:
        sys.path.remove(str(TESTS))


@pytest.fixture(scope="module")
def bad_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path, list[Result], float]:
    """One run of every bad target (and the reference) on the four cases."""
    out = tmp_path_factory.mktemp("bad-run")
    seen: list[Result] = []
    t0 = time.perf_counter()
    the_run = runner.run(load_cases(CASE_IDS),
                         runner.RunOptions(targets=TARGETS, out=out, timeout_s=TIMEOUT_S,
                                           argv=["test"]),
                         progress=seen.append)
    return the_run, out, seen, time.perf_counter() - t0


def results_of(bad_run: tuple[Run, Path, list[Result], float], target: str
               ) -> dict[str, Result]:
    mine = {r.case_id: r for r in bad_run[0].results if r.target == target}
    assert list(mine) == CASE_IDS
    return mine


def others_pass(results: dict[str, Result], except_: tuple[str, ...] = (badtargets.VICTIM,)
                ) -> None:
    for case_id, r in results.items():
        if case_id not in except_:
            assert r.verdict == "pass", (case_id, r.verdict, r.reason)


# --- the whole run -----------------------------------------------------------------------


def test_results_json_has_one_result_per_case_and_target_in_case_order(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    the_run, out, seen, _ = bad_run
    saved = Run.load(out / "results.json")
    expected = [(c, t) for c in CASE_IDS for t in TARGETS]
    assert [(r.case_id, r.target) for r in saved.results] == expected
    assert [(r.case_id, r.target) for r in the_run.results] == expected
    assert sorted((r.case_id, r.target) for r in seen) == sorted(expected)  # progress: each once
    assert all(r.verdict in VERDICTS for r in saved.results)
    assert "finished" in saved.meta and not saved.meta.get("interrupted")
    assert saved.meta["command"] == "test"
    # what was saved is what the run returned
    assert [r.to_json() for r in saved.results] == [r.to_json() for r in the_run.results]


def test_results_json_follows_its_schema(bad_run: tuple[Run, Path, list[Result], float]
                                         ) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema_file = resources.files("renderconf").joinpath("schema", "results-1.json")
    if not schema_file.is_file():
        pytest.skip("renderconf/schema/results-1.json is not written yet")
    schema = json.loads(schema_file.read_text(encoding="utf-8"))
    document = json.loads((bad_run[1] / "results.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator(schema).validate(document)


def test_the_reference_passes_every_case_and_its_arrays_are_saved(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    out = bad_run[1]
    for r in results_of(bad_run, "reference").values():
        assert r.verdict == "pass", (r.case_id, r.reason)
        assert r.checks and all(c.passed for c in r.checks if c.policy == "strict")
        assert {"reference", "target"} <= set(r.arrays)
        for rel in r.arrays.values():
            assert (out / rel).is_file()
        assert r.target_info.get("renderer", "").startswith("renderconf reference")


def test_the_reference_side_arrays_are_saved_once_per_case_by_content(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    """Targets judged against the same reference point at one file of it, a deflated zip
    of one NPY (``array``); a target's own arrays are one file of the result, an NPY per
    role, named by the role; numpy itself reads each back (the reference's at the case's
    size)."""
    the_run, out, _, _ = bad_run
    for case_id in CASE_IDS:
        mine = [r for r in the_run.results if r.case_id == case_id and r.arrays]
        contents: dict[str, bytes] = {}
        for r in mine:
            own = {rel for role, rel in r.arrays.items()
                   if role not in runner.REFERENCE_ROLES | {"mistaken_reference"}}
            assert len(own) == 1, (r.target, r.arrays)  # one file of the frame's own
            assert all(p.endswith("/frame.npz") for p in own), own
            for role, rel in r.arrays.items():
                member = "array" if role in runner.REFERENCE_ROLES else role
                with zipfile.ZipFile(out / rel) as z:
                    infos = {i.filename: i.compress_type for i in z.infolist()}
                    assert infos[f"{member}.npy"] == zipfile.ZIP_DEFLATED, (rel, infos)
                    if role in runner.REFERENCE_ROLES:
                        assert list(infos) == ["array.npy"], (rel, infos)
                with np.load(out / rel, allow_pickle=False) as loaded:
                    array = loaded[member]
                if role in runner.REFERENCE_ROLES:  # (a target's frame may be the wrong size)
                    assert array.shape[:2] == (r.metrics["case"]["height"],
                                               r.metrics["case"]["width"]), (r.target, role)
                if role == "reference":
                    contents[rel] = array.tobytes()
        # one file per distinct reference, and at least two targets share one
        assert len(set(contents.values())) == len(contents), case_id
        paths = [r.arrays["reference"] for r in mine]
        assert len(set(paths)) < len(paths), (case_id, paths)
        assert all("/reference-arrays/" in p for p in paths)


def test_a_result_that_needs_an_emulated_feature_records_it(tmp_path: Path) -> None:
    """The target emulates sRGB encoding: the sRGB case's result names it, the linear
    case's names nothing; both are judged as usual."""
    srgb, linear = load_cases(["color.srgb.half_grey", "raster.fill_rule.shared_diagonal"])
    target = runner.TargetProcess("badtargets:Emulating", TIMEOUT_S, tmp_path / "logs")
    references = runner.ReferenceCache()
    try:
        results = [runner.evaluate(c, target, references) for c in (srgb, linear)]
    finally:
        target.close()
    assert [r.verdict for r in results] == ["pass", "pass"], [r.reason for r in results]
    assert [r.emulated for r in results] == [["srgb-encoding"], []]
    assert results[0].to_json()["emulated"] == ["srgb-encoding"]


def test_run_metadata_names_every_target_and_whether_it_is_available(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    meta = bad_run[0].meta["targets"]
    assert set(meta) == set(TARGETS)
    assert meta["reference"]["available"] is True
    assert meta["badtargets:Unavailable"]["available"] is False
    assert meta["badtargets:Unavailable"]["why"] == badtargets.UNAVAILABLE_REASON


# --- each misbehaviour -------------------------------------------------------------------


@pytest.mark.parametrize("name, code", [("Crash", "3"), ("Abort", str(-signal.SIGABRT))])
def test_a_crash_is_that_cases_error_with_the_stderr_tail(
        bad_run: tuple[Run, Path, list[Result], float], name: str, code: str) -> None:
    results = results_of(bad_run, f"badtargets:{name}")
    r = results[badtargets.VICTIM]
    assert r.verdict == "error"
    assert "crash" in r.reason and f"exit code {code}" in r.reason
    assert badtargets.CRASH_MARK in r.log
    others_pass(results)  # the case after it ran on a fresh worker
    assert not results["raster.fill_rule.shared_diagonal"].log  # logs are per case


def test_a_hang_times_out_and_the_next_case_runs_on_a_fresh_worker(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:Hang")
    r = results[badtargets.VICTIM]
    assert r.verdict == "error"
    assert r.reason.startswith("timeout")
    assert TIMEOUT_S <= r.seconds["target"] < TIMEOUT_S + 60  # stopped, not waited out
    others_pass(results)
    # one worker, killed, and a second one for the remaining cases
    logs = sorted((bad_run[1] / "logs").glob("badtargets_Hang-*.log"))
    assert len(logs) == 2, logs


def test_an_exception_is_an_error_with_its_message_and_traceback(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:Raise")
    r = results[badtargets.VICTIM]
    assert r.verdict == "error"
    assert r.reason == f"ValueError: {badtargets.RAISE_MESSAGE}"
    assert "Traceback" in r.log and "misbehave" in r.log
    others_pass(results)
    # an exception does not cost the worker: no restart
    assert len(list((bad_run[1] / "logs").glob("badtargets_Raise-*.log"))) == 1


def test_the_wrong_size_is_an_error_naming_both_sizes(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:WrongSize")
    r = results[badtargets.VICTIM]
    assert r.verdict == "error"
    assert "wrong size" in r.reason and "16×16" in r.reason and "16×8" in r.reason
    others_pass(results)


def test_nan_is_an_error_naming_nan_and_where(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:NaN")
    r = results[badtargets.VICTIM]
    assert r.verdict == "error"
    assert "NaN" in r.reason and "(2, 1)" in r.reason
    others_pass(results)


def test_not_supported_carries_the_targets_reason(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:Refuse")
    r = results[badtargets.VICTIM]
    assert r.verdict == "not-supported"
    assert r.reason == badtargets.NOT_SUPPORTED_REASON
    others_pass(results)


def test_a_missing_capability_is_not_supported_before_rendering(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    results = results_of(bad_run, "badtargets:NoLines")
    r = results["raster.line.axis_aligned"]
    assert r.verdict == "not-supported"  # NoLines raises AssertionError if asked to render it
    assert "lines" in r.reason and "badtargets draws no lines" in r.reason
    others_pass(results, except_=("raster.line.axis_aligned",))


@pytest.mark.parametrize("name, why", [
    ("Unavailable", badtargets.UNAVAILABLE_REASON),
    ("BrokenInit", "ImportError: badtargets: libGL.so.1 not found"),
    ("ExitAtStart", f"the worker died while starting: {badtargets.CRASH_MARK}"),
])
def test_an_unavailable_target_errors_every_case_and_the_run_goes_on(
        bad_run: tuple[Run, Path, list[Result], float], name: str, why: str) -> None:
    target = f"badtargets:{name}"
    for r in results_of(bad_run, target).values():
        assert r.verdict == "error"
        assert "unavailable" in r.reason and why in r.reason
    # asked once, not once per case
    assert len(list((bad_run[1] / "logs").glob(f"badtargets_{name}-*.log"))) == 1
    others_pass(results_of(bad_run, "reference"), except_=())


def test_a_wrong_image_fails_with_pixels_and_numbers(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    for r in results_of(bad_run, "badtargets:Shift").values():
        assert r.verdict == "fail", (r.case_id, r.verdict, r.reason)
        assert r.failures and r.reason
        assert any("first at (" in f or "worst at (" in f for f in r.failures)
        failed = [c for c in r.checks if not c.passed]
        assert failed and all(c.value > c.limit for c in failed)
        assert "target" in r.arrays  # the wrong image is kept for the report


def test_slightly_off_values_warn_naming_the_strict_check(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    for r in results_of(bad_run, "badtargets:Brighter").values():
        if r.case_id == "raster.line.axis_aligned":  # checks coverage only
            assert r.verdict == "pass", r.reason
            continue
        assert r.verdict == "warn", (r.case_id, r.verdict, r.reason)
        assert "outside the strict tolerance" in r.reason
        strict = [c for c in r.checks if c.policy == "strict" and not c.passed]
        assert [c.name for c in strict] == ["value.outside"]
        assert all(c.passed for c in r.checks if c.policy == "weak")


def test_only_the_hang_waited_for_the_time_limit(
        bad_run: tuple[Run, Path, list[Result], float]) -> None:
    """A crash, an exception or an unavailable target is an answer at once, never a wait
    for the time limit."""
    waited = [(r.case_id, r.target) for r in bad_run[0].results
              if r.reason.startswith("timeout") or r.seconds.get("target", 0) >= TIMEOUT_S]
    assert waited == [(badtargets.VICTIM, "badtargets:Hang")]


# --- the worker process, directly --------------------------------------------------------


def test_target_process_restarts_after_a_crash(tmp_path: Path) -> None:
    before, victim = load_cases(CASE_IDS[:2])
    proc = runner.TargetProcess("badtargets:Crash", TIMEOUT_S, tmp_path)
    try:
        assert proc.render(before).status == "ok"
        crashed = proc.render(victim)
        assert crashed.status == "error" and "crash" in crashed.message
        assert badtargets.CRASH_MARK in crashed.log
        again = proc.render(before)
        assert again.status == "ok" and again.frame is not None
        assert again.frame.color.shape == (16, 16, 4)
        assert proc._starts == 2
    finally:
        proc.close()
    assert proc._proc is None


def test_a_render_asked_ahead_answers_its_own_case_only(tmp_path: Path) -> None:
    """The next case asked of the worker ahead (while the run judges the one before) is
    the answer of a render of that case; a render of another case instead does not take
    it for its own: the answer asked ahead is waited for and dropped, on the same worker."""
    a, b = load_cases(["raster.fill_rule.shared_diagonal", "raster.line.axis_aligned"])
    proc = runner.TargetProcess("reference", TIMEOUT_S, tmp_path)
    try:
        plain = {c.id: proc.render(c) for c in (a, b)}
        assert not np.array_equal(plain[a.id].frame.color, plain[b.id].frame.color)
        proc.ask_ahead(a)
        other = proc.render(b)
        proc.ask_ahead(a)
        own = proc.render(a)
        for got, case in ((other, b), (own, a)):
            assert got.status == "ok" and got.frame is not None
            assert np.array_equal(got.frame.color, plain[case.id].frame.color), case.id
        assert proc._starts == 1
    finally:
        proc.close()


def test_evaluate_without_a_run_folder_saves_nothing(tmp_path: Path) -> None:
    case = load_cases(CASE_IDS[:1])[0]
    proc = runner.TargetProcess("reference", TIMEOUT_S, tmp_path / "logs")
    try:
        r = runner.evaluate(case, proc, runner.ReferenceCache())
    finally:
        proc.close()
    assert r.verdict == "pass" and r.arrays == {}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]


# --- --jobs ------------------------------------------------------------------------------


def test_two_jobs_judge_like_one(tmp_path: Path) -> None:
    ids = [*CASE_IDS[:3], "raster.degenerate.zero_area"]
    targets = ["badtargets:Shift", "badtargets:Refuse"]

    def verdicts(jobs: int) -> list[tuple[str, str, str, str]]:
        out = tmp_path / f"jobs{jobs}"
        runner.run(load_cases(ids), runner.RunOptions(targets=targets, out=out, jobs=jobs,
                                                      timeout_s=TIMEOUT_S))
        saved = Run.load(out / "results.json")
        return [(r.case_id, r.target, r.verdict, r.reason) for r in saved.results]

    one, two = verdicts(1), verdicts(2)
    assert [v[:2] for v in one] == [(c, t) for c in ids for t in targets]
    assert two == one
    assert {v[2] for v in one} == {"pass", "fail", "not-supported"}
    # two jobs: the pool's processes, each target started in one of them, or in both where
    # the second's taking over pays (distribute._Cost: on four small cases it does not)
    assert Run.load(tmp_path / "jobs2" / "results.json").meta["pool"]["slots"] == 2
    assert 1 <= len(list((tmp_path / "jobs2" / "logs").glob("badtargets_Shift-*.log"))) <= 2


# --- an interrupted run ------------------------------------------------------------------


def _renderconf_run(args: list[str], cwd: Path, gate: Path | None = None
                    ) -> subprocess.Popen[str]:
    """``renderconf run ARGS`` in a session of its own (so a SIGINT to its process group is
    a Ctrl-C), with badtargets importable; with ``gate``, its workers wait at the start of
    their interpreters until :func:`_open_gate` (tests/interrupt_gate/sitecustomize.py)."""
    first = [str(TESTS / "interrupt_gate")] if gate is not None else []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [*first, str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])])}
    if gate is not None:
        env["RENDERCONF_TEST_GATE"] = str(gate)
    return subprocess.Popen(foreground([sys.executable, "-m", "renderconf", "run", *args]),
                            cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _interrupt(proc: subprocess.Popen[str], then: Callable[[], None] | None = None
               ) -> tuple[str, str]:
    """Ctrl-C to ``proc``'s process group (``then()`` once it is sent), and its output."""
    try:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        if then is not None:
            then()
        return proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _valid(path: Path) -> Run:
    """results.json, checked against its schema where jsonschema is installed."""
    try:
        from renderconf.reports import validate_results
        validate_results(json.loads(path.read_text(encoding="utf-8")))
    except ImportError:
        pass
    return Run.load(path)


def _journaled(run_dir: Path) -> list[bytes]:
    """The results a running run has recorded so far: its journal's whole lines after
    the first (the run's metadata)."""
    try:
        return (run_dir / "results.jsonl").read_bytes().split(b"\n")[1:-1]
    except OSError:
        return []


def _wait(what: str, ready: Callable[[], bool], proc: subprocess.Popen[str],
          poll_s: float = 0.05) -> None:
    """Wait until ``ready()``; fail (stopping ``proc``) if ``proc`` ends first, or after
    two minutes."""
    deadline = time.monotonic() + 120
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen: {_interrupt(proc)}")
        time.sleep(poll_s)


def test_an_interrupted_run_keeps_what_it_did(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the whole process group, workers included) in the middle of a run:
    exit status 130, results.json holds the finished cases — every one of them a real
    result, none made up by the interruption. The third case hangs (badtargets:Hang, a
    time limit far away), so the Ctrl-C lands while it renders, however slow the machine."""
    ids = ["raster.fill_rule.shared_diagonal", "raster.fill_rule.other_diagonal",
           badtargets.VICTIM, "raster.line.axis_aligned"]
    out = tmp_path / "report"
    proc = _renderconf_run([*ids, "--targets", "badtargets:Hang", "--timeout", "3600", "-o",
                            str(out)], tmp_path)
    _wait("two results", lambda: len(_journaled(out)) >= 2, proc)
    stdout, stderr = _interrupt(proc)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr, stderr
    assert "interrupted" in stderr
    saved = _valid(out / "results.json")
    assert saved.meta.get("interrupted") is True
    done = [r.case_id for r in saved.results]
    assert done == ids[:2]  # the finished cases, in case order; not the one cut short
    assert all(r.verdict == "pass" for r in saved.results), \
        [(r.case_id, r.verdict, r.reason) for r in saved.results]
    assert "cases × 1 target" in stdout  # the summary of what was done is still printed


def _spawned_workers(pid: int) -> list[int]:
    """The worker processes (multiprocessing's ``spawn_main``, once its interpreter has
    been exec'd) whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if parent == pid and b"spawn_main" in command:
            found.append(int(entry.name))
    return found


def _gate(folder: Path) -> Path:
    """A folder for tests/interrupt_gate/sitecustomize.py: its FIFO ``go``, not opened."""
    folder.mkdir()
    os.mkfifo(folder / "go")
    return folder


def _open_gate(folder: Path) -> None:
    """Let the workers held at the gate go on: open its FIFO for writing and close it
    (their read ends). A worker the run has killed meanwhile holds no reader: nothing to
    do."""
    with contextlib.suppress(OSError):  # ENXIO: no worker is waiting
        os.close(os.open(folder / "go", os.O_WRONLY | os.O_NONBLOCK))


def _log_says(folder: Path, mark: str) -> bool:
    with contextlib.suppress(OSError):
        return any(mark in log.read_text(errors="replace") for log in folder.glob("*.log"))
    return False


@pytest.mark.parametrize("moment", ["while its interpreter starts", "in the target's start"])
def test_an_interrupt_while_the_targets_start_leaves_an_empty_run(tmp_path: Path,
                                                                  moment: str) -> None:
    """Ctrl-C before any case ran: exit status 130 and an empty, interrupted results.json —
    not a traceback, and not the results of an earlier run in the same folder. The Ctrl-C
    reaches the worker while its interpreter starts, before it has imported anything of
    its own (held there by tests/interrupt_gate/sitecustomize.py until the Ctrl-C has been
    sent: the window in which a traceback used to escape, whatever the machine's load), or
    once the target is inside its own start (it has said so in its log)."""
    out = tmp_path / "report"
    stale = runner.Run({"stale": True}, [Result(case_id="old.case", target="reference",
                                                stage="rasterization", title="old",
                                                verdict="pass")])
    stale.save(out / "results.json")
    held = moment == "while its interpreter starts"
    gate = _gate(tmp_path / "gate") if held else None
    proc = _renderconf_run([CASE_IDS[0], "--targets", "badtargets:SlowStart", "-o", str(out)],
                           tmp_path, gate)
    if gate is not None:
        _wait("the worker's start", lambda: any(gate.glob("*.started")), proc)
        assert [int(f.stem) for f in gate.glob("*.started")] == _spawned_workers(proc.pid)
        stdout, stderr = _interrupt(proc, then=lambda: _open_gate(gate))
    else:
        _wait("the target's start", lambda: _log_says(out / "logs", badtargets.START_MARK),
              proc)
        stdout, stderr = _interrupt(proc)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr, stderr
    saved = _valid(out / "results.json")
    assert saved.results == [] and not saved.meta.get("stale")
    assert saved.meta.get("interrupted") is True


# --- starting workers ----------------------------------------------------------------------

def test_a_script_without_a_main_guard_runs_once_however_many_workers_it_starts(
        tmp_path: Path) -> None:
    # a spawned child re-runs its parent's main script unless told otherwise: here every
    # run of the script's body adds a line, and the script starts a target's worker and a
    # run's pool of two processes; the body must have run once, in the script's process
    marks = tmp_path / "marks.txt"
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import os\n"
        "from pathlib import Path\n"
        "from renderconf.model.library import find_entries\n"
        "from renderconf.running import runner\n"
        f"with open({str(marks)!r}, 'a') as f:\n"
        "    f.write(str(os.getpid()) + '\\n')\n"
        "cases = [e.case for e in find_entries(['raster.fill_rule.shared_diagonal'])]\n"
        "proc = runner.TargetProcess('reference')\n"
        "print(proc.render(cases[0]).status)\n"
        "proc.close()\n"
        f"done = runner.run(cases, runner.RunOptions(targets=['reference'], jobs=2, "
        f"out=Path({str(tmp_path / 'out')!r}), argv=['test']))\n"
        "print(done.results[0].verdict)\n")
    got = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    assert got.stdout.split() == ["ok", "pass"], got.stderr
    assert len(marks.read_text().split()) == 1, marks.read_text()


def test_a_worker_that_cannot_be_started_makes_its_target_unavailable_with_the_reason(
        monkeypatch: pytest.MonkeyPatch) -> None:
    ctx = runner.spawn_context()

    class Refusing:
        """The spawn context, but the OS refuses every process started (EAGAIN: no more
        processes for this user)."""

        def Pipe(self) -> object:
            return ctx.Pipe()

        def Process(self, *args: Any, **kwargs: Any) -> Any:
            proc = ctx.Process(*args, **kwargs)

            def refuse() -> None:
                raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
            proc.start = refuse
            return proc

    monkeypatch.setattr(runner, "spawn_context", Refusing)
    proc = runner.TargetProcess("reference")
    try:
        assert proc.ensure() is False
        assert "could not be started" in proc.why
        assert "Resource temporarily unavailable" in proc.why
    finally:
        proc.close()
