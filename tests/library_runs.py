"""The whole library run on a target once per test session, shared by every module that
needs it and by the xdist workers.

Several modules judge the same target on the whole library — a target's own module (every
case passes), the diagnosis validation (a correct target gets no finding), the example
renderer's tests — and each used to render it again. :func:`library_run` runs it once, with
diagnosis, into a folder of the session's shared temporary root; a worker that needs a run
another worker is making waits for it (an exclusive ``flock`` on the run's lock file, held
while it is made), and one that needs several starts with those nobody is making.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from renderconf.model.library import load_library
from renderconf.running import runner
from renderconf.running.results import Result, Run, safe_name

#: The file a finished run leaves beside its folder: the run is complete.
DONE = "done"


def _shared_root(factory: pytest.TempPathFactory) -> Path:
    """The session's folder that every xdist worker sees: the parent of the worker's own
    base folder under xdist (``pytest-N/popen-gwK``), the base folder itself otherwise."""
    base = factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = root / "library-runs"
    folder.mkdir(exist_ok=True)
    return folder


def _key(target: str, options: dict[str, Any] | None) -> str:
    text = json.dumps([target, options or {}], sort_keys=True)
    return f"{safe_name(target)}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


@contextmanager
def _locked(path: Path, block: bool) -> Iterator[bool]:
    """Hold an exclusive lock on ``path``; yields False when ``block`` is off and another
    process holds it."""
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _one(folder: Path, target: str, options: dict[str, Any] | None) -> Run:
    """The run of ``target`` in ``folder``: made now unless a finished one is there. The
    caller holds its lock."""
    if not (folder / DONE).is_file():
        out = folder / "run"
        runner.run(load_library(), runner.RunOptions(
            targets=[target], out=out, jobs=2, diagnose=True,
            target_options={target: options} if options else {}))
        (folder / DONE).write_text("")
    done = Run.load(folder / "run" / "results.json")
    assert "diagnosis_error" not in done.meta, done.meta["diagnosis_error"]
    return done


def library_run(factory: pytest.TempPathFactory, targets: list[str],
                options: dict[str, dict[str, Any]] | None = None) -> Run:
    """Every library case on each of ``targets`` (with ``options[target]`` for its
    adapter), diagnosed, as one run: the results and findings of the targets' runs in the
    order of ``targets``, the metadata of the first. Each target's run is made once per
    session, whoever needs it first."""
    options = options or {}
    root = _shared_root(factory)
    folders = {t: root / _key(t, options.get(t)) for t in targets}
    for f in folders.values():
        f.mkdir(exist_ok=True)
    runs: dict[str, Run] = {}
    for block in (False, True):  # first the runs nobody else is making, then the rest
        for t in targets:
            if t in runs:
                continue
            with _locked(folders[t] / "lock", block) as held:
                if held:
                    runs[t] = _one(folders[t], t, options.get(t))
    ordered = [runs[t] for t in targets]
    return Run(ordered[0].meta, [r for one in ordered for r in one.results],
               [f for one in ordered for f in one.findings])


def library_results(factory: pytest.TempPathFactory, target: str,
                    options: dict[str, Any] | None = None) -> dict[str, Result]:
    """:func:`library_run` of one target, its results by case id."""
    done = library_run(factory, [target], {target: options} if options else None)
    return {r.case_id: r for r in done.results}
