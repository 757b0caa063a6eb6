"""The Dask side of :func:`renderconf.running.distribute.open_pool` (docs/scale.md): a
``LocalCluster`` started for the run, or a running scheduler's workers. Dask itself is
imported only when a cluster is asked for; it needs the ``cluster`` extra
(``dask[distributed]``).

A task goes only to a worker that declares the resources it needs (Dask's worker
resources); one no worker of the cluster offers fails at once with
:class:`NoWorker`, never waits. A worker lost while it runs
a task is Dask's to handle: the scheduler runs the task again elsewhere (up to
``distributed.scheduler.allowed-failures`` times).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import threading
from collections.abc import Callable, Hashable, Iterator, Mapping
from typing import Any, TypeVar

from renderconf import adapters
from renderconf.errors import UsageError

T = TypeVar("T")

#: The option whose value names the cluster (named in the errors).
CLUSTER_OPTION = "--cluster"
#: The resources a ``local:N`` cluster's workers declare: every kind a target needs
#: (:data:`renderconf.adapters.RESOURCES`, the sandbox of external programs), one each.
ALL_RESOURCES: tuple[str, ...] = (*dict.fromkeys(
    r for needs in adapters.RESOURCES.values() for r in needs), adapters.EXTERNAL_RESOURCE)
#: The environment setting that lets ``dask worker``'s tasks start processes.
DAEMON_SETTING = "DASK_DISTRIBUTED__WORKER__DAEMON=False"
DAEMON_MESSAGE = (
    "this Dask worker runs its tasks in a daemonic process, which cannot start the "
    "targets' worker processes: start the workers with "
    f"{DAEMON_SETTING} dask worker ... (or distributed.worker.daemon: false in the Dask "
    "configuration)")


class NoWorker(RuntimeError):
    """No worker of the cluster offers a resource a task needs."""


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise UsageError(f"{CLUSTER_OPTION} needs Dask distributed: pip install "
                         "'renderconf[cluster]' (or 'dask[distributed]')") from None
    return distributed


def _daemonic() -> bool:
    """Whether the calling (worker) process is daemonic: run on each worker."""
    import multiprocessing as mp

    return bool(mp.current_process().daemon)


class DaskPool:
    """Tasks on a Dask cluster's workers, through ``client``."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self._lock = threading.Lock()
        self._workers = self._worker_info()
        self.slots = max(1, sum(int(w.get("nthreads", 1)) for w in self._workers.values()))

    def _worker_info(self) -> dict[str, dict[str, Any]]:
        """Worker address → its ``scheduler_info`` entry (resources, nthreads)."""
        try:
            info = self.client.scheduler_info(n_workers=-1)
        except TypeError:  # before n_workers: every worker is listed
            info = self.client.scheduler_info()
        return dict(info.get("workers", {}))

    def _offered(self, resources: Mapping[str, float]) -> str | None:
        """The first resource of ``resources`` no worker offers enough of (asking the
        scheduler again before saying so: workers may have joined), or None."""
        for fresh in (False, True):
            if fresh:
                with self._lock:
                    self._workers = self._worker_info()
            missing = [name for name, amount in resources.items()
                       if not any(float(w.get("resources", {}).get(name, 0)) >= amount
                                  for w in self._workers.values())]
            if not missing:
                return None
        return missing[0]

    def submit(self, fn: Callable[..., T], /, *args: Any,
               resources: Mapping[str, float] | None = None,
               affinity: Hashable = None, later: int = 0) -> cf.Future[T]:
        """``fn(*args)`` on a worker offering ``resources``; the ``affinity`` (and the
        work still to come, ``later``) is left to the scheduler (it places a task by its
        inputs and the workers' load)."""
        outer: cf.Future[T] = cf.Future()
        wanted = dict(resources or {})
        missing = self._offered(wanted) if wanted else None
        if missing is not None:
            offer = ",".join(f"{r}=1" for r in sorted({*wanted, missing}))
            outer.set_exception(NoWorker(
                f"no worker of the cluster offers resource {missing!r}: start workers with "
                f"--resources \"{offer}\" (docs/scale.md)"))
            return outer
        inner = self.client.submit(fn, *args, resources=wanted or None, pure=False)

        def done(f: Any) -> None:
            try:  # whatever fetching the outcome raises is the task's outcome, never a hang
                if f.status == "finished":
                    outer.set_result(f.result())
                elif f.status == "cancelled":
                    outer.set_exception(cf.CancelledError(f"task {f.key} was cancelled"))
                else:
                    outer.set_exception(f.exception())
            except BaseException as exc:
                if not outer.done():
                    outer.set_exception(exc)

        inner.add_done_callback(done)
        return outer

    def check_workers(self) -> None:
        """Raise :class:`UsageError` when a worker runs its tasks in a daemonic process
        (:data:`DAEMON_MESSAGE`), or none is there."""
        if not self._workers:
            raise UsageError(f"{CLUSTER_OPTION}: the scheduler has no workers; start some "
                             "with dask worker ADDRESS --resources ... (docs/scale.md)")
        daemonic = sorted(a for a, d in self.client.run(_daemonic).items() if d)
        if daemonic:
            raise UsageError(f"{CLUSTER_OPTION}: worker(s) {', '.join(daemonic)}: "
                             f"{DAEMON_MESSAGE}")

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        """Close the client (the cluster's workers are the cluster's to end)."""
        with contextlib.suppress(Exception):  # a scheduler already gone has nothing left
            self.client.close()


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[DaskPool]:
    """A ``LocalCluster`` of ``workers`` processes, one thread each, each declaring every
    resource; its workers not daemonic, so that their tasks can start target processes."""
    if workers < 1:
        raise UsageError(f"{CLUSTER_OPTION}: local:N needs N ≥ 1 worker processes, got "
                         f"{workers}")
    distributed = _import_distributed()
    import dask

    # read by the nanny each time it (re)starts a worker: held for the cluster's life
    with dask.config.set({"distributed.worker.daemon": False}), \
            distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                     processes=True, dashboard_address=None,
                                     resources=dict.fromkeys(ALL_RESOURCES, 1)) as cluster, \
            distributed.Client(cluster) as client:
        pool = DaskPool(client)
        yield pool


@contextlib.contextmanager
def connect(address: str, timeout_s: float) -> Iterator[DaskPool]:
    """The workers of the scheduler at ``address``; :class:`UsageError` when it does not
    answer within ``timeout_s`` seconds or its workers cannot run targets."""
    distributed = _import_distributed()
    try:
        client = distributed.Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"{CLUSTER_OPTION}: no Dask scheduler answered at {address} within "
                         f"{timeout_s:g} s ({type(exc).__name__}: {exc}); expected the "
                         "address of a running scheduler (dask scheduler prints it) or "
                         "local:N") from None
    pool = DaskPool(client)
    try:
        pool.check_workers()
        yield pool
    finally:
        pool.shutdown()
