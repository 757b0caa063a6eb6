"""``renderconf diff`` (what changed between two runs) and ``renderconf baseline`` (a
baseline file from a run), docs/baselines.md.

Both are click commands that the ``renderconf`` group registers. Each handles the errors a
user can fix itself (``Error: …`` on stderr, status 2, no traceback), as the group does, so
that it behaves the same on its own.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import click

from renderconf.cli_errors import user_errors
from renderconf.errors import UsageError
from renderconf.progress import verbosity_options
from renderconf.text import json_text, printable

if TYPE_CHECKING:
    from renderconf.running.baseline import RunDiff

EXIT_REGRESSED = 1


def _guarded(work: Callable[[], int]) -> None:
    """Run ``work`` and exit with its status; a user's error is its message and 2
    (:func:`~renderconf.cli_errors.user_errors`)."""
    with user_errors():
        code = work()
    click.get_current_context().exit(code)


@click.command("diff", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("run_a", type=click.Path(path_type=Path), metavar="RUN_A")
@click.argument("run_b", type=click.Path(path_type=Path), metavar="RUN_B")
@click.option("--json", "as_json", is_flag=True, help="Print the changes as JSON.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE.html", help="Also write the changes as a self-contained HTML "
                                        "page, linked to both runs' case pages.")
@verbosity_options
def diff_command(run_a: Path, run_b: Path, as_json: bool, output: Path | None) -> None:
    """Say what changed from RUN_A to RUN_B (run folders or their results.json).

    Per case × target: verdicts that got worse or better, results only one run has, and
    checks whose value moved beyond noise (more than a tenth of the check's limit, or
    across it); per target: likely causes that are new or gone.

    Exit status: 0 when no verdict got worse, 1 when one did (informative targets' apart),
    2 for bad usage.

    \b
    Examples:
      renderconf diff out/yesterday out/today
      renderconf diff a/results.json b/results.json --json
      renderconf diff out/main out/branch -o diff.html
    """
    _guarded(lambda: _diff(run_a, run_b, as_json, output))


def _diff(run_a: Path, run_b: Path, as_json: bool, output: Path | None) -> int:
    from renderconf.running.baseline import diff_runs, read_run

    (a, a_dir), (b, b_dir) = read_run(run_a), read_run(run_b)
    diff = diff_runs(a, b, str(run_a), str(run_b))
    if output is not None:
        _write_page(diff, output, a_dir, b_dir)
    if as_json:
        click.echo(json_text(diff.to_json()))
    else:
        for line in diff_lines(diff):
            click.echo(printable(line))
        if output is not None:
            click.echo(f"page: {output}")
    return EXIT_REGRESSED if diff.regressions else 0


def _write_page(diff: RunDiff, output: Path, a_dir: Path, b_dir: Path) -> None:
    try:
        from renderconf.reports.diff import write_diff_page
    except ImportError:  # the report writers are an optional part of the package
        raise UsageError("-o: the HTML report writers are not installed") from None
    try:
        write_diff_page(diff, output, a_dir, b_dir)
    except OSError as exc:
        raise UsageError(f"-o {output}: cannot write the page ({exc.strerror})") from None


def diff_lines(diff: RunDiff) -> list[str]:
    """The diff for people: a count line, then one line per change, regressions first,
    each moved check indented under its change, then the likely causes that came or went."""
    from renderconf.running.baseline import diff_counts

    counts = ", ".join(f"{n} {kind}" for kind, n in diff_counts(diff).items())
    regressions = len(diff.regressions)
    lines = [f"{diff.a} → {diff.b}: {regressions} regression{'s' if regressions != 1 else ''}"
             + (f" ({counts})" if counts else "; nothing changed beyond noise")]
    for c in sorted(diff.changes, key=lambda c: not c.regressed):
        note = " (informative)" if c.informative else ""
        lines.append(f"{c.kind.upper():8} {c.case_id} @ {c.target}{note}: "
                     f"{c.before or '—'} → {c.after or '—'}")
        lines += [f"           {k.policy}.{k.name}: {k.before:.6g} → {k.after:.6g} "
                  f"(limit {k.limit:.6g}{', crossed' if k.crossed else ''})" for k in c.checks]
    lines += [f"{f.status.upper():8} likely cause @ {f.target}: {f.mistake} ({f.title})"
              for f in diff.findings]
    return lines


@click.command("baseline", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("run_dir", type=click.Path(path_type=Path), metavar="RUN")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE", help="Write the baseline here [default: print it].")
@verbosity_options
def baseline_command(run_dir: Path, output: Path | None) -> None:
    """Write a baseline file (TOML) from RUN (a run folder or its results.json): one
    [[expect]] entry per result that did not pass, expecting its verdict.

    Edit each entry's why, widen case and target with globs, mark flakes "flaky", and pass
    the file to `renderconf run --baseline FILE` (docs/baselines.md).

    \b
    Examples:
      renderconf baseline out/report -o baseline.toml
    """
    _guarded(lambda: _baseline(run_dir, output))


def _baseline(run_dir: Path, output: Path | None) -> int:
    from renderconf.running.baseline import baseline_toml, read_run
    from renderconf.running.results import write_atomic

    run, _ = read_run(run_dir)
    text = baseline_toml(run, str(run_dir))
    if output is None:
        click.echo(text, nl=False)
        return 0
    try:
        write_atomic(output, lambda f: f.write(text.encode("utf-8")))
    except OSError as exc:
        raise UsageError(f"-o {output}: cannot write the baseline ({exc.strerror})") from None
    n = text.splitlines().count("[[expect]]")
    click.echo(f"baseline: {output} ({n} entr{'y' if n == 1 else 'ies'})")
    return 0
