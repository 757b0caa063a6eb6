"""Shared fixtures of the GL target tests: one worker process per target for a module,
skipping (or failing, under CI) when the target cannot run here."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest

from renderconf.model.case import Case
from renderconf.model.library import find_entries
from renderconf.running import runner
from renderconf.running.results import Result


def library() -> list[Case]:
    return [e.case for e in find_entries(["*"])]


def start(target: str, options: dict[str, Any] | None = None) -> Iterator[runner.TargetProcess]:
    proc = runner.TargetProcess(target, timeout_s=120, options=options)
    proc.ensure()
    if not proc.available:
        proc.close()
        message = f"{target} is not available here: {proc.why}"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    yield proc
    proc.close()


def check_pass(result: Result) -> None:
    """Assert a strict pass. (Where Mesa differs from the specification the reference
    models, the case's tolerance says so, with the reason: clip.line.clipped_endpoints.)"""
    assert result.verdict == "pass", (f"{result.case_id}: {result.verdict}: {result.reason}\n"
                                      + "\n".join(result.failures) + "\n" + result.log[-3000:])
