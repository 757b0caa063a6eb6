"""The errors a user can fix, on the command line: one message on stderr and exit status
2, never a traceback (docs/design.md §1). Every command's work runs inside
:func:`user_errors`: the group's commands through it, and the commands that can also be
invoked on their own (``grade``, ``diff``, ``baseline``) themselves."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import click

from renderconf.errors import UsageError
from renderconf.model.case import CaseError
from renderconf.text import printable

#: The exit status of bad input: a malformed file, a bad option, a folder that cannot be
#: used.
EXIT_USAGE = 2


@contextlib.contextmanager
def user_errors(ctx: click.Context | None = None) -> Iterator[None]:
    """Turn the errors a user can fix into their message and :data:`EXIT_USAGE`: a case
    file's problems (:class:`CaseError`, and a library's, one ``file: key: expected`` line
    per problem) as they are, any other :class:`UsageError` after ``Error:``."""
    ctx = ctx or click.get_current_context()
    try:
        yield
    except CaseError as exc:
        click.echo(printable(exc), err=True)
        ctx.exit(EXIT_USAGE)
    except UsageError as exc:
        from renderconf.model.library import LibraryError

        click.echo(printable(exc) if isinstance(exc, LibraryError)
                   else f"Error: {printable(exc)}", err=True)
        ctx.exit(EXIT_USAGE)
