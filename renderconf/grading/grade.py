"""Grading: one submission through the suite (:func:`grade_submission`), or a whole class
(:func:`grade_all`), docs/grading.md.

One submission: its optional build (renderconf/grading/build.py), one run of the visible
cases into ``OUT/NAME/report/`` and one of the hidden cases into ``OUT/_hidden/NAME/``
(the instructor's full report), both with the shared reference cache, every case judged
as the rubric says; then its score and outputs (renderconf/grading/exports.py). A whole
class: ``jobs`` submissions at a time (each a task of
:func:`renderconf.running.distribute.open_pool`: worker processes, or a cluster's
workers, each grading with its own :func:`renderconf.running.runner.run` and a reference
cache over the shared on-disk store), and ``gradebook.csv``; with ``only``, some
submissions regraded and merged into the gradebook with the others' scores as they were.
A broken submission, or a crash while grading one, never stops the others.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import datetime as _dt
import json
import shutil
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from renderconf.errors import UsageError
from renderconf.model.case import Case, CaseError
from renderconf.running.results import Result, Run

from .build import DEFAULT_BUILD_TIMEOUT_S, run_build, sealed, stage_copy
from .exports import (
    GRADEBOOK,
    HIDDEN_FOLDER,
    SUBMISSION_OUTPUTS,
    write_gradebook,
    write_submission_outputs,
)
from .rubric import Rubric
from .scoring import SubmissionScore, likely_causes, score_results, submission_score
from .submission import SUBMISSION_FILE, Submission, declined_cases, load_submission

#: progress(submission name, the result of one case)
Progress = Callable[[str, Result], None]
#: seconds a worker gets beyond its program's wall-time limit (starting, judging)
WORKER_MARGIN_S = 30.0


@dataclass
class GradeOptions:
    out: Path
    timeout_s: float = 120.0
    build_timeout_s: float = DEFAULT_BUILD_TIMEOUT_S
    jobs: int = 1
    #: folders a command submission's program must not see (the output folder, the
    #: hidden cases, the other submissions); the output folder is always among them
    hide: list[Path] = field(default_factory=list)
    #: called with (submission name, case id) as one of its cases starts rendering
    started: Callable[[str, str], None] | None = None
    #: which cases of a submission's report get a page (reports.html.PAGES): by default
    #: those a person will look at, the ones that did not pass
    pages: str = "failing"
    #: the folder of the on-disk reference store shared by every submission, process and
    #: grading (renderconf/running/reference_store.py); None: references in memory only.
    #: Hidden from the submissions' programs like the output folder.
    reference_cache: Path | None = None
    #: where the submissions are graded: None (``jobs`` processes on this machine, or this
    #: process for 1), ``local:N`` or a Dask scheduler's address (docs/scale.md)
    cluster: str | None = None


# --- one submission -------------------------------------------------------------------

def grade_submission(sub: Submission, cases: Sequence[Case], hidden: Sequence[Case],
                     rubric: Rubric, options: GradeOptions,
                     references: Any = None, progress: Progress | None = None
                     ) -> SubmissionScore:
    """Grade one submission on ``cases`` (visible) and ``hidden``; write its outputs to
    ``options.out/NAME/`` (and the hidden cases' report to ``options.out/_hidden/NAME/``)."""
    from renderconf.running import runner
    t0 = time.perf_counter()
    if references is None:
        references = runner.ReferenceCache()
    student = options.out / sub.name
    secret = options.out / HIDDEN_FOLDER / sub.name
    student.mkdir(parents=True, exist_ok=True)
    runner.clear_outputs(student, SUBMISSION_OUTPUTS)
    if secret.exists():
        shutil.rmtree(secret)
    judging = apply_precision(sub, rubric)
    with contextlib.ExitStack() as stack:
        failure, log = _prepare(sub, stack, rubric, options, student)
        # every case as the rubric judges it, whatever the case file or the submission says
        visible = _run_cases(sub, [rubric.judged(c) for c in cases], student / "report",
                             options, references, progress, failure, log)
        failure = failure or _unavailable(sub, visible.values())
        secret_results = _run_cases(sub, [rubric.judged(c) for c in hidden],
                                    secret / "report", options, references, progress,
                                    failure, log)
    results = {**visible, **secret_results}
    scores = score_results(rubric, [*cases, *hidden], results, hidden=[c.id for c in hidden],
                           declined=declined_cases(sub, [*cases, *hidden], results))
    for s in scores:
        page = Path("report") / "cases" / _case_page(s.case_id)
        if not s.hidden and (student / page).is_file():
            s.page = page.as_posix()
    result = submission_score(rubric, [*cases, *hidden], scores, sub.name, sub.kind,
                              error=failure, seconds=time.perf_counter() - t0,
                              judging=judging, findings=likely_causes(
                                  run_findings(student / "report" / "results.json"),
                                  sub.target, scores, rubric.step))
    write_submission_outputs(result, student, rubric)
    return result


def run_findings(path: Path) -> list[Any]:
    """The ``findings`` of the run whose results.json is ``path`` (docs/diagnosis.md); []
    when it has none (a file written before diagnosis, a run that never started)."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    findings = document.get("findings") if isinstance(document, dict) else None
    return findings if isinstance(findings, list) else []


def _prepare(sub: Submission, stack: contextlib.ExitStack, rubric: Rubric,
             options: GradeOptions, student: Path) -> tuple[str, str]:
    """Make a command submission ready to run: its limits (capped by the rubric), its
    working copy (removed when ``stack`` closes), its build, the copy sealed. Why it
    cannot run ("" if it can) and the tail of its build log."""
    failure, log = sub.error, ""
    if sub.kind != "command":
        return failure, log
    sub.options["limits"] = rubric.limits_for(sub.asked_limits)
    copy, failure = stage_copy(sub, stack, options.build_timeout_s)
    failure = sub.error or failure
    if copy is None:
        return failure, log
    sub.options["base_dir"] = str(copy)
    if not failure and sub.build:
        failure = run_build(sub, copy, student / "build.log", options.build_timeout_s,
                            _target_options(sub, options).get("hide", []))
        if failure:
            log = (student / "build.log").read_text(errors="replace")[-4000:]
    return failure or sealed(copy), log


def apply_precision(sub: Submission, rubric: Rubric) -> dict[str, Any]:
    """Set the precision a command submission is judged at (:meth:`Rubric.precision_for`)
    in its options, or its error when it claims one the rubric does not allow; return
    what its score sheet says of it: that precision, what it claimed, and the sandbox it
    runs in (where a mechanism is missing, the weaker one is named)."""
    if sub.kind != "command" or sub.error:
        return {}
    from renderconf.running import sandbox
    iso = sandbox.isolation()
    box = {"isolation": f"{iso.kind} ({iso.description})"}
    decided, problems = rubric.precision_for(sub.claims)
    if problems:
        sub.error = f"malformed {SUBMISSION_FILE}: " \
                    f"{CaseError(SUBMISSION_FILE, problems)}"
        return {"claimed": dict(sub.claims), **box}
    sub.options["capabilities"] = {**sub.options.get("capabilities", {}), **decided}
    return {**decided, "claimed": dict(sub.claims), **box}


def _target_options(sub: Submission, options: GradeOptions) -> dict[str, Any]:
    """The adapter options a submission runs with: for a command, what it must not see,
    the rubric's profiles (never its own) and confinement to its copy."""
    out = dict(sub.options)
    if sub.kind == "command":
        own = sub.folder.resolve()
        seen = [options.out, *options.hide]
        if options.reference_cache is not None:
            seen.append(options.reference_cache)
        out["hide"] = [str(p) for p in dict.fromkeys(Path(h).resolve() for h in seen)
                       if p != own]
        # the cases carry the rubric's profiles; the target never overrides them
        out["capabilities"] = {**out.get("capabilities", {}), "judged_as": None,
                               "informative": False}
        out["confine"] = True  # its folder (the copy) and the system's, nothing it names
    return out


def _run_cases(sub: Submission, cases: Sequence[Case], folder: Path, options: GradeOptions,
               references: Any, progress: Progress | None, failure: str, log: str
               ) -> dict[str, Result]:
    """One run of ``cases`` into ``folder`` (its report written); results by case id. A
    submission that cannot run (``failure``) has every case an error with that reason."""
    from renderconf import reports
    from renderconf.running import runner
    if not cases:
        return {}
    if failure:
        the_run = _error_run(cases, sub.target or "submission", failure, log)
        folder.mkdir(parents=True, exist_ok=True)
        runner.clear_outputs(folder, runner.RUN_OUTPUTS)
        the_run.save(folder / "results.json")
        if progress is not None:
            for r in the_run.results:
                progress(sub.name, r)
    else:
        # a command submission's program is stopped at its wall-time limit; the worker
        # that runs it gets that and some time more
        wall = sub.options.get("limits", {}).get("wall_s")
        timeout_s = max(options.timeout_s, wall + WORKER_MARGIN_S) if wall else \
            options.timeout_s
        run_options = runner.RunOptions(
            targets=[sub.target], out=folder, timeout_s=timeout_s,
            argv=["renderconf", "grade", sub.name],
            target_options={sub.target: _target_options(sub, options)},
            references=references, started=_started(sub, options))
        the_run = runner.run(cases, run_options,
                             progress=(lambda r: progress(sub.name, r)) if progress else None)
    reports.write_all(folder, options.pages, the_run)
    return {r.case_id: r for r in the_run.results}


def _started(sub: Submission, options: GradeOptions) -> Callable[[str, str], None] | None:
    """The run's ``started`` hook for ``sub``: :attr:`GradeOptions.started` with its name."""
    hook = options.started
    if hook is None:
        return None
    return lambda case_id, target: hook(sub.name, case_id)


def _error_run(cases: Sequence[Case], target: str, reason: str, log: str = "") -> Run:
    """A run in which every case is an error for ``reason`` (the target never ran)."""
    meta = {"started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "command": "renderconf grade", "targets": {target: {"available": False,
                                                                 "why": reason}}}
    return Run(meta, [Result(c.id, target, c.stage, c.case.title, "error", reason=reason,
                             log=log) for c in cases])


def _unavailable(sub: Submission, results: Iterable[Result]) -> str:
    """Why the submission's target could not run at all (shaders that do not compile, a
    program that is missing), when that is what every result says; else ""."""
    prefix = f"target {sub.target} unavailable: "
    reasons = {r.reason for r in results if r.verdict != "not-supported"}
    if len(reasons) == 1:
        (reason,) = reasons
        if reason.startswith(prefix):
            return reason.removeprefix(prefix)
    return ""


def _case_page(case_id: str) -> str:
    from renderconf.reports import case_filename

    return case_filename(case_id)


# --- a whole class ----------------------------------------------------------------------

def grade_all(submissions: Sequence[Path], cases: Sequence[Case], hidden: Sequence[Case],
              rubric: Rubric, options: GradeOptions, progress: Progress | None = None,
              done: Callable[[SubmissionScore], None] | None = None,
              references: Any = None, only: Sequence[str] = ()) -> list[SubmissionScore]:
    """Grade every submission folder (with ``only``, those of these names; the others'
    scores are read back from their ``score.json``), ``options.jobs`` at a time, sharing
    the reference frames; write ``gradebook.csv``. Scores in the order of
    ``submissions``; ``done`` is called with each graded one as it is finished.
    ``references`` (and ``progress``, per case) serve grading in this process (``jobs``
    1, no cluster); worker processes use their own cache over
    ``options.reference_cache`` and report a submission at a time."""
    if not cases and not hidden:
        raise UsageError("no case to grade")
    folders = [Path(f) for f in submissions]
    chosen = _chosen(folders, only)
    options = _store_if_hidden(options)
    options.out.mkdir(parents=True, exist_ok=True)
    if options.reference_cache is not None:  # there before any program runs: hidden
        Path(options.reference_cache).mkdir(parents=True, exist_ok=True)
    _remove_stale(options.out, {f.name for f in folders})
    kept = {f.name: read_score(options.out, f.name) for f in folders if f not in chosen}
    graded = _grade_folders(chosen, folders, cases, hidden, rubric, options, progress,
                            done, references)
    scores = [graded[f.name] if f.name in graded else kept[f.name] for f in folders]
    write_gradebook(scores, options.out / GRADEBOOK)
    return scores


def _store_if_hidden(options: GradeOptions) -> GradeOptions:
    """``options``, without the on-disk reference store where a program could reach it:
    only bubblewrap hides a folder from the programs (docs/security.md); under a weaker
    box a program could read the expected frames there, or plant frames that later
    gradings, in a stronger box, would be judged against. The references are then kept
    in memory for this grading alone."""
    from renderconf.running import sandbox

    if options.reference_cache is None or sandbox.hides_folders():
        return options
    return replace(options, reference_cache=None)


def _chosen(folders: Sequence[Path], only: Sequence[str]) -> list[Path]:
    """The folders to grade: all of them, or those named in ``only`` (a usage error
    naming the known submissions for a name that is none of them)."""
    if not only:
        return list(folders)
    known = [f.name for f in folders]
    unknown = [n for n in dict.fromkeys(only) if n not in known]
    if unknown:
        raise UsageError(f"--only {', '.join(unknown)}: no such submission; the "
                         f"submissions are: {', '.join(known)}")
    return [f for f in folders if f.name in only]


def read_score(out: Path, name: str) -> SubmissionScore:
    """The score an earlier grading wrote for submission ``name`` (``OUT/NAME/score.json``,
    with the grader's trace from ``_hidden/NAME/grader-error.txt`` where it failed), as
    the gradebook reads it; a usage error where there is none to read."""
    path = out / name / "score.json"
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        score = SubmissionScore.from_json(document)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--only: {path}: no score to keep ({exc}); grade every "
                         "submission first") from None
    if score.grader_error:
        trace = out / HIDDEN_FOLDER / name / "grader-error.txt"
        with contextlib.suppress(OSError):
            score.grader_error = trace.read_text(encoding="utf-8")
    return score


def _options_for(folder: Path, folders: Sequence[Path], options: GradeOptions
                 ) -> GradeOptions:
    """``options`` for grading ``folder``: every other submission out of its sight."""
    return replace(options, hide=[*options.hide, *(f for f in folders if f != folder)])


def _grade_folders(chosen: Sequence[Path], folders: Sequence[Path], cases: Sequence[Case],
                   hidden: Sequence[Case], rubric: Rubric, options: GradeOptions,
                   progress: Progress | None,
                   done: Callable[[SubmissionScore], None] | None, references: Any
                   ) -> dict[str, SubmissionScore]:
    """Grade ``chosen``, name → score. ``jobs`` 1 without a cluster: in this process,
    one at a time, with ``references`` and per-case progress. Otherwise each submission
    is a task of :func:`renderconf.running.distribute.open_pool` (worker processes, or a
    cluster's workers), graded by :func:`grade_folder` there with that process's
    reference cache over the shared store; what crosses back is its score alone."""
    from renderconf.running import distribute
    here = options.jobs <= 1 and options.cluster is None
    if here and references is None:
        from renderconf.running.references import shared_cache
        references = shared_cache(options.reference_cache)
    scores: dict[str, SubmissionScore] = {}
    with distribute.open_pool(options.jobs, options.cluster) as pool:
        futures: dict[Any, Path] = {}
        for folder in chosen:
            mine = _options_for(folder, folders, options)
            if here:
                future = pool.submit(grade_folder, folder, cases, hidden, rubric, mine,
                                     references, progress)
            else:
                future = pool.submit(grade_folder, folder, cases, hidden, rubric,
                                     replace(mine, started=None),
                                     resources=_resources(folder))
            futures[future] = folder
        try:
            for future in cf.as_completed(futures):
                folder = futures[future]
                score = _score_of(future, folder, cases, hidden, rubric, options)
                scores[folder.name] = score  # by the folder sent, not the name sent back
                if done is not None:
                    done(score)
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            raise
    return scores


def _resources(folder: Path) -> dict[str, float]:
    """What a worker must offer to grade the submission in ``folder``
    (:func:`renderconf.running.distribute.resources_for` of the target it is run as)."""
    from renderconf.running import distribute
    sub = load_submission(folder)
    return distribute.resources_for(sub.target, sub.options) if sub.target else {}


def _score_of(future: Any, folder: Path, cases: Sequence[Case], hidden: Sequence[Case],
              rubric: Rubric, options: GradeOptions) -> SubmissionScore:
    """A finished task's score; where the task itself failed (its worker lost, no worker
    for it), a score of 0 with that trace, as for a failure of the grader."""
    try:
        return future.result()  # type: ignore[no-any-return]
    except Exception:  # the task's failure: that submission scores 0, the others go on
        trace = traceback.format_exc()
    return _zero_score(load_submission(folder), cases, hidden, rubric, options, trace, 0.0)


def grade_folder(folder: Path, cases: Sequence[Case], hidden: Sequence[Case],
                 rubric: Rubric, options: GradeOptions, references: Any = None,
                 progress: Progress | None = None) -> SubmissionScore:
    """The submission in ``folder`` graded (:func:`grade_submission`; a score of 0 where
    the grader fails on it); ``references`` by default this process's cache over
    ``options.reference_cache``. A task of its own: everything it takes is picklable."""
    if references is None:
        from renderconf.running.references import shared_cache
        references = shared_cache(options.reference_cache)
    return _grade_or_zero(load_submission(folder), cases, hidden, rubric, options,
                          references, progress)


def _grade_or_zero(sub: Submission, cases: Sequence[Case], hidden: Sequence[Case],
                   rubric: Rubric, options: GradeOptions, references: Any,
                   progress: Progress | None) -> SubmissionScore:
    """:func:`grade_submission`, or where the grader itself fails on it, a score of 0 with
    the trace for the instructor (``_hidden/NAME/grader-error.txt``), never the student."""
    t0 = time.perf_counter()
    try:
        return grade_submission(sub, cases, hidden, rubric, options, references, progress)
    except Exception:  # the grader's failure on one submission; the others go on
        trace = traceback.format_exc()
    return _zero_score(sub, cases, hidden, rubric, options, trace, time.perf_counter() - t0)


def _zero_score(sub: Submission, cases: Sequence[Case], hidden: Sequence[Case],
                rubric: Rubric, options: GradeOptions, trace: str, seconds: float
                ) -> SubmissionScore:
    """A score of 0 for ``sub``, every case an error "the grader failed", with the
    grader's ``trace`` written for the instructor alone."""
    zero = score_results(rubric, [*cases, *hidden], {
        c.id: Result(c.id, sub.target, c.stage, c.case.title, "error",
                     reason="the grader failed") for c in (*cases, *hidden)},
        hidden={c.id for c in hidden})
    score = submission_score(rubric, [*cases, *hidden], zero, sub.name, sub.kind,
                             error=sub.error, grader_error=trace, seconds=seconds)
    with contextlib.suppress(Exception):
        write_submission_outputs(score, options.out / sub.name, rubric)
    secret = options.out / HIDDEN_FOLDER / sub.name
    with contextlib.suppress(Exception):
        secret.mkdir(parents=True, exist_ok=True)
        (secret / "grader-error.txt").write_text(trace, encoding="utf-8")
    return score


def _remove_stale(out: Path, names: set[str]) -> None:
    """Remove what an earlier grading wrote for submissions no longer graded (their score
    folders, marked by ``score.json``, and their hidden reports), so that the folder and
    its gradebook always say the same."""
    for folder in out.iterdir():
        if folder.is_dir() and folder.name not in names and (folder / "score.json").is_file():
            shutil.rmtree(folder)
    hidden = out / HIDDEN_FOLDER
    if hidden.is_dir():
        for folder in hidden.iterdir():
            if folder.is_dir() and folder.name not in names:
                shutil.rmtree(folder)
