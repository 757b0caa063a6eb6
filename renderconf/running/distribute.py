"""Where a run's tasks run (docs/scale.md): worker processes on this machine, or a Dask
cluster — a ``LocalCluster`` started for the run, or an existing scheduler's workers.

:func:`open_pool` gives a :class:`Pool` whatever the kind; a task is a function and its
arguments (all picklable: a worker may be another machine), and what it needs of a worker
are its **resources** (:func:`resources_for`): ``gl`` for the OpenGL targets, ``mitsuba``
for Mitsuba's, ``sandbox`` for external programs. Dask sends a task only to a worker that
declares them (``dask worker --resources "gl=1,sandbox=1"``); local processes have all.

Dask is imported only when a cluster is asked for: a run without ``--cluster`` never loads
it. A target's worker process is a child of the task's process, so a Dask worker must not
be a daemonic process (docs/scale.md, "Workers"): a ``LocalCluster`` is started with
``distributed.worker.daemon`` off, and an existing cluster's workers are checked.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import functools
import multiprocessing as mp
import re
import threading
import time
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from renderconf.errors import UsageError
from renderconf.running import dask_pool
from renderconf.running.dask_pool import (  # re-exported: the API of pools
    ALL_RESOURCES,
    CLUSTER_OPTION,
    DAEMON_MESSAGE,
    DAEMON_SETTING,
    NoWorker,
)
from renderconf.running.processes import (
    leave_sigint_to_parent,
    sigint_blocked,
    spawn_context,
)

T = TypeVar("T")

__all__ = ["ALL_RESOURCES", "CLUSTER_OPTION", "CONNECT_TIMEOUT_S", "DAEMON_MESSAGE",
           "DAEMON_SETTING", "NoWorker", "Pool", "WorkerLost", "can_start_processes",
           "open_pool", "resources_for"]

#: Seconds to wait for an existing scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 10.0
#: How many times a task whose local worker process died is run again (the pool is
#: started anew each time); the task then fails with :class:`WorkerLost`.
LOCAL_RETRIES = 2
#: What a scheduler address looks like (Dask's ``PROTOCOL://HOST:PORT``).
ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx)://[^\s/]+:\d{1,5}$")
LOCAL = re.compile(r"^local:(\d+)$")


class WorkerLost(RuntimeError):
    """A task's worker process died (a crash, the OOM killer, a kill) more times than it
    is retried."""


class Pool(Protocol):
    """Tasks run elsewhere, ``slots`` at once."""

    slots: int  # how many tasks run at once

    def submit(self, fn: Callable[..., T], /, *args: Any,
               resources: Mapping[str, float] | None = None,
               affinity: Hashable = None, later: int = 0) -> cf.Future[T]:
        """Run ``fn(*args)`` on a worker that offers ``resources`` (where it can, one that
        ran tasks of the same ``affinity``); its future. ``later``: how many more tasks of
        that affinity the caller holds back, to submit after this one (a hint of the work
        still to come, which a pool may weigh when it places tasks)."""
        ...

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        """No more tasks: let the workers end (``kill``: stop them now), waiting for them
        unless ``wait`` is False; again, after one that did not wait: wait for them."""
        ...


def resources_for(target: str, options: Mapping[str, Any] | None = None
                  ) -> dict[str, float]:
    """The worker resources ``target`` needs, one unit of each: the built-in targets'
    from :data:`renderconf.adapters.RESOURCES`; an external program (``external:...``, or
    ``options`` holding a ``command``: a renderer file's table) the sandbox; anything else
    (the reference, a ``module:Factory`` adapter) none."""
    from renderconf import adapters

    if target in adapters.TARGETS:
        return dict.fromkeys(adapters.RESOURCES.get(target, ()), 1.0)
    if target.startswith(adapters.EXTERNAL_PREFIX) or "command" in (options or {}):
        return {adapters.EXTERNAL_RESOURCE: 1.0}
    return {}


def can_start_processes() -> None:
    """Raise RuntimeError (:data:`DAEMON_MESSAGE`) when this process is daemonic and so
    cannot start the targets' worker processes; a task calls it first."""
    if mp.current_process().daemon:
        raise RuntimeError(DAEMON_MESSAGE)


@contextlib.contextmanager
def open_pool(jobs: int, cluster: str | None = None, *, linger: bool = False
              ) -> Iterator[Pool]:
    """A pool for the ``with`` block, shut down after it. With ``linger``, local worker
    processes are told to end when the block ends but not waited for — they close their
    targets (a browser, a GPU device) while the caller goes on — and the caller's own
    ``pool.shutdown()`` waits for them later.

    ``cluster`` None: ``jobs`` local worker processes (the spawn context; ``jobs == 1``
    runs tasks in one thread of this process, as a run always did); ``"local:N"``: a Dask
    ``LocalCluster`` of N worker processes, one thread each, declaring every resource
    (:data:`ALL_RESOURCES`); anything else: the address of a running Dask scheduler
    (``tcp://host:port``), whose workers must not be daemonic. A malformed value or a
    scheduler that does not answer within :data:`CONNECT_TIMEOUT_S` raises
    :class:`~renderconf.errors.UsageError` naming :data:`CLUSTER_OPTION`."""
    if cluster is None:
        pool: ThreadPool | ProcessPool = ThreadPool() if jobs <= 1 else ProcessPool(jobs)
        try:
            yield pool
        except BaseException:
            pool.shutdown(kill=True)
            raise
        pool.shutdown(wait=not linger)
        return
    local = LOCAL.match(cluster.strip())
    if local is None and not ADDRESS.match(cluster.strip()):
        raise UsageError(f"{CLUSTER_OPTION}: expected local:N (N worker processes here) or "
                         f"the address of a Dask scheduler such as tcp://host:8786, got "
                         f"{cluster!r}")
    if local is not None:
        with dask_pool.local_cluster(int(local.group(1))) as pool_:
            yield pool_
    else:
        with dask_pool.connect(cluster.strip(), CONNECT_TIMEOUT_S) as pool_:
            yield pool_


class ThreadPool:
    """One task at a time in a thread of this process (``jobs == 1``)."""

    slots = 1

    def __init__(self) -> None:
        self._executor = cf.ThreadPoolExecutor(1, thread_name_prefix="renderconf-task")

    def submit(self, fn: Callable[..., T], /, *args: Any,
               resources: Mapping[str, float] | None = None,
               affinity: Hashable = None, later: int = 0) -> cf.Future[T]:
        return self._executor.submit(fn, *args)

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        self._executor.shutdown(wait=wait and not kill, cancel_futures=True)


@dataclass
class _Task:
    """A task waiting for a slot: its outcome, what to run, its affinity, its tries; once
    handed to a slot, when, and whether that slot had run its affinity before."""

    outcome: cf.Future[Any]
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    affinity: Hashable
    tries: int = 0
    began: float = 0.0
    warm: bool = False


@dataclass
class _Cost:
    """What the tasks of one affinity took: in slots that had run it before (``warm``) and
    in slots that had not (``cold``: the task and starting what it needs), summed with
    their counts; and how many more the caller holds back (:meth:`ProcessPool.submit`'s
    ``later``)."""

    warm_s: float = 0.0
    warm_n: int = 0
    cold_s: float = 0.0
    cold_n: int = 0
    later: int = 0

    def add(self, seconds: float, warm: bool) -> None:
        if warm:
            self.warm_s, self.warm_n = self.warm_s + seconds, self.warm_n + 1
        else:
            self.cold_s, self.cold_n = self.cold_s + seconds, self.cold_n + 1

    def worth_taking_over(self, waiting: int, owners: int) -> bool:
        """Whether one more slot should start on this affinity's remaining work.

        With ``k`` slots on it, remaining work ``R`` (the waiting tasks and those held
        back, times the mean warm task) and the cost ``s`` of starting it in a new slot
        (the mean cold task less the mean warm one), the work ends at ``R / k`` as it is
        and at ``(R + s) / (k + 1)`` with one more slot: sooner exactly when ``R > k·s``.
        (A run's first task of a group starts its targets and renders nothing: taken as
        a cold task, it makes ``s`` one warm task short, which matters only where a task
        costs about as much as a start, and then errs towards taking over.)
        With nothing known of a start yet, yes (a free slot rather than an idle one);
        with a start known but no warm task yet, not before one tells what a task takes
        (a slot free while the first tasks are being handed out does not start a group
        of targets for work whose size it cannot tell)."""
        if not self.cold_n:
            return True
        if not self.warm_n:
            return False
        mean = self.warm_s / self.warm_n
        start = max(0.0, self.cold_s / self.cold_n - mean)
        return (waiting + self.later) * mean > owners * start


@dataclass
class _Slot:
    """One worker process (an executor of one), whether it runs a task now, and the
    affinities of the tasks it ran: the state its process keeps (started targets)."""

    executor: cf.ProcessPoolExecutor
    busy: bool = False
    ran: set[Hashable] = field(default_factory=set)


def choose(free: Sequence[set[Hashable]], claimed: set[Hashable],
           waiting: Sequence[Hashable],
           worth: Callable[[Hashable], bool] = lambda affinity: True
           ) -> tuple[int, int] | None:
    """Which free slot runs which waiting task: (index in ``free``, index in ``waiting``),
    or None: no free slot should take any of them now.

    ``free`` holds, for each free slot, the affinities it ran; ``claimed`` those some slot
    ran; ``waiting`` the waiting tasks' affinities, oldest first. In order of preference:
    a task a free slot ran the like of (its process holds what the task needs); a task of
    an affinity no slot has run yet, claimed by the free slot that ran the fewest; and
    else the oldest task whose affinity is ``worth`` taking over (a free slot takes over
    another's work rather than stand idle, where what it must start first does not cost
    more than it saves: :meth:`_Cost.worth_taking_over`)."""
    for i, ran in enumerate(free):
        for j, affinity in enumerate(waiting):
            if affinity in ran:
                return i, j
    least = min(range(len(free)), key=lambda i: len(free[i]))
    for j, affinity in enumerate(waiting):
        if affinity not in claimed:
            return least, j
    verdicts: dict[Hashable, bool] = {}
    for j, affinity in enumerate(waiting):
        if affinity not in verdicts:
            verdicts[affinity] = worth(affinity)
        if verdicts[affinity]:
            return least, j
    return None


class ProcessPool:
    """``jobs`` worker processes of this machine (spawned, SIGINT left to this process),
    which offer every resource, a task each at a time; the other tasks wait here.

    A task's **affinity** (any hashable: a run's shards give their group of targets)
    sends it, where it can, to the process that ran tasks of the same affinity before and
    so keeps what they started (:func:`choose`): each process starts only the targets of
    the groups it takes. A free slot takes over another's affinity only where that is
    worth what the slot must start first (:meth:`_Cost.worth_taking_over`, from what the
    affinity's tasks took, cold and warm, and the work still to come): at the end of a
    run, a slot would otherwise start a whole group of targets for its last few cases.

    A worker process that dies breaks only the task it ran: the process is started anew
    and the task runs again, up to :data:`LOCAL_RETRIES` times; finished tasks are never
    run again, and a task that kills its worker cannot use up the tries of others."""

    def __init__(self, jobs: int) -> None:
        self.slots = jobs
        self._lock = threading.Lock()
        self._slots = [_Slot(self._new()) for _ in range(jobs)]
        self._closed = False
        self._waiting: collections.deque[_Task] = collections.deque()
        self._costs: collections.defaultdict[Hashable, _Cost] = \
            collections.defaultdict(_Cost)
        #: after a shutdown that did not wait: each executor's manager thread and
        #: processes, which the executor forgets once told to shut down
        self._ending: list[tuple[threading.Thread | None, list[Any]]] = []

    @staticmethod
    def _new() -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(1, mp_context=spawn_context(),
                                      initializer=leave_sigint_to_parent)

    def submit(self, fn: Callable[..., T], /, *args: Any,
               resources: Mapping[str, float] | None = None,
               affinity: Hashable = None, later: int = 0) -> cf.Future[T]:
        outer: cf.Future[T] = cf.Future()
        with self._lock:
            self._waiting.append(_Task(outer, fn, args, affinity))
            self._costs[affinity].later = later
        self._pump()
        return outer

    def _pump(self) -> None:
        """Hand waiting tasks to free slots (:func:`choose`)."""
        while True:
            with self._lock:
                free = [s for s in self._slots if not s.busy]
                if self._closed or not self._waiting or not free:
                    return
                claimed = set().union(*(s.ran for s in self._slots))
                waiting = [t.affinity for t in self._waiting]
                placed = choose([s.ran for s in free], claimed, waiting,
                                functools.partial(self._worth, collections.Counter(waiting)))
                if placed is None:
                    return  # the slots that own the waiting tasks take them as they free
                slot, task = free[placed[0]], self._waiting[placed[1]]
                del self._waiting[placed[1]]
                slot.busy = True
                task.began, task.warm = time.monotonic(), task.affinity in slot.ran
                slot.ran.add(task.affinity)
            self._attempt(slot, task)

    def _worth(self, waiting: collections.Counter[Hashable], affinity: Hashable) -> bool:
        """Whether a free slot should take over ``affinity``'s work, of which ``waiting``
        tasks wait here (the lock held)."""
        owners = sum(affinity in s.ran for s in self._slots)
        return self._costs[affinity].worth_taking_over(waiting[affinity], owners)

    def _attempt(self, slot: _Slot, task: _Task) -> None:
        """Submit the task to the slot's process; its outcome into ``task.outcome``."""
        with self._lock:
            executor = slot.executor
            if self._closed:
                slot.busy = False
                task.outcome.set_exception(cf.CancelledError("the pool was shut down"))
                return
            try:
                with sigint_blocked():  # a process it spawns ignores a Ctrl-C meant for us
                    inner = executor.submit(task.fn, *task.args)
            except cf.process.BrokenProcessPool as exc:  # broken before it was renewed
                inner = cf.Future()
                inner.set_exception(exc)
        inner.add_done_callback(lambda f: self._done(slot, executor, task, f))

    def _done(self, slot: _Slot, executor: cf.ProcessPoolExecutor, task: _Task,
              f: cf.Future[Any]) -> None:
        """The slot's task came back: its outcome set, or the task queued again first in
        line where its process died and it has tries left (the process renewed)."""
        exc = None if f.cancelled() else f.exception()
        broken = isinstance(exc, cf.process.BrokenProcessPool) and not self._closed
        if broken:
            self._renew(slot, executor)
        with self._lock:
            slot.busy = False
            retry = broken and task.tries < LOCAL_RETRIES
            if exc is None and not f.cancelled():
                self._costs[task.affinity].add(time.monotonic() - task.began, task.warm)
            if retry:
                task.tries += 1
                self._waiting.appendleft(task)
        outer = task.outcome
        if retry:
            pass  # its outcome comes from the next try
        elif f.cancelled():
            outer.cancel() or outer.set_exception(cf.CancelledError())
        elif broken:
            outer.set_exception(WorkerLost(f"its worker process died while running it "
                                           f"({task.tries + 1} tries; {exc})"))
        elif exc is not None:
            outer.set_exception(exc)
        else:
            outer.set_result(f.result())
        self._pump()

    def _renew(self, slot: _Slot, broken: cf.ProcessPoolExecutor) -> None:
        """A new process for the slot whose process died; it has run nothing yet."""
        with self._lock:
            if slot.executor is broken and not self._closed:
                slot.executor = self._new()
                slot.ran = set()
        broken.shutdown(wait=False)

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        """Let the worker processes end (each closes what it started), or with ``kill``
        (an interrupted run) stop them now: tasks not started are cancelled, running
        ones killed. Without ``wait`` the processes are told to end and not waited for;
        calling it again (with ``wait``) waits for them."""
        with self._lock:
            self._closed = True
            executors = [s.executor for s in self._slots]
            waiting, self._waiting = list(self._waiting), collections.deque()
        for task in waiting:
            task.outcome.cancel() or task.outcome.set_exception(
                cf.CancelledError("the pool was shut down"))
        # what each executor runs, taken first: shutting down forgets it (Python 3.11)
        ending = self._ending + [
            (getattr(e, "_executor_manager_thread", None),
             list((getattr(e, "_processes", None) or {}).values())) for e in executors]
        if kill:
            for _, procs in ending:
                for proc in procs:
                    with contextlib.suppress(OSError, ValueError, AttributeError):
                        proc.kill()
        for executor in executors:
            executor.shutdown(wait=wait, cancel_futures=True)
        self._ending = [] if wait else ending
        if wait:
            for thread, _ in ending:
                if thread is not None and thread is not threading.current_thread():
                    thread.join()
