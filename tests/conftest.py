"""Fixtures shared by the test modules."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

#: The system's Python, for test renderers: a box shows the system's folders, never the
#: virtual environment the tests run in (renderconf's own installation).
SYSTEM_PYTHON = shutil.which("python3", path="/usr/local/bin:/usr/bin:/bin") or "python3"


@pytest.fixture
def renderer_dir() -> Iterator[Path]:
    """A folder for a test renderer's files that a box's unprivileged user can read (a
    pytest temporary folder is private to this user): under /tmp, mode 0755."""
    folder = Path(tempfile.mkdtemp(prefix="renderconf-renderer-", dir="/tmp"))
    folder.chmod(0o755)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)
