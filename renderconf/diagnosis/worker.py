"""Worker processes that render the reference with a known mistake (docs/diagnosis.md).

A mistake made by patching reference functions (:attr:`Mistake.patches`) changes module
attributes for as long as it is applied; in a process where the real reference renders
for judging (the runner's threads share one reference cache) that would corrupt verdicts.
So every mistaken reference is made here, in **spawned** processes of their own, whose
initializer allows patches (:func:`renderconf.diagnosis.mistaken.allow_patches`); the
calling process never applies one.

:class:`MistakePool` hands out the expected frames of (mistake, case, precision) for the
judge's reference profiles, each made once per pool: the cache is keyed by the case's id
and a hash of its whole content, as the runner's reference cache is (docs/design.md,
"Running"), and a request another thread made already waits for that one's answer.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.precision import Precision
from renderconf.model.profiles import REFERENCE_PROFILES
from renderconf.running.processes import (
    leave_sigint_to_parent,
    sigint_blocked,
    spawn_context,
)

if TYPE_CHECKING:
    from renderconf.running.reference_store import ReferenceStore

#: What a pool renders: the catalogue ids of one mistake (a pair: two ids, made with
#: :func:`~renderconf.diagnosis.mistaken.combined`), or ``()`` for the unchanged reference
#: of the case given (a detector hands the case as its mistaken renderer reads it).
Spec = tuple[str, ...]
T = TypeVar("T")


def _initialise() -> None:
    """In each worker: leave Ctrl-C to the parent (it closes the pool itself; the process
    was started with SIGINT blocked), and allow patches — in this process only."""
    leave_sigint_to_parent()
    from renderconf.diagnosis import mistaken

    mistaken.allow_patches()


def _mistake(spec: Spec) -> Any:
    from renderconf.diagnosis import catalogue, mistaken

    parts = [catalogue.by_id(i) for i in spec]
    if len(parts) == 1:
        return parts[0]
    if len(parts) == 2:
        return mistaken.combined(parts[0], parts[1])
    raise ValueError(f"a mistake is one catalogue id or a pair of them, got {spec!r}")


@functools.cache
def _store(folder: str) -> ReferenceStore:
    """In a worker: the on-disk store in ``folder``, its keys made with the mistakes' code
    hash (:func:`~renderconf.running.reference_store.mistaken_code_hash`, read once)."""
    from renderconf.running.reference_store import ReferenceStore, mistaken_code_hash

    return ReferenceStore(Path(folder), code=mistaken_code_hash())


def _stored(folder: str | None, parts: list[str], make: Callable[[], T]) -> T:
    """``make()``, read from the store in ``folder`` where it was made before, and kept
    there once made (None: no store)."""
    return make() if folder is None else _store(folder).fetch(parts, make)


def _parts(kind: str, spec: Spec, key: str) -> list[str]:
    return [kind, "+".join(spec) or "-", key]


def _expected(spec: Spec, case: Case, precision: Precision, profiles: tuple[str, ...],
              key: str, folder: str | None) -> dict[str, ReferenceFrame]:
    """In a worker: the expected frames of ``case`` (content key ``key``) rendered with
    the mistake ``spec``, each profile's read from the store in ``folder`` where it holds
    it; those it lacks are made together, in one render."""
    from renderconf.running.reference_store import made_together, precision_part

    make = made_together(lambda: _render_expected(spec, case, precision, profiles))
    parts = [*_parts("mistaken", spec, key), precision_part(precision)]
    return {p: _stored(folder, [*parts, p], lambda p=p: make(p)) for p in profiles}


def _render_expected(spec: Spec, case: Case, precision: Precision,
                     profiles: tuple[str, ...]) -> dict[str, ReferenceFrame]:
    if not spec:
        from renderconf.expectation import expected_frames

        return expected_frames(case, precision, profiles)
    from renderconf.diagnosis import mistaken

    return mistaken.expected_all(_mistake(spec), case, precision, profiles)


def _frame(spec: Spec, case: Case, key: str, folder: str | None) -> Frame:
    """In a worker: what a renderer with the mistake ``spec`` draws for ``case`` (content
    key ``key``), read from the store in ``folder`` where it holds it."""
    from renderconf.diagnosis import mistaken

    return _stored(folder, _parts("mistaken-frame", spec, key),
                   lambda: mistaken.frame(_mistake(spec), case))


class MistakePool:
    """``jobs`` spawned processes (at least one, started on the first request) that render
    mistaken references, and the cache of what they made. Thread-safe; use it as a context
    manager, or :meth:`close` it. Closing (also on Ctrl-C) cancels what has not started
    and waits for the rest."""

    def __init__(self, jobs: int = 1, store: Path | str | None = None) -> None:
        self.jobs = max(1, int(jobs))
        #: the folder of an on-disk store (renderconf/running/reference_store.py) the
        #: workers read what they make from, and keep it in: shared by every run and
        #: submission that names it (None: made afresh by every pool)
        self.store = None if store is None else str(store)
        self._executor: ProcessPoolExecutor | None = None  # started on the first request
        self._closed = False
        self._lock = threading.Lock()
        self._futures: dict[tuple[Any, ...], Future[Any]] = {}
        self._keys: dict[int, tuple[Case, str]] = {}  # id(case) → (case, its content key)
        self._memo: dict[tuple[Any, ...], tuple[Any, tuple[Any, ...]]] = {}

    def __enter__(self) -> MistakePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _submit(self, key: tuple[Any, ...], fn: Any, *args: Any) -> Future[Any]:
        with self._lock:
            future = self._futures.get(key)
            if future is None:
                if self._closed:
                    raise RuntimeError("the diagnosis pool is closed")
                if self._executor is None:
                    self._executor = ProcessPoolExecutor(
                        max_workers=self.jobs, mp_context=spawn_context(),
                        initializer=_initialise)
                with sigint_blocked():
                    future = self._executor.submit(fn, *args)
                self._futures[key] = future
        return future

    def content_key(self, case: Case) -> str:
        """``case.content_key``, hashed once per case object: diagnosis asks for the same
        library case thousands of times, and hashing its whole JSON each time cost more
        than judging it. A :class:`Case` is frozen, so its key never changes; the pool
        holds the cases it keyed, so that no other object can take one's ``id``."""
        hit = self._keys.get(id(case))
        if hit is not None and hit[0] is case:
            return hit[1]
        key = case.content_key
        self._keys[id(case)] = (case, key)
        return key

    def expected_soon(self, spec: Spec, case: Case, precision: Precision
                      ) -> Future[dict[str, ReferenceFrame]]:
        """:meth:`expected`, started and not waited for (ask for many, then read them)."""
        content = self.content_key(case)
        return self._submit(("expected", tuple(spec), content, precision), _expected,
                            tuple(spec), case, precision, REFERENCE_PROFILES, content,
                            self.store)

    def expected(self, spec: Spec, case: Case, precision: Precision
                 ) -> dict[str, ReferenceFrame]:
        """Reference profile → the expected frame of ``case`` rendered with the mistake
        ``spec``, for a target of ``precision`` (one per :data:`REFERENCE_PROFILES`, as
        the judge reads them). A worker's exception is raised here."""
        return self.expected_soon(spec, case, precision).result()

    def frame_soon(self, spec: Spec, case: Case) -> Future[Frame]:
        """:meth:`frame`, started and not waited for."""
        content = self.content_key(case)
        return self._submit(("frame", tuple(spec), content), _frame, tuple(spec), case,
                            content, self.store)

    def frame(self, spec: Spec, case: Case) -> Frame:
        """The frame a renderer with the mistake ``spec`` draws for ``case``
        (:func:`~renderconf.diagnosis.mistaken.frame`)."""
        return self.frame_soon(spec, case).result()

    def remembered(self, key: tuple[Any, ...], make: Callable[[], T],
                   keep: tuple[Any, ...] = ()) -> T:
        """``make()``, worked out once per pool for ``key``: what diagnosis derives from
        the pool's renders alone (whether a mistaken frame differs from the correct one,
        whether a mistake changes a case) is the same for every target that asks, and a
        run or the confusion matrix diagnoses many. ``keep``: objects the key names by
        ``id``, held for the pool's life so that no other object can take their ids."""
        with self._lock:
            hit = self._memo.get(key)
        if hit is not None:
            return hit[0]
        value = make()
        with self._lock:
            self._memo[key] = (value, keep)
        return value

    def __len__(self) -> int:
        with self._lock:
            return len(self._futures)

    def close(self) -> None:
        with self._lock:
            executor, self._executor, self._closed = self._executor, None, True
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)
