"""Where the campaigns run: this process, a local process pool, or Dask (local or a cluster).

Every engine runs :func:`safe_run` (one campaign, never raising) on each job and yields the
records as the campaigns complete:

* ``serial``: one after the other in this process (for debugging and small tests);
* ``processes``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` spawned
  processes, each of which ends itself when its parent is gone (a killed run leaves no
  process behind); when a worker dies, the pool is started again for the campaigns not
  done (at most :data:`MAX_POOL_RESTARTS` times; then they fail, retried by the next run);
* ``dask``: Dask distributed, on a ``LocalCluster`` of ``workers`` processes (one thread
  each; every server, HTTP included, bound to 127.0.0.1 on a free port) or, given ``scheduler``, on the cluster of that
  scheduler (``dask scheduler`` / ``dask worker``); a worker lost is retried by the
  scheduler, and a campaign that keeps killing workers fails alone.

``dask`` is imported only here and only by the ``dask`` engine: ``import kalibrot_pin``
never imports it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.fleet.campaign import CampaignJob, CampaignRecord, failed_record, run_campaign

ENGINES = ("auto", "dask", "processes", "serial")
"""``auto``: Dask's local cluster when Dask is installed, else the process pool."""
INSTALL_HINT = (
    "pip install -e '.[fleet]' in the kalibrot-pin folder (or pip install 'dask[distributed]')"
)
WORKER_TIMEOUT = 60.0
"""Seconds to wait for a first worker on a cluster's scheduler."""
MAX_POOL_RESTARTS = 3
"""How often the process pool is started again after a worker died, before the campaigns
left fail (the next run retries them)."""
PARENT_POLL = 0.5
"""Seconds between a pool worker's checks that the process that started it still runs."""


def dask_available() -> bool:
    """Whether Dask distributed can be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def default_workers() -> int:
    """The CPUs this process may use (its affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def safe_run(job: CampaignJob) -> CampaignRecord:
    """:func:`run_campaign`, with any exception recorded as the campaign's failure."""
    t0 = time.perf_counter()
    try:
        return run_campaign(job)
    except Exception as err:  # an unwritable RESULTS folder, another run writing it, ...
        return failed_record(job, f"{type(err).__name__}: {err}", time.perf_counter() - t0)


def _watch_parent(parent: int) -> None:
    """Pool worker initializer: end this process when ``parent`` is gone (SIGKILL-ed)."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(3)

    threading.Thread(target=watch, name="kalibrot-parent-watch", daemon=True).start()


class Engine:
    """An open engine: :meth:`run` yields the records of jobs as they complete.

    Attributes:
        name: ``serial``, ``processes`` or ``dask``.
        workers: The number of workers (those connected, for a cluster).
        address: The Dask scheduler's address, or None.
    """

    name = "serial"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        self.workers = workers
        self.address = address

    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[CampaignRecord]:
        """Run every job; yield each record when its campaign completes."""
        for job in jobs:
            yield safe_run(job)

    def close(self) -> None:
        """Stop the workers (the engine's own) and release the connection."""


class _PoolEngine(Engine):
    name = "processes"

    def __init__(self, workers: int) -> None:
        super().__init__(workers)
        self._pool: Any = None

    def _start(self) -> Any:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(
            self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_watch_parent,
            initargs=(os.getpid(),),
        )
        return self._pool

    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[CampaignRecord]:
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        todo, restarts = list(jobs), 0
        while todo:
            pool = self._start()
            futures = {pool.submit(safe_run, j): j for j in todo}
            todo = []
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except BrokenProcessPool:  # a worker died: which job killed it is unknown
                    todo.append(futures[fut])
            self.close()
            restarts += 1 if todo else 0
            if todo and restarts > MAX_POOL_RESTARTS:
                why = (
                    f"worker processes died {restarts} times; not run (the next run retries "
                    "it; the dask engine tells which campaign kills its worker)"
                )
                yield from (failed_record(j, why) for j in todo)
                return

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class _DaskEngine(Engine):
    name = "dask"

    def __init__(self, client: Any, cluster: Any, workers: int, address: str) -> None:
        super().__init__(workers, address)
        self._client = client
        self._cluster = cluster
        self._token = secrets.token_hex(4)

    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[CampaignRecord]:
        from distributed import as_completed

        pending: dict[str, tuple[Any, CampaignJob]] = {}
        done = as_completed()
        for j in jobs:
            fut = self._client.submit(safe_run, j, key=f"calibrate-{j.key}-{self._token}",
                                      pure=False)  # fmt: skip
            pending[fut.key] = (fut, j)
            done.add(fut)
        try:
            for fut in done:
                _, job = pending.pop(fut.key)
                try:
                    record = fut.result()
                except Exception as err:  # KilledWorker, a lost connection: this one fails
                    record = failed_record(job, f"{type(err).__name__}: {err}")
                fut.release()  # the worker may forget the result
                yield record
        finally:
            self._client.cancel([f for f, _ in pending.values()])

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()


def _import_dask(why: str) -> Any:
    try:
        import distributed
    except ImportError as err:
        raise ProblemError(f"{why} needs Dask distributed: {INSTALL_HINT}") from err
    return distributed


def _dask_local(workers: int) -> _DaskEngine:
    import dask

    distributed = _import_dask("the dask engine")
    # the workers' statistical profiler keeps growing its history (0.5 to 1 MB a campaign)
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = _local_cluster(distributed, workers)
    try:
        client = distributed.Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return _DaskEngine(client, cluster, workers, cluster.scheduler_address)


def _local_cluster(distributed: Any, workers: int) -> Any:
    return distributed.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address="127.0.0.1:0",  # the HTTP servers too: on loopback, any free port
        silence_logs=logging.ERROR,
    )


def _dask_remote(address: str) -> _DaskEngine:
    distributed = _import_dask(f"--scheduler {address}")
    try:
        client = distributed.Client(address, timeout=WORKER_TIMEOUT)
    except OSError as err:
        raise ProblemError(
            f"--scheduler {address}: cannot connect to a Dask scheduler there ({err})"
        ) from err
    try:
        client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
    except Exception as err:
        client.close()
        raise ProblemError(
            f"--scheduler {address}: no worker connected within {WORKER_TIMEOUT:g} s (start "
            f"some with: dask worker {address} --nthreads 1)"
        ) from err
    n = len(client.scheduler_info().get("workers", {}))
    return _DaskEngine(client, None, n, address)


def _positive_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_cluster(engine: str, workers: int | None, scheduler: str) -> None:
    """``scheduler``: Dask, and no local workers."""
    if workers is not None:
        raise ProblemError("give --workers N (local processes) or --scheduler ADDRESS, not both")
    if engine not in ("auto", "dask"):
        raise ProblemError(f"--scheduler runs on Dask; engine {engine!r} cannot use it")
    _import_dask(f"--scheduler {scheduler}")


def check_engine(
    engine: str = "auto", workers: int | None = None, scheduler: str | None = None
) -> str:
    """Check the engine's options before any work; the engine that will run.

    Returns:
        ``"serial"``, ``"processes"``, ``"dask"`` (local) or ``"cluster"`` (``scheduler``).

    Raises:
        ProblemError: An unknown engine, ``workers`` < 1, both ``workers`` and
            ``scheduler``, or Dask missing for ``dask`` or ``scheduler`` (with the install
            line).
    """
    if engine not in ENGINES:
        raise ProblemError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if scheduler is not None:
        _check_cluster(engine, workers, scheduler)
        return "cluster"
    if workers is not None and not _positive_int(workers):
        raise ProblemError(f"--workers: expected an integer >= 1, got {workers!r}")
    if engine == "serial":
        return "serial"
    if engine == "processes" or (engine == "auto" and not dask_available()):
        return "processes"
    _import_dask("the dask engine")
    return "dask"


def open_engine(
    engine: str = "auto", workers: int | None = None, scheduler: str | None = None
) -> Engine:
    """Start an engine (close it with :meth:`Engine.close`).

    Args:
        engine: One of :data:`ENGINES`.
        workers: Local workers (default :func:`default_workers`); not with ``scheduler``.
        scheduler: A Dask scheduler's address (``tcp://HOST:PORT``): run on its cluster.

    Raises:
        ProblemError: As :func:`check_engine`, or no scheduler or worker reachable.
    """
    kind = check_engine(engine, workers, scheduler)
    n = default_workers() if workers is None else workers
    if kind == "cluster":
        assert scheduler is not None
        return _dask_remote(scheduler)
    if kind == "serial":
        return Engine(1)
    if kind == "processes":
        return _PoolEngine(n)
    return _dask_local(n)


__all__ = [
    "ENGINES",
    "INSTALL_HINT",
    "Engine",
    "check_engine",
    "dask_available",
    "default_workers",
    "open_engine",
    "safe_run",
]
