"""The expected frames a run judges against (docs/design.md §8): the reference's frames
and the statistical expectation of each case, made on first use and shared by every
target (and every submission, when grading) that asks for them; kept on disk too where
the cache has a :class:`~renderconf.running.reference_store.ReferenceStore`, so that
other runs and other processes read them instead of rendering them again."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from renderconf import judge
from renderconf.judge.verdict import Verdict
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Expectation, Frame, ReferenceFrame
from renderconf.model.profiles import REFERENCE_PROFILES, STATISTICAL

from .reference_store import ReferenceStore, made_together, precision_part

__all__ = ["ReferenceCache", "judged", "shared_cache"]


class ReferenceCache:
    """The expected frames a target is judged against, made on first use: the reference
    frames per (case, precision, profile), and the statistical expectation per case.

    Thread-safe, and shareable between runs (grading many submissions renders each
    reference once): a frame that one thread is rendering is waited for by the others
    asking for it, not rendered twice. With a ``store``, a frame not in memory is read
    from it, and one rendered is written to it (shared across runs and processes)."""

    def __init__(self, store: ReferenceStore | None = None) -> None:
        self.store = store
        self._frames: dict[tuple[Any, ...], Any] = {}
        self._lock = threading.Lock()
        self._pending: dict[tuple[Any, ...], threading.Lock] = {}

    def _cached(self, key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
        """The value under ``key``, made by ``make()`` by the first thread that asks."""
        with self._lock:
            hit = self._frames.get(key)
            if hit is not None:
                return hit
            pending = self._pending.setdefault(key, threading.Lock())
        with pending:  # one thread makes it; the others wait here for its value
            with self._lock:
                hit = self._frames.get(key)
            if hit is not None:
                return hit
            value = make() if self.store is None else \
                self.store.fetch([str(k) for k in key], make)
            _read_only(value)
            with self._lock:
                self._frames[key] = value
                self._pending.pop(key, None)
        return value

    def get(self, case: Case, caps: Capabilities, profile: str) -> ReferenceFrame:
        """The reference's frame of ``case`` with the intervals of ``profile`` and the
        coverage classes of the target's precision ``caps.precision``."""
        from renderconf.expectation import expected_frame

        def make() -> ReferenceFrame:
            return expected_frame(case, caps.precision, profile)
        return self._cached(_key(case, caps, profile), make)

    def expected(self, case: Case, caps: Capabilities) -> dict[str, ReferenceFrame]:
        """Reference profile → the reference frame, for each profile the judge reads. The
        frames missing from the cache are rendered together, in one render
        (:func:`~renderconf.expectation.expected_frames`): the first key to be made makes
        them all, and the others take theirs from it."""
        from renderconf.expectation import expected_frames

        make = made_together(lambda: expected_frames(case, caps.precision, REFERENCE_PROFILES))
        return {p: self._cached(_key(case, caps, p), lambda p=p: make(p))
                for p in REFERENCE_PROFILES}

    def statistical(self, case: Case) -> Expectation:
        """The statistical expectation of ``case``
        (:func:`renderconf.expectation.statistical.expectation`)."""
        from renderconf.expectation import statistical

        return self._cached((case.content_key, STATISTICAL),
                            lambda: statistical.expectation(case))

    def __len__(self) -> int:
        with self._lock:
            return len(self._frames)


def _key(case: Case, caps: Capabilities, profile: str) -> tuple[str, str, str]:
    """A reference frame's key: the case's content, the declared precision, the profile."""
    return case.content_key, precision_part(caps.precision), profile


def _read_only(value: Any) -> None:
    """Make the arrays of a cached frame or expectation read-only: every target judged
    against it shares them, so none may change them (and what is derived from them, a
    content name, holds for as long as they are cached)."""
    for f in dataclasses.fields(value):
        array = getattr(value, f.name)
        if isinstance(array, np.ndarray):
            array.flags.writeable = False


def judged(case: Case, frame: Frame, caps: Capabilities, references: ReferenceCache
           ) -> Verdict:
    """The judge's verdict on a target's ``frame`` of ``case``, against the expected frames
    of ``references`` (:func:`renderconf.judge.judge`)."""
    expectation = references.statistical(case) \
        if judge.needs_expectation(case, caps, frame) else None
    return judge.judge(case, frame, caps, references.expected(case, caps), expectation)


#: This process's reference caches, by the folder of the store behind them (None: in
#: memory only), kept across the runs and submissions a worker process serves.
_SHARED: dict[Path | None, ReferenceCache] = {}
_SHARED_LOCK = threading.Lock()


def shared_cache(folder: Path | str | None) -> ReferenceCache:
    """This process's reference cache over the on-disk store in ``folder`` (None: in
    memory only): one per process and folder, so that a pool process renders each
    reference once for every task it is given."""
    key = Path(folder).resolve() if folder is not None else None
    with _SHARED_LOCK:
        if key not in _SHARED:
            _SHARED[key] = ReferenceCache(ReferenceStore(key) if key is not None else None)
        return _SHARED[key]
