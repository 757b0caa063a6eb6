"""Runs in a pool (docs/scale.md): ``--jobs N`` as worker processes, ``--cluster local:N``
(a Dask ``LocalCluster``) and ``--cluster ADDRESS`` (a ``dask scheduler`` and ``dask
worker`` processes started here). The independent check is the plain run — one process,
one case at a time, as a run always was: a pooled run must give every case × target the
same verdict, failures and arrays, whichever process rendered it. A worker killed mid-run
(SIGKILL) must lose nothing finished and duplicate nothing; the run waits on events (the
journal's lines, a gate file the held target waits for), never on the clock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_runner import _badtargets_importable, load_cases  # the gated target importable

from renderconf.errors import UsageError
from renderconf.running import distribute, runner
from renderconf.running.results import JOURNAL, Run, load_array, load_run

__all__ = ["_badtargets_importable"]  # an autouse fixture, used by being here

distributed = pytest.importorskip("distributed")

TESTS = Path(__file__).resolve().parent
VENV_BIN = Path(sys.executable).parent
CASE_IDS = ["raster.fill_rule.fan", "raster.fill_rule.shared_diagonal",
            "raster.line.axis_aligned"]
TARGETS = ["reference", "moderngl"]
GATED = "gated_targets:Gated"
#: generous: a loaded 2-core machine starts a Dask worker in tens of seconds
START_TIMEOUT_S = 240.0
RUN_TIMEOUT_S = 400.0


def _options(out: Path, targets: list[str] = TARGETS, **kw: Any) -> runner.RunOptions:
    return runner.RunOptions(targets=targets, out=out, argv=["test"], diagnose=False,
                             timeout_s=120.0, **kw)


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path]:
    """The plain run: one process, one case at a time."""
    out = tmp_path_factory.mktemp("plain")
    return runner.run(load_cases(CASE_IDS), _options(out)), out


def _same(a: tuple[Run, Path], b: tuple[Run, Path], targets: list[str] = TARGETS) -> None:
    """Every case × target of ``targets`` has one result in each run, with the same
    verdict, failures and arrays."""
    def keyed(run: Run) -> dict[tuple[str, str], Any]:
        mine = [r for r in run.results if r.target in targets]
        assert len(mine) == len({(r.case_id, r.target) for r in mine}), "a duplicate"
        return {(r.case_id, r.target): r for r in mine}

    ka, kb = keyed(a[0]), keyed(b[0])
    assert sorted(ka) == sorted(kb) == sorted((c, t) for c in CASE_IDS for t in targets)
    for key, ra in ka.items():
        rb = kb[key]
        assert (ra.verdict, ra.failures) == (rb.verdict, rb.failures), key
        assert ra.verdict == "pass", (key, ra.reason)
        assert sorted(ra.arrays) == sorted(rb.arrays), key
        for role in ra.arrays:
            np.testing.assert_array_equal(load_array(a[1] / ra.arrays[role], role),
                                          load_array(b[1] / rb.arrays[role], role),
                                          err_msg=f"{key} {role}")


def _journal_lines(out: Path) -> list[dict[str, Any]]:
    path = out / JOURNAL
    return [json.loads(line) for line in path.read_bytes().splitlines()] \
        if path.exists() else []


# --------------------------------------------------------------------------------------
# Local processes
# --------------------------------------------------------------------------------------

PROCESS_RUN = """
import json, sys
from pathlib import Path
from renderconf.model.library import find_entries
from renderconf.running import runner
by_id = {{e.id: e.case for e in find_entries({ids!r})}}
runner.run([by_id[i] for i in {ids!r}],
           runner.RunOptions(targets={targets!r}, out=Path({out!r}), argv=["test"],
                             diagnose=False, timeout_s=120.0, jobs=2))
print(json.dumps({{m: m in sys.modules for m in ("dask", "distributed")}}))
"""


def test_jobs_2_runs_in_processes_like_one_job_without_importing_dask(
        plain: tuple[Run, Path], tmp_path: Path) -> None:
    out = tmp_path / "jobs2"
    done = subprocess.run([sys.executable, "-c", PROCESS_RUN.format(
                              ids=CASE_IDS, targets=TARGETS, out=str(out))],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"dask": False,
                                                               "distributed": False}
    the_run = load_run(out)
    assert the_run.meta["pool"] == {"cluster": None, "slots": 2}
    _same(plain, (the_run, out))


def _killed_mid_run(out: Path, options: runner.RunOptions, kill: Any) -> Run:
    """Run the gated target on four cases, the last three held: once the first result is
    journalled, ``kill()`` a worker, open the gate, and return the finished run."""
    cases = load_cases([*CASE_IDS, "raster.fill_rule.other_diagonal"])
    gate = out.parent / f"{out.name}.gate"
    options.target_options = {GATED: {"gate": str(gate), "held": [c.id for c in cases[1:]]}}
    box: dict[str, Any] = {}

    def go() -> None:
        try:
            box["run"] = runner.run(cases, options)
        except BaseException as exc:  # the test's to raise
            box["error"] = exc

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    journalled = threading.Event()
    while thread.is_alive() and not journalled.wait(0.05):
        if len(_journal_lines(out)) >= 2:  # the header and the first result
            journalled.set()
    assert journalled.is_set(), box.get("error")
    assert len(_journal_lines(out)) == 2  # the held cases cannot have finished
    kill()
    gate.touch()
    thread.join(RUN_TIMEOUT_S)
    assert not thread.is_alive() and "error" not in box, box.get("error")
    lines = _journal_lines(out)[1:]
    assert sorted(r["case_id"] for r in lines) == sorted(c.id for c in cases)  # once each
    the_run = box["run"]
    assert [r.verdict for r in the_run.results] == ["pass"] * len(cases), \
        [r.reason for r in the_run.results]
    return the_run


def test_a_local_worker_process_killed_mid_run_loses_and_repeats_nothing(
        tmp_path: Path) -> None:
    import multiprocessing as mp

    def kill() -> None:
        pool_processes = mp.active_children()  # the pool's; a target's are theirs
        assert pool_processes
        os.kill(pool_processes[0].pid, signal.SIGKILL)

    _killed_mid_run(tmp_path / "run", _options(tmp_path / "run", [GATED], jobs=2), kill)


INTERRUPTED_RUN = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # whatever the shell left
from pathlib import Path
from renderconf.model.library import find_entries
from renderconf.running import runner
by_id = {{e.id: e.case for e in find_entries({ids!r})}}
try:
    runner.run([by_id[i] for i in {ids!r}],
               runner.RunOptions(targets=[{gated!r}], out=Path({out!r}), argv=["test"],
                                 diagnose=False, jobs=2, target_options={options!r}))
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_a_ctrl_c_stops_the_worker_processes_and_keeps_what_was_done(tmp_path: Path
                                                                     ) -> None:
    out, gate = tmp_path / "run", tmp_path / "gate"  # the gate is never opened
    # held longer than the run may take to stop: a run that waits for them fails
    options = {GATED: {"gate": str(gate), "held": CASE_IDS[1:], "timeout_s": 3600.0}}
    proc = subprocess.Popen([sys.executable, "-c", INTERRUPTED_RUN.format(
        ids=CASE_IDS, gated=GATED, out=str(out), options=options)],
        env={**os.environ, "PYTHONPATH": str(TESTS)}, start_new_session=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while len(_journal_lines(out)) < 2 and proc.poll() is None:
            threading.Event().wait(0.05)  # for the first result's line
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    the_run = load_run(out)
    assert the_run.meta["interrupted"] is True
    assert [(r.case_id, r.verdict) for r in the_run.results] == [(CASE_IDS[0], "pass")]


# --------------------------------------------------------------------------------------
# Dask
# --------------------------------------------------------------------------------------

def test_a_local_cluster_run_equals_the_plain_run(plain: tuple[Run, Path],
                                                  tmp_path: Path) -> None:
    out = tmp_path / "local"
    the_run = runner.run(load_cases(CASE_IDS), _options(out, cluster="local:2"))
    assert the_run.meta["pool"] == {"cluster": "local:2", "slots": 2}
    _same(plain, (the_run, out))


def _start_cluster(folder: Path, workers: list[list[str]], daemon: bool = False
                   ) -> tuple[str, list[subprocess.Popen[bytes]]]:
    """A ``dask scheduler`` and one ``dask worker`` per entry of ``workers`` (its extra
    arguments), as processes of their own; the scheduler's address once all have
    joined."""
    folder.mkdir(parents=True, exist_ok=True)
    file = folder / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), *sys.path]),
           "DASK_DISTRIBUTED__WORKER__DAEMON": str(daemon)}
    log = open(folder / "cluster.log", "wb")  # noqa: SIM115 (closed with the processes)
    procs = [subprocess.Popen([str(VENV_BIN / "dask"), "scheduler", "--scheduler-file",
                               str(file), "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard"], stdout=log, stderr=log, env=env)]
    for extra in workers:
        procs.append(subprocess.Popen([str(VENV_BIN / "dask"), "worker", "--scheduler-file",
                                       str(file), "--nthreads", "1", "--no-dashboard",
                                       *extra], stdout=log, stderr=log, env=env))
    with distributed.Client(scheduler_file=str(file), timeout=START_TIMEOUT_S) as client:
        client.wait_for_workers(len(workers), timeout=START_TIMEOUT_S)
        return client.scheduler.address, procs


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in reversed(procs):
        proc.kill()
        proc.wait(60)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A scheduler and two workers: one offering the GL and sandbox resources, one none
    (it runs the reference and Python adapters only); neither offers Mitsuba."""
    address, procs = _start_cluster(tmp_path_factory.mktemp("cluster"),
                                    [["--resources", "gl=1,sandbox=1"], []])
    yield address
    _stop(procs)


def test_a_run_on_a_scheduler_and_its_workers_equals_the_plain_run(
        plain: tuple[Run, Path], cluster: str, tmp_path: Path) -> None:
    out = tmp_path / "remote"
    the_run = runner.run(load_cases(CASE_IDS),
                         _options(out, [*TARGETS, "mitsuba"], cluster=cluster))
    _same(plain, (the_run, out))  # the arrays came back and were saved here
    mitsuba = [r for r in the_run.results if r.target == "mitsuba"]
    assert len(mitsuba) == len(CASE_IDS)
    for result in mitsuba:  # no worker has it: an error at once, never a hang
        assert result.verdict == "error"
        assert result.reason.startswith("no worker of the cluster offers resource "
                                        "'mitsuba': start workers with --resources")


def test_a_dask_worker_killed_mid_run_loses_and_repeats_nothing(cluster: str,
                                                                tmp_path: Path) -> None:
    with distributed.Client(cluster, timeout=START_TIMEOUT_S) as client:
        pids = client.run(os.getpid)

    def kill() -> None:  # the nanny starts it again; the scheduler reruns its task
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)

    _killed_mid_run(tmp_path / "run", _options(tmp_path / "run", [GATED], cluster=cluster),
                    kill)


def test_daemonic_workers_are_refused_with_the_setting_that_fixes_it(
        tmp_path: Path) -> None:
    address, procs = _start_cluster(tmp_path / "daemonic", [[]], daemon=True)
    try:
        with pytest.raises(UsageError, match="DASK_DISTRIBUTED__WORKER__DAEMON=False"):
            runner.run(load_cases(CASE_IDS[:1]),
                       _options(tmp_path / "out", ["reference"], cluster=address))
    finally:
        _stop(procs)


# --------------------------------------------------------------------------------------
# A pool that lingers (the run's, while its targets close and the run is diagnosed)
# --------------------------------------------------------------------------------------

def _waits(started: Any, go: Any) -> bool:
    """In a pool process: say it has started, then block until ``go`` is set."""
    started.set()
    return bool(go.wait(timeout=RUN_TIMEOUT_S))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_pool_told_to_end_without_waiting_ends_when_shut_down_again() -> None:
    """``shutdown(wait=False)`` returns while a task still runs (it waits on an event only
    the test sets); the task still finishes, and the next ``shutdown()`` returns only once
    the process has ended."""
    import multiprocessing as mp

    pool = distribute.ProcessPool(1)
    with mp.get_context("spawn").Manager() as manager:
        started, go = manager.Event(), manager.Event()
        pid = pool.submit(os.getpid).result(timeout=START_TIMEOUT_S)
        running = pool.submit(_waits, started, go)
        assert started.wait(timeout=START_TIMEOUT_S)  # running: a shutdown cancels it not
        pool.shutdown(wait=False)
        assert not running.done() and _alive(pid)
        go.set()
        pool.shutdown()
        assert not _alive(pid)
        # its answer comes through the pool's own thread, which may run a moment later
        assert running.result(timeout=RUN_TIMEOUT_S) is True


def test_a_run_returns_once_its_pool_processes_have_ended(tmp_path: Path) -> None:
    """The run's pool lingers while the run is diagnosed (docs/design.md, "Running"), and
    the run returns only after its processes have ended."""
    import multiprocessing as mp

    before = {p.pid for p in mp.active_children()}
    options = replace(_options(tmp_path / "out", ["reference"], jobs=2), diagnose=True)
    runner.run(load_cases(CASE_IDS[:1]), options)
    assert {p.pid for p in mp.active_children()} <= before


# --------------------------------------------------------------------------------------
# Bad --cluster values
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["nonsense", "local:0", "local:two", "tcp://host"])
def test_a_malformed_cluster_is_a_usage_error(value: str, tmp_path: Path) -> None:
    done = subprocess.run([str(VENV_BIN / "renderconf"), "run", CASE_IDS[0], "--targets",
                           "reference", "-o", str(tmp_path / "out"), "--cluster", value],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert done.returncode == 2, done.stderr
    assert "--cluster" in done.stderr and "Traceback" not in done.stderr


def test_an_unreachable_scheduler_is_a_usage_error_after_a_bounded_wait(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(distribute, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(UsageError, match=r"--cluster: no Dask scheduler answered at "
                                         rf"tcp://127\.0\.0\.1:{port} within 2 s"):
        runner.run(load_cases(CASE_IDS[:1]), _options(tmp_path / "out", ["reference"],
                                                      cluster=f"tcp://127.0.0.1:{port}"))


def test_resources_say_what_each_kind_of_target_needs() -> None:
    from renderconf import adapters

    assert distribute.resources_for("moderngl") == {"gl": 1.0}
    assert distribute.resources_for("mitsuba-path") == {"mitsuba": 1.0}
    assert distribute.resources_for("external:./r {job}") == {"sandbox": 1.0}
    assert distribute.resources_for("minirast", {"command": "./r"}) == {"sandbox": 1.0}
    assert distribute.resources_for("reference") == {}
    assert set(adapters.RESOURCES) <= set(adapters.TARGETS)
    assert {r for rs in adapters.RESOURCES.values() for r in rs} | {
        adapters.EXTERNAL_RESOURCE} == set(distribute.ALL_RESOURCES)


def _square(x: int) -> int:
    return x * x


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)  # the worker process dies, as under the OOM killer


def test_a_task_that_kills_its_worker_uses_up_only_its_own_tries() -> None:
    """A task that kills its worker process every time breaks Python's process pool
    LOCAL_RETRIES + 1 times. Only it ends as WorkerLost: the tasks waiting behind it (one
    slot: they wait while it runs) are not handed to a pool that will break, so they lose
    no try and all finish."""
    pool = distribute.ProcessPool(1)
    try:
        doomed = pool.submit(_die)
        others = [pool.submit(_square, x) for x in range(4)]
        with pytest.raises(distribute.WorkerLost):
            doomed.result(timeout=RUN_TIMEOUT_S)
        assert [f.result(timeout=RUN_TIMEOUT_S) for f in others] == [x * x for x in range(4)]
    finally:
        pool.shutdown(kill=True)


def test_a_free_slot_takes_its_own_then_an_unclaimed_then_the_oldest_task() -> None:
    """distribute.choose, the local pool's placement: (free slot, waiting task)."""
    choose = distribute.choose
    assert choose([{"A"}], {"A", "B"}, ["B", "A"]) == (0, 1)  # its own, though younger
    assert choose([{"B"}, {"A"}], {"A", "B"}, ["A"]) == (1, 0)  # the slot that ran it
    # an affinity no slot ran goes to the free slot that ran the fewest
    assert choose([{"A"}, set()], {"A", "C"}, ["C", "B"]) == (1, 1)
    # nothing of its own or unclaimed: the oldest task, rather than idle
    assert choose([{"B"}], {"A", "B"}, ["A", "A"]) == (0, 0)
    assert choose([set()], set(), [None, None]) == (0, 0)  # no affinity: first come
    # ... the oldest whose affinity is worth taking over; none: the slot stays free
    assert choose([{"B"}], {"A", "B", "C"}, ["A", "C", "A"], lambda a: a == "C") == (0, 1)
    assert choose([{"B"}], {"A", "B"}, ["A", "A"], lambda a: False) is None
    # its own work and unclaimed work are taken whatever the costs say
    assert choose([{"A"}], {"A"}, ["A"], lambda a: False) == (0, 0)
    assert choose([set()], {"A"}, ["A", "B"], lambda a: False) == (0, 1)


def test_a_slot_takes_over_work_when_what_it_saves_exceeds_its_start() -> None:
    """_Cost.worth_taking_over, by hand: warm tasks of 0.5 s, cold ones of 4.5 s (a start
    of s = 4 s). With k slots on R seconds of work left, one more ends it at (R + s)/(k+1)
    instead of R/k: sooner exactly when R > k·s."""
    cost = distribute._Cost()
    assert cost.worth_taking_over(1, 1)  # nothing known of a start: rather than idle
    cost.add(4.5, warm=False)
    assert not cost.worth_taking_over(100, 1)  # a start known, a task's size not yet
    cost.add(0.5, warm=True)
    cost.add(0.4, warm=True)
    cost.add(0.6, warm=True)  # mean 0.5: s = 4.5 − 0.5 = 4
    assert not cost.worth_taking_over(8, 1)  # R = 4 = 1·s: (4 + 4)/2 = 4, no sooner
    assert cost.worth_taking_over(9, 1)  # R = 4.5 > 4: (4.5 + 4)/2 = 4.25 < 4.5
    assert not cost.worth_taking_over(16, 2)  # two slots on it: R = 8 = 2·s
    assert cost.worth_taking_over(17, 2)  # R = 8.5 > 8
    cost.later = 10  # work the caller holds back counts as well
    assert cost.worth_taking_over(0, 1)  # R = 5 > 4
    assert not cost.worth_taking_over(0, 2)  # R = 5 ≤ 8


def _pid() -> int:
    return os.getpid()


def test_a_group_left_smaller_by_an_unavailable_target_runs_where_it_was_started(
        tmp_path: Path) -> None:
    """The reference, an unavailable target and moderngl are one group (the GL one, which
    the free targets join), probed in one pool process; the unavailable one is dropped, and
    the group left runs where it was started: each target's worker starts once (a log file
    a start). Its shards, a group of other targets, were once a new affinity: the other
    process took the first of them and started the group again, then the first took one
    too (nothing known of that group's start yet), and every target started twice."""
    out = tmp_path / "run"
    targets = ["reference", "badtargets:Unavailable", "moderngl"]
    the_run = runner.run(load_cases(CASE_IDS), _options(out, targets, jobs=2,
                                                        only_available=True))
    assert {r.target for r in the_run.results} == {"reference", "moderngl"}
    assert all(r.verdict == "pass" for r in the_run.results), \
        [(r.case_id, r.target, r.reason) for r in the_run.results if r.verdict != "pass"]
    starts = sorted(log.name.split("-")[0] for log in (out / "logs").glob("*.log"))
    # the unavailable target is started once too (its probe says it is not available)
    assert starts == ["badtargets_Unavailable", "moderngl", "reference"], starts


def test_tasks_of_one_affinity_run_in_the_process_that_ran_it_before() -> None:
    """Two slots, tasks of affinity A and B sent a pair at a time in either order (each
    pair done before the next): every A runs in one process and every B in the other, so
    a process keeps what its own tasks started (a run's shards: their group's targets)."""
    pool = distribute.ProcessPool(2)
    try:
        pids: dict[str, set[int]] = {"A": set(), "B": set()}
        for order in ("BA", "AB", "AB", "BA", "AB"):  # first come would mix them
            pair = {a: pool.submit(_pid, affinity=a) for a in order}
            for a, f in pair.items():
                pids[a].add(f.result(timeout=RUN_TIMEOUT_S))
        assert len(pids["A"]) == 1 and len(pids["B"]) == 1 and pids["A"] != pids["B"], pids
    finally:
        pool.shutdown()


def test_a_shard_holds_the_targets_of_one_kind_of_worker(tmp_path: Path) -> None:
    """Targets are grouped by the worker resources they need; on this machine's pool the
    ones that need none join the GL group (they judge against the same reference frames,
    made once there), on a remote cluster they are a group of their own (any worker)."""
    targets = ["reference", "mitsuba", "moderngl", "pyrender", "mitsuba-path"]
    groups = {None: [("reference", "moderngl", "pyrender"), ("mitsuba", "mitsuba-path")],
              "local:2": [("reference", "moderngl", "pyrender"), ("mitsuba", "mitsuba-path")],
              "tcp://scheduler:8786": [("reference",), ("mitsuba", "mitsuba-path"),
                                       ("moderngl", "pyrender")]}
    for cluster, expected in groups.items():
        options = runner.RunOptions(targets=targets, out=tmp_path, jobs=2, cluster=cluster)
        assert runner.target_groups(options) == expected, cluster
    alone = runner.RunOptions(targets=["reference"], out=tmp_path, jobs=2)
    assert runner.target_groups(alone) == [("reference",)]
    no_gl = runner.RunOptions(targets=["mitsuba", "reference"], out=tmp_path, jobs=2)
    assert runner.target_groups(no_gl) == [("reference", "mitsuba")]
