"""The expected frames on disk (docs/design.md §8): a folder of ``.npz`` files, one per
reference frame or statistical expectation, keyed by a hash of everything that decides it,
shared by every run, submission and process that reads the same folder.

The key of a value is the SHA-256 of (:func:`entry_key`)

    the case's content key (:attr:`Case.content_key`: its id and a hash of its JSON and
    of every model file it reads), the precision it was made for (subpixel bits and tie
    rule, as JSON), the profile (or ``statistical``), and the reference's code hash
    (:func:`reference_code_hash`: the source of the reference pipeline, of
    renderconf/expectation/ and renderconf's version),

so that a changed case, a changed reference and a changed renderconf each make a new key
and a stale frame is never served. Diagnosis keeps the references it renders with a known
mistake here too (renderconf/diagnosis/worker.py): their keys begin with ``mistaken`` or
``mistaken-frame`` and the mistake's catalogue ids, and their code hash
(:func:`mistaken_code_hash`) covers renderconf/diagnosis/ as well, where the mistakes are
made. The file is ``FOLDER/KEY[:2]/KEY.npz``: the value's
arrays, each under its field's name, and a JSON document ``__meta__`` (the kind, the
fields that are None, the others' values), read with ``allow_pickle=False``: nothing in a
file can run code. A file is written to a temporary name beside it and renamed into place
(``os.replace``, atomic on one file system), so that several processes writing the same
key at once leave one whole file, and a reader never sees half of one. A file that cannot
be read as such an entry (truncated, planted, from another version) is ignored: the value
is made again and the file rewritten. While one process makes a value, the others asking
for it wait on a lock beside its file (``KEY.lock``, ``flock``, removed once the value is
stored) and then read it: each value is made once, however many processes grade at once.
Entry and lock files are opened without following symbolic links.

The store judges submissions: a program under test must never read it (it would see the
reference) nor write it (it would plant the frame it is judged against), so graders hide
its folder from the sandbox like the output folder (renderconf/grading/grade.py).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from renderconf.model.frame import Expectation, Frame, ReferenceFrame
from renderconf.model.precision import Precision

__all__ = ["CODE_PACKAGES", "MISTAKE_PACKAGES", "ReferenceStore", "entry_key",
           "made_together", "mistaken_code_hash", "precision_part", "reference_code_hash"]


def _package_folder(name: str) -> Path:
    """The folder of the package ``name``, found without importing it."""
    import importlib.util

    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(f"{name}: not found")
    return Path(next(iter(spec.submodule_search_locations)))


#: The packages whose source is part of every key: the reference pipeline and the
#: expectation made from it.
CODE_PACKAGES: tuple[str, ...] = ("renderconf.reference_impl", "renderconf.expectation",
                                  "renderconf.model")
#: The libraries whose versions are part of every key: the arithmetic (NumPy) and the
#: mesh reader (trimesh) the reference's frames depend on.
CODE_LIBRARIES: tuple[str, ...] = ("numpy", "trimesh")
#: The kinds of value a store holds, by the name its files give them.
KINDS: dict[str, type] = {"reference-frame": ReferenceFrame, "expectation": Expectation,
                          "frame": Frame}
META = "__meta__"
T = TypeVar("T")


#: The packages whose source is part, besides :data:`CODE_PACKAGES`, of the key of a
#: reference rendered with a known mistake (:func:`mistaken_code_hash`): the mistakes.
MISTAKE_PACKAGES: tuple[str, ...] = ("renderconf.diagnosis",)


def reference_code_hash(packages: tuple[str, ...] = CODE_PACKAGES) -> str:
    """SHA-256 of renderconf's version, the versions of :data:`CODE_LIBRARIES`, and every
    ``.py`` file of ``packages`` (its path relative to its package and its bytes, in
    sorted order; :data:`CODE_PACKAGES` by default): what changes whenever the reference
    could render differently. Read afresh each call (a few milliseconds; a store reads it
    once)."""
    from importlib.metadata import version

    from renderconf import __version__

    versions = ";".join([__version__, *(f"{lib}={version(lib)}" for lib in CODE_LIBRARIES)])
    return _code_hash(tuple(_package_folder(p) for p in packages), versions)


def mistaken_code_hash() -> str:
    """:func:`reference_code_hash` over the reference's packages and
    :data:`MISTAKE_PACKAGES`: what a mistaken reference (docs/diagnosis.md) depends on —
    the reference, and how each mistake changes it."""
    return reference_code_hash(CODE_PACKAGES + MISTAKE_PACKAGES)


def _code_hash(folders: tuple[Path, ...], version: str) -> str:
    digest = hashlib.sha256(version.encode())
    for folder in folders:
        digest.update(b"\0folder\0" + folder.name.encode())
        for path in sorted(folder.rglob("*.py")):
            digest.update(b"\0" + path.relative_to(folder).as_posix().encode() + b"\0")
            digest.update(path.read_bytes())
    return digest.hexdigest()


def precision_part(precision: Precision) -> str:
    """The part of a key that names a precision: its subpixel bits and tie rule as JSON,
    sorted."""
    return json.dumps(precision.as_dict(), sort_keys=True)


def made_together(make_all: Callable[[], dict[str, T]]) -> Callable[[str], T]:
    """``make(name)`` for values that one piece of work makes together (one render gives
    every profile's frame): the first call makes them all, the later ones take theirs."""
    made: dict[str, T] = {}

    def make(name: str) -> T:
        if not made:
            made.update(make_all())
        return made[name]
    return make


def entry_key(parts: Iterable[str], code: str) -> str:
    """The store's key of a value: SHA-256 of its ``parts`` (content key, precision,
    profile) and the reference's ``code`` hash, each followed by a NUL."""
    digest = hashlib.sha256()
    for part in (*parts, code):
        digest.update(part.encode() + b"\0")
    return digest.hexdigest()


class ReferenceStore:
    """The folder ``root`` of stored expected frames (see the module's docstring)."""

    def __init__(self, root: Path, code: str | None = None) -> None:
        self.root = Path(root)
        #: the reference's code hash in every key (:func:`reference_code_hash`)
        self.code = code if code is not None else reference_code_hash()

    def path(self, parts: Sequence[str]) -> Path:
        """The file of the value keyed by ``parts``."""
        key = entry_key(parts, self.code)
        return self.root / key[:2] / f"{key}.npz"

    def fetch(self, parts: Sequence[str], make: Callable[[], T]) -> T:
        """The value keyed by ``parts``: read from its file, else ``make()`` and stored."""
        path = self.path(parts)
        value = load_entry(path)
        if value is not None:
            return value  # type: ignore[no-any-return]
        # one process makes it; the others asking at once wait here, then read it
        lock = path.with_suffix(".lock")
        with _exclusive(lock):
            value = load_entry(path)
            if value is None:
                value = make()
                save_entry(path, value)
            # the lock's work is done (a process that waited on it finds the entry); one
            # that comes later and finds no entry, the save having failed, makes it again
            with contextlib.suppress(OSError):
                lock.unlink()
        return value  # type: ignore[no-any-return]


@contextlib.contextmanager
def _exclusive(lock: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the file ``lock`` (made if need be), so that one
    process at a time makes a value; where it cannot be had (a read-only folder, a file
    system without locks) go on without it: two processes may then both make the value,
    and the atomic rename keeps the file whole."""
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    except OSError:
        yield
        return
    try:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing it releases the lock


def _kind_of(value: Any) -> str | None:
    return next((k for k, cls in KINDS.items() if type(value) is cls), None)


def _storable(value: Any) -> dict[str, Any] | None:
    """The arrays and the JSON document that hold ``value``, or None where it cannot be
    stored exactly (another type, an object array, metadata JSON would not give back)."""
    kind = _kind_of(value)
    if kind is None:
        return None
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"kind": kind, "none": [], "values": {}}
    for f in dataclasses.fields(value):
        v = getattr(value, f.name)
        if v is None:
            meta["none"].append(f.name)
        elif isinstance(v, np.ndarray):
            if v.dtype.hasobject:
                return None
            arrays[f.name] = v
        else:
            meta["values"][f.name] = v
    try:
        text = json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError):
        return None
    if json.loads(text) != meta:  # a tuple, a NaN: not given back as it was
        return None
    return {**arrays, META: np.array(text)}


def save_entry(path: Path, value: Any) -> bool:
    """Write ``value`` to ``path`` atomically (a temporary file beside it, then
    ``os.replace``); False where it cannot be stored or the folder cannot be written
    (the value is then simply made again next time)."""
    content = _storable(value)
    if content is None:
        return False
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem[:16]}-",
                                   suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **content)
        os.replace(tmp, path)
        return True
    except OSError:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        return False


def load_entry(path: Path) -> Any:
    """The value stored at ``path``, or None where there is none or it is not a whole,
    well-formed entry (never an exception: the caller makes the value again)."""
    try:  # the file itself, never where a link planted in its place points
        with (os.fdopen(os.open(path, os.O_RDONLY | os.O_NOFOLLOW), "rb") as f,
              np.load(f, allow_pickle=False) as npz):
            meta = json.loads(str(npz[META][()]))
            arrays = {name: npz[name] for name in npz.files if name != META}
        return _rebuilt(meta, arrays)
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None


def _rebuilt(meta: Any, arrays: dict[str, np.ndarray]) -> Any:
    """The value the document ``meta`` and ``arrays`` describe; None where they do not
    give every field of its kind exactly once."""
    if not isinstance(meta, dict) or meta.get("kind") not in KINDS:
        return None
    cls = KINDS[meta["kind"]]
    none, values = meta.get("none"), meta.get("values")
    if not isinstance(none, list) or not isinstance(values, dict):
        return None
    given = [*none, *values, *arrays]
    names = [f.name for f in dataclasses.fields(cls)]
    if sorted(given) != sorted(names):
        return None
    return cls(**{**dict.fromkeys(none), **values, **arrays})
