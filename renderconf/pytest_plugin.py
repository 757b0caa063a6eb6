"""The pytest plugin: every case of the library as a test of a target.

``pytest --renderconf-target T [--renderconf-cases PATTERN]`` collects one test per case
(T a built-in target, ``external:COMMAND``, a renderer of ``--renderconf-config FILE`` or
``module:Factory``),
its id the case id (``renderconf::raster.fill_rule.shared_diagonal``), marked with its
stage (``-m renderconf_rasterization``). A ``not-supported`` case is skipped with its
reason; a ``fail``
or ``error`` fails with the numbers and the path of the case's report page (on an
*informative* target, such as pyrender's own PBR shading, it is an xfail instead); a
``warn`` passes with a warning. Where diagnosis named the known mistake a failing frame
matches (``Result.diagnosis``, docs/diagnosis.md), the message says it: what is wrong, what
to change, where to read. It works with ``-k``, ``-x``, ``--junitxml`` and pytest-xdist (each
worker keeps its own target process and writes its own report folder).

The plugin is inert unless ``--renderconf-target`` (or the ini option ``renderconf_target``)
is given; the ``renderconf_judge`` fixture (renderconf.pytest_session) judges a user's own
frames. Under pytest-xdist the controller merges the workers' folders into one report.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Generator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from renderconf.model.case import Case

_KEY_TARGET = pytest.StashKey[Any]()
_KEY_OPTIONS = pytest.StashKey[dict[str, Any]]()
_KEY_POOL = pytest.StashKey[Any]()
_KEY_REPORT = pytest.StashKey[Any]()
_KEY_WORKERS = pytest.StashKey[list[str]]()
#: The report folder when neither the flag nor the ini option gives one.
DEFAULT_REPORT = ".renderconf-report"
DEFAULT_TIMEOUT_S = 120.0


def __getattr__(name: str) -> Any:
    """``RenderconfWarning`` (a case within the weak policy only, verdict ``warn``), from
    :mod:`renderconf.pytest_session`, imported when asked for."""
    if name == "RenderconfWarning":
        from renderconf.pytest_session import RenderconfWarning

        return RenderconfWarning
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: flag → (ini name, ini type, help); each ini option is the flag's default, the flag wins
OPTIONS: dict[str, tuple[str, str, str]] = {
    "--renderconf-target": ("renderconf_target", "string",
                            "Run the renderconf case library on this target (e.g. reference)."),
    "--renderconf-cases": ("renderconf_cases", "linelist",
                           "Case ids, globs on ids ('raster.*') or case files; repeatable "
                           "[default: the whole library]."),
    "--renderconf-report": ("renderconf_report", "string",
                            f"Where the report folder goes [default: {DEFAULT_REPORT}]."),
    "--renderconf-shaders": ("renderconf_shaders", "args",
                             "A vertex and a fragment shader to grade on the moderngl target "
                             "(docs/shaders.md)."),
    "--renderconf-timeout": ("renderconf_timeout", "string",
                             "Seconds the target may take for one case [default: 120]."),
    "--renderconf-config": ("renderconf_config", "string",
                            "A file of [renderers.NAME] tables naming external renderers "
                            "(docs/external.md) [default: ./renderconf.toml if it exists]."),
}


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("renderconf", "renderer conformance (renderconf)")
    extra: dict[str, dict[str, Any]] = {
        "--renderconf-cases": {"action": "append", "metavar": "PATTERN"},
        "--renderconf-shaders": {"nargs": 2, "metavar": "PATH"},
        "--renderconf-timeout": {"type": float, "metavar": "SECONDS"},
        "--renderconf-report": {"metavar": "DIR"}, "--renderconf-config": {"metavar": "FILE"},
        "--renderconf-target": {"metavar": "TARGET"}}
    for flag, (ini, kind, text) in OPTIONS.items():
        group.addoption(flag, default=None, help=text, **extra[flag])
        parser.addini(ini, f"{text} (the default of {flag})", type=kind)


def _ini_path(config: pytest.Config, value: str) -> str:
    """A path of an ini option: relative to the folder of the ini file, as pytest's own
    ``paths`` options are."""
    root = config.inipath.parent if config.inipath is not None else config.rootpath
    return str(root / value)


def option(config: pytest.Config, flag: str) -> Any:
    """The value of one of :data:`OPTIONS`: the flag when given, else its ini option
    (``[pytest] renderconf_target = reference``; paths relative to the ini file), else
    None."""
    given = config.getoption(flag)
    if given not in (None, []):
        return given
    ini = OPTIONS[flag][0]
    value = config.getini(ini)
    if not value:
        return None
    if flag in ("--renderconf-report", "--renderconf-config"):
        return _ini_path(config, value)
    if flag == "--renderconf-shaders":
        if len(value) != 2:
            raise pytest.UsageError(f"{ini}: expected a vertex and a fragment shader "
                                    f"(two paths), got {len(value)}: {' '.join(value)}")
        return [_ini_path(config, v) for v in value]
    if flag == "--renderconf-timeout":
        try:
            return float(value)
        except ValueError:
            raise pytest.UsageError(f"{ini}: expected a number of seconds, got "
                                    f"{value!r}") from None
    return value


def active(config: pytest.Config) -> bool:
    """Whether the plugin runs the library: a target is given (flag or ini option)."""
    return bool(option(config, "--renderconf-target"))


def stage_marker(stage: str) -> str:
    """The marker of a stage's cases: ``renderconf_<stage>`` (``-m renderconf_shading``)."""
    return f"renderconf_{stage}"


def pytest_configure(config: pytest.Config) -> None:
    """The markers, only when the plugin runs the library; its options read once, so that
    a bad ini value is a usage error before anything runs."""
    if not active(config):
        return
    for flag in OPTIONS:
        option(config, flag)
    from renderconf.model.case import STAGES

    for stage in STAGES:
        config.addinivalue_line("markers", f"{stage_marker(stage)}: renderconf cases of "
                                           f"the {stage} stage")
    config.addinivalue_line("markers", "renderconf: a renderconf conformance case")


class _Controller:
    """pytest-xdist's controller: the workers that ran, merged into one report at the end
    (:func:`renderconf.pytest_session.merge_workers`)."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config

    def pytest_testnodedown(self, node: Any, error: Any) -> None:
        self.config.stash[_KEY_WORKERS].append(str(node.gateway.id))


def pytest_sessionstart(session: pytest.Session) -> None:
    """In pytest-xdist's controller (its ``dsession`` plugin is registered by then), the
    hook that notes each worker as it finishes."""
    config = session.config
    if config.pluginmanager.has_plugin("dsession"):
        config.stash[_KEY_WORKERS] = []
        config.pluginmanager.register(_Controller(config), "renderconf-xdist-controller")


def _report_base(config: pytest.Config) -> Path:
    return Path(option(config, "--renderconf-report") or DEFAULT_REPORT)


def session_report(config: pytest.Config) -> Any:
    """This process's :class:`renderconf.pytest_session.SessionReport`, made on first use
    (an xdist worker writes ``DIR/gwN``)."""
    report = config.stash.get(_KEY_REPORT, None)
    if report is None:
        from renderconf.pytest_session import SessionReport

        report = SessionReport(_report_base(config), os.environ.get("PYTEST_XDIST_WORKER"))
        config.stash[_KEY_REPORT] = report
    return report


def _final_page(config: pytest.Config, case_id: str) -> Path:
    """Where a case's page is when the session ends: in the report folder (under xdist
    the controller merges the workers' folders there)."""
    from renderconf.running.results import safe_name

    return _report_base(config) / "cases" / f"{safe_name(case_id)}.html"


@pytest.fixture
def renderconf_judge(request: pytest.FixtureRequest) -> Callable[..., Any]:
    """``renderconf_judge(case_id, frame, *, fail=True, target=None, capabilities=None)``:
    the judge's :class:`~renderconf.judge.verdict.Verdict` on your renderer's ``frame`` of
    a library case (docs/pytest.md). ``frame``: H×W×3 or H×W×4, row 0 at the top, holding
    the values the case's output stores (its ``output.encoding``); float as they are,
    ``uint8`` as 8-bit values; or a :class:`~renderconf.model.frame.Frame`. The result goes
    into the session's report as the target ``target`` (default: the test's name), its case
    page written at once; a ``fail`` or ``error`` verdict fails the test with the numbers
    and the page, unless ``fail=False``."""
    from renderconf import pytest_session

    report = session_report(request.config)

    def judge(case_id: str, frame: Any, *, fail: bool = True, target: str | None = None,
              capabilities: Any = None) -> Any:
        return pytest_session.judge_frame(report, request.node, case_id, frame, fail=fail,
                                          target=target, capabilities=capabilities)
    return judge


class CaseFailure(Exception):
    """A fail or error verdict, with the lines to show."""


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
    from renderconf.pytest_session import RenderconfWarning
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
                                                {"mistaken_reference": image}, "diagnosis"))


class CaseItem(pytest.Item):
    """One case of the library as a test of the session's target."""

    def __init__(self, *, case: Case, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.add_marker(getattr(pytest.mark, stage_marker(case.stage)))
        self.add_marker(pytest.mark.renderconf)

    def _target(self) -> Any:
        """The session's target process, started on first use."""
        from renderconf.running import runner

        config = self.config
        target = config.stash.get(_KEY_TARGET, None)
        if target is None:
            name = option(config, "--renderconf-target")
            shaders = option(config, "--renderconf-shaders")
            options = ({"shaders": [str(Path(p).resolve()) for p in shaders]}
                       if shaders and name == "moderngl" else config.stash[_KEY_OPTIONS])
            timeout = option(config, "--renderconf-timeout") or DEFAULT_TIMEOUT_S
            target = runner.TargetProcess(name, timeout, session_report(config).out / "logs",
                                          options)
            config.stash[_KEY_TARGET] = target
        return target

    def runtest(self) -> None:
        from renderconf import pytest_session
        from renderconf.running import runner

        target = self._target()
        report = session_report(self.config)
        report.run({target.target: target})
        result = runner.evaluate(self.case, target, report.references, report.out)
        _diagnose(self.config, self.case, result, target, report.references, report.out)
        report.add(result)
        self.user_properties.extend(pytest_session.properties(result))
        if result.verdict == "not-supported":
            pytest.skip(f"not supported by {target.target}: {result.reason}")
        if result.verdict in ("fail", "error") and result.informative:
            pytest.xfail(f"{self.case.id}: informative target {target.target}: "
                         f"{result.verdict}: {result.reason}")
        if result.verdict in ("fail", "error"):
            page = _final_page(self.config, self.case.id)
            raise CaseFailure(pytest_session.failure_message(
                result, target.target, page, " (written when the session ends)"))
        if result.verdict == "warn":
            pytest_session.warn_of(result, target.target)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> str:
        if isinstance(excinfo.value, CaseFailure):
            return str(excinfo.value)
        return str(super().repr_failure(excinfo, style=style))

    def reportinfo(self) -> tuple[Path, int, str]:
        return Path(self.case.id), 0, f"renderconf case {self.case.id}"


class CaseCollector(pytest.Collector):
    def __init__(self, *, cases: list[Case], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.cases = cases

    def collect(self) -> list[pytest.Item]:
        return [CaseItem.from_parent(self, name=c.id, case=c) for c in self.cases]


def collector_nodeid(config: pytest.Config) -> str:
    """The node id of the library's collector: ``renderconf`` in the folder pytest was
    started from. Node ids are relative to the rootdir and printed relative to that
    folder, so the tests read ``renderconf::<case id>`` wherever pytest was started (below
    the rootdir; from elsewhere the id is ``renderconf`` itself)."""
    try:
        here = config.invocation_params.dir.relative_to(config.rootpath)
    except ValueError:
        return "renderconf"
    return (here / "renderconf").as_posix()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """Add the case items before -k / -m select among them."""
    if not active(config):
        return
    from renderconf.errors import UsageError
    from renderconf.model.case import CaseError
    from renderconf.model.library import LibraryError, find_entries
    from renderconf.running.renderers import resolve_targets

    target = option(config, "--renderconf-target")
    given = option(config, "--renderconf-config")
    try:
        _, options = resolve_targets([target], Path(given) if given else None,
                                     hide=[_report_base(config)], option="--renderconf-target")
    except (UsageError, CaseError) as exc:
        raise pytest.UsageError(str(exc)) from None
    config.stash[_KEY_OPTIONS] = options.get(target, {})
    patterns = [p for spec in option(config, "--renderconf-cases") or []
                for p in spec.split(",") if p.strip()]
    try:
        entries = find_entries(patterns or ["*"])
    except (LibraryError, CaseError) as exc:
        raise pytest.UsageError(str(exc)) from None
    collector = CaseCollector.from_parent(session, name="renderconf",
                                          nodeid=collector_nodeid(config),
                                          cases=[e.case for e in entries])
    items.extend(session.genitems(collector))  # reported as collected, like any test


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]
                              ) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """A skipped case's summary line (``-rs``) names the case, not the plugin's source:
    ``SKIPPED [1] renderconf::<case id>: not supported by …``."""
    report = yield
    if isinstance(item, CaseItem) and report.skipped and isinstance(report.longrepr, tuple):
        report.longrepr = (f"renderconf::{item.case.id}", None,  # type: ignore[assignment]
                           report.longrepr[2])
    return report


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Close the target and the diagnosis pool; write the report: this process's folder
    in a serial session, the workers' folders merged into one in xdist's controller (a
    worker leaves that to the controller)."""
    config = session.config
    target = config.stash.get(_KEY_TARGET, None)
    if target is not None:
        target.close()
    pool = config.stash.get(_KEY_POOL, None)
    if pool is not None:
        pool.close()
    workers = config.stash.get(_KEY_WORKERS, None)
    if workers is not None:
        from renderconf.pytest_session import merge_workers

        merge_workers(_report_base(config), workers)
        return
    report = config.stash.get(_KEY_REPORT, None)
    if report is None or not report.used:
        return
    if report.worker is None:
        from renderconf.pytest_session import write_reports

        write_reports(report.out, report.save())
    report.close()
