"""How long commands (``run``, ``grade``, ``render``, ``doctor``) show their progress.

One concept for all of them (docs/design.md §8.1): a :class:`Progress` is told when an item
(a case on a target, a submission's case, a target being probed) starts and when it
finishes, with its outcome. Where it is shown depends on where stderr goes:

- a terminal: a live bar with the count done, the counts per outcome and the items that
  are running *now* (not the last one finished);
- anything else (a CI log, a pipe, a file): one plain line per finished item, flushed at
  once, ``[ 12/145] pass           shade.phong.x @ moderngl  (pass 10, fail 1, warn 1)``.

The verbosity is shared by every command through :func:`verbosity_options` (``-q/--quiet``:
no progress, the summary only; ``-v/--verbose``: each result's reason, more detail) and read
with :func:`verbosity`. Callbacks may come from several threads (``run --jobs``): each
method takes a lock.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.progress import Progress as RichProgress

from renderconf.text import printable

QUIET, NORMAL, VERBOSE = -1, 0, 1
_KEY = "renderconf.verbosity"

F = TypeVar("F", bound=Callable[..., Any])


def _set_level(level: int) -> Callable[[click.Context, click.Parameter, bool], None]:
    def callback(ctx: click.Context, param: click.Parameter, value: bool) -> None:
        if not value:
            return
        other = ctx.meta.get(_KEY, NORMAL)
        if other not in (NORMAL, level):
            raise click.UsageError("-q/--quiet and -v/--verbose exclude each other", ctx)
        ctx.meta[_KEY] = level
    return callback


def verbosity_options(command: F) -> F:
    """The click decorator that gives a command ``-q/--quiet`` and ``-v/--verbose``; the
    level is kept in the click context (:func:`verbosity`), not passed as a parameter."""
    quiet = click.option("-q", "--quiet", is_flag=True, expose_value=False, is_eager=True,
                         callback=_set_level(QUIET),
                         help="No progress: the summary (or the result) only.")
    verbose = click.option("-v", "--verbose", is_flag=True, expose_value=False,
                           is_eager=True, callback=_set_level(VERBOSE),
                           help="More detail: each result's reason as it finishes.")
    return quiet(verbose(command))


def verbosity() -> int:
    """The current command's level: :data:`QUIET`, :data:`NORMAL` or :data:`VERBOSE`
    (``NORMAL`` outside a command)."""
    ctx = click.get_current_context(silent=True)  # its meta is shared by nested contexts
    return NORMAL if ctx is None else int(ctx.meta.get(_KEY, NORMAL))


def counts_text(counts: dict[str, int], order: Sequence[str]) -> str:
    """``pass 10, fail 1``: the non-zero counts, in ``order`` first, then any other."""
    keys = [k for k in order if counts.get(k)] + [k for k in counts if k not in order
                                                   and counts[k]]
    return ", ".join(f"{k} {counts[k]}" for k in keys)


class Progress:
    """The progress of ``total`` items, shown on stderr (module docstring).

    ``label`` names the work (``running``, ``grading``); ``outcomes`` is the order in
    which the counts are shown (the verdicts, say) and sets the width of the outcome
    column of the plain lines. Use it as a context manager.
    """

    def __init__(self, total: int, label: str, outcomes: Sequence[str] = (),
                 level: int | None = None, console: Console | None = None) -> None:
        self.total, self.label, self.outcomes = total, label, tuple(outcomes)
        self.level = verbosity() if level is None else level
        self.console = console or Console(stderr=True)
        self.live = self.console.is_terminal and self.level > QUIET
        self.done = 0
        self.counts: dict[str, int] = {}
        self.running: dict[str, None] = {}  # insertion-ordered set
        self._lock = threading.RLock()
        self._width = max((len(o) for o in self.outcomes), default=4)
        self._phase = ""
        self._bar = RichProgress(
            TextColumn("{task.description}"), BarColumn(bar_width=24), MofNCompleteColumn(),
            TextColumn("{task.fields[counts]}"), TimeElapsedColumn(),
            TextColumn("{task.fields[running]}"), console=self.console, transient=True,
            disable=not self.live)
        self._task = self._bar.add_task(label, total=max(total, 1), counts="", running="")

    def __enter__(self) -> Progress:
        self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._bar.stop()

    def _refresh(self) -> None:
        shown = ", ".join(self.running)
        if len(shown) > 60:
            shown = shown[:59] + "…"
        self._bar.update(self._task, completed=self.done,
                         counts=printable(counts_text(self.counts, self.outcomes),
                                          markup=True),
                         running=printable(f"now: {shown}" if shown else "", markup=True))
        if self.live:
            self._bar.refresh()  # at once: the items running now, not a moment ago

    def started(self, item: str) -> None:
        """``item`` is being worked on now (shown on the live bar)."""
        with self._lock:
            self.running[item] = None
            self._refresh()

    def finished(self, item: str, outcome: str, detail: str = "",
                 shown_as: str | None = None) -> None:
        """``item`` is done with ``outcome``; ``detail`` (its reason) is shown with -v;
        the plain line names it ``shown_as`` (``item`` when None)."""
        with self._lock:
            self.running.pop(item, None)
            self.done += 1
            self.counts[outcome] = self.counts.get(outcome, 0) + 1
            self._refresh()
            if self.level == QUIET or (self.live and self.level < VERBOSE):
                return
            digits = len(str(self.total))
            line = (f"[{self.done:>{digits}}/{self.total}] {outcome:<{self._width}}  "
                    f"{shown_as or item}  ({counts_text(self.counts, self.outcomes)})")
            if self.level >= VERBOSE and detail:
                line += f"\n    {detail}"
            self.note(line)

    def set_total(self, total: int) -> None:
        """There are ``total`` items after all (targets left out as unavailable)."""
        with self._lock:
            self.total = max(total, self.done)
            self._bar.update(self._task, total=max(self.total, 1))

    def skipped(self, count: int) -> None:
        """``count`` items will not be done (a submission that stopped early)."""
        self.set_total(self.total - count)

    def phase(self, label: str, done: int, total: int, what: str) -> None:
        """A later step of the command (diagnosing the failures): the bar shows it; the
        plain lines say it once when it starts, and each step with -v."""
        with self._lock:
            self._bar.update(self._task, description=label, completed=done,
                             total=max(total, 1), running=printable(what, markup=True))
            first, self._phase = label != self._phase, label
            if not self.live and (first or (self.level >= VERBOSE and what)):
                self.note(f"{label} [{done}/{total}] {what}".rstrip())

    def note(self, text: str) -> None:
        """A line on stderr above the bar (or in the log), unless quiet."""
        if self.level > QUIET:
            self.warn(text)

    def warn(self, text: str) -> None:
        """A line on stderr above the bar (or in the log), even when quiet: a problem."""
        with self._lock:
            if self.live:
                self._bar.console.print(printable(text, markup=True), highlight=False,
                                        soft_wrap=True)
            else:
                click.echo(printable(text), err=True)  # click.echo flushes the stream
