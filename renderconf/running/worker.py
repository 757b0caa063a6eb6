"""A target's worker process: it loads one target's adapter and renders the cases its
parent sends, one at a time, until told to stop (the parent's side is
:class:`renderconf.running.runner.TargetProcess`).

A worker is a spawned interpreter, so everything it imports at start is paid again by
every target a run starts: this module imports only what serving needs (the case model,
to receive cases, and the adapters), not the runner, the judge or the reports.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import tempfile
import threading
import time
import traceback
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from renderconf.running.processes import leave_sigint_to_parent

if TYPE_CHECKING:
    from renderconf.model.case import Case


def serve(target: str, options: dict[str, Any], conn: Connection, log_path: str,
          scratch: str) -> None:
    """Serve render requests for one target until told to stop. Everything the process
    prints, native libraries included, goes to ``log_path``; its temporary files go to
    ``scratch``, which the parent removes even when it has to kill the worker.

    A Ctrl-C is the parent's to handle (it stops its workers itself): the process was
    started with SIGINT blocked (:func:`~renderconf.running.processes.sigint_blocked`), and
    ignoring it here drops one that came while the interpreter was still starting.

    The worker leads a session of its own (``setsid``), so its process group is the
    worker and everything it starts (a Blender, a browser): the parent kills that group
    (:func:`renderconf.running.runner._kill_tree`), and a terminal's Ctrl-C reaches the
    parent alone. Being out of the parent's group, it would outlive a parent killed
    outright (``kill -9`` of the run's group, a CI job's timeout) in the middle of a
    render: so it ends its group itself when the parent ends (:func:`_end_with_parent`)."""
    os.setsid()
    _end_with_parent()
    leave_sigint_to_parent()
    os.environ["TMPDIR"] = scratch
    tempfile.tempdir = None
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    from renderconf import adapters
    try:
        adapter = adapters.create(target, options)
        ok, why = adapter.available()
        conn.send(("hello", ok, why, adapter.capabilities, _safe_info(adapter) if ok else {}))
        if not ok:
            return
    except Exception as exc:  # reported to the parent as the target's state
        conn.send(("hello", False, f"{type(exc).__name__}: {exc}", None, {}))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg[0] == "stop":
            break
        case: Case = msg[1]
        t0 = time.perf_counter()
        try:
            frame = adapter.render(case)
            conn.send(("ok", frame, time.perf_counter() - t0))
        except adapters.NotSupported as exc:
            conn.send(("not-supported", str(exc), time.perf_counter() - t0))
        except adapters.RenderError as exc:  # the renderer's failure, with its own log
            conn.send(("error", str(exc), exc.log, time.perf_counter() - t0))
        except Exception as exc:  # one case's failure is that case's error
            conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                       time.perf_counter() - t0))
    adapter.close()


def _end_with_parent() -> None:
    """In a worker: a daemon thread waits on the parent process's sentinel (a pipe that
    becomes readable when the parent ends, however it ends) and then SIGKILLs the worker's
    own process group — the worker and what it started."""
    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        parent.join()
        os.killpg(os.getpgid(0), signal.SIGKILL)
    threading.Thread(target=watch, name="renderconf-parent-watch", daemon=True).start()


def _safe_info(adapter: Any) -> dict[str, str]:
    try:
        return {str(k): str(v) for k, v in adapter.info().items()}
    except Exception as exc:
        return {"info_error": f"{type(exc).__name__}: {exc}"}
