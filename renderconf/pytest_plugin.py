"""The pytest plugin: every case of the library as a test of a target.

``pytest --renderconf-target T [--renderconf-cases PATTERN]`` collects one test per case
(T a built-in target, ``external:COMMAND``, a renderer of ``--renderconf-config FILE`` or
``module:Factory``),
its id the case id (``renderconf::raster.fill_rule.shared_diagonal``), marked with its
stage (``-m rasterization``). A ``not-supported`` case is skipped with its reason; a ``fail``
or ``error`` fails with the numbers and the path of the case's report page (on an
*informative* target, such as pyrender's own PBR shading, it is an xfail instead); a
``warn`` passes with a warning. It works with ``-k``, ``-x``, ``--junitxml`` and pytest-xdist (each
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
        the_run.results.append(result)
        the_run.save(out / "results.json")
        page = out / "cases" / f"{runner.safe_name(self.case.id)}.html"
        if result.verdict == "not-supported":
            pytest.skip(f"not supported by {target.target}: {result.reason}")
        if result.verdict in ("fail", "error") and result.informative:
            pytest.xfail(f"informative target {target.target}: {result.verdict}: "
                         f"{result.reason}")
        if result.verdict in ("fail", "error"):
            lines = [f"{result.verdict}: {self.case.id} on {target.target}: {result.reason}"]
            lines += [f"  {f}" for f in result.failures if f not in result.reason]
            lines += [f"  {c.name} = {c.value:g} (limit {c.limit:g}, {c.policy}: {c.reason})"
                      for c in result.checks if not c.passed]
            if result.log:
                lines.append("  log:\n" + result.log[-2000:])
            lines.append(f"  report page: {page} (written when the session ends)")
            raise CaseFailure("\n".join(lines))
        if result.verdict == "warn":
            warnings.warn(f"{self.case.id} on {target.target}: {result.reason}",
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
    out = _report_dir(config)
    try:
        from renderconf import reports
    except ImportError:
        return
    reports.write_all(out)
