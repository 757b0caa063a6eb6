"""Where a run's cases come from, found with as few git processes as can tell it
(docs/design.md §7): whether the cases folder is a checkout of renderconf is asked once
per folder and process; its commit and whether ``cases/`` has uncommitted changes are
asked at every run, in one ``git status``, since either may change between two runs."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

#: ``git -C ROOT ARGS`` → its output, stripped (the runner's; raises on failure).
Git = Callable[..., str]

_checkouts: dict[Path, Path | None] = {}
_lock = threading.Lock()


def checkout(cases_dir: Path, find: Callable[[Path], Path | None]) -> Path | None:
    """``find(cases_dir)`` (the checkout that holds the cases folder, or None), asked once
    per folder: whether a folder is a git checkout of renderconf does not change while a
    process runs."""
    key = Path(cases_dir).resolve()
    with _lock:
        if key in _checkouts:
            return _checkouts[key]
    root = find(cases_dir)
    with _lock:
        _checkouts[key] = root
    return root


def cases_git(root: Path, git: Git) -> dict[str, str]:
    """The commit of the checkout ``root`` and whether its ``cases/`` has uncommitted
    changes, ``{"commit", "dirty": "yes"|"no"}``, from one ``git status --porcelain=v2
    --branch -- cases``: its ``# branch.oid`` header is the commit, any other line a
    change. ValueError where the checkout has no commit yet."""
    lines = git(root, "status", "--porcelain=v2", "--branch", "--", "cases").splitlines()
    commit = next((line.split()[2] for line in lines if line.startswith("# branch.oid ")),
                  "(initial)")
    if commit == "(initial)":
        raise ValueError(f"{root}: the checkout has no commit yet")
    dirty = any(not line.startswith("# ") for line in lines)
    return {"commit": commit, "dirty": "yes" if dirty else "no"}
