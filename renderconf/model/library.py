"""The case library: every case file that ships in the ``renderconf.cases`` package.

Case files live in ``cases/<stage>/<name>.toml`` in the source tree, installed as the package
``renderconf.cases``. :func:`load_library` loads and validates all of them;
:func:`find_cases` picks cases by id, by glob on ids, or by path to any case file on disk.
"""

from __future__ import annotations

import difflib
import fnmatch
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

from renderconf.errors import UsageError
from renderconf.model.case import Case, CaseError, load_case, parse_case, parse_toml

_GLOB_CHARS = frozenset("*?[")


class LibraryError(UsageError):
    """One or more case files could not be used; holds one :class:`CaseError` per problem."""

    def __init__(self, errors: list[CaseError]) -> None:
        self.errors = errors
        super().__init__("\n".join(e.describe() for e in errors))


@dataclass(frozen=True)
class Entry:
    """A loaded case and the file it came from."""

    case: Case
    source: str

    @property
    def id(self) -> str:
        return self.case.id


def library_root() -> Traversable:
    """The folder of the installed ``renderconf.cases`` package."""
    return files("renderconf.cases")


def case_files(root: Traversable | None = None) -> list[Traversable]:
    """Every ``<stage>/<name>.toml`` under ``root`` (the library by default), sorted."""
    root = library_root() if root is None else root
    found: list[Traversable] = []
    for folder in root.iterdir():
        if folder.is_dir() and not folder.name.startswith((".", "_")):
            found.extend(f for f in folder.iterdir()
                         if f.is_file() and f.name.endswith(".toml"))
    return sorted(found, key=lambda f: str(f))


def _load(file: Traversable) -> Case:
    if isinstance(file, Path):
        return load_case(file)
    # a library inside a zip or another non-filesystem resource
    return parse_case(parse_toml(file.read_text(encoding="utf-8"), shown=str(file)), str(file))


def load_entries(root: Traversable | None = None) -> list[Entry]:
    """Load every case file of the library, sorted by id.

    Raises :class:`LibraryError` listing every malformed file and every id used by more than
    one file (naming both files).
    """
    errors: list[CaseError] = []
    by_id: dict[str, Entry] = {}
    for file in case_files(root):
        try:
            case = _load(file)
        except CaseError as exc:
            errors.append(exc)
            continue
        entry = Entry(case, str(file))
        first = by_id.get(case.id)
        if first is not None:
            errors.append(CaseError(entry.source, [(
                "case.id", f"expected a unique id; {case.id!r} is also the id of "
                           f"{first.source}")]))
            continue
        by_id[case.id] = entry
    if errors:
        raise LibraryError(errors)
    return [by_id[k] for k in sorted(by_id)]


def load_library(root: Traversable | None = None) -> list[Case]:
    """Every case of the library, validated, sorted by id."""
    return [e.case for e in load_entries(root)]


def _is_path(pattern: str) -> bool:
    return pattern.endswith(".toml") or "/" in pattern or Path(pattern).is_file()


def find_entries(patterns: Iterable[str] = (), stage: str | None = None,
                 tag: str | None = None, root: Traversable | None = None) -> list[Entry]:
    """Like :func:`find_cases`, with the file each case came from."""
    patterns = list(patterns)
    library: list[Entry] | LibraryError | None = None

    def lib() -> list[Entry]:
        nonlocal library
        if library is None:
            try:
                library = load_entries(root)
            except LibraryError as exc:
                library = exc
        if isinstance(library, LibraryError):
            raise library
        return library

    picked: list[Entry] = []
    if not patterns:
        picked = list(lib())
    errors: list[CaseError] = []
    for pattern in patterns:
        try:
            picked.extend(_match(pattern, lib))
        except CaseError as exc:  # a file given by path: the other patterns are still read
            errors.append(exc)
        except LibraryError:
            pass  # raised below, once, with the files given by path
    _refuse(errors, library if isinstance(library, LibraryError) else None)
    seen: set[str] = set()
    unique: list[Entry] = []
    for entry in picked:
        key = f"{entry.id}\0{entry.source}"
        if key not in seen:
            seen.add(key)
            unique.append(entry)
    return [e for e in unique
            if (stage is None or e.case.stage == stage)
            and (tag is None or tag in e.case.case.tags)]


def _refuse(errors: list[CaseError], library: LibraryError | None) -> None:
    """Raise every malformed file at once: the one file given by path as its
    :class:`CaseError`, several files (or any of the library's) as a :class:`LibraryError`."""
    if library is not None:
        raise LibraryError(errors + library.errors)
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise LibraryError(errors)


def _match(pattern: str, lib: Callable[[], list[Entry]]) -> Iterator[Entry]:
    if _is_path(pattern):
        path = Path(pattern)
        if not path.is_file():
            raise UsageError(f"{pattern}: no such case file")
        yield Entry(load_case(path), str(path))
        return
    entries = lib()
    ids = [e.id for e in entries]
    if _GLOB_CHARS & set(pattern):
        hits = [e for e in entries if fnmatch.fnmatchcase(e.id, pattern)]
        if not hits:
            raise UsageError(f"no case id matches {pattern!r}" + _suggest(pattern, ids))
        yield from hits
        return
    for entry in entries:
        if entry.id == pattern:
            yield entry
            return
    raise UsageError(f"unknown case {pattern!r}" + _suggest(pattern, ids))


def _suggest(pattern: str, ids: list[str]) -> str:
    close = difflib.get_close_matches(pattern.replace("*", ""), ids, n=5, cutoff=0.5)
    if close:
        return "; did you mean: " + ", ".join(close) + "?"
    return " (renderconf list shows every case)"


def find_cases(patterns: Iterable[str] = (), stage: str | None = None,
               tag: str | None = None, root: Traversable | None = None) -> list[Case]:
    """The cases that ``patterns`` name, in the order named, each once, filtered by
    ``stage`` and ``tag``; no patterns means the whole library.

    A pattern is an exact case id (``raster.fill_rule.shared_diagonal``), an fnmatch glob on
    ids (``raster.*``), or a path to a ``.toml`` case file anywhere on disk (a pattern that
    ends in ``.toml``, contains ``/`` or names an existing file). An unknown id or a glob
    that matches nothing raises :class:`UsageError` with the closest ids; a malformed file
    raises :class:`CaseError` (a file given by path) or :class:`LibraryError` (the library).
    """
    return [e.case for e in find_entries(patterns, stage, tag, root)]
