"""Where a scan's tile tasks run: threads on this machine (the default) or a Dask cluster.

Both take the same task list (a function, objects the tasks share, argument tuples that refer
to those by :class:`Shared` keys) and yield ``(task index, result)`` as tasks finish, so the
scan, its cache and its progress do not care which one ran them. A task only reads its
arguments, so the results are the same bits either way.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numba

from mlmg.errors import BuildError
from mlmg.project.config import scheduler_problem


@dataclass(frozen=True)
class Shared:
    """Stands for the shared object ``key`` in a task's arguments (sent to a cluster once)."""

    key: str


def _openblas_thread_control() -> tuple[Callable, Callable] | None:
    """OpenBLAS' (set, get) number-of-threads functions, if an OpenBLAS is loaded (Linux)."""
    try:
        with open("/proc/self/maps") as maps:
            libs = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()})
    except OSError:
        return None
    names = [(f"{p}_set_num_threads{s}", f"{p}_get_num_threads{s}")
             for p in ("scipy_openblas", "openblas") for s in ("64_", "")]
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in names:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                return getattr(lib, set_name), getattr(lib, get_name)
    return None


@contextmanager
def blas_single_threaded() -> Iterator[None]:
    """Run OpenBLAS single-threaded meanwhile (no-op for another BLAS).

    The scan runs one tile per worker thread. OpenBLAS' own threads, spinning between the
    many small GEMMs, would fight those workers for the cores."""
    control = _openblas_thread_control()
    if control is None:
        yield
        return
    set_threads, get_threads = control
    before = int(get_threads())
    set_threads(1)
    try:
        yield
    finally:
        set_threads(before)


def _resolve(args: tuple, shared: dict[str, Any]) -> tuple:
    return tuple(shared[a.key] if isinstance(a, Shared) else a for a in args)


class LocalExecutor:
    """Tasks on a pool of threads (numba's thread count: every core), BLAS single-threaded.

    The kernels release the GIL, so threads run tiles truly in parallel. Interrupted (Ctrl-C),
    queued tasks are dropped and running ones finish."""

    name = "local"

    def __init__(self, threads: int | None = None):
        self.threads = int(threads or numba.get_num_threads())

    def run(self, fn: Callable, shared: dict[str, Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        if not tasks:
            return
        pool = ThreadPoolExecutor(self.threads)
        try:
            with blas_single_threaded():
                futures = {pool.submit(fn, *_resolve(t, shared)): i for i, t in enumerate(tasks)}
                for future in as_completed(futures):
                    # a finished future holds its result: kept in the dict, every tile's output
                    # of a layer stayed in memory until its scan ended (GBs on a large library)
                    i, out = futures.pop(future), future.result()
                    del future
                    yield i, out
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        """Nothing to release."""


_worker_ready = False
LOST_DATA_RETRIES = 3
WORKER_WAIT_S = 60.0


def _on_worker(fn: Callable, *args: Any) -> Any:
    """A task on a Dask worker: one BLAS thread per worker thread, set once per process."""
    global _worker_ready
    if not _worker_ready:
        control = _openblas_thread_control()
        if control is not None:
            control[0](1)
        _worker_ready = True
    return fn(*args)


class DaskExecutor:
    """Tasks on a ``dask.distributed`` cluster: the scheduler at ``address``, or, with
    ``workers``, a LocalCluster of that many single-threaded worker processes on loopback.

    Shared objects are scattered once; results come back to this process. Dask re-runs the
    tasks of a lost worker elsewhere; a round that loses a shared object or a connection to lost
    workers is run again once a worker is back (up to ``LOST_DATA_RETRIES`` times), scattering
    again what the tasks left need; a build stopped altogether resumes from the tile cache."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of mlmg
            raise BuildError("the Dask executor needs the 'distributed' package") from None
        self.cluster = None
        try:
            if address is None:
                self.cluster = LocalCluster(
                    n_workers=int(workers or 2), threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address="127.0.0.1:0", worker_dashboard_address=None,
                    env={"OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"},
                )
                self.client = Client(self.cluster)
            else:
                self.client = Client(address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            self.close()
            raise BuildError(f"cannot reach the Dask scheduler at {address or 'a new LocalCluster'}: {exc}") from None
        self.name = f"dask {address or f'LocalCluster({workers or 2} workers)'}"
        self.threads = sum(self.client.nthreads().values())

    def run(self, fn: Callable, shared: dict[str, Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        if not tasks:
            return
        from distributed import KilledWorker
        from distributed.client import FutureCancelledError

        left = set(range(len(tasks)))
        for attempt in range(LOST_DATA_RETRIES + 1):
            try:
                yield from self._round(fn, shared, tasks, left)
                return
            except KilledWorker as exc:  # a task that kills every worker it runs on: no retry helps
                failure: Exception = exc
                break
            except (FutureCancelledError, OSError, TimeoutError) as exc:  # OSError: CommClosedError too
                failure = exc
                if attempt == LOST_DATA_RETRIES or not self._workers_back():
                    break
        raise BuildError(
            f"the Dask cluster failed ({type(failure).__name__}: {failure}); the tiles finished so far are cached: "
            "the same command resumes"
        )

    def _workers_back(self) -> bool:
        """Wait for a worker to serve the next round; False if none comes or the scheduler is gone.

        Lost workers fail a round in more ways than cancelled futures: a scatter the scheduler
        sends to a worker that just died closes the client's stream (CommClosedError)."""
        try:
            self.client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (OSError, TimeoutError):
            return False
        return True

    def _round(self, fn: Callable, shared: dict[str, Any], tasks: Sequence[tuple], left: set[int]) -> Iterator:
        """Scatter the shared objects and run the tasks in ``left``, removing each as it is yielded.

        Scattered data has no task to recompute it, and Dask keeps one copy (its memory manager
        drops extra replicas), so a killed worker can take an object with it; the tasks that
        needed it are then cancelled, and the next round scatters again and runs what is left."""
        from distributed import as_completed as dask_completed

        used = {a.key for i in left for a in tasks[i] if isinstance(a, Shared)}
        futures: dict = {}
        remote: dict = {}
        try:
            remote = {key: self.client.scatter(shared[key], hash=False) for key in sorted(used)}
            for i in sorted(left):
                args = tuple(remote[a.key] if isinstance(a, Shared) else a for a in tasks[i])
                futures[self.client.submit(_on_worker, fn, *args, pure=False)] = i
            for future in dask_completed(futures):
                out = future.result()
                i = futures.pop(future)  # released: the workers may drop its result
                left.discard(i)
                del future
                yield i, out
        finally:
            self.client.cancel(list(futures) + list(remote.values()))

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self.cluster
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def max_workers() -> int:
    """The most local Dask workers a build may start: more processes than cores only wait, and
    each holds its own copy of the shared tiles' inputs."""
    return 2 * (os.cpu_count() or 1)


def check_executor(scheduler: str | None = None, workers: int | None = None) -> None:
    """A BuildError, before any work, for a worker count or scheduler address no cluster can have."""
    if workers is not None and workers < 1:
        raise BuildError(f"workers must be at least 1, got {workers:,}")
    if workers is not None and workers > max_workers():
        raise BuildError(f"{workers:,} workers are more than twice this machine's cores (`nproc`): each is a process "
                         "running one tile at a time, so the rest would only wait")  # fmt: skip
    problem = None if scheduler is None else scheduler_problem(scheduler)
    if problem is not None:
        raise BuildError(problem)


def make_executor(scheduler: str | None = None, workers: int | None = None) -> LocalExecutor | DaskExecutor:
    """The executor a build asked for: a scheduler address, a LocalCluster of ``workers``
    (``workers`` alone), or threads here. Close it when done (``contextlib.closing``)."""
    check_executor(scheduler, workers)
    if scheduler is None and workers is None:
        return LocalExecutor()
    return DaskExecutor(scheduler, None if scheduler else workers)
