"""The reference cache's options, shared by the commands that judge frames (``grade``,
``run``): ``--reference-cache DIR`` and ``--no-reference-cache``
(renderconf/running/reference_store.py, docs/grading.md "The reference cache")."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from renderconf.errors import UsageError
from renderconf.running.results import make_folder

#: Where a command keeps the cache by default, inside its output folder.
DEFAULT_FOLDER = Path("_cache") / "reference"


def reference_cache_options(default_text: str) -> Callable[[Any], Any]:
    """``--reference-cache DIR`` (into ``reference_cache``) and ``--no-reference-cache``
    (into ``no_reference_cache``); ``default_text`` says where it is without either."""
    def decorate(f: Any) -> Any:
        f = click.option("--no-reference-cache", "no_reference_cache", is_flag=True,
                         help="Keep the reference frames in memory only: render them "
                              "again in every process and every run.")(f)
        return click.option(
            "--reference-cache", "reference_cache", metavar="DIR",
            type=click.Path(path_type=Path, file_okay=False),
            help="The folder of the reference frames kept on disk, keyed by a hash of the "
                 "case, the precision, the profile and the reference's code, shared by "
                 f"every run and process that names it [default: {default_text}]. Programs "
                 "under test never see it.")(f)
    return decorate


def reference_cache_folder(reference_cache: Path | None, no_reference_cache: bool,
                           default: Path | None) -> Path | None:
    """The store's folder the options say: ``--reference-cache DIR``, none with
    ``--no-reference-cache``, else the command's ``default`` (grade:
    ``OUT/_cache/reference``; run: None, in memory); both at once is a usage error. The
    folder is made now, before any program runs, so that it is there to be hidden from
    it; one that cannot be made is a usage error naming the option."""
    if no_reference_cache and reference_cache is not None:
        raise UsageError("--reference-cache and --no-reference-cache: give one of them")
    if no_reference_cache:
        return None
    folder = reference_cache if reference_cache is not None else default
    if folder is not None:
        try:
            make_folder(folder)
        except OSError as exc:
            raise UsageError(f"--reference-cache {folder}: cannot make the folder "
                             f"({exc.strerror or exc})") from None
    return folder
