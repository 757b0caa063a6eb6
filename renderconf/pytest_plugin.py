"""The pytest plugin: every case of the library as a test of a target.

``pytest --renderconf-target T [--renderconf-cases PATTERN]`` collects one test per case
(T a built-in target, ``external:COMMAND``, a renderer of ``--renderconf-config FILE`` or
``module:Factory``),
its id the case id (``renderconf::raster.fill_rule.shared_diagonal``), marked with its
stage (``-m rasterization``). A ``not-supported`` case is skipped with its reason; a ``fail``
or ``error`` fails with the numbers and the path of the case's report page (on an
*informative* target, such as pyrender's own PBR shading, it is an xfail instead); a
``warn`` passes with a warning. Where diagnosis named the known mistake a failing frame
matches (``Result.diagnosis``, docs/diagnosis.md), the message says it: what is wrong, what
to change, where to read. It works with ``-k``, ``-x``, ``--junitxml`` and pytest-xdist (each
worker keeps its own target process and writes its own report folder).

The plugin is inert unless ``--renderconf-target`` is given.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import pytest

from renderconf.model.case import STAGES, Case

_KEY_TARGET = pytest.StashKey[Any]()
_KEY_RUN = pytest.StashKey[Any]()
_KEY_OPTIONS = pytest.StashKey[dict[str, Any]]()
_KEY_POOL = pytest.StashKey[Any]()


class RenderconfWarning(UserWarning):
    """A case within the weak policy only (verdict ``warn``)."""


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("renderconf", "renderer conformance (renderconf)")
    group.addoption("--renderconf-target", metavar="TARGET",
                    help="Run the renderconf case library on this target (e.g. reference).")
    group.addoption("--renderconf-cases", metavar="PATTERN", action="append", default=[],
                    help="Case ids, globs on ids ('raster.*') or case files; repeatable "
                         "[default: the whole library].")
    group.addoption("--renderconf-report", metavar="DIR", default=".renderconf-report",
                    help="Where the report folder goes [default: .renderconf-report].")
    group.addoption("--renderconf-shaders", metavar="PATH", nargs=2, default=None,
                    help="A vertex and a fragment shader to grade on the moderngl target "
                         "(docs/shaders.md).")
    group.addoption("--renderconf-timeout", metavar="SECONDS", type=float, default=120.0,
                    help="Seconds the target may take for one case [default: 120].")
    group.addoption("--renderconf-config", metavar="FILE", default=None,
                    help="A file of [renderers.NAME] tables naming external renderers "
                         "(docs/external.md) [default: ./renderconf.toml if it exists].")


def pytest_configure(config: pytest.Config) -> None:
    for stage in STAGES:
        config.addinivalue_line("markers", f"{stage}: renderconf cases of the {stage} stage")
    config.addinivalue_line("markers", "renderconf: a renderconf conformance case")


def _report_dir(config: pytest.Config) -> Path:
    base = Path(config.getoption("--renderconf-report"))
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    return base / worker if worker else base


class CaseFailure(Exception):
    """A fail or error verdict, with the lines to show."""


def failure_message(result: Any, case_id: str, target: str, page: Path) -> str:
    """The message of a failing case: the verdict and reason, the failures and failed
    checks with their numbers, the log's tail, the likely cause when diagnosis named one
    (what is wrong, what to change, where to read) and the case's report page."""
    from renderconf.reports.causes import cause_lines

    lines = [f"{result.verdict}: {case_id} on {target}: {result.reason}"]
    lines += [f"  {f}" for f in result.failures if f not in result.reason]
    lines += [f"  {c.name} = {c.value:g} (limit {c.limit:g}, {c.policy}: {c.reason})"
              for c in result.checks if not c.passed]
    if result.log:
        lines.append("  log:\n" + result.log[-2000:])
    lines += cause_lines(result.diagnosis, "  ")
    lines.append(f"  report page: {page} (written when the session ends)")
    return "\n".join(lines)


def _diagnose(config: pytest.Config, case: Case, result: Any, target: Any, references: Any,
              out: Path) -> None:
    """The known mistake a failing or warning frame matches, as a run's diagnosis names it
    (docs/diagnosis.md), here from this case alone: into ``result.diagnosis``, with the
    reference rendered with it as the array ``mistaken_reference``. The mistaken
    references render in one worker process of the session's own; a failure of diagnosis
    leaves the result as it is (its verdict stands)."""
    if result.verdict not in ("fail", "warn") or result.informative:
        return
    from renderconf.diagnosis import matching
    from renderconf.diagnosis.worker import MistakePool
    from renderconf.running import runner

    pool = config.stash.get(_KEY_POOL, None)
    if pool is None:
        pool = config.stash[_KEY_POOL] = MistakePool(1)
    try:
        found = matching.diagnose([case], [result],
                                  lambda r: runner.saved_frame(out, case, r),
                                  {target.target: target.capabilities}.get, references, pool)
    except Exception as exc:  # the verdict stands; the message says why no cause is named
        result.diagnosis = None
        warnings.warn(f"{case.id} on {target.target}: diagnosis failed: "
                      f"{type(exc).__name__}: {exc}", RenderconfWarning, stacklevel=1)
        return
    key = (case.id, target.target)
    result.diagnosis = found.per_result.get(key)
    image = found.images.get(key)
    if image is not None:
        result.arrays.update(runner.save_arrays(out, case, target.target,
                                                {"mistaken_reference": image}))


class CaseItem(pytest.Item):
    def __init__(self, *, case: Case, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.add_marker(getattr(pytest.mark, case.stage))
        self.add_marker(pytest.mark.renderconf)

    def runtest(self) -> None:
        from renderconf.running import runner
        config = self.config
        target = config.stash.get(_KEY_TARGET, None)
        if target is None:
            name = config.getoption("--renderconf-target")
            shaders = config.getoption("--renderconf-shaders")
            options = ({"shaders": [str(Path(p).resolve()) for p in shaders]}
                       if shaders and name == "moderngl" else config.stash[_KEY_OPTIONS])
            target = runner.TargetProcess(name, config.getoption("--renderconf-timeout"),
                                          _report_dir(config) / "logs", options)
            config.stash[_KEY_TARGET] = target
            config.stash[_KEY_RUN] = (runner.Run(runner.run_metadata({target.target: target},
                                                                    [])),
                                      runner.ReferenceCache())
        the_run, references = config.stash[_KEY_RUN]
        out = _report_dir(config)
        result = runner.evaluate(self.case, target, references, out)
        _diagnose(config, self.case, result, target, references, out)
        the_run.results.append(result)
        the_run.save(out / "results.json")
        page = out / "cases" / f"{runner.safe_name(self.case.id)}.html"
        if result.verdict == "not-supported":
            pytest.skip(f"not supported by {target.target}: {result.reason}")
        if result.verdict in ("fail", "error") and result.informative:
            pytest.xfail(f"informative target {target.target}: {result.verdict}: "
                         f"{result.reason}")
        if result.verdict in ("fail", "error"):
            raise CaseFailure(failure_message(result, self.case.id, target.target, page))
        if result.verdict == "warn":
            from renderconf.reports.causes import cause_line
            cause = cause_line(result.diagnosis)
            warnings.warn(f"{self.case.id} on {target.target}: {result.reason}"
                          + (f"; likely cause: {cause}" if cause else ""),
                          RenderconfWarning, stacklevel=1)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> str:
        if isinstance(excinfo.value, CaseFailure):
            return str(excinfo.value)
        return str(super().repr_failure(excinfo, style=style))

    def reportinfo(self) -> tuple[Path, int, str]:
        return Path(self.case.case.id), 0, f"renderconf case {self.case.id}"


class CaseCollector(pytest.Collector):
    def __init__(self, *, cases: list[Case], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.cases = cases

    def collect(self) -> list[pytest.Item]:
        return [CaseItem.from_parent(self, name=c.id, case=c) for c in self.cases]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """Add the case items before -k / -m select among them."""
    if not config.getoption("--renderconf-target"):
        return
    from renderconf.errors import UsageError
    from renderconf.model.case import CaseError
    from renderconf.model.library import LibraryError, find_entries
    from renderconf.running.renderers import resolve_targets

    target = config.getoption("--renderconf-target")
    given = config.getoption("--renderconf-config")
    try:
        _, options = resolve_targets([target], Path(given) if given else None,
                                     hide=[_report_dir(config)], option="--renderconf-target")
    except (UsageError, CaseError) as exc:
        raise pytest.UsageError(str(exc)) from None
    config.stash[_KEY_OPTIONS] = options.get(target, {})
    patterns = [p for spec in config.getoption("--renderconf-cases") for p in spec.split(",")
                if p.strip()]
    try:
        entries = find_entries(patterns or ["*"])
    except (LibraryError, CaseError) as exc:
        raise pytest.UsageError(str(exc)) from None
    collector = CaseCollector.from_parent(session, name="renderconf", nodeid="renderconf",
                                          cases=[e.case for e in entries])
    items.extend(session.genitems(collector))  # reported as collected, like any test


def pytest_sessionfinish(session: pytest.Session) -> None:
    config = session.config
    target = config.stash.get(_KEY_TARGET, None)
    if target is None:
        return
    target.close()
    pool = config.stash.get(_KEY_POOL, None)
    if pool is not None:
        pool.close()
    out = _report_dir(config)
    try:
        from renderconf import reports
    except ImportError:
        return
    reports.write_all(out)
