"""Running cases on targets: render, compare, judge, record — one case × target at a time.

Each target renders in a **worker process** of its own, started once and kept for the
whole run (a GL context or a browser page is expensive), so that a crash or a hang in one
case becomes an ``error`` result for that case while the run goes on: a worker that
dies is restarted for the next case, one that exceeds the time limit is killed.

The reference frames a target is judged against are rendered here, once per case for
each precision the targets declare and each tolerance profile the policy needs.
Results are written as each case finishes (``results.json``, atomically, and the arrays
under ``arrays/``), so an interrupted run keeps what it did.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import multiprocessing as mp
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from renderconf import __version__
from renderconf.capabilities import Capabilities
from renderconf.case import Case
from renderconf.frame import Frame, ReferenceFrame
from renderconf.results import Check, Result, Run

#: Profiles the reference is rendered with for judging (the policy reads them all).
PROFILES = ("strict", "weak")
DEFAULT_TIMEOUT_S = 120.0
#: How long a target may take to start (a GL context, LLVM, a browser), whatever the
#: per-case limit is.
STARTUP_TIMEOUT_S = 300.0
#: What a run writes into its folder; a new run removes these first, so a reused folder
#: never mixes two runs' pages and arrays.
RUN_OUTPUTS = ("results.json", "junit.xml", "index.html", "arrays", "cases", "logs")


# --------------------------------------------------------------------------------------
# The worker process
# --------------------------------------------------------------------------------------

def _worker_main(target: str, options: dict[str, Any], conn: Connection, log_path: str,
                 scratch: str) -> None:
    """Serve render requests for one target until told to stop. Everything the process
    prints, native libraries included, goes to ``log_path``; its temporary files go to
    ``scratch``, which the parent removes even when it has to kill the worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the parent's to handle
    os.environ["TMPDIR"] = scratch
    tempfile.tempdir = None
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    from renderconf import adapters

    try:
        adapter = adapters.create(target, options)
        ok, why = adapter.available()
        conn.send(("hello", ok, why, adapter.capabilities, _safe_info(adapter) if ok else {}))
        if not ok:
            return
    except Exception as exc:  # reported to the parent as the target's state
        conn.send(("hello", False, f"{type(exc).__name__}: {exc}", None, {}))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg[0] == "stop":
            break
        case: Case = msg[1]
        t0 = time.perf_counter()
        try:
            frame = adapter.render(case)
            conn.send(("ok", frame, time.perf_counter() - t0))
        except adapters.NotSupported as exc:
            conn.send(("not-supported", str(exc), time.perf_counter() - t0))
        except adapters.RenderError as exc:  # the renderer's failure, with its own log
            conn.send(("error", str(exc), exc.log))
        except Exception as exc:  # one case's failure is that case's error
            conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
    adapter.close()


def _safe_info(adapter: Any) -> dict[str, str]:
    try:
        return {str(k): str(v) for k, v in adapter.info().items()}
    except Exception as exc:
        return {"info_error": f"{type(exc).__name__}: {exc}"}


@dataclass
class Outcome:
    """What a target did with one case."""

    status: str  # ok | not-supported | error
    frame: Frame | None = None
    message: str = ""
    log: str = ""
    seconds: float = 0.0


class TargetProcess:
    """One target's worker process: started lazily, restarted after a crash or a hang."""

    def __init__(self, target: str, timeout_s: float = DEFAULT_TIMEOUT_S,
                 log_dir: Path | None = None, options: dict[str, Any] | None = None) -> None:
        self.target = target
        self.options = dict(options or {})
        self.timeout_s = timeout_s
        self._own_logs = log_dir is None  # a folder of its own, removed on close
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="renderconf-worker-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._scratch: str | None = None
        self.available = False
        self.why = ""
        self.capabilities: Capabilities | None = None
        self.info: dict[str, str] = {}
        self._proc: Any = None
        self._conn: Connection | None = None
        self._log: Path | None = None
        self._starts = 0

    def start(self) -> None:
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._starts += 1
        self._log = self.log_dir / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', self.target)}-" \
                                   f"{os.getpid()}-{id(self)}-{self._starts}.log"
        self._log.write_text("")
        self._scratch = tempfile.mkdtemp(prefix="renderconf-scratch-")
        self._proc = ctx.Process(target=_worker_main, args=(self.target, self.options, child,
                                                             str(self._log), self._scratch),
                                 daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        startup = max(self.timeout_s, STARTUP_TIMEOUT_S)
        if not parent.poll(startup):
            self._kill()
            self.available, self.why = False, f"did not start within {startup:g} s"
            return
        try:
            _, ok, why, caps, info = parent.recv()
        except EOFError:
            self.available, self.why = False, "the worker died while starting: " + self._tail()
            self._kill()
            return
        self.available, self.why, self.info = ok, why, info
        if caps is not None:
            self.capabilities = caps
        if not ok:
            self._kill()

    def ensure(self) -> bool:
        """Start the worker if it is not running; False once the target has said it is
        unavailable here (that answer is not asked again)."""
        if self._starts and not self.available:
            return False
        if self._proc is None or not self._proc.is_alive():
            self.start()
        return self.available

    def _tail(self, n: int = 4000) -> str:
        if self._log is None or not self._log.exists():
            return ""
        return self._log.read_text(errors="replace")[-n:]

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)
        self._proc = None
        if self._conn is not None:
            self._conn.close()
        self._conn = None
        if self._scratch is not None:  # what a killed worker could not clean up
            shutil.rmtree(self._scratch, ignore_errors=True)
            self._scratch = None

    def render(self, case: Case) -> Outcome:
        if not self.ensure():
            return Outcome("error", message=f"target {self.target} unavailable: {self.why}")
        assert self._conn is not None
        log_start = len(self._tail(10**9))
        t0 = time.perf_counter()
        try:
            self._conn.send(("render", case))
            if not self._conn.poll(self.timeout_s):
                self._kill()
                return Outcome("error", message=f"timeout: no frame after {self.timeout_s:g} s",
                               seconds=time.perf_counter() - t0)
            msg = self._conn.recv()
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
            code = self._proc.exitcode if self._proc is not None else None
            self._proc.join(5) if self._proc is not None else None
            code = self._proc.exitcode if self._proc is not None else code
            log = self._tail(10**9)[log_start:][-4000:]
            self._kill()
            return Outcome("error", message=f"crash: the target's process died (exit code "
                           f"{code})", log=log, seconds=time.perf_counter() - t0)
        if msg[0] == "ok":
            return Outcome("ok", frame=msg[1], seconds=msg[2])
        if msg[0] == "not-supported":
            return Outcome("not-supported", message=msg[1], seconds=msg[2])
        return Outcome("error", message=msg[1], log=msg[2], seconds=time.perf_counter() - t0)

    def close(self) -> None:
        if self._conn is not None and self._proc is not None and self._proc.is_alive():
            with contextlib.suppress(OSError, BrokenPipeError):
                self._conn.send(("stop",))
            self._proc.join(5)
        self._kill()
        if self._own_logs:
            shutil.rmtree(self.log_dir, ignore_errors=True)


# --------------------------------------------------------------------------------------
# Judging one frame
# --------------------------------------------------------------------------------------

class ReferenceCache:
    """Reference frames per (case, precision, profile), rendered on first use.

    Thread-safe, and shareable between runs (grading many submissions renders each
    reference once): a frame that one thread is rendering is waited for by the others
    asking for it, not rendered twice."""

    def __init__(self) -> None:
        self._frames: dict[tuple[str, int | None, str | None, str], ReferenceFrame] = {}
        self._lock = threading.Lock()
        self._pending: dict[tuple[str, int | None, str | None, str], threading.Lock] = {}

    def get(self, case: Case, caps: Capabilities, profile: str) -> ReferenceFrame:
        from renderconf.reference_impl.pipeline import render
        from renderconf.reference_impl.raster import Precision

        content = hashlib.sha256(case.model_dump_json().encode()).hexdigest()
        key = (case.id + "\0" + content, caps.subpixel_bits, caps.tie_rule, profile)
        with self._lock:
            hit = self._frames.get(key)
            if hit is not None:
                return hit
            pending = self._pending.setdefault(key, threading.Lock())
        with pending:  # one thread renders; the others wait here for its frame
            with self._lock:
                hit = self._frames.get(key)
            if hit is not None:
                return hit
            variant = case.model_copy(update={"tolerance": case.tolerance.model_copy(
                update={"profile": profile})})
            frame = render(variant, target=Precision(caps.subpixel_bits, caps.tie_rule))
            with self._lock:
                self._frames[key] = frame
                self._pending.pop(key, None)
        return frame

    def __len__(self) -> int:
        with self._lock:
            return len(self._frames)


def judge_frame(case: Case, frame: Frame, caps: Capabilities, references: ReferenceCache,
                ) -> tuple[str, str, list[Check], list[str], dict[str, Any],
                           dict[str, np.ndarray], ReferenceFrame]:
    """Compare a target's frame with the reference for every profile and apply the case's
    policy: (verdict, reason, checks, failures, metrics, maps, strict reference)."""
    from renderconf import compare, policy

    if caps.judged_as is not None and caps.judged_as != case.tolerance.profile:
        case = case.model_copy(update={"tolerance": case.tolerance.model_copy(
            update={"profile": caps.judged_as})})
    strict = references.get(case, caps, "strict")
    problem = compare.validate_frame(frame, case)
    if problem is not None:
        return "error", problem, [], [problem], {}, {}, strict
    comparisons = {p: compare.compare(references.get(case, caps, p), frame, case)
                   for p in PROFILES}
    if case.tolerance.profile == "statistical" and frame.samples is not None:
        from renderconf import stochastic

        stats, t_map = stochastic.test(frame.samples, stochastic.expectation(case))
        comparisons["strict"].metrics["statistical"] = stats
        comparisons["strict"].maps["statistical_t"] = t_map
    verdict, checks, failures = policy.judge(case, comparisons)
    failing = [c.name for c in checks if not c.passed and c.policy == "strict"]
    reason = "; ".join(failures[:3]) if failures else ""
    if verdict == "warn" and not reason:
        reason = "within the weak policy only: " + ", ".join(failing)
    return (verdict, reason, checks, failures, comparisons["strict"].metrics,
            comparisons["strict"].maps, strict)


def _case_summary(case: Case) -> dict[str, Any]:
    return {"why": case.case.why.strip(), "checks": list(case.case.checks),
            "requires": sorted(case.case.requires), "tags": list(case.case.tags),
            "width": case.output.width, "height": case.output.height,
            "format": case.output.format, "encoding": case.output.encoding}


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", text)


def save_arrays(run_dir: Path, case: Case, target: str, arrays: dict[str, np.ndarray | None]
                ) -> dict[str, str]:
    """Write the arrays of one case × target as NPY; return role → relative path."""
    folder = Path("arrays") / safe_name(case.id) / safe_name(target)
    (run_dir / folder).mkdir(parents=True, exist_ok=True)
    out = {}
    for role, array in arrays.items():
        if array is None:
            continue
        rel = folder / f"{role}.npy"
        np.save(run_dir / rel, np.asarray(array))
        out[role] = rel.as_posix()
    return out


def evaluate(case: Case, target: TargetProcess, references: ReferenceCache,
             run_dir: Path | None = None) -> Result:
    """Render ``case`` on ``target`` and judge it; never raises for the case's sake."""
    base = dict(case_id=case.id, target=target.target, stage=case.stage,
                title=case.case.title)
    summary = {"case": _case_summary(case)}
    available = target.ensure()
    caps = target.capabilities
    missing = caps.why_not(case) if caps is not None else None
    if not available and not missing:  # what it could not do anyway stays not-supported
        return Result(**base, verdict="error", metrics=summary,
                      reason=f"target {target.target} unavailable: {target.why}")
    assert caps is not None
    if missing:
        return Result(**base, verdict="not-supported", reason=missing, metrics=summary,
                      target_info=target.info)
    outcome = target.render(case)
    seconds = {"target": outcome.seconds}
    if outcome.status != "ok":
        verdict = "not-supported" if outcome.status == "not-supported" else "error"
        return Result(**base, verdict=verdict, reason=outcome.message, log=outcome.log,
                      metrics=summary, seconds=seconds, target_info=target.info)
    assert outcome.frame is not None
    t0 = time.perf_counter()
    try:
        verdict, reason, checks, failures, metrics, maps, ref = judge_frame(
            case, outcome.frame, caps, references)
    except Exception as exc:  # a judging crash is this case's error
        return Result(**base, verdict="error", reason=f"comparison failed: "
                      f"{type(exc).__name__}: {exc}", log=traceback.format_exc(),
                      metrics=summary, seconds=seconds, target_info=target.info)
    seconds["compare"] = time.perf_counter() - t0
    seconds["reference"] = float(ref.meta.get("seconds", 0.0))
    arrays: dict[str, str] = {}
    if run_dir is not None:
        test = outcome.frame
        arrays = save_arrays(run_dir, case, target.target, {
            "reference": ref.color, "target": test.color, "lo": ref.lo, "hi": ref.hi,
            "coverage": ref.coverage, "value_mask": ref.value_mask,
            "reference_depth": ref.depth if test.depth is not None else None,
            "target_depth": test.depth, **maps})
    return Result(**base, verdict=verdict, reason=reason, failures=failures, checks=checks,
                  informative=caps.informative,
                  metrics={**summary, **metrics}, seconds=seconds,
                  target_info={**target.info, **{k: str(v) for k, v in
                                                 outcome.frame.meta.items()}},
                  arrays=arrays)


# --------------------------------------------------------------------------------------
# A whole run
# --------------------------------------------------------------------------------------

def _git_commit(path: Path) -> dict[str, str]:
    try:
        head = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], check=True,
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(path), "status", "--porcelain", "--", "."],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return {"commit": head, "dirty": "yes" if dirty else "no"}
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown (not a git checkout)"}


def run_metadata(targets: dict[str, TargetProcess], argv: list[str]) -> dict[str, Any]:
    import importlib.resources

    cases_dir = Path(str(importlib.resources.files("renderconf.cases")))
    return {
        "renderconf": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": {"host": platform.node(), "system": platform.platform(),
                    "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(argv),
        "cases_git": _git_commit(cases_dir),
        "targets": {name: {"available": t.available, "why": t.why, **t.info}
                    for name, t in targets.items()},
    }


@dataclass
class RunOptions:
    targets: list[str]
    out: Path
    jobs: int = 1
    timeout_s: float = DEFAULT_TIMEOUT_S
    argv: list[str] = field(default_factory=lambda: list(sys.argv))
    #: per target, keyword arguments for its adapter's factory (e.g. ``shaders``)
    target_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: leave out targets that say they are unavailable here, instead of recording errors
    only_available: bool = False
    #: reference frames to judge against, shared with other runs (e.g. grading many
    #: submissions on the same cases); a new cache for this run when None
    references: ReferenceCache | None = None


def clear_outputs(folder: Path, names: Iterable[str]) -> None:
    """Remove what an earlier run wrote into ``folder`` (files or folders by name)."""
    for name in names:
        old = folder / name
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        elif old.exists() or old.is_symlink():
            old.unlink()


def run(cases: Iterable[Case], options: RunOptions,
        progress: Callable[[Result], None] | None = None) -> Run:
    """Every case on every target, ``options.jobs`` at a time; results saved as they come.

    ``progress`` is called with each result. A KeyboardInterrupt stops the run; what was
    done is saved (``run.meta["interrupted"]``) and the exception propagates.
    """
    cases = list(cases)
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    clear_outputs(out, RUN_OUTPUTS)
    jobs = max(1, options.jobs)
    pools = [{t: TargetProcess(t, options.timeout_s, out / "logs",
                               options.target_options.get(t)) for t in options.targets}
             for _ in range(jobs)]
    try:
        for proc in pools[0].values():
            proc.ensure()
    except KeyboardInterrupt:  # before any case: an empty run, not an earlier run's file
        for pool in pools:
            for proc in pool.values():
                proc.close()
        Run({**run_metadata(pools[0], options.argv), "interrupted": True}).save(
            out / "results.json")
        raise
    skipped = {}
    if options.only_available:
        skipped = {t: p.why for t, p in pools[0].items() if not p.available}
        options = replace(options, targets=[t for t in options.targets if t not in skipped])
        for pool in pools:
            for t in skipped:
                pool.pop(t).close()
    the_run = Run(run_metadata(pools[0], options.argv))
    the_run.meta["unavailable_targets"] = skipped
    references = options.references if options.references is not None \
        else ReferenceCache()
    lock = threading.Lock()
    results_path = out / "results.json"
    the_run.save(results_path)
    todo = list(range(len(cases)))
    todo_lock = threading.Lock()
    stop = threading.Event()

    def worker(pool: dict[str, TargetProcess]) -> None:
        while not stop.is_set():
            with todo_lock:
                if not todo:
                    return
                i = todo.pop(0)
            case = cases[i]
            for name in options.targets:
                if stop.is_set():
                    return
                result = evaluate(case, pool[name], references, out)
                if stop.is_set():  # interrupted mid-case: the shutdown's doing, not the target's
                    return
                with lock:
                    the_run.results.append(result)
                    the_run.save(results_path)
                if progress is not None:
                    progress(result)

    threads = [threading.Thread(target=worker, args=(pool,), daemon=True) for pool in pools]
    try:
        for th in threads:
            th.start()
        while any(th.is_alive() for th in threads):
            for th in threads:
                th.join(0.2)
    except KeyboardInterrupt:
        stop.set()
        the_run.meta["interrupted"] = True
        raise
    finally:
        for pool in pools:
            for proc in pool.values():
                proc.close()
        order = {c.id: k for k, c in enumerate(cases)}
        with lock:
            the_run.results.sort(key=lambda r: (order.get(r.case_id, 0),
                                                options.targets.index(r.target)
                                                if r.target in options.targets else 0))
            the_run.meta["finished"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            the_run.save(results_path)
    return the_run
