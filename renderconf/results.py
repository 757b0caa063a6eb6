"""Results of a run: one :class:`Result` per case × target, and the run's metadata.

This is the data every report is made from (``results.json`` is this, serialised; its JSON
Schema ships as ``renderconf/schema/results-1.json``). A result never holds images: the
runner saves the arrays of each case × target beside it (``arrays/<case>/<target>/``,
NPY), and report writers read them from there.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

SCHEMA_ID = "renderconf.results/1"
VERDICTS = ("pass", "warn", "fail", "not-supported", "error")
#: Display and sort order: what needs attention first.
VERDICT_ORDER = {"error": 0, "fail": 1, "warn": 2, "not-supported": 3, "pass": 4}


@dataclass
class Check:
    """One threshold of a verdict policy, applied: ``passed`` is ``value <= limit``."""

    name: str  # e.g. "coverage.missed_must", "value.outside", "deltae.p95"
    value: float
    limit: float
    passed: bool
    policy: str  # "strict" | "weak" | "perceptual"
    reason: str  # why the limit is what it is

    @property
    def margin(self) -> float:
        return self.limit - self.value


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
    target_info: dict[str, str] = field(default_factory=dict)
    arrays: dict[str, str] = field(default_factory=dict)  # role → path relative to the run
    log: str = ""  # stderr tail of a crashed or timed-out target
    informative: bool = False  # the target's verdicts inform but do not gate a run

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for c in d["checks"]:
            c["margin"] = c["limit"] - c["value"]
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

    def to_json(self) -> dict[str, Any]:
        return {"schema": SCHEMA_ID, "run": self.meta,
                "results": [r.to_json() for r in self.results]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Run:
        if d.get("schema") != SCHEMA_ID:
            raise ValueError(f"expected schema {SCHEMA_ID!r}, got {d.get('schema')!r}")
        return cls(d["run"], [Result.from_json(r) for r in d["results"]])

    def save(self, path: Path) -> None:
        """Write atomically (an interrupted run keeps the last complete version)."""
        write_json(path, self.to_json())

    @classmethod
    def load(cls, path: Path) -> Run:
        return cls.from_json(json.loads(Path(path).read_text(encoding="utf-8")))

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(VERDICTS, 0)
        for r in self.results:
            out[r.verdict] += 1
        return out


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically: a reader never sees half a file. NumPy values are written as
    plain numbers and lists; NaN is refused."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".json")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, allow_nan=False, default=_plain)
    os.replace(tmp, path)


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and arrays that slip into metrics."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
