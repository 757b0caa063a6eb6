"""Worker processes and Ctrl-C: the parent stops its workers itself, so a worker must never
die of a SIGINT sent to the whole process group — not even while its interpreter is still
starting. Used by the runner's target workers and diagnosis's mistake workers."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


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
