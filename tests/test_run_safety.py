"""A run never claims success it did not have, and never loses anyone's data: ``renderconf
run`` in real processes. Every case × target gets a result (an exception is that case's
error, and a non-zero exit); file names made from ids and commands are bounded; duplicate
ids, a folder of someone else's, a file as ``-o`` and a second run into a folder being
written are refused with exit status 2 and nothing removed; result files are 0644. (Where
one test checks several refusals, one is in a real process and the others' wording is
read in this process, click's runner.)"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import badtargets
import pytest
import test_external
from click.testing import CliRunner
from conftest import SYSTEM_PYTHON
from foreground import foreground
from test_runner import _journaled

from renderconf.cli import cli
from renderconf.errors import UsageError
from renderconf.model import case as case_module
from renderconf.model.library import find_entries
from renderconf.reports import case_filename
from renderconf.running import runner
from renderconf.running.results import NAME_MAX, Result, Run, load_run, safe_name

TESTS = Path(__file__).resolve().parent
BEHAVE = TESTS / "external_programs" / "behave.py"
#: The longest id a case file may have (checked at load), else a long one.
LONGEST_ID = case_module.ID_MAX_LENGTH
EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130

#: A triangle wholly outside the view volume: only the clear colour shows, so that
#: ``behave.py clear`` is right by construction (tests/external_programs/behave.py).
OUTSIDE_TOML = test_external.OUTSIDE_TOML.replace('id = "test.external.cli"', 'id = "{id}"')

#: A target whose frames are right but carry a value whose text cannot be made: the run
#: raises while it records the result, after the target did its work.
UNPRINTABLE = '''
from renderconf.adapters.reference import ReferenceAdapter

MESSAGE = "unprintable: this value has no text"


class Unprintable:
    def __str__(self) -> str:
        raise RuntimeError(MESSAGE)


class BadMeta(ReferenceAdapter):
    name = "badmeta"

    def render(self, case):
        frame = super().render(case)
        frame.meta["note"] = Unprintable()
        return frame
'''


def renderconf(*args: str, cwd: Path, path: tuple[Path, ...] = (), umask: int | None = None,
               timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``renderconf ARGS`` in a process of its own, with badtargets (and ``path``)
    importable."""
    return subprocess.run(_command(args), cwd=cwd, env=_env(path), capture_output=True,
                          text=True, timeout=timeout,
                          preexec_fn=None if umask is None else lambda: os.umask(umask))


def _command(args: tuple[str, ...] | list[str]) -> list[str]:
    return [sys.executable, "-m", "renderconf", *args]


def _env(path: tuple[Path, ...] = ()) -> dict[str, str]:
    entries = [str(TESTS), *map(str, path), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(entries), "COLUMNS": "200"}
    env.pop("RENDERCONF_DEBUG", None)
    return env


def usage_in_process(*args: str) -> tuple[int, str]:
    """``renderconf ARGS`` refused in this process (click's runner): its exit status and
    stderr. The command line is the one a real process gets; each test that uses this
    also runs one refusal in a real process, to see that no traceback gets out."""
    done = CliRunner().invoke(cli, list(args))
    assert done.exception is None or isinstance(done.exception, SystemExit), done.exception
    return done.exit_code, done.stderr


def write_case(folder: Path, case_id: str, name: str = "case.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(OUTSIDE_TOML.format(id=case_id), encoding="utf-8")
    return path


def long_id(length: int) -> str:
    """A valid case id of exactly ``length`` characters."""
    head = "test.long."
    return head + "x" * (length - len(head))


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` and its content (None for a folder)."""
    return {p.relative_to(folder).as_posix(): None if p.is_dir() else p.read_bytes()
            for p in sorted(folder.rglob("*"))}


# --- file names --------------------------------------------------------------------------


def test_safe_name_keeps_ordinary_names_and_bounds_the_others(tmp_path: Path) -> None:
    assert safe_name("raster.fill_rule.fan") == "raster.fill_rule.fan"
    assert safe_name("reference") == "reference"
    long_text = "test.long." + "y" * 390
    assert len(long_text) == 400
    others = [long_text, long_text[:-1] + "z", "external:" + "a " * 300, "a/b", "a_b", "..",
              ".", "", "-rf", "é", "x" * NAME_MAX, "x" * (NAME_MAX + 1)]
    names = [safe_name(t) for t in others]
    assert len(set(names)) == len(names)  # never two texts on one name
    for text, name in zip(others, names, strict=True):
        assert 0 < len(name) <= NAME_MAX, (text, name)
        assert name[0] not in ".-" and name not in (".", "..")
        assert set(name) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                "0123456789._-")
    assert names[0].startswith("test.long.yyyy")  # a readable prefix
    assert safe_name("x" * NAME_MAX) == "x" * NAME_MAX
    # the file system takes the longest of them, with what a run adds around it
    for name in names:
        (tmp_path / f"{name}-4194304-140000000000000-99.log").write_text("")
        (tmp_path / f"{name}.html").write_text("")
    # one function names everything: the runner's arrays and logs, the report's pages
    assert runner.safe_name is safe_name
    assert case_filename(long_text) == safe_name(long_text) + ".html"


def test_the_longest_id_and_a_long_external_command_get_their_results(
        tmp_path: Path, renderer_dir: Path) -> None:
    """Before, the log name of a long ``external:`` command was too long for the file
    system and the run died; a 400-character id did the same under ``arrays/``."""
    program = renderer_dir / "behave.py"
    shutil.copy(BEHAVE, program)
    program.chmod(0o755)
    # many short arguments (behave.py clear ignores them): each one a name the file
    # system takes, the whole far longer than a file name may be
    command = shlex.join([SYSTEM_PYTHON, str(program), "clear", "{job}",
                          *(f"pad{i}" for i in range(80))])
    target = f"external:{command}"
    assert len(target) > 400
    the_id = long_id(LONGEST_ID)
    files = [write_case(tmp_path / "cases", the_id, "long.toml"),
             write_case(tmp_path / "cases", "test.long.short", "short.toml")]
    out = tmp_path / "out"
    p = renderconf("run", *map(str, files), "--targets", f"reference,{target}", "-o",
                   str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    results = Run.load(out / "results.json").results
    assert [(r.case_id, r.target, r.verdict) for r in results] == [
        (the_id, "reference", "pass"), (the_id, target, "pass"),
        ("test.long.short", "reference", "pass"), ("test.long.short", target, "pass")]
    for r in results:
        assert r.arrays and all((out / rel).is_file() for rel in r.arrays.values())
    for path in out.rglob("*"):
        assert len(path.name) <= NAME_MAX + 40, path.name
    assert (out / "cases" / case_filename(the_id)).is_file()


# --- every case gets a result -----------------------------------------------------------


def test_an_exception_in_the_run_is_that_cases_error_and_exits_1(tmp_path: Path) -> None:
    """The run raises while it records each frame of ``unprintable:BadMeta``. Before, the
    job's thread died: the first case lost that result, the second lost both, exit 0."""
    (tmp_path / "mod").mkdir()
    (tmp_path / "mod" / "unprintable.py").write_text(UNPRINTABLE, encoding="utf-8")
    ids = ["raster.fill_rule.shared_diagonal", badtargets.VICTIM]
    out = tmp_path / "out"
    p = renderconf("run", *ids, "--targets", "unprintable:BadMeta,reference", "-o", str(out),
                   cwd=tmp_path, path=(tmp_path / "mod",))
    assert p.returncode == EXIT_FAILED, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    results = Run.load(out / "results.json").results
    assert [(r.case_id, r.target) for r in results] == [
        (c, t) for c in ids for t in ("unprintable:BadMeta", "reference")]
    for r in results:
        if r.target == "reference":
            assert r.verdict == "pass", r.reason
        else:
            assert r.verdict == "error"
            assert r.reason == ("the run failed on this case: RuntimeError: unprintable: "
                                "this value has no text")
            assert "Traceback" in r.log and "__str__" in r.log
    assert "ERROR raster.fill_rule.shared_diagonal @ unprintable:BadMeta" in p.stdout


class _Stop(BaseException):
    """Not an Exception: it gets past a case's own error handling and ends a job."""


def test_a_job_that_stops_leaves_no_case_without_a_result(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cases = [e.case for e in find_entries(["raster.fill_rule.shared_diagonal",
                                           badtargets.VICTIM,
                                           "raster.fill_rule.other_diagonal"])]
    evaluate = runner.evaluate

    def stop_at_the_victim(case: Any, *args: Any) -> Result:
        if case.id == badtargets.VICTIM:
            raise _Stop("the job stopped here")
        return evaluate(case, *args)

    monkeypatch.setattr(runner, "evaluate", stop_at_the_victim)
    the_run = runner.run(cases, runner.RunOptions(targets=["reference"], out=tmp_path / "o",
                                                  argv=["test"]))
    saved = Run.load(tmp_path / "o" / "results.json")
    got = [(r.case_id, r.verdict) for r in saved.results]
    assert got == [(cases[0].id, "pass"), (cases[1].id, "error"), (cases[2].id, "error")]
    for r in saved.results[1:]:
        assert r.reason.startswith("no result: the run stopped before this case was done")
        assert "_Stop: the job stopped here" in r.reason
    assert [r.to_json() for r in the_run.results] == [r.to_json() for r in saved.results]


# --- duplicate ids -----------------------------------------------------------------------


def test_two_case_files_with_one_id_are_refused_naming_both(tmp_path: Path) -> None:
    first = write_case(tmp_path / "mine", "test.same.id")
    second = write_case(tmp_path / "theirs", "test.same.id")
    out = tmp_path / "out"
    p = renderconf("run", str(first), str(second), "--targets", "reference", "-o", str(out),
                   cwd=tmp_path)
    assert p.returncode == EXIT_USAGE, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert "'test.same.id'" in p.stderr
    assert str(first) in p.stderr and str(second) in p.stderr
    assert not out.exists()  # refused before anything was written
    # a library case and a copy of its file elsewhere: the same id from two files
    library = next(iter(find_entries([badtargets.VICTIM])))
    copy = tmp_path / "copy.toml"
    shutil.copy(library.source, copy)
    code, stderr = usage_in_process("run", badtargets.VICTIM, str(copy), "--targets",
                                    "reference", "-o", str(out))
    assert code == EXIT_USAGE and library.source in stderr and str(copy) in stderr, stderr
    assert not out.exists()
    # one file named twice is one case
    p = renderconf("run", str(first), str(tmp_path / "mine" / ".." / "mine" / "case.toml"),
                   "--targets", "reference", "-o", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert [r.case_id for r in Run.load(out / "results.json").results] == ["test.same.id"]


def test_the_runner_refuses_two_cases_with_one_id(tmp_path: Path) -> None:
    (case,) = [e.case for e in find_entries([badtargets.VICTIM])]
    with pytest.raises(UsageError, match=f"two selected cases share the id '{case.id}'"):
        runner.run([case, case], runner.RunOptions(targets=["reference"], out=tmp_path / "o"))
    assert not (tmp_path / "o").exists()


# --- the output folder -------------------------------------------------------------------


def test_a_users_folder_is_refused_and_nothing_is_removed(tmp_path: Path) -> None:
    folder = tmp_path / "work"
    write_case(folder / "cases", "test.user.case")
    (folder / "logs").mkdir()
    (folder / "logs" / "monday.log").write_text("my notes\n")
    (folder / "results.json").write_text('{"mine": true}\n')
    before = tree(folder)
    p = renderconf("run", badtargets.VICTIM, "--targets", "reference", "-o", str(folder),
                   cwd=tmp_path)
    assert p.returncode == EXIT_USAGE, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert f"{folder}: expected a new or empty folder" in p.stderr
    assert "Nothing was removed" in p.stderr
    assert tree(folder) == before
    # an empty folder is fine, and is marked as the run's
    empty = tmp_path / "empty"
    empty.mkdir()
    p = renderconf("run", badtargets.VICTIM, "--targets", "reference", "-o", str(empty),
                   cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (empty / runner.MARKER).is_file() and (empty / "results.json").is_file()


def test_o_naming_a_file_or_a_folder_that_cannot_be_made_exits_2(tmp_path: Path) -> None:
    file = tmp_path / "notes.txt"
    file.write_text("keep me\n")
    unwritable = [(file, "expected a folder for the run's report, found a file"),
                  (file / "sub", f"cannot make the folder: a file is in the way: {file}")]
    if os.path.ismount("/sys") and not os.path.exists("/sys/renderconf-test"):
        # sysfs takes no new folder, not even from root
        unwritable.append((Path("/sys/renderconf-test/report"), "cannot make the folder: "))
    (out, message), *others = unwritable
    p = renderconf("run", badtargets.VICTIM, "--targets", "reference", "-o", str(out),
                   cwd=tmp_path)
    assert p.returncode == EXIT_USAGE, (out, p.stdout + p.stderr)
    assert "Traceback" not in p.stderr + p.stdout  # a real process: no traceback
    assert f"Error: {out}: {message}" in p.stderr, p.stderr
    for out, message in others:  # the same command line's handling, in this process
        code, stderr = usage_in_process("run", badtargets.VICTIM, "--targets", "reference",
                                        "-o", str(out))
        assert code == EXIT_USAGE and f"Error: {out}: {message}" in stderr, (out, stderr)
    assert file.read_text() == "keep me\n"


@contextlib.contextmanager
def _background_run(args: list[str], cwd: Path) -> Iterator[subprocess.Popen[str]]:
    """``renderconf run ARGS`` in a session of its own, stopped (SIGINT to its group, as a
    Ctrl-C) if it is still running at the end."""
    proc = subprocess.Popen(foreground(_command(["run", *args])), cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()


def _wait_for(what: str, ready: Any, proc: subprocess.Popen[str], limit_s: float = 120
              ) -> None:
    """Wait until ``ready()``, failing if ``proc`` ends first (or after ``limit_s``)."""
    deadline = time.monotonic() + limit_s
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen: {proc.communicate()}")
        time.sleep(0.05)


def test_a_second_run_into_the_same_folder_is_refused_naming_the_first(tmp_path: Path
                                                                       ) -> None:
    """The first run hangs on its second case (badtargets:Hang, a long timeout), holding
    the folder: the second run is refused with the first one's PID and removes nothing;
    once the first has ended, the folder can be used again."""
    out = tmp_path / "out"
    ids = ["raster.fill_rule.shared_diagonal", badtargets.VICTIM]
    with _background_run([*ids, "--targets", "badtargets:Hang", "--timeout", "3600", "-o",
                          str(out)], tmp_path) as first:
        _wait_for("the first result", lambda: len(_journaled(out)) == 1, first)
        before = tree(out)
        second = renderconf("run", ids[0], "--targets", "reference", "-o", str(out),
                            cwd=tmp_path)
        assert second.returncode == EXIT_USAGE, second.stdout + second.stderr
        assert "Traceback" not in second.stderr
        assert f"another renderconf run (PID {first.pid}) is writing into this folder" \
            in second.stderr
        assert tree(out) == before
        assert (out / runner.MARKER).read_text().strip() == str(first.pid)
        (kept,) = load_run(out).results  # results.json comes at the end: the journal
        assert kept.target == "badtargets:Hang" and kept.verdict == "pass"
        assert all((out / rel).is_file() for rel in kept.arrays.values())
        os.killpg(first.pid, signal.SIGINT)
        first.communicate(timeout=120)
        assert first.returncode == EXIT_INTERRUPTED
    third = renderconf("run", ids[0], "--targets", "reference", "-o", str(out), cwd=tmp_path)
    assert third.returncode == 0, third.stdout + third.stderr
    assert [(r.case_id, r.target) for r in Run.load(out / "results.json").results] == [
        (ids[0], "reference")]
    assert (out / "arrays" / safe_name(ids[0]) / safe_name("reference")).is_dir()
    assert not (out / "arrays" / safe_name(ids[0]) / safe_name("badtargets:Hang")).exists()


# --- file modes --------------------------------------------------------------------------


def test_result_files_are_0644_whatever_the_umask(tmp_path: Path) -> None:
    out = tmp_path / "out"
    p = renderconf("run", badtargets.VICTIM, "--targets", "reference,badtargets:Shift",
                   "-o", str(out), cwd=tmp_path, umask=0o077)
    assert p.returncode == EXIT_FAILED, p.stdout + p.stderr  # Shift fails
    files = [f for f in out.rglob("*") if f.is_file()]
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, (f, oct(f.stat().st_mode))
    names = {f.relative_to(out).parts[0] for f in files}
    assert names >= {"results.json", "index.html", "junit.xml", "cases", "arrays", "logs",
                     runner.MARKER}
    for folder in [out, *(d for d in out.rglob("*") if d.is_dir())]:
        assert stat.S_IMODE(folder.stat().st_mode) == 0o755, folder
