"""A command started as a shell starts a foreground job: with SIGINT (Ctrl-C) at its
default action, whatever the process running the tests inherited.

A job that a non-interactive shell starts in the background (``make test &``, ``nohup``)
inherits SIGINT *ignored*, and a Python started so never installs its KeyboardInterrupt
handler (nor does what it spawns). A test that stops a run with a Ctrl-C would then wait
for it in vain. :func:`foreground` puts a small Python before the command that sets SIGINT
back to its default and ``exec``s the command in its place (the same process, so its pid
is the command's): the command starts as it does when a person types it."""

from __future__ import annotations

import sys

_SHIM = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
         "os.execv(sys.argv[1], sys.argv[1:])")


def foreground(command: list[str]) -> list[str]:
    """``command`` (its program an absolute path), started with SIGINT at its default."""
    return [sys.executable, "-c", _SHIM, *command]
