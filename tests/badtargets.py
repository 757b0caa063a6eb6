"""Real adapters that misbehave, for the runner, CLI and pytest-plugin tests.

Each is a target named ``badtargets:Name`` (the tests put this folder on ``sys.path``, and
the runner's spawned worker inherits it). Most of them render correctly, through the
reference, except for one case, :data:`VICTIM`, where they do their particular wrong
thing — so a test can check that the cases before and after it still get results, on a
fresh worker where the bad one took its process down.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.reference import ReferenceAdapter
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame

#: The case the selective adapters misbehave on.
VICTIM = "raster.fill_rule.fan"
#: Written to stderr just before a crash; the runner must show it in the result's log.
CRASH_MARK = "badtargets: about to crash, the driver's last words"
RAISE_MESSAGE = "badtargets: the shader would not compile"
NOT_SUPPORTED_REASON = "badtargets: this renderer has no fill rule today"
UNAVAILABLE_REASON = "badtargets: no such GPU on this machine"
#: Written to stderr when SlowStart begins to start.
START_MARK = "badtargets: starting, slowly"


class _Base(ReferenceAdapter):
    """The reference, renamed; subclasses override :meth:`misbehave`."""

    name = "badtargets"

    def render(self, case: Case) -> Frame:
        if case.id == VICTIM:
            return self.misbehave(case)
        return super().render(case)

    def misbehave(self, case: Case) -> Frame:
        return super().render(case)


class Crash(_Base):
    """The process dies (as a segfaulting driver would) on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        print(CRASH_MARK, file=sys.stderr, flush=True)
        os._exit(3)


class Abort(_Base):
    """``abort()`` on the victim case: killed by SIGABRT, not a clean exit."""

    def misbehave(self, case: Case) -> Frame:
        print(CRASH_MARK, file=sys.stderr, flush=True)
        os.abort()


class Hang(_Base):
    """Never returns on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        time.sleep(10**6)
        raise AssertionError("unreachable")


#: Written to stderr by :class:`HangWithChild`, followed by its child's process id.
CHILD_MARK = "badtargets: started child"


class HangWithChild(_Base):
    """On the victim case, starts a child process (a real one, sleeping) and then never
    returns, as a renderer waiting on a helper program it started would: a timeout must
    take the child down with the worker."""

    def misbehave(self, case: Case) -> Frame:
        import subprocess

        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(10**6)"])
        print(f"{CHILD_MARK} {child.pid}", file=sys.stderr, flush=True)
        child.wait()
        raise AssertionError("unreachable")


class Raise(_Base):
    """A Python exception on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        raise ValueError(RAISE_MESSAGE)


class WrongSize(_Base):
    """Half the case's height on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        frame = super().misbehave(case)
        frame.color = np.ascontiguousarray(frame.color[: frame.height // 2])
        frame.depth = None
        return frame


class NaN(_Base):
    """One NaN pixel on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        frame = super().misbehave(case)
        frame.color = frame.color.copy()
        frame.color[1, 2, 0] = np.nan
        return frame


class Refuse(_Base):
    """Raises :class:`NotSupported` on the victim case."""

    def misbehave(self, case: Case) -> Frame:
        raise NotSupported(NOT_SUPPORTED_REASON)


class Shift(_Base):
    """Every image moved one pixel to the right: a half-pixel-offset kind of bug. Wrong on
    every case that draws something."""

    def render(self, case: Case) -> Frame:
        frame = ReferenceAdapter.render(self, case)
        frame.color = np.roll(frame.color, 1, axis=1)
        if frame.depth is not None:
            frame.depth = np.roll(frame.depth, 1, axis=1)
        return frame


class Unavailable(_Base):
    """Says it does not work here."""

    def available(self) -> tuple[bool, str]:
        return False, UNAVAILABLE_REASON


class BrokenInit:
    """The factory itself raises (a missing library, say)."""

    def __init__(self) -> None:
        raise ImportError("badtargets: libGL.so.1 not found")


class ExitAtStart:
    """The process dies while the adapter is being made (a driver that aborts on load)."""

    def __init__(self) -> None:
        print(CRASH_MARK, file=sys.stderr, flush=True)
        os._exit(4)


class SlowStart(_Base):
    """Never gets through its start (a GL context, a browser that hangs while it loads):
    says :data:`START_MARK` on stderr, then waits, for a test to interrupt it there."""

    def __init__(self) -> None:
        print(START_MARK, file=sys.stderr, flush=True)
        time.sleep(10**6)


class Slow(_Base):
    """Correct, but takes 0.3 s a case (for interrupting a run)."""

    def render(self, case: Case) -> Frame:
        time.sleep(0.3)
        return ReferenceAdapter.render(self, case)


class NoLines(_Base):
    """Declares it cannot draw lines: cases with lines are not supported, with the
    capability named, before anything is rendered."""

    capabilities = Capabilities(features=frozenset(FEATURES) - {"lines"},
                                reasons={"lines": "badtargets draws no lines"})

    def render(self, case: Case) -> Frame:
        if any(m.primitive == "lines" for m in case.mesh):
            raise AssertionError("the runner asked for a case the target cannot express")
        return super().render(case)


class Emulating(_Base):
    """Correct, and declares that it encodes sRGB itself rather than its renderer: such
    cases judge the adapter and are recorded as emulated."""

    capabilities = Capabilities(features=frozenset(FEATURES),
                                emulated=frozenset({"srgb-encoding"}))


class Brighter(_Base):
    """Every colour channel 0.3 % too bright: outside the strict tolerance, inside the weak
    one (a renderer with coarser arithmetic) — a ``warn``."""

    def render(self, case: Case) -> Frame:
        frame = ReferenceAdapter.render(self, case)
        frame.color = frame.color.copy()
        frame.color[..., :3] *= 1.003
        return frame


#: The folder :class:`TogetherStart` meets in (an environment variable, which the runner's
#: spawned workers inherit).
BARRIER_ENV = "BADTARGETS_BARRIER"
#: How many targets :class:`TogetherStart` waits for, and how long (generous: a busy
#: machine starts a worker in seconds; a run that starts them one after another never
#: gets there).
BARRIER_PARTIES = 2
BARRIER_TIMEOUT_S = 120.0


class TogetherStart(_Base):
    """Correct, but its start ends only once :data:`BARRIER_PARTIES` targets are starting
    at the same time: each leaves a file in the folder :data:`BARRIER_ENV` names and waits
    for the others' (a file barrier); alone past :data:`BARRIER_TIMEOUT_S` it raises,
    and the target is unavailable."""

    def __init__(self) -> None:
        folder = os.environ[BARRIER_ENV]
        with open(os.path.join(folder, f"{type(self).__name__}-{os.getpid()}"), "w"):
            pass
        deadline = time.monotonic() + BARRIER_TIMEOUT_S
        while len(os.listdir(folder)) < BARRIER_PARTIES:
            if time.monotonic() > deadline:
                raise RuntimeError(f"badtargets: started alone for {BARRIER_TIMEOUT_S:g} s")
            time.sleep(0.01)


class TogetherStartToo(TogetherStart):
    """:class:`TogetherStart` as a second target."""
