"""Worker processes: how they are spawned, and Ctrl-C. The parent stops its workers
itself, so a worker must never die of a SIGINT sent to the whole process group — not even
while its interpreter is still starting. Used by the runner's target workers, the run's
pool processes and diagnosis's mistake workers."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import sys
from collections.abc import Iterator
from importlib.machinery import ModuleSpec
from multiprocessing.context import SpawnContext


def spawn_context() -> SpawnContext:
    """multiprocessing's ``spawn`` context, its children told not to run this process's
    main script.

    A spawned child first re-runs the parent's ``__main__`` by its path (as
    ``__mp_main__``), for what the parent's main module defines; renderconf's workers
    receive only what the package itself defines, so that run is pure cost: for the
    ``renderconf`` command it imports the whole command line (the runner, the judge, the
    reports), about 0.1 s of CPU in every target worker and pool process a run starts, and
    a script that calls renderconf without an ``if __name__ == "__main__"`` guard would run
    again in each child. A main module that has a ``__spec__`` (``python -m``) is found by
    name instead, and one named ``__main__`` is never re-run (CPython's
    ``multiprocessing.spawn._fixup_main_from_name``): so a main script without one is given
    a spec of that name, as ``python -m`` gives its module. Nothing else reads it."""
    main = sys.modules.get("__main__")
    if main is not None and getattr(main, "__spec__", None) is None:
        main.__spec__ = ModuleSpec("__main__", None)
    return mp.get_context("spawn")


@contextlib.contextmanager
def sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in the calling thread while workers are started in the block. A
    spawned interpreter inherits the signal mask through ``exec``, so a Ctrl-C while it
    imports waits until it calls :func:`leave_sigint_to_parent` instead of ending it with a
    KeyboardInterrupt traceback; one meant for this process is delivered after the block.

    Starting a process first starts multiprocessing's resource tracker if it is not running,
    and that unblocks SIGINT when done: so it is started before the mask is set."""
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def leave_sigint_to_parent() -> None:
    """In a worker started under :func:`sigint_blocked`: ignore SIGINT from now on, and
    unblock it, which drops one that came while the interpreter was starting."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
