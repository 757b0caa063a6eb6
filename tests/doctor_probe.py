"""``renderconf doctor --json`` run once per test session, shared by every module that
checks it and by the xdist workers.

``doctor`` starts every target, each in a process of its own, which takes a minute or
more on a busy machine; the doctor tests (the reference's row, the GL targets' renderer
strings) read the same probe. The first worker to need it runs it under an exclusive
``flock`` and leaves its output in the session's shared temporary root; the others wait
for the lock and read the files.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from library_runs import _locked, _shared_root

TESTS = Path(__file__).resolve().parent


@dataclass(frozen=True)
class DoctorProbe:
    """What ``renderconf doctor --json`` printed: its exit status, stdout, stderr."""

    returncode: int
    stdout: str
    stderr: str

    @property
    def rows(self) -> dict[str, dict[str, Any]]:
        """The JSON rows by target name, in the order doctor printed them."""
        assert self.returncode == 0, self.stdout + self.stderr
        return {r["target"]: r for r in json.loads(self.stdout)}


def _run_doctor(cwd: Path) -> DoctorProbe:
    """``renderconf doctor --json`` in a process of its own in ``cwd`` (no config file
    there), with badtargets importable as in the other CLI tests. The time limit only
    stops a doctor that hangs."""
    path = [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path), "COLUMNS": "200"}
    env.pop("RENDERCONF_DEBUG", None)
    p = subprocess.run([sys.executable, "-m", "renderconf", "doctor", "--json"], cwd=cwd,
                       env=env, capture_output=True, text=True, timeout=900)
    return DoctorProbe(p.returncode, p.stdout, p.stderr)


def doctor_probe(factory: pytest.TempPathFactory) -> DoctorProbe:
    """The session's doctor probe: run now unless another module or worker ran it."""
    folder = _shared_root(factory) / "doctor"
    folder.mkdir(exist_ok=True)
    saved = folder / "probe.json"
    with _locked(folder / "lock", block=True):
        if not saved.is_file():
            work = folder / "cwd"
            work.mkdir(exist_ok=True)
            probe = _run_doctor(work)
            partial = folder / "probe.json.tmp"
            partial.write_text(json.dumps(probe.__dict__), encoding="utf-8")
            partial.replace(saved)
    return DoctorProbe(**json.loads(saved.read_text(encoding="utf-8")))


def doctor_fixture() -> Any:
    """A session-scoped ``doctor`` fixture for a test module to bind at module level."""

    @pytest.fixture(scope="session")
    def doctor(tmp_path_factory: pytest.TempPathFactory) -> DoctorProbe:
        return doctor_probe(tmp_path_factory)

    return doctor
