"""Holds a spawned worker at the very start of its interpreter, for the interrupt test of
tests/test_runner.py (``PYTHONPATH`` names this folder only for that test's run).

When ``RENDERCONF_TEST_GATE`` names a folder and this interpreter is a multiprocessing
worker (its command line runs ``spawn_main``), ``site`` imports this module before the
worker has imported anything of its own: it writes ``<folder>/<pid>.started`` and then
waits in ``open(<folder>/go)``, a FIFO, until the test opens the FIFO for writing. A
Ctrl-C the test sends meanwhile lands in exactly the window where an interpreter that does
not block SIGINT ends with a KeyboardInterrupt traceback — however fast or busy the
machine. Any other interpreter (the run itself, the resource tracker) passes through.
"""

from __future__ import annotations

import os
import sys


def _hold() -> None:
    folder = os.environ.get("RENDERCONF_TEST_GATE")
    if not folder or "spawn_main" not in " ".join(getattr(sys, "orig_argv", sys.argv)):
        return
    with open(os.path.join(folder, f"{os.getpid()}.started"), "w"):
        pass
    with open(os.path.join(folder, "go"), encoding="utf-8") as fifo:  # the test's go
        fifo.read()


_hold()
