"""A target's whole process tree ends with its worker: a worker killed for a timeout takes
down the programs it started (a Blender, a browser), not only itself (the worker leads a
process group of its own, and the runner kills the group)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from renderconf.model.library import find_entries
from renderconf.running import runner

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
import badtargets  # noqa: E402

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="process groups and pidfds as Linux has them")

#: the per-case limit: long enough for the worker to start its child on a busy machine
TIMEOUT_S = 10.0
#: how long the child may take to end once its worker is killed (it ends at once)
GONE_WITHIN_S = 60.0
PR_SET_CHILD_SUBREAPER = 36


@pytest.fixture()
def subreaper() -> Iterator[None]:
    """This process as the child subreaper (``prctl(PR_SET_CHILD_SUBREAPER)``): the worker's
    orphaned children become ours, so that we can wait for one and reap it (here PID 1
    may reap nobody)."""
    libc = ctypes.CDLL(None, use_errno=True)
    assert libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0, os.strerror(ctypes.get_errno())
    yield
    libc.prctl(PR_SET_CHILD_SUBREAPER, 0, 0, 0, 0)


def _child_pid(log_dir: Path) -> int:
    """The pid :class:`badtargets.HangWithChild` wrote into its worker's log."""
    text = "".join(p.read_text() for p in log_dir.glob("badtargets_HangWithChild-*.log"))
    found = re.search(re.escape(badtargets.CHILD_MARK) + r" (\d+)", text)
    assert found, f"no child pid in the worker's log: {text!r}"
    return int(found.group(1))


def _ended(pid: int, within_s: float) -> bool:
    """Whether process ``pid`` ends within ``within_s`` seconds (its pidfd turns readable
    when it exits; one already gone and reaped, by us or by PID 1, has ended); killed and
    reaped either way where it is ours, so that no test leaves it behind."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        ready, _, _ = select.select([fd], [], [], within_s)
    finally:
        os.close(fd)
    if not ready:
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):  # reparented to PID 1, not to us
        os.waitpid(pid, 0)
    return bool(ready)


def test_a_timeout_kills_what_the_worker_started(tmp_path: Path, subreaper: None) -> None:
    """The victim case starts a sleeping child and hangs: after the timeout the child has
    ended with the worker (``os.kill(pid, 0)`` finds no such process), and the next case
    renders on a fresh worker."""
    victim = next(e.case for e in find_entries([badtargets.VICTIM]))
    proc = runner.TargetProcess("badtargets:HangWithChild", TIMEOUT_S, tmp_path)
    try:
        outcome = proc.render(victim)
        assert outcome.status == "error" and outcome.message.startswith("timeout")
        child = _child_pid(tmp_path)
        assert _ended(child, GONE_WITHIN_S), "the worker's child outlived the timeout"
        with pytest.raises(ProcessLookupError):
            os.kill(child, 0)
    finally:
        proc.close()


def test_the_worker_leads_a_process_group_of_its_own(tmp_path: Path) -> None:
    """A terminal's Ctrl-C goes to its foreground group: the worker is not in ours (the run
    stops its workers itself), and its group is its own, which a kill takes whole."""
    proc = runner.TargetProcess("badtargets:HangWithChild", TIMEOUT_S, tmp_path)
    try:
        assert proc.ensure()
        pid = proc._proc.pid
        assert os.getpgid(pid) == pid != os.getpgid(0)
    finally:
        proc.close()
    assert proc._proc is None


#: a run's process in small: start the target, print its worker's pid, render the victim
#: (which hangs); the test kills this process outright
_RUN = """
import sys
sys.path.insert(0, {tests!r})
from pathlib import Path
from renderconf.model.library import find_entries
from renderconf.running import runner
import badtargets
def main():
    victim = next(e.case for e in find_entries([badtargets.VICTIM]))
    proc = runner.TargetProcess("badtargets:HangWithChild", 3600.0, Path({logs!r}))
    assert proc.ensure(), proc.why
    print(proc._proc.pid, flush=True)
    proc.render(victim)
if __name__ == "__main__":
    main()
"""


def _wait_for_child(log_dir: Path, run: subprocess.Popen[str]) -> int:
    """The child's pid, once the worker has written it to its log (the render has begun),
    the log read again every 50 ms for at most GONE_WITHIN_S."""
    deadline = time.monotonic() + GONE_WITHIN_S
    while time.monotonic() < deadline:
        text = "".join(p.read_text() for p in log_dir.glob("badtargets_HangWithChild-*.log"))
        found = re.search(re.escape(badtargets.CHILD_MARK) + r" (\d+)", text)
        if found:
            return int(found.group(1))
        assert run.poll() is None, "the run ended before its render began"
        select.select([], [], [], 0.05)
    raise AssertionError("the worker never started its child")


def test_a_worker_ends_with_a_run_killed_outright(tmp_path: Path, subreaper: None) -> None:
    """SIGKILL to the run's process alone (no ``finally`` runs, nothing closes its
    workers) while a render hangs: the worker, out of the run's process group, sees its
    parent end and takes its own group down, the child it started with it."""
    logs = tmp_path / "logs"
    logs.mkdir()
    run = subprocess.Popen([sys.executable, "-c", _RUN.format(tests=str(TESTS),
                                                              logs=str(logs))],
                           stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        worker = int(run.stdout.readline())
        child = _wait_for_child(logs, run)
    finally:
        run.kill()
        run.wait(timeout=GONE_WITHIN_S)
    assert _ended(worker, GONE_WITHIN_S), "the worker outlived the run"
    assert _ended(child, GONE_WITHIN_S), "the worker's child outlived the run"
