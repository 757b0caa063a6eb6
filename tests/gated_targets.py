"""A target that holds its frames until a test lets them go, for the distributed-run tests:
``gated_targets:Gated`` (this folder on ``sys.path``, or on ``PYTHONPATH`` for workers
started as processes of their own).

It is the reference, renamed, except that the cases in ``held`` wait, before they render,
until the file ``gate`` exists (or the process that started them is gone): a test can
stop a run with some results in and the rest running, kill a worker then, and let the run
go on — no sleeps, no races with the clock.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.model.case import Case
from renderconf.model.frame import Frame

#: How long a held case waits for its gate at most (a test that forgets it fails, late).
GATE_TIMEOUT_S = 300.0


class Gated(ReferenceAdapter):
    """The reference; the cases of ``held`` wait for the file ``gate`` first."""

    name = "gated"

    def __init__(self, gate: str, held: list[str], timeout_s: float = GATE_TIMEOUT_S) -> None:
        self.gate = Path(gate)
        self.timeout_s = timeout_s
        self.held = frozenset(held)
        self._parent = os.getppid()  # the run's worker that started this one

    def render(self, case: Case) -> Frame:
        if case.id in self.held:
            deadline = time.monotonic() + self.timeout_s
            while not self.gate.exists():
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{self.gate}: the gate was never opened")
                if os.getppid() != self._parent:  # the run was stopped: so is this
                    raise SystemExit(0)
                time.sleep(0.02)  # waiting for the test's event, not for time to pass
        return super().render(case)
