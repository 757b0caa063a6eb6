"""What the pytest plugin keeps for one session (docs/pytest.md): the report folder it
writes, the run whose results it holds, the judging of a user's own frames
(``renderconf_judge``) and the merging of pytest-xdist workers' folders into one report.

The plugin module itself stays light (pytest imports it on every run, active or not); this
module, which brings numpy, the case model and the runner, is imported only when a case is
run or a frame is judged.

Folders: a serial session writes ``DIR`` (``--renderconf-report``), an xdist worker
``DIR/gwN``; when the workers are done, the controller moves their arrays and logs into
``DIR``, writes one ``results.json``, ``index.html``, ``cases/`` and ``junit.xml`` there
and removes the ``gwN`` folders. Either way the folder is claimed first
(:class:`~renderconf.running.runner.RunFolder`): what an earlier run wrote there, serial or
xdist, is removed, so ``DIR`` always describes this session.
"""

from __future__ import annotations

import re
import shutil
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from renderconf.judge.verdict import Verdict
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case, CaseError
from renderconf.model.features import FEATURES
from renderconf.model.frame import Frame
from renderconf.model.library import LibraryError, find_entries
from renderconf.running import runner
from renderconf.running.results import JOURNAL, Journal, Result, Run, load_run, safe_name


class RenderconfWarning(UserWarning):
    """A case within the weak policy only (verdict ``warn``)."""


#: The folder names of pytest-xdist's workers.
WORKER_FOLDER = re.compile(r"gw\d+")


# --------------------------------------------------------------------------------------
# The report folder of a session
# --------------------------------------------------------------------------------------

def _workers_left(folder: Path) -> list[str]:
    """The ``gwN`` folders an earlier xdist session left in ``folder``."""
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir()
                  if p.is_dir() and not p.is_symlink() and WORKER_FOLDER.fullmatch(p.name))


def _claim_old_layout(folder: Path) -> None:
    """A folder holding only worker folders, each marked by a run (as an xdist session
    left it before the controller merged them): the marker the top-level folder lacks, so
    that :class:`~renderconf.running.runner.RunFolder` takes it as renderconf's."""
    names = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
    if names and names == _workers_left(folder) and all(
            (folder / n / runner.MARKER).is_file() for n in names):
        (folder / runner.MARKER).touch()


class SessionReport:
    """The report folder of this pytest process and the run it holds, made on first use.

    ``base`` is the session's report folder, ``worker`` the xdist worker id (None in a
    serial session or the controller): the process writes ``base/worker``."""

    def __init__(self, base: Path, worker: str | None) -> None:
        self.base = base
        self.worker = worker
        self.out = base / worker if worker else base
        self.references = runner.ReferenceCache()
        self._folder: runner.RunFolder | None = None
        self._run: Run | None = None
        self._journal: Journal | None = None
        self._saved = 0  # how many results the results.json written last holds

    def run(self, targets: dict[str, runner.TargetProcess] | None = None) -> Run:
        """The session's run: on first use the folder is claimed (an earlier run's
        outputs, and in the top-level folder its workers' folders, removed; a folder that
        is not renderconf's ends the session with a usage error); ``targets`` started since
        are added to its metadata."""
        if self._run is None:
            if self.worker is None:
                _claim_old_layout(self.out)
            names = [*runner.RUN_OUTPUTS, *([] if self.worker else _workers_left(self.out))]
            try:
                self._folder = runner.RunFolder(self.out, names).__enter__()
            except runner.OutputFolderError as exc:  # someone's own folder: stop, say so
                pytest.exit(f"--renderconf-report: {exc}", pytest.ExitCode.USAGE_ERROR)
            self._run = Run(runner.run_metadata(targets or {}, []))
        elif targets and not set(targets) <= set(self._run.meta.get("targets", {})):
            self._run.meta = runner.run_metadata(targets, [])
        return self._run

    def add(self, result: Result) -> None:
        """Keep ``result`` and record it in the folder's journal (one line, as a run does
        with each result: docs/design.md §8.1); results.json is written once, by
        :meth:`save`, and a session killed before that is read back from the journal
        (:func:`~renderconf.running.results.load_run`)."""
        the_run = self.run()
        if self._journal is None:
            self._journal = Journal(self.out / JOURNAL, the_run.meta, [], [])
        the_run.results.append(result)
        self._journal.append(result)

    def save(self) -> Run:
        """Write the session's results.json (atomically) and return its run."""
        the_run = self.run()
        the_run.save(self.out / "results.json")
        self._saved = len(the_run.results)
        return the_run

    def page(self, case_id: str) -> Path:
        """Where the report page of a case goes, in this process's folder."""
        return self.out / "cases" / f"{safe_name(case_id)}.html"

    @property
    def used(self) -> bool:
        return self._run is not None

    def close(self) -> None:
        """Write results.json where results came since it was last written (an xdist
        worker's folder, which the controller merges), close the journal and give the
        folder back."""
        if self._run is not None and len(self._run.results) != self._saved:
            self.save()
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self._folder is not None:
            self._folder.release()
            self._folder = None


def write_reports(folder: Path, the_run: Run | None = None) -> Path | None:
    """``index.html``, the case pages and ``junit.xml`` of ``the_run`` (by default the run
    in ``folder``) in ``folder``; None when the report writers cannot be imported (jinja2
    missing)."""
    try:
        from renderconf import reports
    except ImportError:
        return None
    return reports.write_all(folder, run=the_run)


# --------------------------------------------------------------------------------------
# Messages and JUnit properties
# --------------------------------------------------------------------------------------

def failure_message(result: Result, target: str, page: Path, note: str) -> str:
    """The message of a failing case: the verdict and reason, the failures and failed
    checks with their numbers, the log's tail, the likely cause when diagnosis named one
    (what is wrong, what to change, where to read) and the case's report page with
    ``note`` (when it is written)."""
    from renderconf.reports.causes import cause_lines

    lines = [f"{result.verdict}: {result.case_id} on {target}: {result.reason}"]
    lines += [f"  {f}" for f in result.failures if f not in result.reason]
    lines += [f"  {c.name} = {c.value:g} (limit {c.limit:g}, {c.policy}: {c.reason})"
              for c in result.checks if not c.passed]
    if result.log:
        lines.append("  log:\n" + result.log[-2000:])
    lines += cause_lines(result.diagnosis, "  ")
    lines.append(f"  report page: {page}{note}")
    return "\n".join(lines)


def properties(result: Result) -> list[tuple[str, object]]:
    """The JUnit properties of a result (pytest's ``user_properties``, written by
    ``--junitxml`` as ``<property name=… value=…>``): case, stage, target, verdict, reason
    and, for each check the verdict was decided on, its value and limit under each tier's
    policy (``renderconf.strict.deltae.p95``, ``renderconf.strict.deltae.p95.limit``)."""
    props: list[tuple[str, object]] = [
        ("renderconf.case", result.case_id), ("renderconf.stage", result.stage),
        ("renderconf.target", result.target), ("renderconf.verdict", result.verdict)]
    if result.reason:
        props.append(("renderconf.reason", result.reason))
    if result.informative:
        props.append(("renderconf.informative", "true"))
    for check in result.checks:
        key = f"renderconf.{check.policy}.{check.name}"
        props += [(key, f"{check.value:g}"), (f"{key}.limit", f"{check.limit:g}")]
    return props


def warn_of(result: Result, target: str) -> None:
    """A ``warn`` verdict as a :class:`RenderconfWarning`, with the likely cause when
    diagnosis named one."""
    from renderconf.reports.causes import cause_line

    cause = cause_line(result.diagnosis)
    warnings.warn(f"{result.case_id} on {target}: {result.reason}"
                  + (f"; likely cause: {cause}" if cause else ""),
                  RenderconfWarning, stacklevel=3)


# --------------------------------------------------------------------------------------
# renderconf_judge: a user's own frame against a case
# --------------------------------------------------------------------------------------

def find_case(case_id: str) -> Case:
    """The library's case of exactly this id (or the case file at this path)."""
    try:
        entries = find_entries([case_id])
    except (LibraryError, CaseError) as exc:
        raise pytest.UsageError(f"renderconf_judge: {exc}") from None
    exact = [e for e in entries if e.id == case_id] or (entries if len(entries) == 1 else [])
    if len(exact) != 1:
        raise pytest.UsageError(f"renderconf_judge: expected one case id or case file, "
                                f"{case_id!r} names {len(entries)} cases")
    return exact[0].case


def as_frame(frame: Any, case: Case) -> Frame:
    """A user's frame as a :class:`~renderconf.model.frame.Frame` of ``case``.

    Accepted: a ``Frame`` as it is; or an array H×W×3 or H×W×4, row 0 at the top, of the
    values the case's output stores (``output.encoding``: linear, sRGB- or gamma-encoded):
    floating point as they are, ``uint8`` as the 8-bit values (divided by 255, as a
    ``unorm8`` readback is); H×W×3 gets alpha 1. Anything else is handed to the judge as
    it is, which calls it an ``error`` naming what is wrong
    (:func:`renderconf.judge.validation.validate_frame`)."""
    if isinstance(frame, Frame):
        return frame
    color = np.asarray(frame)
    if color.dtype == np.uint8:
        color = color.astype(np.float32) / np.float32(255.0)
    elif np.issubdtype(color.dtype, np.floating):
        color = color.astype(np.float32)
    if color.ndim == 3 and color.shape[2] == 3:
        color = np.dstack([color, np.ones(color.shape[:2], dtype=color.dtype)])
    return Frame(color=np.ascontiguousarray(color), encoding=case.output.encoding)


def own_capabilities(frame: Any) -> Capabilities:
    """What a user's frame is judged as: every feature, GL's rasterization precision, and
    an 8-bit readback for a ``uint8`` array (float32 otherwise)."""
    output = "unorm8" if getattr(frame, "dtype", None) == np.uint8 else "float32"
    return Capabilities(features=frozenset(FEATURES), output=output)


def judge_frame(report: SessionReport, item: pytest.Item, case_id: str, frame: Any, *,
                fail: bool = True, target: str | None = None,
                capabilities: Capabilities | None = None) -> Verdict:
    """The judge's verdict on ``frame`` (:func:`as_frame`) of the case ``case_id``, kept in
    the session's report as the target ``target`` (default: the test's name) with its case
    page written at once; the test's JUnit properties get the result's
    (:func:`properties`). With ``fail``, a ``fail`` or ``error`` verdict fails the test with
    the numbers and the page, and ``warn`` warns; a case the capabilities lack is
    skipped."""
    case = find_case(case_id)
    report.run()
    caps = capabilities or own_capabilities(frame)
    name = target or item.name
    missing = caps.why_not(case)
    if missing:
        pytest.skip(f"{case.id}: not supported by {name}: {missing}")
    test = as_frame(frame, case)
    verdict = runner.judged(case, test, caps, report.references)
    arrays = runner.save_arrays(report.out, case, name, runner.frame_arrays(
        report.references.get(case, caps, "strict"), test, verdict))
    result = Result.judged(verdict, case_id=case.id, target=name, stage=case.stage,
                           title=case.case.title, arrays=arrays,
                           metrics={"case": runner._case_summary(case)},
                           target_info={"frames": f"renderconf_judge in {item.nodeid}"})
    report.add(result)
    item.user_properties.extend(properties(result))
    page = write_page(report, case.id)
    if fail and verdict.verdict in ("fail", "error"):
        where = page if page is not None else report.page(case.id)
        note = "" if page is not None else " (not written: the report needs jinja2)"
        pytest.fail(failure_message(result, name, where, note), pytrace=False)
    if fail and verdict.verdict == "warn":
        warn_of(result, name)
    return verdict


def write_page(report: SessionReport, case_id: str) -> Path | None:
    """The report page of one case of the session's run, written now; None without the
    report writers."""
    try:
        from renderconf import reports
    except ImportError:
        return None
    return reports.write_case_page(report.out, report.run(), case_id)


# --------------------------------------------------------------------------------------
# pytest-xdist: the workers' folders merged by the controller
# --------------------------------------------------------------------------------------

def _move_tree(source: Path, dest: Path) -> None:
    """Move every file under ``source`` to the same place under ``dest`` (replacing)."""
    for path in sorted(source.rglob("*")):
        if path.is_file():
            to = dest / path.relative_to(source)
            to.parent.mkdir(parents=True, exist_ok=True)
            path.replace(to)


def merge_workers(base: Path, workers: Iterable[str]) -> Path | None:
    """One report in ``base`` from the folders of this session's xdist ``workers``
    (``base/gwN``): the results of all in one ``results.json`` (the metadata of the first,
    the results in worker order), their arrays and logs moved up, the pages, index and
    JUnit written; then every ``gwN`` folder, this session's and any an earlier one left,
    is removed. Returns ``index.html`` (None when no worker wrote a run, or without the
    report writers)."""
    folders = [base / w for w in sorted(workers) if (base / w / "results.json").is_file()
               or (base / w / JOURNAL).is_file()]
    runs = [load_run(f) for f in folders]  # a worker killed: what its journal recorded
    if not runs:
        return None
    _claim_old_layout(base)
    with runner.RunFolder(base, [*runner.RUN_OUTPUTS, *(set(_workers_left(base))
                                                        - {f.name for f in folders})]):
        merged = Run(runs[0].meta, [r for one in runs for r in one.results],
                     [f for one in runs for f in one.findings])
        for folder in folders:
            for part in ("arrays", "logs"):
                _move_tree(folder / part, base / part)
        merged.save(base / "results.json")
        for name in _workers_left(base):
            shutil.rmtree(base / name)
        return write_reports(base, merged)
