"""The whole library run on a target once per test session, shared by every module that
needs it and by the xdist workers.

Several modules judge the same target on the whole library — a target's own module (every
case passes), the diagnosis validation (a correct target gets no finding), the example
renderer's tests — and each used to render it again. :func:`library_run` runs it once, with
diagnosis, into a folder of the session's shared temporary root; a worker that needs a run
another worker is making waits for it (an exclusive ``flock`` on the run's lock file, held
while it is made), and one that needs several starts with those nobody is making.

The targets one call makes are made as one run: their workers start together, and one
diagnosis pool serves them all, so a mistaken reference two targets of the same precision
both need is rendered once (docs/diagnosis.md, "Matching"; the pool's cache is keyed by
mistake, case content and precision). Judging and diagnosis are per target, so each
target's results and findings are what a run of that target alone gives.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest

from renderconf.model.case import Case
from renderconf.model.library import load_library
from renderconf.running import runner
from renderconf.running.results import Result, Run, safe_name

#: The file a target's folder holds once its run is complete: the path of the results.json
#: that holds it (a run of several targets, made together).
DONE = "done"


def _shared_root(factory: pytest.TempPathFactory) -> Path:
    """The session's folder that every xdist worker sees: the parent of the worker's own
    base folder under xdist (``pytest-N/popen-gwK``), the base folder itself otherwise."""
    base = factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = root / "library-runs"
    folder.mkdir(exist_ok=True)
    return folder


def _key(target: str, options: dict[str, Any] | None, diagnose: bool = True,
         cases: list[str] | None = None) -> str:
    text = json.dumps([target, options or {}] + ([] if diagnose else ["undiagnosed"])
                      + ([] if cases is None else [cases]), sort_keys=True)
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


def _made(root: Path, folders: dict[str, Path], options: dict[str, dict[str, Any]],
          diagnose: bool = True, cases: list[str] | None = None) -> dict[str, Run]:
    """The runs of the targets of ``folders`` (target → its folder, whose lock the caller
    holds): those not finished yet made now, together, as one run in a folder of its own,
    of the library's ``cases`` (ids; None: every case)."""
    todo = [t for t, f in folders.items() if not (f / DONE).is_file()]
    if todo:
        names = "\0".join(folders[t].name for t in todo)
        out = root / f"run-{hashlib.sha256(names.encode()).hexdigest()[:16]}"
        runner.run(_cases(cases), runner.RunOptions(
            targets=todo, out=out, jobs=2, diagnose=diagnose,
            target_options={t: options[t] for t in todo if options.get(t)}))
        for t in todo:
            (folders[t] / DONE).write_text(str(out / "results.json"))
    return {t: _target_run(Path((f / DONE).read_text()), t) for t, f in folders.items()}


def _cases(ids: list[str] | None) -> list[Case]:
    """The library's cases of ``ids``, in library order (None: the whole library)."""
    library = load_library()
    if ids is None:
        return library
    missing = set(ids) - {c.id for c in library}
    assert not missing, f"no library case {sorted(missing)}"
    return [c for c in library if c.id in set(ids)]


def _target_run(results: Path, target: str) -> Run:
    """One target's part of the run saved in ``results``."""
    done = Run.load(results)
    assert "diagnosis_error" not in done.meta, done.meta["diagnosis_error"]
    return Run(done.meta, [r for r in done.results if r.target == target],
               [f for f in done.findings if f["target"] == target])


def merged(runs: list[Run]) -> Run:
    """One run of the results and findings of ``runs``, in their order, with the metadata
    of the first."""
    return Run(runs[0].meta, [r for one in runs for r in one.results],
               [f for one in runs for f in one.findings])


def library_run(factory: pytest.TempPathFactory, targets: list[str],
                options: dict[str, dict[str, Any]] | None = None, diagnose: bool = True,
                cases: list[str] | None = None) -> Run:
    """Every library case on each of ``targets`` (with ``options[target]`` for its
    adapter), diagnosed, as one run: the results and findings of the targets' runs in the
    order of ``targets``, the metadata of the first. Each target's run is made once per
    session, whoever needs it first; those of ``targets`` nobody else is making are made
    now, together, and then each of the others is waited for. ``diagnose=False``: a run
    without diagnosis (no findings), for a module that checks verdicts only; it is a run
    of its own, not shared with the diagnosed one. ``cases``: only these library cases
    (ids), a run of its own too."""
    options = options or {}
    root = _shared_root(factory)
    folders = {t: root / _key(t, options.get(t), diagnose, cases) for t in targets}
    for f in folders.values():
        f.mkdir(exist_ok=True)
    runs: dict[str, Run] = {}
    with ExitStack() as stack:  # the locks nobody holds, taken without waiting
        free = {t: f for t, f in folders.items()
                if stack.enter_context(_locked(f / "lock", block=False))}
        runs.update(_made(root, free, options, diagnose, cases))
    for t in targets:  # then, one at a time, the runs another worker was making
        if t not in runs:
            with _locked(folders[t] / "lock", block=True):
                runs.update(_made(root, {t: folders[t]}, options, diagnose, cases))
    return merged([runs[t] for t in targets])


def library_results(factory: pytest.TempPathFactory, target: str,
                    options: dict[str, Any] | None = None, diagnose: bool = True,
                    cases: list[str] | None = None) -> dict[str, Result]:
    """:func:`library_run` of one target, its results by case id."""
    done = library_run(factory, [target], {target: options} if options else None, diagnose,
                       cases)
    return {r.case_id: r for r in done.results}
