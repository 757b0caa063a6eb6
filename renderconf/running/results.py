"""Results of a run: one :class:`Result` per case × target, and the run's metadata.

This is the data every report is made from (``results.json`` is this, serialised; its JSON
Schema ships as ``renderconf/schema/results-1.json``). A result never holds images: the
runner saves the arrays of each case × target beside it (``arrays/<case>/<target>/``,
NPY), and report writers read them from there.
"""

from __future__ import annotations

import errno
import hashlib
import io
import itertools
import json
import os
import re
import threading
import zipfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from renderconf.judge.verdict import VERDICTS, Check, Verdict

SCHEMA_ID = "renderconf.results/1"
#: Display and sort order: what needs attention first.
VERDICT_ORDER = {"error": 0, "fail": 1, "warn": 2, "not-supported": 3, "pass": 4}
#: The verdicts that fail a run (unless the target is informative or a baseline expects
#: them: :attr:`Result.gates`).
FAILING = ("fail", "error")
#: The mode of every file a run writes, whatever the umask: a report is there to be read.
FILE_MODE = 0o644
#: The mode of every folder a run makes, for the same reason.
FOLDER_MODE = 0o755
#: The longest name :func:`safe_name` gives: a longer text keeps a prefix and gets a hash.
#: Below the 255 bytes a file name may have, with room for what is added around it
#: (``-<pid>-<n>.log``, ``.html``).
NAME_MAX = 128
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
_HASH_LENGTH = 12


@dataclass
class Result:
    case_id: str
    target: str
    stage: str
    title: str
    verdict: str  # one of VERDICTS
    reason: str = ""  # one line: the failing checks, the missing capability, the error
    failures: list[str] = field(default_factory=list)  # each names pixels and numbers
    checks: list[Check] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)  # reference, target, compare
    target_info: dict[str, str | float] = field(default_factory=dict)  # numbers stay numbers
    arrays: dict[str, str] = field(default_factory=dict)  # role → path relative to the run
    log: str = ""  # stderr tail of a crashed or timed-out target
    informative: bool = False  # the target's verdicts inform but do not gate a run
    #: the case's features the target's adapter emulates rather than its renderer
    #: (Capabilities.emulated): the verdict judges the adapter there, and the result is
    #: not counted as the target's own conformance
    emulated: list[str] = field(default_factory=list)
    #: the known mistake this failing or warning frame matches best (docs/diagnosis.md):
    #: mistake id, title, fix, reads, kind, score, and the frame's verdict against the
    #: reference rendered with it; None when diagnosis found none or did not run
    diagnosis: dict[str, Any] | None = None
    #: how the result stands against a baseline of expected outcomes (``run --baseline``):
    #: "" (no baseline, or the case is not in it and passes), "known" (a failure the
    #: baseline expects), "flaky" (the baseline marks the case as flaky and it did not pass),
    #: "new" (a failure the baseline does not expect), "fixed" (the baseline expects a
    #: failure and the case passed)
    baseline: str = ""

    @property
    def gates(self) -> bool:
        """Whether this result fails the run: a ``fail`` or ``error`` on a target whose
        verdicts count (not :attr:`informative`) that no baseline expects (:attr:`baseline`
        neither ``known`` nor ``flaky``). Exactly these make ``renderconf run`` exit 1;
        reports word the others apart (docs/design.md §7)."""
        return (self.verdict in FAILING and not self.informative
                and self.baseline not in ("known", "flaky"))

    @classmethod
    def judged(cls, verdict: Verdict, **fields: Any) -> Result:
        """The result of a judged case: the judge's ``verdict`` (its verdict, reason,
        failures and checks; its metrics after those in ``fields``) and the rest."""
        metrics = {**fields.pop("metrics", {}), **verdict.metrics}
        return cls(verdict=verdict.verdict, reason=verdict.reason,
                   failures=list(verdict.failures), checks=list(verdict.checks),
                   metrics=metrics, **fields)

    def to_json(self) -> dict[str, Any]:
        """The result as results.json holds it, a copy that shares nothing with it (each
        check with its ``margin = limit − value``)."""
        d = asdict(self)
        for c in d["checks"]:
            c["margin"] = c["limit"] - c["value"]
        return d

    def _serialised(self) -> dict[str, Any]:
        """What :meth:`to_json` gives, for writing it out at once: the same keys and values
        without the deep copy (``dataclasses.asdict`` copies every nested metric, the
        larger part of writing a result); the mappings and lists are the result's own."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["checks"] = [{**{f.name: getattr(c, f.name) for f in fields(c)},
                        "margin": c.limit - c.value} for c in self.checks]
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Result:
        d = dict(d)
        d["checks"] = [Check(**{k: v for k, v in c.items() if k != "margin"})
                       for c in d.get("checks", [])]
        return cls(**d)


@dataclass
class Run:
    """A run: its metadata (versions, renderer strings, machine, time, git commit of the
    cases) and its results."""

    meta: dict[str, Any]
    results: list[Result] = field(default_factory=list)
    #: the likely causes of each target's failures, ranked per target
    #: (:meth:`renderconf.diagnosis.model.Finding.as_dict`, docs/diagnosis.md)
    findings: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"schema": SCHEMA_ID, "run": self.meta,
                "results": [r.to_json() for r in self.results],
                "findings": list(self.findings)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Run:
        if d.get("schema") != SCHEMA_ID:
            raise ValueError(f"expected schema {SCHEMA_ID!r}, got {d.get('schema')!r}")
        return cls(d["run"], [Result.from_json(r) for r in d["results"]],
                   list(d.get("findings", [])))

    def save(self, path: Path) -> None:
        """Write atomically (an interrupted run keeps the last complete version): what
        :meth:`to_json` gives, each result on a line of its own (:meth:`text`)."""
        text = self.text()
        write_atomic(path, lambda f: f.write(text.encode("utf-8")))

    def text(self) -> str:
        """results.json's text: the JSON of :meth:`to_json`, the run's metadata and
        findings indented, each result compact on one line. Python's indenting encoder
        is pure Python and several times slower than its compact one, which the results
        (nearly all of the file) go through."""
        results = ",\n".join(_compact(r._serialised()) for r in self.results)
        parts = [f'"schema": {_compact(SCHEMA_ID)}', f'"run": {_indented(self.meta)}',
                 f'"results": [\n{results}\n]', f'"findings": {_indented(self.findings)}']
        return "{\n" + ",\n".join(parts) + "\n}\n"

    @classmethod
    def load(cls, path: Path) -> Run:
        return cls.from_json(json.loads(Path(path).read_text(encoding="utf-8")))

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(VERDICTS, 0)
        for r in self.results:
            out[r.verdict] += 1
        return out


def failing_cases(results: Iterable[Result]) -> list[str]:
    """The cases, in order of first appearance, with at least one result that gates the
    run (:attr:`Result.gates`)."""
    return list(dict.fromkeys(r.case_id for r in results if r.gates))


def informative_target(results: Iterable[Result]) -> bool:
    """Whether the results of one target are an informative target's: every judged one
    (not ``not-supported``, which is decided before the target's verdicts are marked) is
    informative, and there is at least one."""
    judged = [r for r in results if r.verdict != "not-supported"]
    return bool(judged) and all(r.informative for r in judged)


def safe_name(text: str) -> str:
    """``text`` (a case id, a target's name or command) as one file name: letters, digits,
    ``.``, ``_`` and ``-``, at most :data:`NAME_MAX` characters, never starting with ``.``
    or ``-``. A text that is such a name already is kept as it is; any other keeps a
    readable prefix and gets a short hash of the whole text, so that two texts never share
    a name (``a/b`` and ``a_b``, or two long commands that differ at their end)."""
    if len(text) <= NAME_MAX and not _UNSAFE.search(text) and text[:1] not in ("", ".", "-"):
        return text
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:_HASH_LENGTH]
    prefix = _UNSAFE.sub("_", text).lstrip(".-")[:NAME_MAX - _HASH_LENGTH - 1]
    return f"{prefix or '_'}-{digest}"


def make_folder(path: Path) -> None:
    """``mkdir -p path``; each folder it makes is :data:`FOLDER_MODE` whatever the umask,
    so that the files in it can be read (folders that exist are left as they are)."""
    missing: list[Path] = []
    folder = Path(path)
    while not folder.is_dir() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    for folder in reversed(missing):
        try:
            folder.mkdir()
        except FileExistsError:  # made meanwhile (another job), or a file
            if not folder.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, "a file is in the way",
                                         str(folder)) from None
            continue
        os.chmod(folder, FOLDER_MODE)


def write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` through ``write(file)`` on a temporary file beside it, renamed into
    place: a reader never sees half a file, and an interrupted write leaves the old one.
    The file is :data:`FILE_MODE` whatever the umask. The folder is made (:func:`make_folder`)
    only when it is missing: a run writes thousands of arrays into folders that exist."""
    try:
        fd, tmp = _temporary(path)
    except (FileNotFoundError, NotADirectoryError):  # made here, or a clear error why not
        make_folder(path.parent)
        fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


_temporaries = itertools.count()


def _temporary(path: Path) -> tuple[int, str]:
    """A new file beside ``path`` to write it through (``O_EXCL``: never one that exists),
    named by the process, the thread and a counter: ``.<name>-<pid>-<thread>-<n>.tmp``."""
    while True:
        tmp = (f"{path.parent}{os.sep}.{path.name[:64]}-{os.getpid()}-"
               f"{threading.get_ident()}-{next(_temporaries)}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC,
                           0o600), tmp
        except FileExistsError:  # left by a process of the same pid that was killed
            continue


#: The suffix of a saved array file (:func:`save_array_file`).
ARRAY_SUFFIX = ".npz"
#: The name of the one array of a file of one (:func:`save_array`), and its NPY's.
ONE_ARRAY = "array"
ARRAY_MEMBER = f"{ONE_ARRAY}.npy"
#: How a zip file starts (a local file header, PKWARE APPNOTE §4.3.7).
_ZIP_MAGIC = b"PK\x03\x04"


def save_array_file(path: Path, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` atomically as one NPZ, each a deflated NPY named ``<name>.npy``
    (level 1: a run's float maps are mostly zeros and smooth gradients and shrink about
    fifteen-fold, at a few milliseconds a megabyte): ``numpy.load(path)[name]`` reads
    one. The zip is made in memory and written in one call (zipfile seeks back to each
    header it has written: on a file, that is most of the time small arrays take); the
    arrays of one result go in one file, not a file each (a file costs more to make
    than a small array to compress)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, array in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(array), allow_pickle=False)
    data = buffer.getbuffer()
    return write_atomic(path, lambda f: f.write(data))


def save_array(path: Path, array: np.ndarray) -> Path:
    """Write ``array`` alone (:func:`save_array_file`), as the NPY :data:`ARRAY_MEMBER`."""
    return save_array_file(path, {ONE_ARRAY: array})


def load_array_file(path: Path) -> dict[str, np.ndarray]:
    """Every array of a file :func:`save_array_file` wrote, by name (``array`` for one
    :func:`save_array` wrote; a plain NPY is the one array ``array``); never unpickles.
    Raises OSError, ValueError (not an array file, or a member that is not ``.npy``),
    EOFError or ``zipfile.BadZipFile``, as ``numpy.load`` does. The file is read in one
    call and parsed in memory (``numpy.load`` seeks through the zip: a fifth slower on a
    run's small arrays, which a report reads thousands of)."""
    data = Path(path).read_bytes()
    if not data.startswith(_ZIP_MAGIC):  # a plain NPY, or numpy says what it is not
        return {ONE_ARRAY: np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)}
    out = {}
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        for member in z.namelist():
            if not member.endswith(".npy"):
                raise ValueError(f"{path}: {member!r} is not an array (.npy)")
            out[member.removesuffix(".npy")] = np.lib.format.read_array(
                io.BytesIO(z.read(member)), allow_pickle=False)
    return out


def array_of(arrays: Mapping[str, np.ndarray], role: str | None, path: Path | str
             ) -> np.ndarray:
    """The array of ``role`` among a file's ``arrays`` (:func:`load_array_file`): the one
    named so; else, with no role asked, the file's only array, and for any role the one
    :func:`save_array` names ``array``. Raises ValueError naming ``path`` and what it
    holds."""
    if role is not None and role in arrays:
        return arrays[role]
    if role is None and len(arrays) == 1:
        return next(iter(arrays.values()))
    if list(arrays) == [ONE_ARRAY]:
        return arrays[ONE_ARRAY]
    wanted = f"the array {role!r} or " if role is not None else ""
    raise ValueError(f"{path}: expected {wanted}one array named {ARRAY_MEMBER!r}, found "
                     f"{sorted(arrays)}")


def load_array(path: Path, role: str | None = None) -> np.ndarray:
    """The array of ``role`` in the file at ``path`` (:func:`array_of`,
    :func:`load_array_file`): what a result's ``arrays[role]`` names."""
    return array_of(load_array_file(path), role, path)


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (:func:`write_atomic`). NumPy values are written as plain
    numbers and lists; NaN is refused."""
    text = _indented(data)
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))


def _indented(data: Any) -> str:
    """``data`` as indented JSON (NumPy values as numbers, NaN refused)."""
    return json.dumps(data, indent=1, allow_nan=False, default=_plain)


def _compact(data: Any) -> str:
    """``data`` as compact JSON on one line (NumPy values as numbers, NaN refused)."""
    return json.dumps(data, allow_nan=False, default=_plain, separators=(",", ":"))


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and arrays that slip into metrics, and for dataclasses
    (as ``dataclasses.asdict`` gives them)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if is_dataclass(value) and not isinstance(value, type):
        return asdict(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


# --------------------------------------------------------------------------------------
# The journal of a run (docs/design.md §8.1)
# --------------------------------------------------------------------------------------

#: A run's journal, beside its results.json: its first line the run's metadata, the ids of
#: its cases and its targets in run order (``{"schema", "run", "cases", "targets"}``), then
#: one :meth:`Result.to_json` per line, in the order the results came.
JOURNAL = "results.jsonl"


def in_run_order(results: list[Result], case_ids: list[str], targets: list[str]) -> None:
    """Sort ``results`` in place as results.json holds them: by case (the order of
    ``case_ids``), then by target (the order of ``targets``); a case or target not named
    sorts first."""
    order = {c: k for k, c in enumerate(case_ids)}
    rank = {t: k for k, t in enumerate(targets)}
    results.sort(key=lambda r: (order.get(r.case_id, 0), rank.get(r.target, 0)))


def _json_line(data: Any) -> bytes:
    """``data`` as one compact JSON line (NumPy values as numbers, NaN refused)."""
    return (_compact(data) + "\n").encode("utf-8")


class Journal:
    """The append-only record of a run's results as they come (:data:`JOURNAL`), from
    which :func:`recover` rebuilds the run when it ended before writing results.json.

    Each line goes to the file in one ``write`` on a descriptor opened ``O_APPEND``: once
    the call returns the line is the kernel's, and survives the run's process being
    killed. It is not ``fsync``'d — that guards against the machine losing power, which
    costs a disk flush per result, and results.json is not synced either."""

    def __init__(self, path: Path, meta: dict[str, Any], case_ids: list[str],
                 targets: list[str]) -> None:
        make_folder(path.parent)
        self.path = Path(path)
        self._fd: int | None = os.open(
            self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND | os.O_CLOEXEC,
            FILE_MODE)
        os.fchmod(self._fd, FILE_MODE)
        self._write({"schema": SCHEMA_ID, "run": meta, "cases": list(case_ids),
                     "targets": list(targets)})

    def _write(self, data: Any) -> None:
        assert self._fd is not None, f"{self.path}: the journal is closed"
        line = memoryview(_json_line(data))
        while line:  # a regular file takes it in one call; a short write goes on
            line = line[os.write(self._fd, line):]

    def append(self, result: Result) -> None:
        """Record ``result``."""
        self._write(result._serialised())

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _journal_record(path: Path, number: int, line: bytes) -> dict[str, Any]:
    """Line ``number`` of the journal ``path``, parsed; ValueError naming both."""
    try:
        record = json.loads(line)
    except (UnicodeDecodeError, ValueError, RecursionError):
        record = None
    if not isinstance(record, dict):
        raise ValueError(f"{path}:{number}: expected one JSON object per line, found "
                         f"{line[:80]!r}")
    return record


def _journal_result(path: Path, number: int, record: dict[str, Any]) -> Result:
    try:
        return Result.from_json(record)
    except (TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"{path}:{number}: expected a result "
                         f"(renderconf/schema/results-1.json), found {exc}") from None


def recover(run_dir: Path) -> Run:
    """The run in ``run_dir`` rebuilt from its journal (:data:`JOURNAL`): its metadata
    (marked ``interrupted``, with a ``recovered`` note) and every result it recorded, in
    run order (:func:`in_run_order`). A last line cut short (the run killed while writing
    it: no newline ends it) is ignored and the note says so; any other line that is not a
    result raises ValueError naming the file and the line."""
    path = Path(run_dir) / JOURNAL
    *lines, torn = path.read_bytes().split(b"\n")
    if not lines:
        raise ValueError(f"{path}: expected a first line with the run's metadata; the "
                         "journal holds none")
    head = _journal_record(path, 1, lines[0])
    if head.get("schema") != SCHEMA_ID or not isinstance(head.get("run"), dict):
        raise ValueError(f"{path}:1: expected the run's metadata (schema {SCHEMA_ID!r}, "
                         f"\"run\"), found schema {head.get('schema')!r}")
    results = [_journal_result(path, n, _journal_record(path, n, line))
               for n, line in enumerate(lines[1:], 2)]
    in_run_order(results, list(head.get("cases", [])), list(head.get("targets", [])))
    note: dict[str, Any] = {"journal": JOURNAL, "results": len(results)}
    if torn:
        note["ignored"] = (f"line {len(lines) + 1} ({len(torn)} bytes) was cut short as "
                           "the run stopped")
    return Run({**head["run"], "interrupted": True, "recovered": note}, results)


def load_run(run_dir: Path) -> Run:
    """The run in ``run_dir`` with every result it finished: its results.json, or, where
    the run stopped before writing it (killed), the run :func:`recover` rebuilds from the
    journal. A run clears both files before it starts and writes results.json last, so
    its presence alone says the run ended; file times are not consulted (a program that
    can touch the folder could set them)."""
    run_dir = Path(run_dir)
    saved = run_dir / "results.json"
    if saved.is_file() or not (run_dir / JOURNAL).is_file():
        return Run.load(saved)
    return recover(run_dir)
