"""Where the cells of a benchmark run: in this process, in local processes, or on a Dask cluster.

Each executor has the same four methods: ``submit(fn, *args)`` returns a future,
``wait_any(futures)`` returns those that finished, ``recover(exc)`` repairs the
executor after a worker died, ``close(cancel)`` shuts it down.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

__all__ = ["EXECUTORS", "THREAD_VARS", "limit_threads", "make_executor", "map_jobs"]

#: how cells are run: local processes, in this process, or on a Dask cluster
EXECUTORS = ("process", "serial", "dask")

#: environment variables that size the BLAS / OpenMP thread pools
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS")


def limit_threads() -> None:
    """One BLAS/OpenMP thread per worker, so that N workers use N cores and do not fight."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(limits=1)
    except Exception:  # threadpoolctl missing or a library it cannot handle: the env vars still apply
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


class _Serial:
    """Runs each cell at submission, in this process (debugging, workers=1)."""

    def submit(self, fn, *args):
        fut = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future like the other executors
            fut.set_exception(exc)
        return fut

    def wait_any(self, futures):
        return set(futures)

    def recover(self, exc):
        pass

    def close(self, cancel: bool = False):
        pass


class _Processes:
    """Local worker processes (spawned: no fork of a parent that may hold threads)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = self._start()

    def _start(self):
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=limit_threads)

    def recover(self, exc):
        """A worker died (killed, out of memory, a crash in a solver): start a new pool."""
        if isinstance(exc, BrokenProcessPool) and getattr(self.pool, "_broken", False):
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._start()

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def wait_any(self, futures):
        done, _ = wait(futures, return_when=FIRST_COMPLETED)
        return done

    def close(self, cancel: bool = False):
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _Dask:
    """A Dask distributed cluster: a local one with ``workers`` processes, or ``scheduler_address``."""

    def __init__(self, workers: int, scheduler_address: str | None):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise ImportError('executor "dask" needs Dask distributed, an optional extra: '
                              'pip install -e ".[distributed]"') from None
        self._cluster = None
        if scheduler_address:
            self.client = Client(scheduler_address)
        else:
            # one thread per worker process, and the BLAS/OpenMP pools limited before they start
            with dask.config.set({"distributed.nanny.pre-spawn-environ": {v: "1" for v in THREAD_VARS}}):
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def recover(self, exc):
        pass  # the scheduler replaces lost workers itself

    def wait_any(self, futures):
        from distributed import wait
        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return set(done)

    def close(self, cancel: bool = False):
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(executor: str, workers: int, scheduler_address: str | None):
    if executor == "serial" or (executor == "process" and workers == 1):
        return _Serial()
    if executor == "process":
        return _Processes(workers)
    return _Dask(workers, scheduler_address)


def map_jobs(fn, jobs, workers: int = 1, executor: str = "process", scheduler_address: str | None = None) -> list:
    """``[fn(*job) for job in jobs]``, on the executor a benchmark runs its cells on.

    Parameters
    ----------
    fn : callable
        A module-level function (the workers import it: ``"process"`` spawns them).
    jobs : iterable of tuple
        The arguments of each call.
    workers : int
        Worker processes (1: in this process, in turn).
    executor : {"process", "serial", "dask"}
    scheduler_address : str, optional
        A Dask scheduler (``executor="dask"``).

    Returns
    -------
    list
        The results in the order of ``jobs``; the first job that raised re-raises here.
    """
    jobs = [tuple(job) for job in jobs]
    ex = make_executor(executor, max(1, min(int(workers), len(jobs) or 1)), scheduler_address)
    try:
        futures = [ex.submit(fn, *job) for job in jobs]
        return [f.result() for f in futures]
    finally:
        ex.close()
