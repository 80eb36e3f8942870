"""Where a study's chunks run: this machine's cores, or a Dask cluster.

An engine maps a picklable task function over picklable tasks and yields
``(index, result)`` pairs as they finish, in any order.  The study writes each result as
it arrives and merges them in task order afterwards, so the outcome never depends on
which engine ran a chunk or when it finished.

* :class:`LocalEngine` -- a process pool of ``workers`` processes (default: every core).
  On Linux the workers are forked: they start with this process's modules imported,
  where a spawned worker first spends 1-2 s importing numpy, scipy and numba (a fifth
  of a 1000-run study on two cores); elsewhere, or with ``start_method='spawn'``, they
  are spawned with one BLAS thread each (the batched products are small; more threads
  per process only contend for the same cores).  A forked worker keeps this process's
  BLAS threads: the few products large enough to use them cost ~3% more CPU than with
  one thread, at the same wall time (1000 runs x 4 methods on 2 cores).  ``workers=1``
  runs in this process (no pool; what the tests and a debugger want).
* :class:`DaskEngine` -- ``dask.distributed``: ``tcp://HOST:8786`` connects to a running
  scheduler (``dask scheduler`` / ``dask worker tcp://HOST:8786 --nthreads 1`` on the
  hosts); ``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes
  for the study and closes it afterwards.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import sys
from typing import Callable, Iterable, Iterator

_THREAD_VARS = ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS')


class EngineError(RuntimeError):
    """The engine cannot start (e.g. no scheduler at the address); one line."""


class LocalEngine:
    name = 'local'

    def __init__(self, workers: int | None = None, start_method: str | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)
        if start_method is None:
            fork_ok = sys.platform.startswith('linux') and 'fork' in multiprocessing.get_all_start_methods()
            start_method = 'fork' if fork_ok else 'spawn'
        self.start_method = start_method

    def describe(self) -> str:
        return f'local, {self.workers} process{"es" if self.workers > 1 else ""}'

    def map_unordered(self, fn: Callable, tasks: Iterable) -> Iterator:
        tasks = list(tasks)
        if self.workers == 1 or len(tasks) <= 1:
            for i, task in enumerate(tasks):
                yield i, fn(task)
            return
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update(dict.fromkeys(_THREAD_VARS, '1'))    # inherited by the spawned workers
        try:
            pool = cf.ProcessPoolExecutor(min(self.workers, len(tasks)),
                                          mp_context=multiprocessing.get_context(self.start_method))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        with pool:
            futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
            try:
                for fut in cf.as_completed(futures):
                    yield futures.pop(fut), fut.result()
            finally:
                for fut in futures:
                    fut.cancel()


class DaskEngine:
    name = 'dask'

    def __init__(self, scheduler: str):
        self.scheduler = scheduler

    def describe(self) -> str:
        return f'dask {self.scheduler}'

    def _client(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError as err:      # pragma: no cover - pinned in requirements.txt
            raise EngineError(f'--scheduler needs dask.distributed: {err}') from None
        if self.scheduler.startswith('local:'):
            try:
                n = int(self.scheduler.split(':', 1)[1])
            except ValueError:
                n = 0
            if n < 1:
                raise EngineError(f'--scheduler {self.scheduler}: expected local:N with N >= 1')
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
            return Client(cluster), cluster
        try:
            return Client(self.scheduler, timeout='10s'), None
        except (OSError, TimeoutError, ValueError) as err:
            raise EngineError(f'--scheduler {self.scheduler}: cannot connect ({err})') from None

    def map_unordered(self, fn: Callable, tasks: Iterable) -> Iterator:
        from distributed import as_completed
        tasks = list(tasks)
        client, cluster = self._client()
        try:
            # pure=False: every task runs (the keys would be equal for equal arguments anyway)
            futures = client.map(fn, tasks, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                result = fut.result()
                i = index[fut.key]
                fut.release()
                yield i, result
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def make_engine(scheduler: str | None = None, workers: int | None = None):
    """``None`` -> :class:`LocalEngine` (``workers`` processes); else a :class:`DaskEngine`."""
    if not scheduler:
        return LocalEngine(workers)
    if not (scheduler.startswith('local:') or '://' in scheduler):
        raise EngineError(f'--scheduler {scheduler}: expected tcp://HOST:PORT or local:N')
    return DaskEngine(scheduler)
