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


def library_fixtures(target: str) -> tuple[Any, Any, Any]:
    """The module-scoped fixtures of a GL target's test module — ``target`` (its worker
    process), ``references`` (a reference cache) and ``results`` (every library case
    evaluated on it) — to be bound to those names there:
    ``target, references, results = library_fixtures("moderngl")``."""

    @pytest.fixture(scope="module", name="target")
    def target_fixture() -> Iterator[runner.TargetProcess]:
        yield from start(target)

    @pytest.fixture(scope="module", name="references")
    def references_fixture() -> runner.ReferenceCache:
        return runner.ReferenceCache()

    @pytest.fixture(scope="module", name="results")
    def results_fixture(target: runner.TargetProcess, references: runner.ReferenceCache
                        ) -> dict[str, Result]:
        return {c.id: runner.evaluate(c, target, references) for c in library()}

    return target_fixture, references_fixture, results_fixture


def check_library_case(result: Result) -> None:
    """A library case's result: skipped when not supported (with the reason), else
    :func:`check_pass`."""
    if result.verdict == "not-supported":
        pytest.skip(result.reason)
    check_pass(result)
