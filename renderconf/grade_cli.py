"""``renderconf grade``: a folder of submissions through the suite, scored by a rubric.

:data:`grade_command` is a click command; the ``renderconf`` group registers it as
``grade``. It handles the errors a user can fix itself (a malformed rubric or case file:
``file: key: expected``; a usage mistake: ``Error: …``; status 2, no traceback), as the
group does, so that it behaves the same on its own.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from renderconf.cache_options import (
    DEFAULT_FOLDER,
    reference_cache_folder,
    reference_cache_options,
)
from renderconf.cli_errors import user_errors
from renderconf.cli_options import output_option
from renderconf.errors import UsageError
from renderconf.progress import Progress, verbosity_options
from renderconf.text import printable

#: the grader itself failed on some submission (a bug, not a student's doing)
EXIT_GRADER_FAILED = 1


def _patterns(values: tuple[str, ...]) -> list[str]:
    return [p.strip() for v in values for p in v.split(",") if p.strip()]


@click.command("grade", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("submissions_dir", type=click.Path(path_type=Path), metavar="SUBMISSIONS_DIR")
@click.option("--rubric", "rubric_path", required=True, metavar="FILE",
              type=click.Path(path_type=Path), help="The rubric (TOML; docs/grading.md).")
@click.option("--hidden-cases", "hidden_dir", type=click.Path(path_type=Path), metavar="DIR",
              help="Extra case files graded but never shown to students beyond id, title "
                   "and verdict.")
@click.option("--cases", "case_patterns", multiple=True, metavar="PATTERNS",
              help="Grade only these case ids or globs (comma-separated or repeated) "
                   "[default: the rubric's cases, else every case].")
@output_option("The output folder.", old=("--out",), default=Path("out/grades"),
               show_default=True)
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(1, 64),
              help="Submissions graded at once: more than 1, each in a worker process of "
                   "its own (the progress then advances a submission at a time).")
@click.option("--cluster", metavar="ADDRESS|local:N",
              help="Grade on a Dask cluster, a submission a task: local:N starts N worker "
                   "processes here; tcp://HOST:PORT uses an existing scheduler's workers, "
                   "which must see SUBMISSIONS_DIR and the output folder at the same paths "
                   "(docs/scale.md). Progress advances a submission at a time.")
@click.option("--only", "only", multiple=True, metavar="NAME",
              help="Regrade only this submission (its folder's name; repeatable) and merge "
                   "it into the gradebook: the others keep the scores in their "
                   "score.json.")
@reference_cache_options("OUT/_cache/reference")
@click.option("--timeout", "timeout_s", default=120.0, show_default=True,
              type=click.FloatRange(min=0.1), help="Seconds a submission may take for one "
                                                    "case.")
@click.option("--build-timeout", "build_timeout_s", default=300.0, show_default=True,
              type=click.FloatRange(min=1), help="Seconds a submission's build may take.")
@click.option("--pages", type=click.Choice(["failing", "all"]), default="failing",
              show_default=True,
              help="Which cases get a page in each report/: those that did not pass (the "
                   "score sheet links them), or all.")
@verbosity_options
def grade_command(submissions_dir: Path, rubric_path: Path, hidden_dir: Path | None,
                  case_patterns: tuple[str, ...], out: Path, jobs: int, cluster: str | None,
                  only: tuple[str, ...], reference_cache: Path | None,
                  no_reference_cache: bool, timeout_s: float, build_timeout_s: float,
                  pages: str) -> None:
    """Grade every submission in SUBMISSIONS_DIR with the rubric.

    Each submission is a folder with a submission.toml: a command (and an optional build)
    or a vertex and fragment shader (docs/grading.md). Every graded case runs on it and is
    judged against the reference; the rubric turns the verdicts into points.

    \b
    Writes, in the output folder:
      SUBMISSION/score.html    the score sheet (per stage and case, with links to report/)
      SUBMISSION/score.json    the same for machines
      SUBMISSION/results.json  Gradescope's autograder format
      SUBMISSION/report/       the run's report (index.html, a page per case, images)
      gradebook.csv            one row per submission
      _hidden/SUBMISSION/      the hidden cases' full report (never give it to students)
      _cache/reference/        the reference frames, reused by the next grading

    Exit status: 0 when every submission was graded (whatever its score), 1 when the
    grader itself failed on one (the others are graded), 2 for bad input.

    \b
    Examples:
      renderconf grade submissions/ --rubric examples/grading/rubric.toml --jobs 2
      renderconf grade submissions/ --rubric rubric.toml --hidden-cases hidden/ -o grades
      renderconf grade submissions/ --rubric rubric.toml -o grades --only alice
    """
    with user_errors():
        _folders_apart(submissions_dir, hidden_dir, out, reference_cache)
        store = reference_cache_folder(reference_cache, no_reference_cache,
                                       out / DEFAULT_FOLDER)
        code = _grade(submissions_dir, rubric_path, hidden_dir, _patterns(case_patterns), out,
                      jobs, timeout_s, build_timeout_s, pages,
                      extra={"reference_cache": store, "cluster": cluster},
                      only=list(only))
    click.get_current_context().exit(code)


def _absolute(options: Any) -> Any:
    """``options`` (:class:`~renderconf.grading.GradeOptions`) with every folder absolute."""
    from dataclasses import replace

    cache = options.reference_cache
    return replace(options, out=options.out.resolve(),
                   hide=[Path(h).resolve() for h in options.hide],
                   reference_cache=Path(cache).resolve() if cache is not None else None)


def _folders_apart(submissions_dir: Path, hidden_dir: Path | None, out: Path,
                   cache: Path | None) -> None:
    """Refuse, before any folder is made, an output folder inside the submissions or the
    hidden cases (students' folders would be graded as submissions; the report would sit
    among the cases), a reference cache inside or holding either (a student's folder
    would hold the frames its program is judged against), and one in the output folder
    anywhere but under ``OUT/_cache`` (a submission's report folder is its student's)."""
    subs = submissions_dir.resolve()
    hidden = hidden_dir.resolve() if hidden_dir is not None else None
    resolved_out = out.resolve()
    if resolved_out.is_relative_to(subs):
        raise UsageError(f"-o {out}: the output folder may not be inside the submissions "
                         "folder (students' folders would be graded as submissions)")
    if hidden is not None and resolved_out.is_relative_to(hidden):
        raise UsageError(f"-o {out}: the output folder may not be inside --hidden-cases")
    if cache is None:
        return
    folder = cache.resolve()
    own = resolved_out / DEFAULT_FOLDER.parts[0]  # OUT/_cache: no submission's name
    if folder.is_relative_to(resolved_out) and not folder.is_relative_to(own):
        raise UsageError(f"--reference-cache {cache}: the reference cache may not be the "
                         f"output folder or another folder inside it than {own} (each "
                         "submission's folder there is handed to its student)")
    for option, other in (("SUBMISSIONS_DIR", subs), ("--hidden-cases", hidden)):
        if other is not None and (folder.is_relative_to(other)
                                  or other.is_relative_to(folder)):
            raise UsageError(f"--reference-cache {cache}: the reference cache may not be "
                             f"inside {option} ({other}), nor hold it; expected a folder "
                             "of its own")


def _grade(submissions_dir: Path, rubric_path: Path, hidden_dir: Path | None,
           patterns: list[str], out: Path, jobs: int, timeout_s: float,
           build_timeout_s: float, pages: str = "failing",
           extra: dict[str, Any] | None = None, only: list[str] | None = None) -> int:
    """Grade as the options say; ``extra``: more :class:`GradeOptions` fields
    (``reference_cache``, ``cluster``). The exit status."""
    from renderconf import grading
    from renderconf.model.library import load_library
    from renderconf.running.results import VERDICTS, Result

    if not rubric_path.is_file():
        raise UsageError(f"--rubric {rubric_path}: no such file")
    rubric = grading.load_rubric(rubric_path)
    folders = grading.find_submissions(submissions_dir)
    hidden = grading.load_hidden_cases(hidden_dir) if hidden_dir is not None else []
    cases, hidden = grading.select_cases(rubric, load_library(), hidden, patterns)
    if not cases and not hidden:
        raise UsageError("no case to grade: the selection is empty")
    per = len(cases) + len(hidden)
    t0 = time.perf_counter()
    graded = len(set(only)) if only else len(folders)

    with Progress(graded * per, "grading", VERDICTS) as shown:
        options = grading.GradeOptions(out=out, timeout_s=timeout_s,
                                       build_timeout_s=build_timeout_s, jobs=jobs,
                                       pages=pages, **(extra or {}),
                                       hide=[hidden_dir] if hidden_dir is not None else [],
                                       started=lambda name, case_id: shown.started(
                                           f"{name}: {case_id}"))
        seen: dict[str, int] = {}
        lock = threading.Lock()

        def step(name: str, result: Result) -> None:
            with lock:
                seen[name] = seen.get(name, 0) + 1
            shown.finished(f"{name}: {result.case_id}", result.verdict, result.reason)

        def done(score: Any) -> None:
            # a grader failure ends a submission early: its other cases will not come
            with lock:
                rest = per - seen.get(score.name, 0)
                seen[score.name] = per
            shown.skipped(max(0, rest))
            shown.note(f"{score.name}: {grading.points_text(score.score)} / "
                       f"{grading.points_text(score.max_score)}")

        if options.cluster is not None:  # a worker elsewhere resolves relative paths
            options = _absolute(options)  # against its own folder: send absolute ones
            folders = [f.resolve() for f in folders]
        scores = grading.grade_all(folders, cases, hidden, rubric, options, progress=step,
                                   done=done, only=only or ())
    if only:
        scores = [s for s in scores if s.name in only]
    _summary(scores, out, time.perf_counter() - t0)
    return EXIT_GRADER_FAILED if any(s.grader_error for s in scores) else 0


def _summary(scores: list[Any], out: Path, seconds: float) -> None:
    from renderconf import grading
    from renderconf.running.results import VERDICTS

    table = Table(title=f"{len(scores)} submission{'s' if len(scores) != 1 else ''} graded "
                        f"in {seconds:.1f} s", title_justify="left")
    table.add_column("submission", style="bold")
    table.add_column("score", justify="right")
    table.add_column("%", justify="right")
    styles = {"pass": "green", "warn": "yellow", "fail": "red", "error": "magenta",
              "not-supported": "dim"}
    for v in VERDICTS:
        table.add_column(v, justify="right", style=styles[v])
    table.add_column("problem")
    for s in scores:
        pct = 100.0 * s.score / s.max_score if s.max_score else 0.0
        counts = s.counts()
        problem = s.error or ("grader error (see " f"{grading.HIDDEN_FOLDER}/{s.name}/"
                              "grader-error.txt)" if s.grader_error else "")
        table.add_row(printable(s.name, markup=True),
                      f"{grading.points_text(s.score)} / {grading.points_text(s.max_score)}",
                      f"{pct:.1f}", *[str(counts[v]) for v in VERDICTS],
                      printable(problem[:120], markup=True))
    Console().print(table)
    click.echo(f"gradebook: {out / grading.GRADEBOOK}")
    click.echo(f"score sheets: {out}/<submission>/score.html")
