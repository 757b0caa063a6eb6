"""Errors that are the user's to fix, shown as a message and never as a traceback.

:class:`UsageError` covers wrong arguments, unknown names and files that cannot be read or
written. Malformed case files raise :class:`renderconf.model.case.CaseError` instead, which names
the file, the key and what was expected. The CLI prints either and exits with status 2.
"""

from __future__ import annotations

from pathlib import Path


class UsageError(Exception):
    """Something the user asked for that cannot be done as asked."""


class ImageError(UsageError):
    """An image file that cannot be written or read; the message starts with its path."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = str(path)
        self.what = what
        super().__init__(f"{self.path}: {what}")
