"""Running cases on targets: render, compare, judge, record — one case × target at a time.

Each target renders in a **worker process** of its own, started once and kept for the
whole run (a GL context or a browser page is expensive), so that a crash or a hang in one
case becomes an ``error`` result for that case while the run goes on: a worker that
dies is restarted for the next case, one that exceeds the time limit is killed.

The reference frames a target is judged against are rendered here, once per case for
each precision the targets declare and each tolerance profile the policy needs.
Each result is recorded as it comes, a line in the run's journal (``results.jsonl``,
:class:`~renderconf.running.results.Journal`) and its arrays under ``arrays/``;
``results.json`` is written once, atomically, when the run ends — interrupted or not — and a
run killed before that is rebuilt from the journal
(:func:`~renderconf.running.results.recover`), so a stopped run keeps what it did.

A run never claims more than it did: anything that goes wrong while a case is run and
judged becomes that case's ``error`` result, and after the run every case × target has a
result. The folder it writes is claimed first (:class:`RunFolder`): a run writes only into
a missing or empty folder or one a run wrote before (it holds :data:`MARKER`), and holds a
lock on it for as long as it lasts, so a second run into the same folder is refused.

When every case is done and saved, the run is diagnosed (:func:`diagnose_run`,
docs/diagnosis.md): the known mistakes the failing targets' frames match are named, in
worker processes of their own, and written into the results.
"""

from __future__ import annotations

import atexit
import collections
import concurrent.futures as cf
import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from multiprocessing import util as mp_util
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from renderconf import __version__
from renderconf.errors import UsageError
from renderconf.judge import compare
from renderconf.judge.verdict import Verdict
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.running import distribute, worker
from renderconf.running.processes import sigint_blocked, spawn_context
from renderconf.running.references import ReferenceCache, judged, shared_cache
from renderconf.running.results import (
    ARRAY_SUFFIX,
    FILE_MODE,
    JOURNAL,
    SCHEMA_ID,
    Journal,
    Result,
    Run,
    array_of,
    in_run_order,
    load_array_file,
    make_folder,
    safe_name,
    save_array,
    save_array_file,
)

DEFAULT_TIMEOUT_S = 120.0
#: How long a target may take to start (a GL context, LLVM, a browser), whatever the
#: per-case limit is.
STARTUP_TIMEOUT_S = 300.0
#: What a run writes into its folder; a new run removes these first, so a reused folder
#: never mixes two runs' pages and arrays.
RUN_OUTPUTS = ("results.json", JOURNAL, "junit.xml", "index.html", "arrays", "cases",
               "logs")
#: The file that marks a folder as written by renderconf, and its lock: a run holds an
#: exclusive ``flock`` on it while it writes, and it holds that run's PID.
MARKER = ".renderconf-run"


def _kill_tree(proc: Any) -> None:
    """SIGKILL to the worker's process group — the worker and what it started — then to
    the worker itself, in case it had not yet made its group
    (:func:`renderconf.running.worker.serve`); a group or process already gone is no
    error."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if proc.pid is not None:
            os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if proc.is_alive():
            proc.kill()


def _new_log(path: Path) -> None:
    """An empty log file at ``path``, :data:`FILE_MODE` whatever the umask."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, FILE_MODE)
    try:
        os.fchmod(fd, FILE_MODE)
    finally:
        os.close(fd)


@dataclass
class Outcome:
    """What a target did with one case."""

    status: str  # ok | not-supported | error
    frame: Frame | None = None
    message: str = ""
    log: str = ""
    seconds: float = 0.0


@dataclass
class TargetState:
    """What a target's worker said when it started, without the worker: whether the
    target is available, why not, its capabilities and info, and the options it was
    started with (what a run records of a target started in another process)."""

    target: str
    available: bool
    why: str
    capabilities: Capabilities | None
    info: dict[str, str]
    options: dict[str, Any]

    @classmethod
    def of(cls, proc: TargetProcess) -> TargetState:
        return cls(proc.target, proc.available, proc.why, proc.capabilities,
                   dict(proc.info), dict(proc.options))


class TargetProcess:
    """One target's worker process: started lazily, restarted after a crash or a hang."""

    def __init__(self, target: str, timeout_s: float = DEFAULT_TIMEOUT_S,
                 log_dir: Path | None = None, options: dict[str, Any] | None = None) -> None:
        self.target = target
        self.options = dict(options or {})
        self.timeout_s = timeout_s
        self._own_logs = log_dir is None  # a folder of its own, removed on close
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="renderconf-worker-"))
        self._scratch: str | None = None
        self.available = False
        self.why = ""
        self.capabilities: Capabilities | None = None
        self.info: dict[str, str] = {}
        self._proc: Any = None
        self._conn: Connection | None = None
        self._log: Path | None = None
        self._starts = 0
        self._kill_lock = threading.Lock()
        self._stop_sent: Connection | None = None  # the pipe "stop" was sent on
        #: a render asked ahead (:meth:`ask_ahead`): the case, when it was asked, and the
        #: log's size then; its answer is the next one on the pipe
        self._asked: tuple[Case, float, int] | None = None

    def _spawn(self) -> Connection:
        """Make the log file and the scratch folder and start the worker process."""
        ctx = spawn_context()
        parent, child = ctx.Pipe()
        self._conn = parent
        self._asked = None  # a new worker has been asked nothing
        try:
            make_folder(self.log_dir)
            self._log = self.log_dir / (f"{safe_name(self.target)}-{os.getpid()}-{id(self)}-"
                                        f"{self._starts}.log")
            _new_log(self._log)
            self._scratch = tempfile.mkdtemp(prefix="renderconf-scratch-")
            self._proc = ctx.Process(target=worker.serve,
                                     args=(self.target, self.options, child, str(self._log),
                                           self._scratch), daemon=True)
            with sigint_blocked():
                self._proc.start()
        finally:
            child.close()
        return parent

    def start(self) -> None:
        """Start the worker and wait for its hello. A worker that cannot even be started
        (its log file, the process) makes the target unavailable, with the reason."""
        self._starts += 1
        try:
            parent = self._spawn()
        except Exception as exc:
            self._kill()
            self.available = False
            self.why = f"its worker could not be started: {type(exc).__name__}: {exc}"
            return
        startup = max(self.timeout_s, STARTUP_TIMEOUT_S)
        if not parent.poll(startup):
            self._kill()
            self.available, self.why = False, f"did not start within {startup:g} s"
            return
        try:
            _, ok, why, caps, info = parent.recv()
        except EOFError:
            self.available, self.why = False, "the worker died while starting: " + self._tail()
            self._kill()
            return
        except Exception as exc:  # an answer this process cannot read (unpickled)
            self.available = False
            self.why = f"its worker's answer could not be read: {type(exc).__name__}: {exc}"
            self._kill()
            return
        self.available, self.why, self.info = ok, why, info
        if caps is not None:
            self.capabilities = caps
        if not ok:
            self._kill()

    def ensure(self) -> bool:
        """Start the worker if it is not running; False once the target has said it is
        unavailable here (that answer is not asked again)."""
        if self._starts and not self.available:
            return False
        if self._proc is None or not self._proc.is_alive():
            self.start()
        return self.available

    def _tail(self, n: int = 4000) -> str:
        """The last ``n`` characters of the worker's log."""
        return self._log_since(0, n)

    def _log_size(self) -> int:
        """The worker's log's size in bytes now (0 when there is none)."""
        try:
            return self._log.stat().st_size if self._log is not None else 0
        except OSError:
            return 0

    def _log_since(self, offset: int, n: int = 4000) -> str:
        """The last ``n`` characters the worker logged after byte ``offset``."""
        if self._log is None:
            return ""
        try:
            with self._log.open("rb") as f:
                f.seek(offset)
                return f.read().decode(errors="replace")[-n:]
        except OSError:
            return ""

    def _kill(self) -> None:
        """Kill the worker and let go of its pipe, scratch folder and box. Safe from any
        thread and more than once: each thing is taken under the lock and let go by one
        caller only (two closes of one pipe would close a descriptor reused meanwhile)."""
        with self._kill_lock:
            proc, self._proc = self._proc, None
            conn, self._conn = self._conn, None
            scratch, self._scratch = self._scratch, None
            self._asked = None
        killed = proc is not None and proc.is_alive()
        if proc is not None and proc.pid is not None:  # it was started; an ended worker
            _kill_tree(proc)                           # may leave children in its group
            proc.join(60)
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.close()
        if scratch is not None:  # what a killed worker could not clean up
            shutil.rmtree(scratch, ignore_errors=True)
        if killed:  # its sandboxed program's job folder and cgroup, if it was running one
            from renderconf.running import sandbox
            sandbox.sweep()

    def ask_ahead(self, case: Case) -> None:
        """Ask the running worker for ``case``'s frame now, without waiting for it: the
        next :meth:`render` of that case takes the answer, so the worker renders while
        the caller judges the case before. Nothing is asked where the worker is not
        running, the target cannot render the case, or a render is asked already. The
        time limit counts from now."""
        proc, conn = self._proc, self._conn
        caps = self.capabilities
        if self._asked is not None or conn is None or proc is None or not proc.is_alive() \
                or not self.available or caps is None or caps.why_not(case):
            return
        log_start, t0 = self._log_size(), time.perf_counter()
        try:
            conn.send(("render", case))
        except (BrokenPipeError, ConnectionResetError, OSError):
            self._kill()  # render starts a fresh worker and says what happened
            return
        self._asked = (case, t0, log_start)

    def _answer_ahead(self, case: Case) -> tuple[float, int] | None:
        """When ``case`` was asked ahead and the log's size then; a render asked ahead
        for another case is waited for and its answer dropped (the worker answers in
        order), and a worker that gives none in time is killed."""
        asked, self._asked = self._asked, None
        if asked is None:
            return None
        if asked[0] is case:
            return asked[1], asked[2]
        conn = self._conn
        try:
            if conn is None or not conn.poll(max(0.0, self.timeout_s - (
                    time.perf_counter() - asked[1]))):
                raise TimeoutError
            conn.recv()
        except Exception:  # no answer, or one that cannot be read: start afresh
            self._kill()
            self.ensure()
        return None

    def render(self, case: Case) -> Outcome:
        if not self.ensure():
            return Outcome("error", message=f"target {self.target} unavailable: {self.why}")
        ahead = self._answer_ahead(case)
        if self._conn is None:  # the worker asked ahead for another case was lost
            return Outcome("error", message=f"target {self.target} unavailable: {self.why}")
        if ahead is not None:
            t0, log_start = ahead
        else:
            log_start = self._log_size()  # not the whole log read again for every case
            t0 = time.perf_counter()
        try:
            if ahead is None:
                self._conn.send(("render", case))
            if not self._conn.poll(max(0.0, self.timeout_s - (time.perf_counter() - t0))):
                self._kill()
                return Outcome("error", message=f"timeout: no frame after {self.timeout_s:g} s",
                               seconds=time.perf_counter() - t0)
            msg = self._conn.recv()
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
            code = self._proc.exitcode if self._proc is not None else None
            self._proc.join(5) if self._proc is not None else None
            code = self._proc.exitcode if self._proc is not None else code
            log = self._log_since(log_start)
            self._kill()
            return Outcome("error", message=f"crash: the target's process died (exit code "
                           f"{code})", log=log, seconds=time.perf_counter() - t0)
        if msg[0] == "ok":
            return Outcome("ok", frame=msg[1], seconds=msg[2])
        if msg[0] == "not-supported":
            return Outcome("not-supported", message=msg[1], seconds=msg[2])
        return Outcome("error", message=msg[1], log=msg[2], seconds=msg[3])

    def abort(self) -> None:
        """Kill the worker process now, from any thread: a start waiting for its hello
        then ends at once (the worker is gone) and cleans up after it."""
        proc = self._proc
        if proc is not None:
            _kill_tree(proc)

    def stop(self) -> None:
        """Ask the worker to end, without waiting: it closes its renderer and exits.
        Stopping several workers first and then closing them waits for the slowest, not
        for their sum (:func:`close_all`)."""
        conn, proc = self._conn, self._proc
        if conn is not None and proc is not None and proc.is_alive() and \
                self._stop_sent is not conn:
            self._stop_sent = conn
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("stop",))

    def close(self) -> None:
        """Stop the worker, wait for it a few seconds, then kill what is left."""
        self.stop()
        proc = self._proc
        if proc is not None and proc.is_alive():
            proc.join(5)
        self._kill()
        if self._own_logs:
            shutil.rmtree(self.log_dir, ignore_errors=True)


# --------------------------------------------------------------------------------------
# Judging one frame
# --------------------------------------------------------------------------------------

def _case_summary(case: Case) -> dict[str, Any]:
    return {"why": case.case.why.strip(), "checks": list(case.case.checks),
            "requires": sorted(case.case.requires), "tags": list(case.case.tags),
            "width": case.output.width, "height": case.output.height,
            "format": case.output.format, "encoding": case.output.encoding}


#: The roles of a result's arrays that come from the reference, not the target: the same
#: for every target judged at the same precision, so a run stores each distinct one once.
REFERENCE_ROLES = frozenset({"reference", "lo", "hi", "coverage", "value_mask",
                             "reference_depth"})
#: The folder of a case's arrays that holds the reference's, by content.
SHARED_ARRAYS = "reference-arrays"


def save_arrays(run_dir: Path, case: Case, target: str, arrays: dict[str, np.ndarray | None],
                name: str = "frame") -> dict[str, str]:
    """Write the arrays of one case × target; return role → path relative to ``run_dir``.

    The target's own arrays go together into ``arrays/<case>/<target>/<name>.npz``, each
    the member named by its role (``numpy.load(path)[role]``); a later call for the same
    result (a diagnosis' arrays) names a file of its own. The reference's
    (:data:`REFERENCE_ROLES`) go to ``arrays/<case>/reference-arrays/<sha256>.npz``, one
    array each, named by its content, so targets judged against the same reference share
    one file (names through :func:`~renderconf.running.results.safe_name`; the format is
    :func:`~renderconf.running.results.save_array_file`'s, read by
    :func:`~renderconf.running.results.load_array`)."""
    case_folder = Path("arrays") / safe_name(case.id)
    out: dict[str, str] = {}
    own: dict[str, np.ndarray] = {}
    for role, array in arrays.items():
        if array is None:
            continue
        if role not in REFERENCE_ROLES:
            own[role] = array
            continue
        rel = case_folder / SHARED_ARRAYS / f"{_content_name(array)}{ARRAY_SUFFIX}"
        if not (run_dir / rel).is_file():
            save_array(run_dir / rel, np.ascontiguousarray(array))
        out[role] = rel.as_posix()
    if own:
        rel = case_folder / safe_name(target) / f"{safe_name(name)}{ARRAY_SUFFIX}"
        save_array_file(run_dir / rel, own)
        out.update(dict.fromkeys(own, rel.as_posix()))
    return out


#: The content names of the arrays named last, by the array (kept, so that its ``id``
#: is not reused): the targets of a case are judged against the same reference arrays.
_named: collections.OrderedDict[int, tuple[np.ndarray, str]] = collections.OrderedDict()
_named_lock = threading.Lock()


def _content_name(array: np.ndarray) -> str:
    """The first 24 hex digits of the SHA-256 of ``array``'s dtype, shape and bytes (C
    order), remembered for the last few arrays named (they are read-only in a frame)."""
    with _named_lock:
        known = _named.get(id(array))
        if known is not None and known[0] is array and not array.flags.writeable:
            return known[1]
    data = np.ascontiguousarray(array)
    digest = hashlib.sha256(f"{data.dtype.str}{data.shape}".encode())
    digest.update(memoryview(data).cast("B"))  # the bytes, not a copy of them
    name = digest.hexdigest()[:24]
    if not array.flags.writeable:  # a writeable array may change: its name is not kept
        with _named_lock:
            _named[id(array)] = array, name
            while len(_named) > 64:
                _named.popitem(last=False)
    return name


def frame_arrays(ref: ReferenceFrame, test: Frame, verdict: Verdict
                 ) -> dict[str, np.ndarray | None]:
    """What the result of a judged frame keeps (role → array, for :func:`save_arrays`):
    the strict reference with its interval, coverage classes and value mask, the target's
    frame, depth of both where the target read it back, and the verdict's maps."""
    return {"reference": ref.color, "target": test.color, "lo": ref.lo, "hi": ref.hi,
            "coverage": ref.coverage, "value_mask": ref.value_mask,
            "reference_depth": ref.depth if test.depth is not None else None,
            "target_depth": test.depth, **verdict.maps}


def error_result(case: Case, target: str, reason: str, log: str = "") -> Result:
    """An ``error`` result of ``case`` on ``target``."""
    return Result(case_id=case.id, target=target, stage=case.stage, title=case.case.title,
                  verdict="error", reason=reason, log=log,
                  metrics={"case": _case_summary(case)})


Arrays = dict[str, np.ndarray | None]


def _failed(case: Case, target: str, exc: Exception) -> Result:
    """The ``error`` result of ``case`` on ``target`` when running it raised ``exc``."""
    return error_result(case, target, f"the run failed on this case: "
                        f"{type(exc).__name__}: {exc}", traceback.format_exc())


def evaluated(case: Case, target: TargetProcess, references: ReferenceCache,
              then: Case | None = None) -> tuple[Result, Arrays]:
    """Render ``case`` on ``target`` and judge it, the arrays not saved yet (role →
    array, for :func:`saved`); never raises: what goes wrong on the way (the target, the
    comparison, an answer from the worker that cannot be read) is this case's ``error``,
    with the message and the traceback, and no arrays. ``then``: the case this target
    renders next, asked of it (:meth:`TargetProcess.ask_ahead`) once this one's frame is
    in, so that it renders while this one is judged."""
    try:
        return _evaluate(case, target, references, then)
    except Exception as exc:
        return _failed(case, target.target, exc), {}


def saved(result: Result, arrays: Arrays, run_dir: Path, case: Case) -> Result:
    """``result`` with ``arrays`` saved into ``run_dir`` (:func:`save_arrays`); a save
    that fails makes it this case's ``error``."""
    if not arrays:
        return result
    try:
        return replace(result, arrays=save_arrays(run_dir, case, result.target, arrays))
    except Exception as exc:
        return _failed(case, result.target, exc)


def evaluate(case: Case, target: TargetProcess, references: ReferenceCache,
             run_dir: Path | None = None, then: Case | None = None) -> Result:
    """Render ``case`` on ``target``, judge it and save its arrays into ``run_dir`` (none
    when None); never raises. Whatever goes wrong on the way (the target, the
    comparison, saving the arrays, an answer from the worker that cannot be read) is this
    case's ``error``, with the message and the traceback."""
    result, arrays = evaluated(case, target, references, then)
    return saved(result, arrays, run_dir, case) if run_dir is not None else result


def info_values(meta: dict[str, Any]) -> dict[str, str | float]:
    """A frame's ``meta`` as ``target_info`` values (results.json): finite numbers stay
    numbers (``program_seconds``: 0.412, never "0.412"), everything else its ``str``."""
    def value(v: Any) -> str | float:
        if isinstance(v, int | float | np.integer | np.floating) and not isinstance(
                v, bool | np.bool_) and np.isfinite(v):
            return int(v) if isinstance(v, int | np.integer) else float(v)
        return str(v)

    return {k: value(v) for k, v in meta.items()}


def _evaluate(case: Case, target: TargetProcess, references: ReferenceCache,
              then: Case | None = None) -> tuple[Result, Arrays]:
    base: dict[str, Any] = dict(case_id=case.id, target=target.target, stage=case.stage,
                                title=case.case.title, metrics={"case": _case_summary(case)})
    available = target.ensure()
    caps = target.capabilities
    missing = caps.why_not(case) if caps is not None else None
    if not available and not missing:  # what it could not do anyway stays not-supported
        return Result(**base, verdict="error",
                      reason=f"target {target.target} unavailable: {target.why}"), {}
    assert caps is not None
    if missing:
        if then is not None:
            target.ask_ahead(then)
        return Result(**base, verdict="not-supported", reason=missing,
                      target_info=target.info), {}
    base["emulated"] = caps.emulated_for(case)
    # the checks it is judged on: a check it cannot make (depth, without depth readback)
    # is left out of the verdict, which names it (docs/design.md §4.2)
    base["metrics"]["case"]["checked"] = list(caps.checks_made(case))
    outcome = target.render(case)
    if then is not None:  # the next case renders while this one is judged
        target.ask_ahead(then)
    seconds = {"target": outcome.seconds}
    if outcome.status != "ok":
        verdict = "not-supported" if outcome.status == "not-supported" else "error"
        return Result(**base, verdict=verdict, reason=outcome.message, log=outcome.log,
                      seconds=seconds, target_info=target.info), {}
    assert outcome.frame is not None
    t0 = time.perf_counter()
    try:
        verdict = judged(case, outcome.frame, caps, references)
        ref = references.get(case, caps, "strict")
    except Exception as exc:  # a judging crash is this case's error
        return Result(**base, verdict="error", reason=f"comparison failed: "
                      f"{type(exc).__name__}: {exc}", log=traceback.format_exc(),
                      seconds=seconds, target_info=target.info), {}
    seconds["compare"] = time.perf_counter() - t0
    seconds["reference"] = float(ref.meta.get("seconds", 0.0))
    return Result.judged(verdict, **base, seconds=seconds, informative=caps.informative,
                         target_info={**target.info, **info_values(outcome.frame.meta)}
                         ), frame_arrays(ref, outcome.frame, verdict)


# --------------------------------------------------------------------------------------
# A whole run
# --------------------------------------------------------------------------------------

def _git(root: Path, *args: str) -> str:
    """``git -C root ARGS``'s output, stripped; raises OSError/SubprocessError on failure."""
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True,
                          text=True, timeout=10).stdout.strip()


def source_checkout(cases_dir: Path) -> Path | None:
    """The top level of the git checkout of renderconf that holds ``cases_dir``, or None.

    A checkout is a folder whose ``pyproject.toml`` names the ``renderconf`` project, whose
    ``cases/`` is ``cases_dir``, and which is git's own top level there (an installed copy
    in site-packages, or an unpacked sdist inside someone else's repository, is none)."""
    import tomllib

    root = cases_dir.resolve().parent
    if {"site-packages", "dist-packages"} & set(root.parts):
        return None
    try:
        project = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
        toplevel = Path(_git(root, "rev-parse", "--show-toplevel")).resolve()
    except (OSError, ValueError, subprocess.SubprocessError):
        return None
    named = project.get("project", {}).get("name") == "renderconf"
    return root if named and toplevel == root and (root / "cases").resolve() == \
        cases_dir.resolve() else None


def cases_provenance(cases_dir: Path) -> dict[str, Any]:
    """Where the run's cases come from (docs/design.md §7): ``cases_git`` (commit, and
    whether ``cases/`` has uncommitted changes) for a checkout of renderconf, else
    ``renderconf_version``, the release whose cases these are. One git process a run
    (:mod:`renderconf.running.provenance`): whether the folder is a checkout is asked once
    per process."""
    from renderconf.running import provenance

    root = provenance.checkout(cases_dir, source_checkout)
    if root is not None:
        with contextlib.suppress(OSError, subprocess.SubprocessError, ValueError):
            return {"cases_git": provenance.cases_git(root, _git)}
    return {"renderconf_version": __version__}


def run_metadata(targets: Mapping[str, TargetProcess | TargetState], argv: list[str]
                 ) -> dict[str, Any]:
    import importlib.resources

    cases_dir = Path(str(importlib.resources.files("renderconf.cases")))
    return {
        "renderconf": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": {"host": platform.node(), "system": platform.platform(),
                    "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(argv),
        **cases_provenance(cases_dir),
        "targets": {name: {"available": t.available, "why": t.why, **t.info,
                           **_judging(t)} for name, t in targets.items()},
    }


def _judging(target: TargetProcess | TargetState) -> dict[str, str]:
    """How a target is judged when not by each case's own profile: its ``judged_as`` and
    what set it (a renderer file's ``[capabilities]``, or the target itself)."""
    caps = target.capabilities
    if caps is None or caps.judged_as is None:
        return {}
    from_file = (target.options.get("capabilities") or {}).get("judged_as") is not None
    return {"judged_as": caps.judged_as,
            "judged_as_set_by": "the renderer file" if from_file else "the target"}


@dataclass
class RunOptions:
    targets: list[str]
    out: Path
    jobs: int = 1
    timeout_s: float = DEFAULT_TIMEOUT_S
    argv: list[str] = field(default_factory=lambda: list(sys.argv))
    #: per target, keyword arguments for its adapter's factory (e.g. ``shaders``)
    target_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: leave out targets that say they are unavailable here, instead of recording errors
    only_available: bool = False
    #: reference frames to judge against, shared with other runs (e.g. grading many
    #: submissions on the same cases); a new cache for this run when None
    references: ReferenceCache | None = None
    #: the folder of an on-disk reference store (renderconf/running/reference_store.py)
    #: that this run's references (and its pool processes') are kept in and read from,
    #: shared with other runs; None: in memory, for this run only
    reference_store: Path | None = None
    #: ``out``, claimed already by the caller, who holds it for longer than the run (the
    #: command line writes the report into it afterwards); claimed by the run when None
    folder: RunFolder | None = None
    #: after the cases, name the known mistakes the failing targets' frames match
    #: (docs/diagnosis.md): findings in the run, a diagnosis in each failing result
    diagnose: bool = True
    #: called with (done, total, what) while diagnosing
    diagnosis_progress: Callable[[int, int, str], None] | None = None
    #: called with (case id, target) as a case is handed to a target's worker, in this
    #: process (the job threads dispatch; the workers only render)
    started: Callable[[str, str], None] | None = None
    #: called once with the targets that will run (those left out as unavailable are
    #: not among them), after their workers have started and before the first case
    ready: Callable[[list[str]], None] | None = None
    #: run on a Dask cluster (:func:`renderconf.running.distribute.open_pool`:
    #: ``local:N`` or a scheduler's address); None: on this machine, ``jobs`` at a time
    #: (in worker processes when more than one; docs/scale.md)
    cluster: str | None = None


# --------------------------------------------------------------------------------------
# The folder a run writes
# --------------------------------------------------------------------------------------

class OutputFolderError(UsageError):
    """The folder a run was asked to write cannot be used: a file, a folder that cannot be
    made or written, a folder of someone else's, or one another run is writing."""


def _why(exc: OSError) -> str:
    """The reason of ``exc`` and the path it names, without Python's ``[Errno N]``."""
    if exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return exc.strerror or str(exc)


def _earlier_run(folder: Path, names: list[str]) -> bool:
    """Whether ``folder`` holds an earlier run's outputs and nothing else, as a run wrote
    them before runs marked their folders: a ``results.json`` of this schema."""
    if "results.json" not in names or not set(names) <= set(RUN_OUTPUTS):
        return False
    try:
        document = json.loads((folder / "results.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(document, dict) and document.get("schema") == SCHEMA_ID


def check_folder(folder: Path) -> None:
    """Raise :class:`OutputFolderError` unless a run may write into ``folder``: one that
    does not exist, an empty one, or one renderconf wrote (it holds :data:`MARKER`).
    Anything else is someone's own folder, and a run would remove parts of it."""
    if folder.exists() and not folder.is_dir():
        raise OutputFolderError(f"{folder}: expected a folder for the run's report, found "
                                "a file")
    if not folder.is_dir():
        return
    try:
        names = sorted(os.listdir(folder))
    except OSError as exc:
        raise OutputFolderError(f"{folder}: cannot be read: {_why(exc)}") from None
    if not names or MARKER in names or _earlier_run(folder, names):
        return
    shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
    raise OutputFolderError(
        f"{folder}: expected a new or empty folder, or one a renderconf run wrote; it holds "
        f"{shown}, and no {MARKER} file says renderconf wrote it. Nothing was removed: "
        "give another folder")


def _read_pid(fd: int) -> int | None:
    text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    return int(text) if text.isdigit() else None


def _lock(folder: Path) -> int:
    """Take the lock of ``folder`` (an exclusive ``flock`` on its :data:`MARKER`, which
    then holds this process's PID); the descriptor holds it until it is closed."""
    marker = folder / MARKER
    try:
        fd = os.open(marker, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, FILE_MODE)
    except OSError as exc:
        raise OutputFolderError(f"{marker}: cannot be written: {_why(exc)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        pid = _read_pid(fd) if isinstance(exc, BlockingIOError) else None
        os.close(fd)
        if not isinstance(exc, BlockingIOError):
            raise OutputFolderError(f"{marker}: cannot be locked: {_why(exc)}") from None
        who = f"PID {pid}" if pid is not None else "its PID not written yet"
        raise OutputFolderError(f"{folder}: another renderconf run ({who}) is writing into "
                                "this folder; wait for it to end, or give another "
                                "folder") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        os.fchmod(fd, FILE_MODE)
    except OSError as exc:
        os.close(fd)
        raise OutputFolderError(f"{marker}: cannot be written: {_why(exc)}") from None
    return fd


def _remove(folder: Path, names: Iterable[str]) -> None:
    for name in names:
        old = folder / name
        try:
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old)
            elif old.exists() or old.is_symlink():
                old.unlink()
        except OSError as exc:
            raise OutputFolderError(f"{old}: an earlier run's output cannot be removed: "
                                    f"{_why(exc)}") from None


class RunFolder:
    """The folder a run writes, claimed for as long as the ``with`` block lasts.

    Entering checks that a run may write there (:func:`check_folder`), makes the folder,
    takes its lock (:func:`_lock`: a second run into it is refused, naming this one's PID)
    and removes ``outputs``, what an earlier run left. Leaving releases the lock; the
    marker stays, so the next run may reuse the folder. Every refusal is an
    :class:`OutputFolderError`, before anything is removed."""

    def __init__(self, path: Path, outputs: Iterable[str] = RUN_OUTPUTS) -> None:
        self.path = Path(path)
        self.outputs = tuple(outputs)
        self._fd: int | None = None

    def __enter__(self) -> RunFolder:
        check_folder(self.path)
        try:
            make_folder(self.path)
        except OSError as exc:
            raise OutputFolderError(f"{self.path}: cannot make the folder: {_why(exc)}"
                                    ) from None
        self._fd = _lock(self.path)
        try:
            _remove(self.path, self.outputs)
        except BaseException:
            self.release()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def clear_outputs(folder: Path, names: Iterable[str]) -> None:
    """Remove what an earlier run wrote into ``folder`` (files or folders by name), where
    a run may write (:class:`RunFolder`: the folder is made and marked if need be; someone
    else's folder, or one another run holds, raises :class:`OutputFolderError`)."""
    with RunFolder(folder, names):
        pass


# --------------------------------------------------------------------------------------
# A whole run
# --------------------------------------------------------------------------------------

def _refuse_duplicate_ids(cases: list[Case]) -> None:
    """Two cases with one id would write the same arrays and page: refused."""
    seen: set[str] = set()
    for case in cases:
        if case.id in seen:
            raise UsageError(f"two selected cases share the id {case.id!r}; a run names its "
                             "arrays and pages by case id, so each must be unique")
        seen.add(case.id)


def _complete(the_run: Run, cases: list[Case], targets: list[str], why: str) -> None:
    """Give every case × target that has no result an ``error`` result saying ``why``, so
    that a finished run has one result for each, and nothing is dropped unseen."""
    have = {(r.case_id, r.target) for r in the_run.results}
    for case in cases:
        for target in targets:
            if (case.id, target) not in have:
                the_run.results.append(error_result(case, target, why))
    missing = {(c.id, t) for c in cases for t in targets} - \
        {(r.case_id, r.target) for r in the_run.results}
    assert not missing, f"results missing after the run: {sorted(missing)}"


def run(cases: Iterable[Case], options: RunOptions,
        progress: Callable[[Result], None] | None = None) -> Run:
    """Every case on every target, ``options.jobs`` at a time; results recorded as they
    come (the journal), results.json written once at the end.

    ``progress`` is called with each result. Every case × target gets a result (an
    exception while one is run and judged is its ``error``). The folder is claimed first
    (:class:`RunFolder`, unless ``options.folder`` holds it already): a folder that cannot
    be used raises :class:`OutputFolderError`, and duplicate case ids :class:`UsageError`,
    before anything is written. A KeyboardInterrupt stops the run; what was done is saved
    (``run.meta["interrupted"]``) and the exception propagates. A run killed outright
    leaves its journal, from which :func:`~renderconf.running.results.recover` rebuilds
    it.
    """
    cases = list(cases)
    _refuse_duplicate_ids(cases)
    options = replace(options, targets=list(dict.fromkeys(options.targets)))
    if options.folder is not None:
        return _run(cases, options, progress)
    with RunFolder(options.out) as folder:
        return _run(cases, replace(options, folder=folder), progress)


Targets = dict[str, TargetProcess]


def _start(options: RunOptions) -> tuple[Targets, RunOptions, dict[str, str]]:
    """The targets' worker processes, started; with ``only_available``, the targets
    unavailable here are left out (the options say which remain) and returned with why.
    A Ctrl-C while they start closes them and saves an empty run (not an earlier run's
    file) before it propagates."""
    pool = {t: TargetProcess(t, options.timeout_s, options.out / "logs",
                             options.target_options.get(t)) for t in options.targets}
    try:
        _start_together(list(pool.values()))
    except KeyboardInterrupt:
        close_all(pool.values())
        Run({**run_metadata(pool, options.argv), "interrupted": True}).save(
            options.out / "results.json")
        raise
    skipped: dict[str, str] = {}
    if options.only_available:
        skipped = {t: p.why for t, p in pool.items() if not p.available}
        options = replace(options, targets=[t for t in options.targets if t not in skipped])
        for t in skipped:
            pool.pop(t).close()
    return pool, options, skipped


def _join(threads: list[threading.Thread]) -> None:
    """Wait for ``threads``, in short waits, so that a Ctrl-C reaches this thread."""
    while any(th.is_alive() for th in threads):
        for th in threads:
            th.join(0.2)


def _start_together(procs: list[TargetProcess]) -> None:
    """Start the workers of ``procs`` at once, each :meth:`TargetProcess.ensure` in a
    thread of its own: the run waits for the slowest start, not for the sum of them
    (docs/design.md §8.1). What a start raises is raised here, as if they had started one
    after another. A Ctrl-C while they start kills the workers (their starts then end at
    once, the worker gone) and, once every start has ended, propagates."""
    raised: list[BaseException] = []

    def ensure(proc: TargetProcess) -> None:
        try:
            proc.ensure()
        except BaseException as exc:  # the caller's to raise, in its own thread
            raised.append(exc)

    threads = [threading.Thread(target=ensure, args=(p,), daemon=True) for p in procs]
    for th in threads:
        th.start()
    try:
        _join(threads)
    except KeyboardInterrupt:
        while any(th.is_alive() for th in threads):  # a worker spawned meanwhile, too
            for proc in procs:
                proc.abort()
            for th in threads:
                th.join(0.2)
        raise
    if raised:
        raise raised[0]


def close_all(procs: Iterable[TargetProcess]) -> None:
    """Close target workers: every one asked to stop first, then each waited for."""
    procs = list(procs)
    for proc in procs:
        proc.stop()
    for proc in procs:
        proc.close()


def _finish(the_run: Run, cases: list[Case], targets: list[str], crashed: list[str]) -> None:
    """Complete the run (every case × target a result, unless it was interrupted), sort its
    results by case then target, and stamp its end."""
    if not the_run.meta.get("interrupted"):
        _complete(the_run, cases, targets,
                  "no result: the run stopped before this case was done ("
                  + ("; ".join(crashed) or "no reason given") + ")")
    in_run_order(the_run.results, [c.id for c in cases], targets)
    the_run.meta["finished"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _references(store: Path | None) -> ReferenceCache:
    """A run's own reference cache, over the on-disk store in ``store`` where one is
    named (:class:`~renderconf.running.reference_store.ReferenceStore`)."""
    from renderconf.running.reference_store import ReferenceStore

    return ReferenceCache(ReferenceStore(store) if store is not None else None)


def _run(cases: list[Case], options: RunOptions,
         progress: Callable[[Result], None] | None) -> Run:
    if options.jobs > 1 or options.cluster is not None:  # in a pool (docs/scale.md)
        return run_pooled(cases, options, progress)
    out = options.out
    pool, options, skipped = _start(options)
    the_run = Run(run_metadata(pool, options.argv))
    the_run.meta["unavailable_targets"] = skipped
    if options.ready is not None:
        options.ready(list(options.targets))
    references = options.references if options.references is not None \
        else _references(options.reference_store)
    lock = threading.Lock()
    results_path = out / "results.json"
    journal = Journal(out / JOURNAL, the_run.meta, [c.id for c in cases], options.targets)
    stop = threading.Event()
    crashed: list[str] = []  # why the run stopped before its cases were done

    def work() -> None:
        for i, case in enumerate(cases):
            # one target (a submission being graded): its next case renders while this
            # one is judged; with more, the others' cases come between
            then = cases[i + 1] if i + 1 < len(cases) and len(options.targets) == 1 \
                else None
            for name in options.targets:
                if stop.is_set():
                    return
                if options.started is not None:
                    options.started(case.id, name)
                result = evaluate(case, pool[name], references, out, then)
                if stop.is_set():  # interrupted mid-case: the shutdown's doing, not the target's
                    return
                with lock:
                    the_run.results.append(result)
                    journal.append(result)
                if progress is not None:
                    progress(result)

    def worker() -> None:
        try:
            work()
        except BaseException as exc:  # the cases left get error results, saying this
            crashed.append(f"{type(exc).__name__}: {exc}")

    # the cases run in a thread of their own, so that a Ctrl-C reaches this one at once
    thread = threading.Thread(target=worker, daemon=True)
    ended = False
    try:
        thread.start()
        _join([thread])
        ended = True
    except KeyboardInterrupt:
        stop.set()
        the_run.meta["interrupted"] = True
        raise
    finally:
        close_all(pool.values())
        with lock:
            journal.close()
            _finish(the_run, cases, options.targets, crashed)
            if not (ended and options.diagnose):  # else written once diagnosis is done
                the_run.save(results_path)
    if options.diagnose:
        diagnose_run(the_run, cases, {t: p.capabilities for t, p in pool.items()},
                     references, options)
    return the_run


# --------------------------------------------------------------------------------------
# A run in a pool (docs/scale.md)
# --------------------------------------------------------------------------------------
# With ``--jobs N`` (N > 1) a run goes to N worker processes of this machine, with
# ``--cluster`` to a Dask cluster's workers (:func:`renderconf.running.distribute.open_pool`).
#
# The task is a **shard**: one case on a group of targets, those that need the same worker
# resources (:func:`~renderconf.running.distribute.resources_for`): a case's GL targets go
# to a worker with ``gl``, its Mitsuba targets to one with ``mitsuba``, so machines need
# not have every renderer; each group's process renders the references it judges against.
# A shard's affinity is its group: the local pool sends it to the process that ran the
# group before (:class:`~renderconf.running.distribute.ProcessPool`), so that each
# process starts the targets of its own groups only, and a group's targets are started
# once, not once per process.
#
# A pool process keeps its targets' worker processes (:class:`TargetProcess`) started from
# one task to the next, and its reference frames, for as long as it lives
# (:func:`_process_targets`). It renders, judges and — where the run's folder is on its
# machine (local processes, ``local:N``) — saves the arrays; a worker of an existing
# scheduler, which may be another machine, sends them back with the results and this
# process saves them. This process appends each result to the run's journal as it comes:
# a worker lost mid-run loses nothing that came back, and its task is run again (by Dask,
# or by the local pool: :class:`~renderconf.running.distribute.ProcessPool`); a task that
# fails for good gives each of its case × target an ``error`` result saying why.

#: At most this many target worker processes are kept by one pool process (the least
#: recently used is closed first): a long-lived cluster worker that serves many runs or
#: submissions does not accumulate them.
MAX_KEPT_TARGETS = 16
#: Tasks of each group handed to the pool ahead of those running, per slot: enough that
#: no worker waits for its group's next, few enough that "running" means running.
AHEAD_PER_SLOT = 2
#: Seconds between checks for a Ctrl-C while waiting for tasks.
POLL_S = 0.25


@dataclass(frozen=True)
class Shard:
    """One task of a pooled run: ``case`` on ``targets``, everything the pool process
    needs to start them (picklable: it may go to another machine)."""

    case: Case
    targets: tuple[str, ...]
    timeout_s: float
    #: per target, its adapter's options
    target_options: dict[str, dict[str, Any]]
    #: where the targets' logs go; None: a folder of the pool process's own
    log_dir: str | None
    #: where the arrays are saved; None: they are sent back with the results
    run_dir: str | None
    #: the on-disk reference store's folder, where the pool process can reach it
    reference_store: str | None = None


# --------------------------------------------------------------------------------------
# In the pool process
# --------------------------------------------------------------------------------------

_kept: collections.OrderedDict[tuple[Any, ...], TargetProcess] = collections.OrderedDict()
_kept_lock = threading.Lock()
_closer_registered = False


def _close_kept() -> None:
    """Close every kept target worker (the pool process is ending)."""
    with _kept_lock:
        procs = list(_kept.values())
        _kept.clear()
    close_all(procs)


def _register_closer() -> None:
    """Close the kept targets when this process ends: a multiprocessing finaliser (run
    before a pool process's daemonic children are stopped) and, for a plain process,
    atexit."""
    global _closer_registered
    if not _closer_registered:
        _closer_registered = True
        mp_util.Finalize(None, _close_kept, exitpriority=10)
        atexit.register(_close_kept)


def _process_targets(shard: Shard) -> dict[str, TargetProcess]:
    """The shard's targets' worker processes in this process, started (together) where
    new; kept for the next task of this thread (a thread's targets are its own: a Dask
    worker may run several tasks at once)."""
    _register_closer()
    thread = threading.get_ident()
    procs: dict[str, TargetProcess] = {}
    evicted: list[TargetProcess] = []
    with _kept_lock:
        for name in shard.targets:
            options = shard.target_options.get(name)
            key = (thread, name, shard.timeout_s, shard.log_dir,
                   json.dumps(options, sort_keys=True, default=str))
            if key not in _kept:
                _kept[key] = TargetProcess(name, shard.timeout_s,
                                           Path(shard.log_dir) if shard.log_dir else None,
                                           options)
            _kept.move_to_end(key)
            procs[name] = _kept[key]
        while len(_kept) > MAX_KEPT_TARGETS:
            evicted.append(_kept.popitem(last=False)[1])
    for proc in evicted:
        proc.close()
    _start_together([p for p in procs.values() if not p._starts])
    return procs


def probe_targets(shard: Shard) -> dict[str, TargetState]:
    """Start the shard's targets here (they are kept) and say how they started; and load
    what judging imports on first use, so that the process's first case (which the pool
    times as a warm task) is like its others."""
    distribute.can_start_processes()
    states = {name: TargetState.of(proc) for name, proc in _process_targets(shard).items()}
    compare.load_libraries()
    return states


def run_shard(shard: Shard) -> list[tuple[Result, Arrays]]:
    """The shard's case on each of its targets, rendered and judged here: each result
    with its arrays, saved already (and so none sent back) when the shard names the
    run's folder."""
    distribute.can_start_processes()
    procs = _process_targets(shard)
    out: list[tuple[Result, Arrays]] = []
    for name in shard.targets:
        result, arrays = evaluated(shard.case, procs[name],
                                   shared_cache(shard.reference_store))
        if shard.run_dir is not None:
            result, arrays = saved(result, arrays, Path(shard.run_dir), shard.case), {}
        out.append((result, arrays))
    return out


# --------------------------------------------------------------------------------------
# In the run's process
# --------------------------------------------------------------------------------------

def target_groups(options: RunOptions) -> list[tuple[str, ...]]:
    """The run's targets in the groups a shard runs together: those that need the same
    worker resources (in the run's order). Where the pool is this machine's (no cluster,
    or ``local:N``, whose workers offer every resource) the targets that need none (the
    reference, a ``module:Factory`` adapter) join the group of the GL targets, or else
    the first: they judge against the same reference frames, rendered once there."""
    groups: dict[tuple[tuple[str, float], ...], list[str]] = {}
    for name in options.targets:
        needs = distribute.resources_for(name, options.target_options.get(name))
        groups.setdefault(tuple(sorted(needs.items())), []).append(name)
    local = options.cluster is None or distribute.LOCAL.match(options.cluster.strip())
    free = groups.get(())
    if local and free is not None and len(groups) > 1:
        del groups[()]
        host = next((g for k, g in groups.items() if ("gl", 1.0) in k), next(iter(groups.values())))
        host[:0] = free
    order = {name: i for i, name in enumerate(options.targets)}
    return sorted((tuple(g) for g in groups.values()), key=lambda g: order[g[0]])


def _shard(options: RunOptions, case: Case, targets: tuple[str, ...]) -> Shard:
    """The shard of ``case`` on ``targets``: logs and arrays into the run's folder when
    the pool runs on this machine (no cluster, or ``local:N``), else sent back."""
    here = options.cluster is None or distribute.LOCAL.match(options.cluster.strip())
    return Shard(case, targets, options.timeout_s,
                 {t: options.target_options[t] for t in targets
                  if t in options.target_options},
                 str(options.out / "logs") if here else None,
                 str(options.out) if here else None,
                 str(options.reference_store) if here and options.reference_store else None)


def _resources(shard: Shard) -> dict[str, float]:
    needs: dict[str, float] = {}
    for name in shard.targets:
        needs.update(distribute.resources_for(name, shard.target_options.get(name)))
    return needs


def _wait(futures: Iterator[cf.Future[Any]] | list[cf.Future[Any]]) -> set[cf.Future[Any]]:
    """The futures of ``futures`` done after a short wait (so a Ctrl-C gets through)."""
    done, _ = cf.wait(list(futures), timeout=POLL_S, return_when=cf.FIRST_COMPLETED)
    return done


def _probe(pool: distribute.Pool, options: RunOptions, groups: list[tuple[str, ...]],
           cases: list[Case]) -> dict[str, TargetState]:
    """Each group's targets started on a worker, and how they started; a group whose
    task failed (no worker offers its resources, a daemonic worker) is unavailable, with
    that reason."""
    shards = {g: _shard(options, cases[0], g) for g in groups}
    futures = {pool.submit(probe_targets, shards[g], resources=_resources(shards[g]),
                           affinity=g): g for g in groups}
    pending = set(futures)
    while pending:
        pending -= _wait(pending)
    states: dict[str, TargetState] = {}
    for future, group in futures.items():
        exc = future.exception()
        for name in group:
            states[name] = future.result()[name] if exc is None else TargetState(
                name, False, _task_failure(exc), None, {},
                dict(options.target_options.get(name, {})))
    return states


def _task_failure(exc: BaseException) -> str:
    """What a failed task's exception says, for its results."""
    if isinstance(exc, distribute.NoWorker | distribute.WorkerLost):
        return str(exc)
    return f"the worker running this case failed: {type(exc).__name__}: {exc}"


def _results(shard: Shard, future: cf.Future[list[tuple[Result, Arrays]]],
             run_dir: Path) -> list[Result]:
    """A done task's results, its arrays saved here where they came back; an ``error``
    result for each of its targets when the task failed."""
    exc = future.exception()
    if exc is not None:
        return [error_result(shard.case, t, _task_failure(exc)) for t in shard.targets]
    return [saved(r, arrays, run_dir, shard.case) if arrays else r
            for r, arrays in future.result()]


def _stream(pool: distribute.Pool, shards: list[Shard], options: RunOptions,
            record: Callable[[Result], None],
            probed: Mapping[tuple[str, ...], tuple[str, ...]]) -> None:
    """Run ``shards`` in ``pool``, each group's a few ahead of those running (so that a
    slot finds its own group's next shard until the group has none left); each result
    to ``record`` as its task comes back. A shard's affinity is the group its targets
    were probed in (``probed``: a group → that group, which held unavailable targets too
    where some were dropped): the process that started them."""
    queues: dict[tuple[str, ...], collections.deque[Shard]] = {}
    for shard in shards:
        queues.setdefault(shard.targets, collections.deque()).append(shard)
    pending: dict[cf.Future[Any], Shard] = {}
    ahead = AHEAD_PER_SLOT * max(1, pool.slots)
    while any(queues.values()) or pending:
        for group, queue in queues.items():
            running = sum(1 for s in pending.values() if s.targets == group)
            for _ in range(min(len(queue), ahead - running)):
                shard = queue.popleft()
                if options.started is not None:
                    for name in shard.targets:
                        options.started(shard.case.id, name)
                pending[pool.submit(run_shard, shard, resources=_resources(shard),
                                    affinity=probed.get(group, group),
                                    later=len(queue))] = shard
        for future in _wait(pending):
            for result in _results(pending.pop(future), future, options.out):
                record(result)


def _run_in(pool: distribute.Pool, cases: list[Case], options: RunOptions,
            progress: Callable[[Result], None] | None) -> tuple[Run, RunOptions,
                                                                dict[str, TargetState]]:
    """The run's shards in ``pool``, journalled as they come; results.json saved when it
    ends (by diagnosis, when that follows). The run, the options as run (unavailable
    targets left out with ``only_available``), and how each target started."""
    groups = target_groups(options)
    try:
        states = _probe(pool, options, groups, cases)
    except KeyboardInterrupt:
        Run({**run_metadata({}, options.argv), "interrupted": True}).save(
            options.out / "results.json")
        raise
    skipped = {t: s.why for t, s in states.items() if not s.available} \
        if options.only_available else {}
    options = replace(options, targets=[t for t in options.targets if t not in skipped])
    the_run = Run(run_metadata({t: states[t] for t in options.targets}, options.argv))
    the_run.meta["unavailable_targets"] = skipped
    the_run.meta["pool"] = {"cluster": options.cluster, "slots": pool.slots}
    if options.ready is not None:
        options.ready(list(options.targets))
    journal = Journal(options.out / JOURNAL, the_run.meta, [c.id for c in cases],
                      options.targets)

    def record(result: Result) -> None:
        the_run.results.append(result)
        journal.append(result)
        if progress is not None:
            progress(result)

    probed = {tuple(t for t in g if t in options.targets): g for g in groups}
    groups = target_groups(options)  # the targets left, once the unavailable are dropped
    shards = [_shard(options, case, g) for case in cases for g in groups]
    ended = False
    try:
        _stream(pool, shards, options, record, probed)
        ended = True
    except KeyboardInterrupt:
        the_run.meta["interrupted"] = True
        raise
    finally:
        journal.close()
        _finish(the_run, cases, options.targets, [])
        if not (ended and options.diagnose):
            the_run.save(options.out / "results.json")
    return the_run, options, states


def run_pooled(cases: list[Case], options: RunOptions,
               progress: Callable[[Result], None] | None) -> Run:
    """:func:`renderconf.running.runner.run`'s work in a pool (``options.jobs`` local
    processes, or ``options.cluster``); diagnosis after, here, as for any run."""
    if not cases:  # nothing to shard: the run in this process says so
        return _run(cases, replace(options, jobs=1, cluster=None), progress)
    # the pool's processes close their targets while the run is diagnosed
    with distribute.open_pool(options.jobs, options.cluster, linger=True) as pool:
        the_run, options, states = _run_in(pool, cases, options, progress)
    try:
        if options.diagnose:
            diagnose_run(the_run, cases,
                         {t: states[t].capabilities for t in options.targets},
                         options.references or _references(options.reference_store),
                         options)
    except BaseException:
        pool.shutdown(kill=True)
        raise
    pool.shutdown()
    return the_run


# --------------------------------------------------------------------------------------
# Diagnosis, after the run
# --------------------------------------------------------------------------------------

def saved_frame(run_dir: Path, case: Case, result: Result) -> Frame | None:
    """A result's frame as the run saved it (``target`` and ``target_depth``), in the
    case's encoding; None when it has none."""
    rel = result.arrays.get("target")
    if rel is None:
        return None
    depth = result.arrays.get("target_depth")
    files: dict[str, dict[str, np.ndarray]] = {}  # each read once: frame and depth share one

    def read(path: str, role: str) -> np.ndarray:
        if path not in files:
            files[path] = load_array_file(run_dir / path)
        return array_of(files[path], role, path)

    return Frame(color=read(rel, "target"), encoding=case.output.encoding,
                 depth=read(depth, "target_depth") if depth is not None else None)


def diagnose_run(the_run: Run, cases: list[Case], caps: dict[str, Capabilities | None],
                 references: ReferenceCache, options: RunOptions) -> None:
    """Name the known mistakes the failing targets' frames match (docs/diagnosis.md), once
    every case is done and saved: the findings into ``the_run.findings``, each failing or
    warning result's best mistake into its ``diagnosis`` and the reference rendered with
    it as its array ``mistaken_reference``; results.json saved (once). Mistaken references
    render in worker processes of their own, ``options.jobs`` of them. A crash in
    diagnosis is recorded in the run's meta (``diagnosis_error``) and loses no result; a
    Ctrl-C is recorded there too, and propagates."""
    by_id = {c.id: c for c in cases}
    t0 = time.perf_counter()
    try:
        from renderconf.diagnosis import matching
        from renderconf.diagnosis.worker import MistakePool

        # the mistaken references are kept where the correct ones are, when on disk
        store = references.store.root if references.store is not None else None
        with MistakePool(options.jobs, store=store) as pool:
            found = matching.diagnose(
                cases, the_run.results,
                lambda r: saved_frame(options.out, by_id[r.case_id], r), caps.get,
                references, pool, progress=options.diagnosis_progress)
        _record_diagnosis(the_run, by_id, found, options.out)
        the_run.meta["diagnosis"] = {"seconds": round(time.perf_counter() - t0, 3),
                                     "findings": len(found.findings),
                                     "not_tried": found.errors[:50]}
    except KeyboardInterrupt:
        the_run.meta["diagnosis_error"] = "interrupted: diagnosis stopped by Ctrl-C"
        the_run.save(options.out / "results.json")
        raise
    except Exception as exc:  # the results stand; diagnosis says why it has nothing
        the_run.meta["diagnosis_error"] = f"diagnosis failed: {type(exc).__name__}: {exc}"
    the_run.save(options.out / "results.json")


def _record_diagnosis(the_run: Run, by_id: dict[str, Case], found: Any, run_dir: Path
                      ) -> None:
    """The diagnosis ``found`` (:class:`renderconf.diagnosis.matching.Diagnosis`) into
    the run: findings, each result's diagnosis and its mistaken reference array."""
    for r in the_run.results:
        key = (r.case_id, r.target)
        r.diagnosis = found.per_result.get(key)
        image = found.images.get(key)
        if image is not None:
            r.arrays.update(save_arrays(run_dir, by_id[r.case_id], r.target,
                                        {"mistaken_reference": image}, "diagnosis"))
    the_run.findings = [f.as_dict() for f in found.findings]
